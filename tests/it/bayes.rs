//! MC dropout and deep ensembles through the Predictor.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bayesdepth::graph::plan::OpKind;
use bayesdepth::kernels::welford_update::Accumulators;
use bayesdepth::meta::DropoutMode;
use bayesdepth::RgbImage;
use bayesdepth::{GpuContext, Input, Model, ModelConfig, Prediction, RunOptions, Session};
use bayesdepth_eval::io::npy;

use crate::common::{
    assert_close, assert_within_range, check_close, check_within_range, gpu, session,
};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn tiny() -> Model {
    Model::load(fixtures().join("tiny.safetensors")).unwrap()
}

fn image() -> RgbImage {
    let rgb = npy::read_u8(fixtures().join("tiny_input_rgb.npy")).unwrap();
    RgbImage::new(rgb.shape[1] as u32, rgb.shape[0] as u32, rgb.data).unwrap()
}

fn ctx() -> Option<Arc<GpuContext>> {
    gpu().map(Arc::new)
}

fn predictor(ctx: &Arc<GpuContext>, models: &[Model], config: ModelConfig) -> Session {
    session(ctx.clone(), models, config).unwrap()
}

fn planes(p: &Prediction) -> Vec<f32> {
    [p.depth.as_slice(), &p.epistemic, &p.aleatoric, &p.total].concat()
}

/// The M = 8 moments of the fixture (CEnc, p = 0.3, passes 0..7, f64 in PyTorch) within the
/// issue's bound of 1e-4 of each plane's range. Measured on lavapipe: every plane within
/// 2.3e-6 of its range (f32 Welford against f64 two-pass).
#[test]
fn tiny_moments_over_8_passes_match_pytorch() {
    let Some(ctx) = ctx() else { return };
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("tiny.json")).unwrap())
            .unwrap();
    let seed = meta["moments"]["seed"].as_u64().unwrap();
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let got = p
        .predict(&image(), RunOptions::new(8).with_seed(seed))
        .unwrap();
    let want = npy::read_f32(fixtures().join("tiny_moments.npy")).unwrap();
    let n = (got.width * got.height) as usize;
    let names = ["depth", "epistemic", "aleatoric", "total"];
    for (k, (name, plane)) in names
        .iter()
        .zip([&got.depth, &got.epistemic, &got.aleatoric, &got.total])
        .enumerate()
    {
        let w = &want.data[k * n..(k + 1) * n];
        let d = assert_within_range(name, plane, w, 1e-4);
        eprintln!("{name}: max abs error {:e}, range {}", d.max, d.span);
    }
    // The mutation this comparison must catch: a NaN in one pixel of the Welford output.
    let mut poisoned = got.depth.clone();
    poisoned[5] = f32::NAN;
    assert!(check_within_range("depth", &poisoned, &want.data[..n], 1e-4, 0.0).is_err());
}

/// Reusing the deterministic prefix changes no bit. With reuse, the first dropout site is
/// also split off its conv (the conv runs once, a dropout op draws each sample's masks); the
/// full recompute keeps dropout fused into every conv's epilogue. CEnc's first site is the
/// stem's (site 0), CDec's the decoder's first conv; element and channel masks.
#[test]
fn prefix_reuse_gives_the_same_bits_as_recomputing() {
    let Some(ctx) = ctx() else { return };
    // The split dropout kernel reads its input through a texture where the convs do: both
    // ways, on the device's own reads and the other.
    let other = Arc::new(gpu().unwrap().with_reads(match ctx.conv_geometry().reads {
        bayesdepth::ConvReads::Storage => bayesdepth::ConvReads::Texture,
        bayesdepth::ConvReads::Texture => bayesdepth::ConvReads::Storage,
    }));
    for ctx in [ctx, other] {
        prefix_reuse_keeps_the_bits(&ctx);
    }
}

fn prefix_reuse_keeps_the_bits(ctx: &Arc<GpuContext>) {
    let opts = RunOptions::new(6).with_seed(42);
    // The dropout kernel takes 4 elements per invocation where a plane is whole vec4s (site 0,
    // 5, 26 here) and 1 otherwise: the tiny model's deepest planes are 2x3 (sites 16, 17).
    let cases = [
        ((17..27).collect::<Vec<u32>>(), DropoutMode::Element),
        (vec![16], DropoutMode::Element),
        (vec![26], DropoutMode::Element),
        ((0..17).collect(), DropoutMode::Element),
        ((0..17).collect(), DropoutMode::Channel),
        (vec![0, 20], DropoutMode::Channel),
        (vec![5], DropoutMode::Element),
    ];
    for (sites, mode) in cases {
        let mut model = tiny();
        model.meta.dropout.mode = mode;
        let config = ModelConfig::default()
            .with_dropout_p(Some(0.4))
            .with_dropout_sites(Some(sites.clone()));
        let mut reuse = predictor(ctx, std::slice::from_ref(&model), config.clone());
        let mut full = predictor(ctx, &[model], config.with_reuse_prefix(false));
        assert!(reuse.model().plan().repeat_from > 0 && full.model().plan().repeat_from == 0);
        let split = reuse.model().plan().ops[reuse.model().plan().first_stochastic]
            .kind
            .clone();
        assert!(
            matches!(split, OpKind::Dropout { dropout, .. } if dropout.site == sites[0]),
            "sites {sites:?}: the first site is split off its conv"
        );
        let a = reuse.predict(&image(), opts).unwrap();
        let b = full.predict(&image(), opts).unwrap();
        assert!(
            a == b,
            "sites {sites:?} {mode:?}, {:?} reads: prefix reuse changed the result",
            ctx.conv_geometry().reads
        );
        assert!(
            a.epistemic.iter().any(|&e| e > 0.0),
            "dropout must make passes differ"
        );
    }
}

/// A prediction drawn with the 64-bit Philox multiplies (where the device has SHADER_INT64)
/// has the bits of one drawn with the portable generator: batched CEnc with masks in the
/// fused conv epilogues and the split dropout kernel, and CDec.
#[test]
fn the_64_bit_and_the_portable_philox_predict_the_same_bits() {
    let Some(ctx) = ctx() else { return };
    if !ctx.philox_int64() {
        eprintln!(
            "!!! no SHADER_INT64 on {}: only the portable generator here",
            ctx.adapter_info().name
        );
        return;
    }
    let portable = Arc::new(gpu().unwrap().with_portable_philox());
    let opts = RunOptions::new(7).with_seed(11);
    for (sites, mode) in [
        ((0..17).collect::<Vec<u32>>(), DropoutMode::Element),
        ((17..27).collect(), DropoutMode::Channel),
    ] {
        let mut model = tiny();
        model.meta.dropout.mode = mode;
        let config = ModelConfig::default()
            .with_dropout_p(Some(0.4))
            .with_dropout_sites(Some(sites.clone()))
            .with_batch(Some(4));
        let a = predictor(&ctx, std::slice::from_ref(&model), config.clone())
            .predict(&image(), opts)
            .unwrap();
        let b = predictor(&portable, &[model], config)
            .predict(&image(), opts)
            .unwrap();
        assert!(a == b, "sites {sites:?} {mode:?}: the generators disagree");
        assert!(
            a.epistemic.iter().any(|&e| e > 0.0),
            "dropout must make passes differ"
        );
    }
}

#[test]
fn same_seed_same_bits_other_seed_other_result() {
    let Some(ctx) = ctx() else { return };
    let opts = RunOptions::new(4).with_seed(7);
    let mut one = predictor(&ctx, &[tiny()], ModelConfig::default());
    let a = one.predict(&image(), opts).unwrap();
    let again = one.predict(&image(), opts).unwrap();
    let mut two = predictor(&ctx, &[tiny()], ModelConfig::default());
    let fresh = two.predict(&image(), opts).unwrap();
    assert!(
        a == again && a == fresh,
        "the same seed must give the same bits"
    );
    let other = one.predict(&image(), opts.with_seed(8)).unwrap();
    let differing = a
        .depth
        .iter()
        .zip(&other.depth)
        .filter(|(x, y)| x != y)
        .count();
    assert!(
        differing > a.depth.len() / 2,
        "only {differing} pixels differ between seeds 7 and 8"
    );
}

/// M = 260 crosses a submission boundary (256 passes each): the result equals Welford over the
/// 260 single passes, folded on the CPU.
#[test]
fn many_passes_equal_welford_over_single_passes() {
    let Some(ctx) = ctx() else { return };
    let (passes, seed) = (260u32, 99u64);
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let all = p
        .predict(&image(), RunOptions::new(passes).with_seed(seed))
        .unwrap();
    assert_eq!(all.samples, passes);
    let mut acc = Accumulators::new(all.depth.len());
    for m in 0..passes {
        let one = p
            .predict(
                &image(),
                RunOptions::new(1).with_seed(seed).with_first_pass(m),
            )
            .unwrap();
        acc.update(&one.depth, &one.aleatoric);
    }
    let epistemic: Vec<f32> = acc.m2.iter().map(|v| v / passes as f32).collect();
    // Same f32 operations in the same order, except FMA contraction on the GPU.
    assert_close("depth", &all.depth, &acc.mean, 1e-6);
    assert_close("epistemic", &all.epistemic, &epistemic, 1e-5);
    assert_close("aleatoric", &all.aleatoric, &acc.alea_mean, 1e-6);
}

#[test]
fn memory_does_not_grow_with_passes() {
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    p.predict(&image(), RunOptions::new(1).with_seed(0))
        .unwrap();
    let m1 = p.memory();
    let before = ctx
        .device()
        .generate_allocator_report()
        .map(|r| r.total_allocated_bytes);
    p.predict(&image(), RunOptions::new(64).with_seed(0))
        .unwrap();
    assert_eq!(
        m1,
        p.memory(),
        "memory report changed between M = 1 and M = 64"
    );
    let after = ctx
        .device()
        .generate_allocator_report()
        .map(|r| r.total_allocated_bytes);
    assert_eq!(before, after, "the allocator grew between M = 1 and M = 64");
}

fn perturbed(model: &Model, factor: f32) -> Model {
    let mut m = model.clone();
    for t in m.members_mut()[0].convs.values_mut() {
        t.bias.iter_mut().for_each(|b| *b *= factor);
    }
    m
}

#[test]
fn an_ensemble_is_the_moments_of_its_members() {
    let Some(ctx) = ctx() else { return };
    let members = [tiny(), perturbed(&tiny(), 1.5), perturbed(&tiny(), 0.5)];
    let off = || ModelConfig::default().with_dropout_sites(Some(vec![]));
    let opts = RunOptions::new(1).with_seed(0);
    let mut ensemble = predictor(&ctx, &members, off());
    assert_eq!(ensemble.model().member_count(), 3);
    let got = ensemble.predict(&image(), opts).unwrap();
    assert_eq!(got.samples, 3);
    let mut acc = Accumulators::new(got.depth.len());
    for m in &members {
        let one = predictor(&ctx, std::slice::from_ref(m), off())
            .predict(&image(), opts)
            .unwrap();
        acc.update(&one.depth, &one.aleatoric);
    }
    let epistemic: Vec<f32> = acc.m2.iter().map(|v| v / 3.0).collect();
    assert_close("ensemble depth", &got.depth, &acc.mean, 1e-6);
    assert_close("ensemble epistemic", &got.epistemic, &epistemic, 1e-5);
    assert_close("ensemble aleatoric", &got.aleatoric, &acc.alea_mean, 1e-6);
    // The mutation these comparisons must catch: a NaN in one pixel of the head's output.
    let mut poisoned = got.epistemic.clone();
    poisoned[5] = f32::NAN;
    assert!(check_close("ensemble epistemic", &poisoned, &epistemic, 1e-5).is_err());
    assert!(
        got.epistemic.iter().any(|&e| e > 1e-6),
        "different members must disagree"
    );

    // N members hold N weight sets and share everything else.
    let single = predictor(&ctx, &[tiny()], off()).memory();
    let mut two = predictor(&ctx, &members[..2], off());
    two.predict(&image(), opts).unwrap();
    let (two, three) = (two.memory(), ensemble.memory());
    assert_eq!(three.weights, 3 * single.weights);
    assert_eq!(2 * three.weights, 3 * two.weights);
    assert_eq!(three.activations, two.activations);
    assert_eq!(three.accumulators, two.accumulators);
    assert_eq!(three.staging, two.staging);
}

#[test]
fn bad_requests_are_clear_errors() {
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let err = p
        .predict(&image(), RunOptions::new(0).with_seed(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("passes") && err.contains("got 0"), "{err}");

    let err = session(ctx.clone(), &[], ModelConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("expected at least one model"), "{err}");

    let mut other = tiny();
    other.widths.dec[0] = 7;
    other.path = PathBuf::from("other.safetensors");
    let err = session(ctx.clone(), &[tiny(), other], ModelConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("members must share an architecture") && err.contains("other.safetensors"),
        "{err}"
    );

    // Members whose metadata differs in anything but dropout are refused, naming the field:
    // the runtime reads one normalization, one pair of heads and one depth range for all.
    let mut deeper = tiny();
    deeper.meta.max_depth_m = 5.0;
    deeper.path = PathBuf::from("deeper.safetensors");
    let err = session(ctx.clone(), &[tiny(), deeper], ModelConfig::default())
        .err()
        .unwrap();
    assert_eq!(err.kind(), bayesdepth::ErrorKind::InvalidInput);
    let err = err.to_string();
    assert!(
        err.contains("`max_depth` is 10 in") && err.contains("and 5 in `deeper.safetensors`"),
        "{err}"
    );
    let mut other_std = tiny();
    other_std.meta.std[1] = 0.3;
    let err = session(ctx.clone(), &[tiny(), other_std], ModelConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("`input.std`"), "{err}");
    let mut other_dropout = tiny();
    other_dropout.meta.dropout.p = 0.1;
    session(
        ctx.clone(),
        &[tiny(), other_dropout],
        ModelConfig::default(),
    )
    .expect("members may differ in dropout");

    let bad_p = ModelConfig::default().with_dropout_p(Some(1.0));
    assert!(session(ctx.clone(), &[tiny()], bad_p).is_err());
    let bad_site = ModelConfig::default().with_dropout_sites(Some(vec![30]));
    let err = session(ctx.clone(), &[tiny()], bad_site)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("got 30"), "{err}");
    let bad_c = ModelConfig::default().with_aleatoric_c(0.0);
    assert!(session(ctx.clone(), &[tiny()], bad_c).is_err());
}

#[test]
fn images_of_any_size_come_back_at_their_size() {
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let opts = RunOptions::new(2).with_seed(3);
    for (w, h) in [(37u32, 23u32), (200, 130), (96, 64)] {
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let pred = p
            .predict(&RgbImage::new(w, h, data).unwrap(), opts)
            .unwrap();
        assert_eq!((pred.width, pred.height), (w, h));
        assert_eq!(pred.depth.len(), (w * h) as usize);
        assert!(planes(&pred).iter().all(|v| v.is_finite()));
        for i in 0..pred.total.len() {
            assert!(
                (pred.total[i] - pred.epistemic[i] - pred.aleatoric[i]).abs()
                    <= 1e-6 * pred.total[i].abs().max(1.0)
            );
            assert!(pred.epistemic[i] >= 0.0 && pred.aleatoric[i] > 0.0);
        }
    }
}

/// A texture of `format` holding the image's pixels (alpha 255): 8-bit formats their bytes
/// in the format's order, Rgba16Float the bytes k as k / 255; an sRGB format lists its
/// non-sRGB view format where `view` says.
fn texture_of(
    ctx: &GpuContext,
    image: &RgbImage,
    format: wgpu::TextureFormat,
    view: bool,
) -> wgpu::Texture {
    use wgpu::TextureFormat as F;
    let size = wgpu::Extent3d {
        width: image.width,
        height: image.height,
        depth_or_array_layers: 1,
    };
    let linear = [format.remove_srgb_suffix()];
    let texture = ctx.device().create_texture(&wgpu::TextureDescriptor {
        label: Some("camera frame"),
        size,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: if view { &linear } else { &[] },
    });
    let pixels = image.data.chunks(3);
    let (bytes, texel): (Vec<u8>, u32) = match format {
        F::Rgba8Unorm | F::Rgba8UnormSrgb => {
            (pixels.flat_map(|p| [p[0], p[1], p[2], 255]).collect(), 4)
        }
        F::Bgra8Unorm | F::Bgra8UnormSrgb => {
            (pixels.flat_map(|p| [p[2], p[1], p[0], 255]).collect(), 4)
        }
        F::Rgba16Float => (
            pixels
                .flat_map(|p| [p[0], p[1], p[2], 255])
                .flat_map(|k| half::f16::from_f32(f32::from(k) / 255.0).to_le_bytes())
                .collect(),
            8,
        ),
        other => panic!("no test pixels for {other:?}"),
    };
    ctx.queue().write_texture(
        texture.as_image_copy(),
        &bytes,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(texel * image.width),
            rows_per_image: Some(image.height),
        },
        size,
    );
    texture
}

/// A frame already on the device, as a texture of any float format a host has (the
/// swapchain's Bgra8Unorm, Rgba16Float, sRGB through its linear view) or as a buffer of packed
/// RGB, predicts the bits of the same pixels uploaded from the host, at the model's size and
/// at another.
#[test]
fn gpu_inputs_predict_the_bits_of_the_host_image() {
    use wgpu::TextureFormat as F;
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let opts = RunOptions::new(3).with_seed(9);
    let want = p.predict(&image(), opts).unwrap();
    let odd: Vec<u8> = (0..37 * 23 * 3).map(|i| (i * 13 % 256) as u8).collect();
    for image in [image(), RgbImage::new(37, 23, odd).unwrap()] {
        let host = p.predict(&image, opts).unwrap();
        for format in [
            F::Rgba8Unorm,
            F::Bgra8Unorm,
            F::Rgba16Float,
            F::Rgba8UnormSrgb,
        ] {
            let texture = texture_of(&ctx, &image, format, true);
            let from_texture = p.predict(&texture, opts).unwrap();
            assert_eq!(
                from_texture, host,
                "{format:?} texture input at {}x{}",
                image.width, image.height
            );
        }
        let words = bayesdepth::kernels::preprocess::pack_rgb(&image.data);
        let buffer = ctx.storage_from("frame", &words).unwrap();
        let from_buffer = p
            .predict(
                Input::Rgb8Buffer {
                    buffer: buffer.buffer(),
                    width: image.width,
                    height: image.height,
                },
                opts,
            )
            .unwrap();
        assert_eq!(
            from_buffer, host,
            "buffer input at {}x{}",
            image.width, image.height
        );
    }
    // What the preprocessing cannot read is refused by name: an sRGB texture without its
    // linear view format, an integer format, a buffer too short.
    let srgb = texture_of(&ctx, &image(), F::Rgba8UnormSrgb, false);
    let err = p.predict(&srgb, opts).unwrap_err();
    assert!(err.to_string().contains("view_formats"), "{err}");
    let uint = ctx.device().create_texture(&wgpu::TextureDescriptor {
        label: Some("integer frame"),
        size: wgpu::Extent3d {
            width: 8,
            height: 8,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: F::Rgba8Uint,
        usage: wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let err = p.predict(&uint, opts).unwrap_err();
    assert_eq!(err.kind(), bayesdepth::ErrorKind::InvalidInput, "{err}");
    assert!(err.to_string().contains("samples as float"), "{err}");
    let short = ctx.storage_zeroed("short", 4).unwrap();
    let err = p
        .predict(
            Input::Rgb8Buffer {
                buffer: short.buffer(),
                width: 96,
                height: 64,
            },
            opts,
        )
        .unwrap_err();
    assert_eq!(err.kind(), bayesdepth::ErrorKind::InvalidInput, "{err}");
    // The session still predicts the host image's bits after every refusal.
    assert_eq!(p.predict(&image(), opts).unwrap(), want);
}

/// Two cameras of different sizes: after one frame of each, alternating between them
/// allocates nothing (their buffers are cached), and the cache keeps the most recent
/// IMAGE_SIZES_CACHED sizes.
#[test]
fn alternating_image_sizes_reuse_their_buffers() {
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let opts = RunOptions::new(1);
    let frame = |w: u32, h: u32| {
        RgbImage::new(w, h, (0..w * h * 3).map(|i| (i % 251) as u8).collect()).unwrap()
    };
    let (a, b) = (frame(96, 64), frame(160, 120));
    let first_a = p.predict(&a, opts).unwrap();
    p.predict(&b, opts).unwrap();
    let staging_two = p.memory().staging;
    let allocated = || {
        ctx.device()
            .generate_allocator_report()
            .map(|r| r.total_allocated_bytes)
    };
    let before = allocated();
    assert!(
        before.is_some(),
        "wgpu gives no allocator report on this device"
    );
    for _ in 0..2 {
        assert_eq!(p.predict(&a, opts).unwrap(), first_a);
        p.predict(&b, opts).unwrap();
    }
    assert_eq!(allocated(), before, "alternating sizes allocated");
    assert_eq!(p.memory().staging, staging_two);
    // More sizes than the cache holds: the oldest go, the report follows.
    for w in [64u32, 128, 192, 224] {
        p.predict(&frame(w, 48), opts).unwrap();
    }
    let bytes = |w: u64, h: u64| (w * h * 3).div_ceil(4) * 4 + 2 * 16 * w * h;
    let table = 256 * bayesdepth::kernels::PASS_INFO_BYTES;
    let want: u64 = [64u64, 128, 192, 224]
        .iter()
        .map(|&w| bytes(w, 48))
        .sum::<u64>()
        + table;
    assert_eq!(bayesdepth::diagnostics::IMAGE_SIZES_CACHED, 4);
    assert_eq!(p.memory().staging, want);
}

/// An image whose public bytes were changed after it was checked is refused by name, not
/// written past its upload buffer.
#[test]
fn an_image_with_the_wrong_byte_count_is_refused() {
    let Some(ctx) = ctx() else { return };
    let mut p = predictor(&ctx, &[tiny()], ModelConfig::default());
    let mut img = image();
    img.data.truncate(img.data.len() - 3);
    let err = p.predict(&img, RunOptions::new(1)).unwrap_err();
    assert!(matches!(err, bayesdepth::Error::Shape { .. }), "{err}");
    // The predictor goes on working.
    p.predict(&image(), RunOptions::new(1)).unwrap();
}

/// A batch of B MC samples per dispatch gives the bits of one pass per dispatch: every
/// sample draws the masks of its own pass and the head folds them in pass order. CEnc (the
/// whole network repeated) and CDec (the encoder reused as a shared prefix), element and
/// channel dropout, M a multiple of B or not (the last batch partial), B = 1, B > M, and on
/// every conv path (the tiled one reads its samples through workgroup z too).
#[test]
fn batched_samples_give_the_unbatched_bits() {
    let Some(ctx) = ctx() else { return };
    let tiled = Arc::new(
        gpu()
            .unwrap()
            .with_conv_path(bayesdepth::ConvPath::Tiled)
            .unwrap(),
    );
    let cenc: Vec<u32> = (0..17).collect();
    let cdec: Vec<u32> = (17..27).collect();
    // Dropout off: the head is the only repeated op and reads one tensor for every sample.
    let none: Vec<u32> = vec![];
    let cases = [
        (&ctx, &none, DropoutMode::Element, 5, 4),
        (&ctx, &cenc, DropoutMode::Element, 7, 4),
        (&ctx, &cenc, DropoutMode::Channel, 8, 8),
        (&ctx, &cdec, DropoutMode::Element, 7, 4),
        (&ctx, &cdec, DropoutMode::Channel, 6, 2),
        (&ctx, &cdec, DropoutMode::Element, 3, 1),
        (&ctx, &cenc, DropoutMode::Element, 2, 5),
        (&tiled, &cenc, DropoutMode::Element, 7, 4),
        (&tiled, &cdec, DropoutMode::Channel, 5, 3),
    ];
    for (ctx, sites, mode, passes, batch) in cases {
        let mut model = tiny();
        model.meta.dropout.mode = mode;
        let config = ModelConfig::default()
            .with_dropout_p(Some(0.3))
            .with_dropout_sites(Some(sites.clone()));
        let mut one = predictor(
            ctx,
            std::slice::from_ref(&model),
            config.clone().with_batch(Some(1)),
        );
        let mut many = predictor(ctx, &[model], config.with_batch(Some(batch)));
        assert_eq!((one.model().batch(), many.model().batch()), (1, batch));
        let what = format!(
            "{:?} sites {:?}.., {mode:?}, M = {passes}, B = {batch}",
            ctx.conv_path(),
            sites.first()
        );
        let opts = RunOptions::new(passes).with_seed(5).with_first_pass(2);
        let a = one.predict(&image(), opts).unwrap();
        let b = many.predict(&image(), opts).unwrap();
        assert_eq!(b.samples, passes, "{what}");
        assert!(a == b, "{what}: batching changed the result");
        assert_eq!(
            a.epistemic.iter().any(|&e| e > 0.0),
            !sites.is_empty(),
            "{what}: passes differ exactly where there is dropout"
        );
    }
}

/// GPU memory grows with the batch, never with M: activations by class for B = 1, 2, 4, 8 are
/// the plan's slots (which hold B samples of every repeated tensor), weights and accumulators
/// do not change, and M = 64 at B = 8 holds the bytes of M = 8.
#[test]
fn memory_grows_with_the_batch_not_with_passes() {
    let Some(ctx) = ctx() else { return };
    let mut reports = vec![];
    for batch in [1, 2, 4, 8] {
        let config = ModelConfig::default().with_batch(Some(batch));
        let mut p = predictor(&ctx, &[tiny()], config);
        p.predict(&image(), RunOptions::new(8).with_seed(0))
            .unwrap();
        let m8 = p.memory();
        p.predict(&image(), RunOptions::new(64).with_seed(0))
            .unwrap();
        assert_eq!(
            m8,
            p.memory(),
            "B = {batch}: M = 64 must hold the bytes of M = 8"
        );
        assert_eq!(m8.activations, p.model().plan().slot_bytes(), "B = {batch}");
        let repeated: u64 = p
            .model()
            .plan()
            .tensors
            .iter()
            .filter(|t| t.per_sample)
            .map(|t| t.len as u64 * 4)
            .sum();
        let single: u64 = p
            .model()
            .plan()
            .tensors
            .iter()
            .filter(|t| !t.per_sample)
            .map(|t| t.len as u64 * 4)
            .sum();
        eprintln!("B = {batch}: {m8:?} (repeated tensors {repeated} B, single {single} B)");
        reports.push((batch, m8, repeated, single));
    }
    let (_, first, rep1, single1) = reports[0];
    for &(batch, m, rep, single) in &reports[1..] {
        assert_eq!(m.weights, first.weights, "B = {batch}: weights");
        assert_eq!(
            m.accumulators, first.accumulators,
            "B = {batch}: accumulators"
        );
        assert_eq!(
            rep,
            rep1 * u64::from(batch),
            "B = {batch}: repeated tensors"
        );
        assert_eq!(single, single1, "B = {batch}: prefix tensors");
        assert!(
            m.activations > first.activations,
            "B = {batch}: activations grow"
        );
    }
}

/// `predict_with_progress` reports each finished submission (one batch first, then at most
/// 256 passes each, as the device's speed says) and the end, and a false answer stops the
/// prediction with `Error::Cancelled` after the submission that ran; the predictor then
/// predicts as before, with the bits of a prediction without progress.
#[test]
fn progress_is_reported_and_a_prediction_can_be_stopped() {
    let Some(ctx) = ctx() else { return };
    let config = ModelConfig::default().with_batch(Some(1));
    let mut p = predictor(&ctx, &[tiny()], config);
    let opts = RunOptions::new(600).with_seed(3);
    let mut seen = vec![];
    let all = p
        .predict_with_progress(&image(), opts, &mut |done, total| {
            seen.push((done, total));
            true
        })
        .unwrap();
    assert_eq!(seen[0], (1, 600), "one batch first");
    assert_eq!(seen.last(), Some(&(600, 600)));
    for w in seen.windows(2) {
        let step = w[1].0 - w[0].0;
        assert!((1..=256).contains(&step) && w[1].1 == 600, "{seen:?}");
    }
    let err = p
        .predict_with_progress(&image(), opts, &mut |_, _| false)
        .expect_err("stopped after the first submission");
    assert!(
        matches!(err, bayesdepth::Error::Cancelled { done: 1, of: 600 }),
        "{err}"
    );
    assert_eq!(err.kind(), bayesdepth::ErrorKind::Cancelled);
    assert!(
        p.predict(&image(), opts).unwrap() == all,
        "usable after a stop"
    );
}

/// The shipped model stores its weights as F16: where the kernels read textures they stay f16
/// on the device (`WeightPrecision::AsStored`, the default), half the bytes of f32 textures,
/// and an MC dropout prediction gives the bits of the same weights widened to f32. The
/// allocator sees the difference too.
#[test]
fn f16_weights_stay_f16_on_the_device_at_the_same_bits() {
    let Some(ctx) = ctx() else { return };
    let demo = Model::demo().unwrap();
    let img = image();
    let run = |precision| {
        let before = ctx
            .device()
            .generate_allocator_report()
            .map(|r| r.total_allocated_bytes);
        let mut p = predictor(
            &ctx,
            std::slice::from_ref(&demo),
            ModelConfig::default().with_weights(precision),
        );
        let after = ctx
            .device()
            .generate_allocator_report()
            .map(|r| r.total_allocated_bytes);
        let pred = p.predict(&img, RunOptions::new(6).with_seed(9)).unwrap();
        let grew = before.zip(after).map(|(b, a)| a - b);
        let winograd = p
            .model()
            .conv_layouts()
            .iter()
            .any(|(_, l)| l.winograd != bayesdepth::Winograd::Off);
        (planes(&pred), p.memory().weights, grew, winograd)
    };
    let (half, half_bytes, half_grew, winograd) = run(bayesdepth::WeightPrecision::AsStored);
    let (full, full_bytes, full_grew, _) = run(bayesdepth::WeightPrecision::F32);
    assert!(
        half.iter()
            .zip(&full)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "f16 weights changed the prediction"
    );
    let geometry = ctx.conv_geometry();
    let textures = geometry.reads == bayesdepth::ConvReads::Texture
        && geometry.path != bayesdepth::ConvPath::Tiled;
    if winograd {
        // Winograd convs' transformed filters stay f32: only the other convs' shrink.
        assert!(half_bytes < full_bytes, "{half_bytes} vs {full_bytes}");
    } else if textures || ctx.profile().f16_pairs {
        // The textures halve, or the storage reads' f16 pairs; the biases (a few KiB) stay f32.
        assert!(
            10 * half_bytes < 6 * full_bytes,
            "{half_bytes} vs {full_bytes}"
        );
        if let (Some(h), Some(f)) = (half_grew, full_grew) {
            assert!(
                f - h >= (full_bytes - half_bytes) / 2,
                "allocator: {h} vs {f}"
            );
        }
    } else {
        assert_eq!(half_bytes, full_bytes);
    }
}

/// A copy of `model` whose conv weights are on a grid of 2^-10 (every one an f16, as in a
/// file stored as f16: the textures of lavapipe are then rgba16float), or scaled off it by
/// `off` != 1 (no f16: f32 textures).
fn quantized(model: &Model, off: f32) -> Model {
    let mut m = model.clone();
    for t in m.members_mut()[0].convs.values_mut() {
        t.weight
            .iter_mut()
            .for_each(|w| *w = (*w * 1024.0).round() / 1024.0 * off);
    }
    m
}

fn bits(p: &Prediction) -> Vec<u32> {
    planes(p).iter().map(|v| v.to_bits()).collect()
}

#[test]
fn a_streamed_ensemble_equals_the_resident_one_bit_for_bit_in_constant_memory() {
    let Some(ctx) = ctx() else { return };
    let off = || ModelConfig::default().with_dropout_sites(Some(vec![]));
    // Two passes a member: a member's samples span more than one dispatch.
    let opts = RunOptions::new(2).with_seed(4);
    let f16 = |m: &Model| quantized(m, 1.0);
    // Members all of f16 values (the slots' textures f16), and one that is not among them
    // (the slots f32 where a member needs it).
    let sets = [
        [
            f16(&tiny()),
            f16(&perturbed(&tiny(), 1.5)),
            f16(&perturbed(&tiny(), 0.5)),
        ],
        [
            f16(&tiny()),
            f16(&perturbed(&tiny(), 1.5)),
            quantized(&perturbed(&tiny(), 0.5), 1.000_123),
        ],
    ];
    for (set, members) in sets.iter().enumerate() {
        let mut resident = predictor(&ctx, members, off());
        let want = resident.predict(&image(), opts).unwrap();
        assert_eq!(want.samples, 6);
        assert!(
            want.epistemic.iter().any(|&e| e > 1e-6),
            "members must disagree"
        );
        for slots in [1, 2] {
            let mut streamed = predictor(&ctx, members, off().with_resident(Some(slots)));
            assert_eq!(streamed.model().member_count(), 3);
            assert_eq!(streamed.model().resident_members(), slots as usize);
            // Twice: the slots hold the last members of the first image when the second
            // starts.
            for round in 0..2 {
                let got = streamed.predict(&image(), opts).unwrap();
                assert_eq!(got.samples, 6);
                assert!(
                    bits(&got) == bits(&want),
                    "set {set}, {slots} slot(s), image {round}"
                );
            }
            // Submissions of one pass each, reported: the same bits.
            let mut calls = 0;
            let got = streamed
                .predict_with_progress(&image(), opts, &mut |_, _| {
                    calls += 1;
                    true
                })
                .unwrap();
            assert!(calls >= 3, "a member per submission at least: {calls}");
            assert!(
                bits(&got) == bits(&want),
                "set {set}, {slots} slot(s) with progress"
            );
        }
        // The mutation the comparison must catch: a member left out.
        let mut two = predictor(&ctx, &members[..2], off().with_resident(Some(1)));
        assert!(bits(&two.predict(&image(), opts).unwrap()) != bits(&want));

        // GPU weight memory is the slots', whatever the members: for one slot, that of the
        // widest member resident (f32 where any member needs it).
        let single = predictor(&ctx, &members[2..], off()).memory().weights;
        let one_slot = |n: usize| {
            predictor(&ctx, &members[..n], off().with_resident(Some(1)))
                .memory()
                .weights
        };
        assert_eq!(one_slot(3), single, "set {set}");
        if set == 0 {
            assert_eq!(one_slot(2), one_slot(3), "O(1) in the members");
        }
        let two_slots = predictor(&ctx, members, off().with_resident(Some(2))).memory();
        assert_eq!(two_slots.weights, 2 * single);
        assert_eq!(resident.memory().activations, two_slots.activations);
        // As many slots as members, or more: resident.
        let all = predictor(&ctx, members, off().with_resident(Some(3)));
        assert_eq!(all.memory().weights, resident.memory().weights);
    }
}

#[test]
fn a_streamed_ensemble_refuses_what_it_cannot_do() {
    let Some(ctx) = ctx() else { return };
    let members = [tiny(), perturbed(&tiny(), 1.5)];
    let Err(err) = session(
        ctx.clone(),
        &members,
        ModelConfig::default().with_resident(Some(0)),
    ) else {
        panic!("no slot for the members was accepted");
    };
    let err = err.to_string();
    assert!(
        err.contains("resident members") && err.contains("got 0"),
        "{err}"
    );
    let mut streamed = predictor(
        &ctx,
        &members,
        ModelConfig::default().with_resident(Some(1)),
    );
    let mut encoder = ctx.device().create_command_encoder(&Default::default());
    let err = streamed
        .encode(&mut encoder, &image(), RunOptions::new(1))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("streamed ensemble") && err.contains("use run"),
        "{err}"
    );
}

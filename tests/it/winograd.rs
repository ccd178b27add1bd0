//! Winograd convs (src/kernels/winograd.rs) against the f64 direct reference, on every conv
//! path and both read paths (the transformed input in a texture and in a storage buffer
//! where the convs read textures), with each tile size: reflection and zero padding, the fused
//! upsample and skip, the epilogue (bias, residual, activation, element and channel dropout),
//! heights and widths that are not multiples of the tile, and batches.

use bayesdepth::diagnostics::ConvGeometry;
use bayesdepth::gpu::GpuContext;
use bayesdepth::kernels::conv2d::{
    self, Activation, Conv2dSpec, ConvBatch, Dropout, DropoutMode, Padding,
};
use bayesdepth::kernels::PassInfo;
use bayesdepth::{ConvPath, ConvReads, RegisterTile, Winograd};

use crate::common::{diff, gpu, Rng};
use crate::kernels::{bind_conv, check_conv, run_conv_dispatch, ConvData};

fn cases() -> Vec<Conv2dSpec> {
    let element = |site| {
        Some(Dropout {
            site,
            p: 0.3,
            mode: DropoutMode::Element,
        })
    };
    vec![
        // An encoder block conv: residual, relu, element dropout; 7 rows (not a multiple
        // of 2 or 4), 20 columns (5 tiles of 4, 10 of 2: partial groups of 4 tiles).
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            dropout: element(4),
            ..Conv2dSpec::plain(3, 1, 1, 9, 12, 7, 20)
        },
        // A decoder upconv: reflection, elu, channel dropout, 4 output channels.
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            dropout: Some(Dropout {
                site: 17,
                p: 0.5,
                mode: DropoutMode::Channel,
            }),
            ..Conv2dSpec::plain(3, 1, 1, 11, 4, 6, 12)
        },
        // A decoder iconv: an upsampled input concatenated with a skip, reflected, element
        // dropout (w 16: the source row 8 wide).
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            upsample: true,
            c_b: 5,
            dropout: element(18),
            ..Conv2dSpec::plain(3, 1, 1, 3, 13, 10, 16)
        },
        // Zero padding through the upsample, wide enough for two groups of 4 tiles.
        Conv2dSpec {
            upsample: true,
            c_b: 3,
            ..Conv2dSpec::plain(3, 1, 1, 4, 18, 4, 40)
        },
        // Input channels a multiple of 4: the GEMM takes 4 a trip.
        Conv2dSpec {
            act: Activation::Relu,
            ..Conv2dSpec::plain(3, 1, 1, 8, 16, 5, 8)
        },
        // The row of one tile (4 columns), a single row, and 300 channels.
        Conv2dSpec::plain(3, 1, 1, 6, 300, 1, 4),
        // Reflection on a whole number of 4-tile groups.
        Conv2dSpec {
            padding: Padding::Reflect,
            residual: true,
            ..Conv2dSpec::plain(3, 1, 1, 9, 40, 8, 32)
        },
    ]
}

/// The contexts every Winograd case runs on: the context's own, both reads of the direct
/// paths, the transformed input in a buffer and in a texture, per-lane loads, 16 pixels a
/// lane, and the tiled path with both register tiles (the GEMM on the GPU's kernel).
fn contexts() -> Vec<GpuContext> {
    vec![
        gpu().unwrap(),
        gpu().unwrap().with_reads(ConvReads::Storage),
        gpu().unwrap().with_reads(ConvReads::Texture),
        // The transformed input in a storage buffer and in a texture, whichever the device
        // keeps it in.
        with_winograd_input(
            gpu().unwrap().with_reads(ConvReads::Texture),
            ConvReads::Storage,
        ),
        with_winograd_input(
            gpu().unwrap().with_reads(ConvReads::Texture),
            ConvReads::Texture,
        ),
        gpu().unwrap().without_subgroup_loads(),
        // 16 pixels a lane (Mesa 25's), where a GEMM of rows of 32 tiles takes a row.
        gpu().unwrap().with_pixels(16).unwrap(),
        gpu().unwrap().with_conv_path(ConvPath::Tiled).unwrap(),
        gpu()
            .unwrap()
            .with_conv_geometry(ConvGeometry::tiled(256).with_register_tile(RegisterTile::LARGE))
            .unwrap(),
    ]
}

/// Every case runs the tile asked for on every context of [`contexts`]; the worst error of
/// each tile against the f64 reference is printed (relative to max(1, |y|)).
#[test]
fn winograd_convs_match_reference() {
    let Some(_) = gpu() else { return };
    for tile in [Winograd::F2, Winograd::F4] {
        let mut worst = 0.0f32;
        // The GEMM shapes of 16 pixels a lane, a row of 16 tiles and a row of 32 (F2), and a
        // row of 12 (F4: the 3 x 4 grids, one row of 12 without padding), are run.
        let narrow = ConvGeometry::subgroup(8).with_pixels(16);
        let gemm_tiles: Vec<u32> = cases()
            .iter()
            .map(|c| c.running_layout(narrow, tile, 1).tile)
            .collect();
        let shapes: &[u32] = if tile == Winograd::F2 {
            &[16, 32]
        } else {
            &[12, 16]
        };
        assert!(
            shapes.iter().all(|t| gemm_tiles.contains(t)),
            "{gemm_tiles:?}"
        );
        for ctx in contexts() {
            let ctx = ctx.with_winograd(tile);
            for (i, spec) in cases().into_iter().enumerate() {
                assert_eq!(spec.winograd(ctx.conv_geometry()), tile, "{spec:?}");
                let e = run_case(&ctx, spec, 700 + i as u64, ConvBatch::ONE);
                worst = worst.max(e);
            }
        }
        eprintln!("winograd {tile:?}: worst error {worst:e} of max(1, |y|)");
    }
}

fn with_winograd_input(ctx: GpuContext, reads: ConvReads) -> GpuContext {
    let geometry = ctx.conv_geometry().with_winograd_input(reads);
    ctx.with_conv_geometry(geometry).unwrap()
}

/// Batches: per-sample inputs and residuals, each sample with its own pass's masks, and a
/// shared input (the deterministic prefix); the last batch partial. The GEMM runs the
/// batch's tile grids as one image, each sample's under the one before: a grid of one GEMM
/// row (6 x 16 as F4, whose workgroups' blocks of rows hold parts of two samples) and of
/// three (7 x 20 as F2: 4 x 12 tiles, rows of 16), on every path.
#[test]
fn batched_winograd_convs_match_reference_per_sample() {
    let Some(_) = gpu() else { return };
    let drop = Some(Dropout {
        site: 3,
        p: 0.4,
        mode: DropoutMode::Element,
    });
    let specs = [
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            dropout: drop,
            ..Conv2dSpec::plain(3, 1, 1, 5, 12, 6, 16)
        },
        Conv2dSpec {
            residual: true,
            dropout: drop,
            ..Conv2dSpec::plain(3, 1, 1, 9, 12, 7, 20)
        },
    ];
    for tile in [Winograd::F2, Winograd::F4] {
        for ctx in contexts() {
            let ctx = ctx.with_winograd(tile);
            for (i, spec) in specs.into_iter().enumerate() {
                for a in [true, false] {
                    let batch = ConvBatch {
                        samples: 3,
                        a,
                        b: false,
                        residual: true,
                    };
                    run_case(&ctx, spec, 900 + i as u64, batch);
                }
            }
        }
    }
}

/// Runs `spec` on random data over `batch` (all its samples, then all but the last, then
/// the first alone: a lone sample of a batch runs the one-sample GEMM) and checks each
/// dispatched sample against the reference; the worst relative error.
fn run_case(ctx: &GpuContext, spec: Conv2dSpec, seed: u64, batch: ConvBatch) -> f32 {
    let mut rng = Rng(seed);
    let samples = batch.samples as usize;
    let (h_a, w_a) = spec.a_size();
    let a_len = (spec.c_a * h_a * w_a) as usize;
    let n = spec.out_len();
    let a = rng.vec(a_len * if batch.a { samples } else { 1 }, -1.0, 1.0);
    let b = rng.vec((spec.c_b * spec.h_in * spec.w_in) as usize, -1.0, 1.0);
    let w = rng.vec((spec.c_out * spec.c_in() * 9) as usize, -1.0, 1.0);
    let bias = rng.vec(spec.c_out as usize, -0.5, 0.5);
    let residual = rng.vec(n * samples, -1.0, 1.0);
    let data = ConvData {
        a: &a,
        b: &b,
        w: &w,
        bias: &bias,
        residual: &residual,
    };
    let mut worst = 0.0f32;
    let mut counts = vec![batch.samples, batch.samples.saturating_sub(1).max(1), 1];
    counts.dedup();
    for dispatched in counts {
        let info = PassInfo {
            samples: dispatched,
            ..PassInfo::new(3, 0xfeed_beef_0000_0042)
        };
        let sentinel = 7.5f32;
        let dst = ctx
            .storage_from("dst", &vec![sentinel; n * samples])
            .unwrap();
        let conv = bind_conv(ctx, spec, &data, &dst, info, batch);
        run_conv_dispatch(ctx, &conv, dispatched);
        let got = ctx.read_f32(&dst).unwrap();
        for s in 0..samples {
            let out = &got[s * n..(s + 1) * n];
            let what = format!(
                "{:?} winograd conv {spec:?}, sample {s} of {dispatched}",
                ctx.conv_geometry()
            );
            if s >= dispatched as usize {
                assert!(
                    out.iter().all(|&v| v == sentinel),
                    "{what}: not dispatched, yet written"
                );
                continue;
            }
            let a_s = if batch.a {
                &a[s * a_len..(s + 1) * a_len]
            } else {
                &a[..]
            };
            let r_s = &residual[if batch.residual { s * n } else { 0 }..][..n];
            let pass = PassInfo::new(info.index + s as u32, 0xfeed_beef_0000_0042);
            let want = conv2d::reference(&spec, a_s, &b, &w, &bias, r_s, pass).unwrap();
            check_conv(&what, &spec, out, &want);
            let d = diff(out, &want);
            worst = worst.max(d.max / d.scale.max(1.0));
        }
    }
    worst
}

/// `Auto` runs F4 on the layers with the output channels and pixels of its thresholds, direct
/// elsewhere, and nothing runs Winograd that cannot (not 3x3 stride 1, rows not whole vec4s).
#[test]
fn auto_picks_the_layers_of_its_thresholds() {
    use bayesdepth::diagnostics::ConvGeometry;
    use bayesdepth::WinogradAuto;
    let auto = ConvGeometry::subgroup(8).with_winograd(Winograd::Auto(WinogradAuto::MESA_22));
    let conv = |c_out, h, w| Conv2dSpec::plain(3, 1, 1, 64, c_out, h, w);
    assert_eq!(conv(64, 12, 16).winograd(auto), Winograd::F4);
    assert_eq!(conv(256, 48, 64).winograd(auto), Winograd::F4);
    assert_eq!(conv(32, 48, 64).winograd(auto), Winograd::Off);
    assert_eq!(conv(64, 6, 32).winograd(auto), Winograd::Off);
    assert_eq!(conv(64, 24, 8).winograd(auto), Winograd::Off);
    let auto25 = auto.with_winograd(Winograd::Auto(WinogradAuto::MESA_25));
    assert_eq!(conv(32, 12, 16).winograd(auto25), Winograd::F4);
    assert_eq!(conv(16, 192, 256).winograd(auto25), Winograd::Off);
    assert_eq!(conv(128, 6, 8).winograd(auto25), Winograd::Off);
    assert_eq!(conv(256, 6, 8).winograd(auto25), Winograd::F2);
    assert_eq!(conv(512, 3, 4).winograd(auto25), Winograd::Off);
    assert_eq!(conv(256, 6, 8).winograd(auto), Winograd::Off);
    // At 16 lanes on Mesa 22: at most 24 x 32 pixels, in both directions.
    let wide = auto.with_winograd(Winograd::Auto(WinogradAuto::MESA_22_16_LANES));
    for (c_out, h, w, want) in [
        (64, 24, 32, Winograd::F4),
        (256, 12, 16, Winograd::F4),
        (64, 48, 64, Winograd::Off),
        (128, 28, 32, Winograd::Off),
        (128, 24, 36, Winograd::Off),
        (32, 24, 32, Winograd::Off),
    ] {
        assert_eq!(conv(c_out, h, w).winograd(wide), want, "{c_out} at {h}x{w}");
    }
    let f4 = auto.with_winograd(Winograd::F4);
    assert_eq!(conv(16, 6, 8).winograd(f4), Winograd::F4);
    assert_eq!(
        Conv2dSpec::plain(3, 2, 1, 64, 64, 48, 64).winograd(f4),
        Winograd::Off
    );
    assert_eq!(
        Conv2dSpec::plain(1, 1, 0, 64, 64, 48, 64).winograd(f4),
        Winograd::Off
    );
    assert_eq!(conv(64, 24, 30).winograd(f4), Winograd::Off);
    let up = Conv2dSpec {
        upsample: true,
        ..conv(64, 24, 36)
    };
    assert_eq!(
        up.winograd(f4),
        Winograd::Off,
        "a source row of 18 columns is not whole vec4s"
    );
}

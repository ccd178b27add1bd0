//! Every kernel against its CPU reference, on several shapes including sizes that are not
//! multiples of the workgroup or the tile and odd channel counts.

use bayesdepth::diagnostics::ConvGeometry;
use bayesdepth::gpu::{GpuContext, StorageBuffer};
use bayesdepth::kernels::conv2d::{
    self, Activation, Conv2d, Conv2dIo, Conv2dSpec, Conv2dWeights, ConvBatch, Dropout, DropoutMode,
    Padding,
};
use bayesdepth::kernels::head::{
    self, DepthActivation, Head, HeadSpec, HeadWeights, ScaleActivation,
};
use bayesdepth::kernels::preprocess::{self, Normalization, Preprocess};
use bayesdepth::kernels::welford_update::{Accumulators, WelfordUpdate};
use bayesdepth::kernels::{finalize, maxpool, PassInfo};
use bayesdepth::{ConvPath, ConvReads, Error, RegisterTile, WeightPrecision};

use crate::common::{assert_close, gpu, options, Rng};

/// f32 accumulation over up to c_in * k * k = 392 products of values in [-1, 1] against an
/// f64 reference: the rounding error stays well below 1e-5 of the output scale.
const CONV_TOL: f32 = 1e-5;
/// exp/log in the activations are a few ulp off the CPU's: 1e-5 relative is ample.
const HEAD_TOL: f32 = 1e-5;
/// Bilinear weights computed in f32 on both sides in the same order: only FMA contraction
/// can differ.
const RESIZE_TOL: f32 = 1e-5;

fn pass_info(ctx: &GpuContext, info: PassInfo) -> wgpu::Buffer {
    ctx.uniform("pass info", &info).unwrap()
}

fn run<F: FnOnce(&mut wgpu::ComputePass<'_>)>(ctx: &GpuContext, f: F) {
    ctx.run("test", |enc| {
        let mut pass = enc.begin_compute_pass(&Default::default());
        f(&mut pass);
    })
    .unwrap();
}

/// A context on a direct conv path reading through `reads`: the device's own path, or
/// subgroup loads (per-lane where the device has none) where BAYESDEPTH_CONV_PATH forces the
/// tiled path, which always reads buffers.
fn direct(reads: ConvReads) -> GpuContext {
    let ctx = gpu().unwrap();
    let ctx = if ctx.conv_path() == ConvPath::Tiled {
        ctx.with_conv_path(ConvPath::Subgroup)
            .unwrap_or_else(|_| gpu().unwrap().without_subgroup_loads())
    } else {
        ctx
    };
    ctx.with_reads(reads)
}

/// Runs the first `n` samples of `conv`'s batch: its input copies (where it reads textures),
/// then its dispatch.
pub(crate) fn run_conv_dispatch(ctx: &GpuContext, conv: &Conv2d, n: u32) {
    ctx.run("test", |enc| {
        conv.encode_inputs(enc, n);
        let mut pass = enc.begin_compute_pass(&Default::default());
        conv.encode_samples(&mut pass, n);
    })
    .unwrap();
}

struct ConvCase {
    spec: Conv2dSpec,
    seed: u64,
}

fn run_conv(ctx: &GpuContext, case: &ConvCase) {
    let spec = case.spec;
    let mut rng = Rng(case.seed);
    let (h_a, w_a) = spec.a_size();
    let a = rng.vec((spec.c_a * h_a * w_a) as usize, -1.0, 1.0);
    let b = rng.vec((spec.c_b * spec.h_in * spec.w_in) as usize, -1.0, 1.0);
    let w = rng.vec(
        (spec.c_out * spec.c_in() * spec.k * spec.k) as usize,
        -1.0,
        1.0,
    );
    let bias = rng.vec(spec.c_out as usize, -0.5, 0.5);
    let residual = rng.vec(spec.out_len(), -1.0, 1.0);
    let info = PassInfo::new(3, 0xfeed_beef_0000_0042);
    let data = ConvData {
        a: &a,
        b: &b,
        w: &w,
        bias: &bias,
        residual: &residual,
    };
    let dst = ctx.storage_zeroed("dst", spec.out_len()).unwrap();
    let conv = bind_conv(ctx, spec, &data, &dst, info, ConvBatch::ONE);
    run_conv_dispatch(ctx, &conv, 1);
    let got = ctx.read_f32(&dst).unwrap();
    let want = conv2d::reference(&spec, &a, &b, &w, &bias, &residual, info).unwrap();
    check_conv(&format!("conv2d {spec:?}"), &spec, &got, &want);
}

/// The host data of one conv test.
pub(crate) struct ConvData<'a> {
    pub a: &'a [f32],
    pub b: &'a [f32],
    pub w: &'a [f32],
    pub bias: &'a [f32],
    pub residual: &'a [f32],
}

/// Uploads `d` and binds a conv of `spec` writing `dst` for `batch` at pass `info` (the bind
/// group keeps the buffers alive).
pub(crate) fn bind_conv(
    ctx: &GpuContext,
    spec: Conv2dSpec,
    d: &ConvData<'_>,
    dst: &StorageBuffer,
    info: PassInfo,
    batch: ConvBatch,
) -> Conv2d {
    // Transformed for the context's Winograd tile where the conv runs one.
    let weights =
        Conv2dWeights::for_conv(ctx, "w", d.w, d.bias, &spec, WeightPrecision::AsStored).unwrap();
    bind_conv_weights(ctx, spec, d, &weights, dst, info, batch)
}

/// [`bind_conv`] with weights uploaded already.
fn bind_conv_weights(
    ctx: &GpuContext,
    spec: Conv2dSpec,
    d: &ConvData<'_>,
    weights: &Conv2dWeights,
    dst: &StorageBuffer,
    info: PassInfo,
    batch: ConvBatch,
) -> Conv2d {
    let a = ctx.storage_from("a", d.a).unwrap();
    let b = ctx.storage_from("b", d.b).unwrap();
    let r = ctx.storage_from("residual", d.residual).unwrap();
    let pass_buf = pass_info(ctx, info);
    Conv2d::new(
        ctx,
        "conv",
        spec,
        weights,
        Conv2dIo {
            a: &a,
            b: (spec.c_b > 0).then_some(&b),
            residual: spec.residual.then_some(&r),
            dst,
            pass_info: &pass_buf,
            batch,
            textures: None,
            scratch: None,
        },
    )
    .unwrap()
}

/// A conv's output against its reference: within CONV_TOL, and with dropout the same
/// elements dropped (exact zeros coincide wherever the value was not ~0).
pub(crate) fn check_conv(what: &str, spec: &Conv2dSpec, got: &[f32], want: &[f32]) {
    assert_close(what, got, want, CONV_TOL);
    if spec.dropout.is_some() {
        for (i, (g, r)) in got.iter().zip(want).enumerate() {
            assert_eq!(
                *g == 0.0,
                *r == 0.0,
                "{what}: dropout decision differs at element {i}: {g} vs {r}"
            );
        }
    }
}

/// The convs every conv path runs against the reference (the conv2d_matches_reference_*
/// tests, one per group of contexts, [`ReferencePaths`]).
fn reference_cases() -> [Conv2dSpec; 26] {
    let element = |site| {
        Some(Dropout {
            site,
            p: 0.3,
            mode: DropoutMode::Element,
        })
    };
    [
        // The stem: 7x7 stride 2, zero padding, relu, dropout (site 0).
        Conv2dSpec {
            act: Activation::Relu,
            dropout: element(0),
            ..Conv2dSpec::plain(7, 2, 3, 3, 8, 34, 46)
        },
        // A BasicBlock conv2: residual add then relu, odd channel counts, width 13.
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            ..Conv2dSpec::plain(3, 1, 1, 5, 7, 9, 13)
        },
        // A downsampling conv and its 1x1 shortcut.
        Conv2dSpec::plain(3, 2, 1, 6, 9, 17, 23),
        Conv2dSpec::plain(1, 2, 0, 6, 9, 17, 23),
        // 1x1 convs taking 4 input channels a trip (Conv2dSpec::channel_step): a shortcut, and
        // of stride 1 on rows of whole vec4s (a Winograd GEMM's shape), unpadded, so that a
        // row load starts at the tile's first vec4: 16 columns, and 64 (two tiles of 32, each
        // the 8 vec4s of one trip of 8 lanes) with 2 channels a trip.
        Conv2dSpec::plain(1, 2, 0, 8, 9, 9, 16),
        Conv2dSpec::plain(1, 1, 0, 12, 10, 6, 16),
        Conv2dSpec::plain(1, 1, 0, 6, 20, 3, 64),
        // 1x1 convs whose lanes take two groups of 4 channels each where a lane keeps 64
        // pixels (SETS; Conv2dSpec::lane_sets): with the whole epilogue, and a shortcut of 128
        // channels; and one of 72 (18 groups, not two workgroups' worth) that keeps one.
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            dropout: element(5),
            ..Conv2dSpec::plain(1, 1, 0, 8, 64, 4, 32)
        },
        Conv2dSpec::plain(1, 2, 0, 6, 128, 8, 16),
        Conv2dSpec::plain(1, 1, 0, 4, 72, 2, 32),
        // A decoder upconv: reflection, elu, channel dropout.
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            dropout: Some(Dropout {
                site: 17,
                p: 0.5,
                mode: DropoutMode::Channel,
            }),
            ..Conv2dSpec::plain(3, 1, 1, 11, 6, 6, 10)
        },
        // A decoder iconv: upsampled input concatenated with a skip, element dropout.
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            upsample: true,
            c_b: 5,
            dropout: element(18),
            ..Conv2dSpec::plain(3, 1, 1, 3, 13, 12, 34)
        },
        // A tile wider than the row (w_out = 3).
        Conv2dSpec::plain(3, 1, 1, 4, 4, 5, 3),
        // The activation alone, applied as the outputs are stored (STORE_ACT, a constant of
        // the pipeline): the stem as the network runs it (its dropout split off), with vec4
        // stores, a decoder conv and a stride-2 ReLU one with one-pixel stores (w_out 13 and
        // 7). (ELU with vec4 stores and no activation with either are among the cases below
        // and above.)
        Conv2dSpec {
            act: Activation::Relu,
            ..Conv2dSpec::plain(7, 2, 3, 3, 8, 10, 32)
        },
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            ..Conv2dSpec::plain(3, 1, 1, 6, 10, 5, 13)
        },
        Conv2dSpec {
            act: Activation::Relu,
            ..Conv2dSpec::plain(3, 2, 1, 5, 6, 7, 13)
        },
        // Two channels per lane (17 outputs: 9 groups, the last one padded), element dropout.
        Conv2dSpec {
            act: Activation::Relu,
            dropout: element(5),
            ..Conv2dSpec::plain(3, 1, 1, 7, 17, 7, 19)
        },
        // Two channels per lane on a 46-pixel row: tiles of 32, the second one partial;
        // reflection and an upsampled input with a skip.
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            upsample: true,
            c_b: 3,
            ..Conv2dSpec::plain(3, 1, 1, 4, 18, 6, 46)
        },
        // Vec4 stores (w_out 36) in a 32-pixel tile and a partial one, 2 rows per workgroup
        // over 5 rows (the last pair half empty), with the whole epilogue.
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            dropout: element(9),
            ..Conv2dSpec::plain(3, 1, 1, 6, 40, 5, 36)
        },
        // Four channels per lane, 300 outputs: 75 groups, 10 workgroups of 8 along z.
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            ..Conv2dSpec::plain(3, 1, 1, 9, 300, 4, 6)
        },
        // Rows of whole vec4s, which the direct paths load four columns at a time (the
        // cases above keep one-column loads, but the 36-wide one): the 7x7 stem over two
        // 16-pixel tiles; a stride-2 conv over a whole and a partial tile, zero padding at
        // both ends; reflection over two tiles (the left edge in one, the right in the
        // other) and within one 16-pixel tile (both in it); an upsampled input with a skip,
        // reflected, 2 channels per lane; and one zero-padded.
        Conv2dSpec {
            act: Activation::Relu,
            dropout: element(0),
            ..Conv2dSpec::plain(7, 2, 3, 3, 8, 20, 64)
        },
        Conv2dSpec::plain(3, 2, 1, 6, 9, 9, 72),
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            ..Conv2dSpec::plain(3, 1, 1, 5, 6, 5, 64)
        },
        Conv2dSpec {
            padding: Padding::Reflect,
            residual: true,
            ..Conv2dSpec::plain(3, 1, 1, 9, 40, 6, 16)
        },
        Conv2dSpec {
            padding: Padding::Reflect,
            act: Activation::Elu,
            upsample: true,
            c_b: 3,
            dropout: element(18),
            ..Conv2dSpec::plain(3, 1, 1, 4, 18, 6, 64)
        },
        Conv2dSpec {
            upsample: true,
            c_b: 3,
            ..Conv2dSpec::plain(3, 1, 1, 4, 12, 4, 48)
        },
    ]
}

/// The contexts the reference convs run on, in groups, each a test of its own so that the
/// test runner runs them side by side (one test of all of them was the last to finish of its
/// run, compiling alone on one core). Most of the time is lavapipe compiling each case's
/// pipeline, which differs by path and by Mesa (Mesa 25 compiles per-lane loads slowest; the
/// tiled path compiles fastest on both).
#[derive(Clone, Copy, Debug)]
enum ReferencePaths {
    /// The device's own path, and the direct paths reading storage buffers and textures.
    Direct,
    /// Per-lane loads from buffers and from textures.
    PerLane,
    /// Per-lane loads at other pixels a lane: a group of its own, since Mesa 25 compiles them
    /// slowest (with a cold shader cache 72 s alone, where the direct paths took 23; each
    /// group it was put in was the last to finish of its run).
    PerLanePixels,
    /// The subgroup path at other pixels a lane, and the other lane sets.
    Geometry,
    /// The tiled path at its widest workgroups (256 lanes: 16-, 32- and 64-channel tiles) and
    /// its narrowest (64: every layer in 16-channel tiles).
    Tiled,
    /// The tiled path's other register tiles (RegisterTile): 8 pixels or 8 channels a lane,
    /// 128-pixel blocks and 128-channel ones on 256 lanes; 8 x 8 on 64 lanes too, whose narrow
    /// blocks (16 channels on 32 invocations) fill each patch-tile column from several lanes.
    RegisterTiles,
}

impl ReferencePaths {
    const ALL: [ReferencePaths; 6] = [
        ReferencePaths::Direct,
        ReferencePaths::PerLane,
        ReferencePaths::PerLanePixels,
        ReferencePaths::Geometry,
        ReferencePaths::Tiled,
        ReferencePaths::RegisterTiles,
    ];

    /// The group's contexts. BAYESDEPTH_CONV_PATH (scripts/test.sh's tiled run) replaces the
    /// device's own path.
    fn contexts(self) -> Vec<GpuContext> {
        // The pixels a lane computes (ConvGeometry::pixels): the device's, and another (16
        // where the device takes 64, 32 where it takes fewer), which lays some cases out
        // differently.
        let other_pixels = |pixels| if pixels == 64 { 16 } else { 32 };
        let texture = || direct(ConvReads::Texture).conv_geometry();
        match self {
            ReferencePaths::Direct => vec![
                gpu().unwrap(),
                direct(ConvReads::Storage),
                direct(ConvReads::Texture),
            ],
            ReferencePaths::PerLane => vec![
                gpu().unwrap().without_subgroup_loads(),
                gpu()
                    .unwrap()
                    .without_subgroup_loads()
                    .with_reads(ConvReads::Texture),
            ],
            ReferencePaths::PerLanePixels => vec![gpu()
                .unwrap()
                .without_subgroup_loads()
                .with_pixels(other_pixels(texture().pixels))
                .unwrap()],
            ReferencePaths::Geometry => {
                let geometry = texture();
                vec![
                    gpu()
                        .unwrap()
                        .with_conv_geometry(geometry.with_pixels(other_pixels(geometry.pixels)))
                        .unwrap(),
                    // The channel groups a lane of the narrow 1x1 convs computes
                    // (ConvGeometry::lane_sets): the device's, and the other one, so that
                    // both run on every device (on a direct path: the tiled one has none).
                    gpu()
                        .unwrap()
                        .with_conv_geometry(geometry.with_lane_sets(3 - geometry.lane_sets))
                        .unwrap(),
                ]
            }
            ReferencePaths::Tiled => vec![
                gpu().unwrap().with_conv_path(ConvPath::Tiled).unwrap(),
                gpu()
                    .unwrap()
                    .with_conv_geometry(ConvGeometry::tiled(64))
                    .unwrap(),
            ],
            ReferencePaths::RegisterTiles => RegisterTile::NAMES
                .iter()
                .filter(|&&(_, tile)| tile != RegisterTile::SMALL)
                .map(|&(_, tile)| ConvGeometry::tiled(256).with_register_tile(tile))
                .chain([ConvGeometry::tiled(64).with_register_tile(RegisterTile::LARGE)])
                .map(|geometry| gpu().unwrap().with_conv_geometry(geometry).unwrap())
                .collect(),
        }
    }

    /// Every reference case on each of the group's contexts.
    fn run(self) {
        if gpu().is_none() {
            return;
        }
        for ctx in self.contexts() {
            for (i, spec) in reference_cases().into_iter().enumerate() {
                run_conv(
                    &ctx,
                    &ConvCase {
                        spec,
                        seed: 100 + i as u64,
                    },
                );
            }
        }
    }
}

#[test]
fn conv2d_matches_reference_on_the_direct_paths() {
    ReferencePaths::Direct.run();
}

#[test]
fn conv2d_matches_reference_with_per_lane_loads() {
    ReferencePaths::PerLane.run();
}

#[test]
fn conv2d_matches_reference_with_per_lane_loads_at_other_pixels() {
    ReferencePaths::PerLanePixels.run();
}

#[test]
fn conv2d_matches_reference_at_other_pixels_and_lane_sets() {
    ReferencePaths::Geometry.run();
}

#[test]
fn conv2d_matches_reference_on_the_tiled_path() {
    ReferencePaths::Tiled.run();
}

#[test]
fn conv2d_matches_reference_on_every_register_tile() {
    ReferencePaths::RegisterTiles.run();
}

/// The reference cases and contexts cover what they are there for: each conv path, both row
/// loads and weight reads, both lane sets, the tiled path's tiles and stores.
#[test]
fn conv2d_reference_cases_cover_every_layout() {
    let Some(ctx) = gpu() else { return };
    let cases = reference_cases();
    let [direct_paths, per_lane, per_lane_pixels, geometries, tiled, tiles] =
        ReferencePaths::ALL.map(ReferencePaths::contexts);
    let [own, storage, texture] = &direct_paths[..] else {
        panic!("three direct contexts")
    };
    let [other_pixels, other_sets] = &geometries[..] else {
        panic!("two geometries")
    };
    let [per_lane_other_pixels] = &per_lane_pixels[..] else {
        panic!("one context of per-lane loads at other pixels")
    };
    // Every conv path (see ConvPath). Lavapipe has subgroups of exactly 8 lanes, so there
    // the subgroup one must be what the device gets by default. BAYESDEPTH_CONV_PATH
    // (scripts/test.sh's tiled run) replaces the default.
    assert_eq!(own.conv_path(), ctx.conv_path());
    if ctx.adapter_info().name.contains("llvmpipe") && !path_forced() {
        assert_eq!(ctx.conv_path(), ConvPath::Subgroup);
    }
    assert!(per_lane.iter().all(|c| c.conv_path() == ConvPath::PerLane));
    assert_eq!(per_lane_other_pixels.conv_path(), ConvPath::PerLane);
    assert_eq!(tiled[0].conv_geometry(), ConvGeometry::tiled(256));
    assert_eq!(tiled[1].conv_geometry(), ConvGeometry::tiled(64));
    let layouts = |ctx: &GpuContext| cases.map(|c| c.layout(ctx.conv_geometry()));
    assert!(tiles
        .iter()
        .any(|t| layouts(t).iter().any(|l| l.lanes < l.tile)));
    assert!(tiles.iter().any(|t| layouts(t)
        .iter()
        .any(|l| l.lanes * l.channels_per_lane == 16 * 128)));
    // Both row loads of the direct paths are covered: four columns a trip where rows are
    // whole vec4s, one elsewhere.
    let geometry = ConvGeometry::subgroup(8);
    assert!(cases.iter().any(|c| c.layout(geometry).vec4_rows));
    assert!(cases
        .iter()
        .any(|c| c.k > 1 && !c.layout(geometry).vec4_rows));
    // Both lane sets of the direct paths where the geometry gives two: one group a lane, and
    // two (8 channels).
    let lane_channels = |c: &Conv2dSpec| c.layout(geometry).channels_per_lane;
    assert!(cases.iter().any(|c| c.k == 1 && lane_channels(c) == 8));
    assert!(cases
        .iter()
        .any(|c| c.k == 1 && c.c_out > 64 && lane_channels(c) == 4));
    // Both stores of the tiled path: vec4s where the output plane is whole vec4s, one pixel
    // at a time elsewhere.
    let vec4_out = |c: &Conv2dSpec| {
        let (h, w) = c.out_size();
        (h * w) % 4 == 0
    };
    assert!(cases.iter().any(vec4_out) && !cases.iter().all(vec4_out));
    // Both weight reads of the direct paths (see ConvReads), whichever the device gets.
    assert_eq!(storage.conv_geometry().reads, ConvReads::Storage);
    assert_eq!(texture.conv_geometry().reads, ConvReads::Texture);
    assert_eq!(per_lane[1].conv_geometry().reads, ConvReads::Texture);
    // Through textures, both row loads too.
    assert!(cases
        .iter()
        .any(|c| c.input_textures(texture.conv_geometry())));
    assert!(cases
        .iter()
        .any(|c| c.k > 1 && !c.input_textures(texture.conv_geometry())));
    // Where the device gives a 3x3 conv of one channel a lane four times the pixels
    // (ConvGeometry::one_channel_pixels: lavapipe of Mesa 22), more than any other layer's
    // budget: the 13-channel iconv above (12 rows of 34: tiles of 32 x 6 rows).
    let geometry = texture.conv_geometry();
    let one_channel = |c: &Conv2dSpec| {
        let l = c.layout(geometry);
        c.k == 3 && l.channels_per_lane == 1 && l.tile * l.rows > 2 * geometry.pixels
    };
    if geometry.one_channel_pixels > 1 {
        assert!(cases.iter().any(one_channel));
    }
    // Another pixels a lane and the other lane sets each lay some cases out differently.
    assert_ne!(other_pixels.conv_geometry().pixels, geometry.pixels);
    assert_eq!(
        per_lane_other_pixels.conv_geometry().pixels,
        other_pixels.conv_geometry().pixels
    );
    assert!(cases
        .iter()
        .any(|c| c.layout(geometry) != c.layout(other_pixels.conv_geometry())));
    assert_ne!(other_sets.conv_geometry().lane_sets, geometry.lane_sets);
    assert!(cases
        .iter()
        .any(|c| c.layout(geometry) != c.layout(other_sets.conv_geometry())));
}

/// Weights whose values are all f16 (as a file storing F16 gives them) go to a weight texture
/// as `rgba16float` (half the bytes) and give the bits of the same values in `rgba32float`;
/// values that are not f16 keep `rgba32float`; `WeightPrecision::F16` rounds them to f16 on
/// every path, so that a buffer-reading path gives the bits of the texture path, and it
/// refuses a value past f16's range.
#[test]
fn f16_weight_textures_give_the_bits_of_f32_ones() {
    let Some(_) = gpu() else { return };
    let texture = direct(ConvReads::Texture);
    let storage = direct(ConvReads::Storage);
    let tiled = gpu().unwrap().with_conv_path(ConvPath::Tiled).unwrap();
    let f16 = |v: f32| half::f16::from_f32(v).to_f32();
    let cases = [
        Conv2dSpec {
            act: Activation::Relu,
            residual: true,
            ..Conv2dSpec::plain(3, 1, 1, 9, 40, 6, 16)
        },
        Conv2dSpec::plain(7, 2, 3, 3, 8, 20, 64),
        Conv2dSpec::plain(1, 2, 0, 6, 9, 17, 23),
        Conv2dSpec {
            padding: Padding::Reflect,
            upsample: true,
            c_b: 3,
            ..Conv2dSpec::plain(3, 1, 1, 4, 18, 6, 64)
        },
    ];
    for (i, spec) in cases.into_iter().enumerate() {
        let mut rng = Rng(300 + i as u64);
        let (h_a, w_a) = spec.a_size();
        let a = rng.vec((spec.c_a * h_a * w_a) as usize, -1.0, 1.0);
        let b = rng.vec((spec.c_b * spec.h_in * spec.w_in) as usize, -1.0, 1.0);
        let raw = rng.vec(
            (spec.c_out * spec.c_in() * spec.k * spec.k) as usize,
            -1.0,
            1.0,
        );
        let w16: Vec<f32> = raw.iter().map(|&v| f16(v)).collect();
        let bias = rng.vec(spec.c_out as usize, -0.5, 0.5);
        let residual = rng.vec(spec.out_len(), -1.0, 1.0);
        let info = PassInfo::new(3, 0x0123_4567);
        let run = |ctx: &GpuContext, w: &[f32], precision| {
            let weights = Conv2dWeights::new(
                ctx,
                "w",
                w,
                &bias,
                spec.c_out,
                spec.c_in(),
                spec.k,
                precision,
            )
            .unwrap();
            let data = ConvData {
                a: &a,
                b: &b,
                w,
                bias: &bias,
                residual: &residual,
            };
            let dst = ctx.storage_zeroed("dst", spec.out_len()).unwrap();
            let conv = bind_conv_weights(ctx, spec, &data, &weights, &dst, info, ConvBatch::ONE);
            run_conv_dispatch(ctx, &conv, 1);
            (ctx.read_f32(&dst).unwrap(), weights.len_bytes())
        };
        let what = format!("{spec:?}");
        let (half, half_bytes) = run(&texture, &w16, WeightPrecision::AsStored);
        let (full, full_bytes) = run(&texture, &w16, WeightPrecision::F32);
        let bias_bytes = (spec.c_out.next_multiple_of(4) * 4) as u64;
        assert!(
            half.iter()
                .zip(&full)
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "{what}: f16 texture differs from f32"
        );
        // Half the texture's bytes (the bias buffer stays f32; its padding is at most 3).
        assert!(
            half_bytes < full_bytes,
            "{what}: {half_bytes} vs {full_bytes}"
        );
        assert!(
            2 * half_bytes <= full_bytes + 2 * bias_bytes,
            "{what}: {half_bytes} vs {full_bytes}"
        );
        let want = conv2d::reference(&spec, &a, &b, &w16, &bias, &residual, info).unwrap();
        check_conv(&what, &spec, &half, &want);
        // Storage reads, of the tiled path (GPUs) and of the direct path (SwiftShader, any
        // device whose textures are slow): a buffer of f16 pairs read with unpack2x16float,
        // the same bits as its f32 buffer and as the textures, in half the bytes. The direct
        // path's cases take groups of 4 lane channels (c_out 64 at 8 lanes), of 2 and of 1.
        for (path, on) in [("tiled", &tiled), ("storage", &storage)] {
            let (pairs, pairs_bytes) = run(on, &w16, WeightPrecision::AsStored);
            let (wide, wide_bytes) = run(on, &w16, WeightPrecision::F32);
            assert!(
                pairs
                    .iter()
                    .zip(&wide)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{what}: f16 pairs differ from f32 on the {path} path"
            );
            check_conv(&format!("{what}, {path} f16"), &spec, &pairs, &want);
            // The bias stays f32, padded at most to the tiled path's 64 columns.
            let bias = (spec.c_out.next_multiple_of(64) * 4) as u64;
            assert!(
                2 * pairs_bytes <= wide_bytes + 2 * bias && pairs_bytes < wide_bytes,
                "{what}: {path} {pairs_bytes} vs {wide_bytes}"
            );
            let (_, raw_bytes) = run(on, &raw, WeightPrecision::AsStored);
            assert_eq!(
                raw_bytes, wide_bytes,
                "{what}: not f16, stays f32 on {path}"
            );
        }
        // Values that are not f16 stay f32 as stored.
        let (_, raw_bytes) = run(&texture, &raw, WeightPrecision::AsStored);
        assert_eq!(raw_bytes, full_bytes, "{what}");
        // Rounded on load: the texture path and the buffer path agree bit for bit, and with
        // the f16 values given as they are.
        let (rounded, _) = run(&texture, &raw, WeightPrecision::F16);
        let (rounded_storage, _) = run(&storage, &raw, WeightPrecision::F16);
        for other in [&rounded, &rounded_storage] {
            assert!(
                other
                    .iter()
                    .zip(&half)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{what}: rounded weights differ"
            );
        }
    }
    let err = Conv2dWeights::new(
        &texture,
        "big",
        &[1e5; 9],
        &[0.0],
        1,
        1,
        3,
        WeightPrecision::F16,
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("big") && err.to_string().contains("65504"),
        "{err}"
    );
}

/// A batch of B = 4 samples, of which the first n = 1..4 are dispatched: sample s equals the
/// unbatched reference of pass index + s, with each input either one per sample or shared by
/// all (a tensor of the prefix), and a sample past n stays untouched (sample 3 at n = 3 is in
/// the buffer: a kernel that computed samples in pairs would have to leave it alone).
fn run_conv_batched(ctx: &GpuContext, spec: Conv2dSpec, per_sample_a: bool, seed: u64) {
    const B: u32 = 4;
    let mut rng = Rng(seed);
    let (h_a, w_a) = spec.a_size();
    let a_len = (spec.c_a * h_a * w_a) as usize;
    let b_len = (spec.c_b * spec.h_in * spec.w_in) as usize;
    let n_a = if per_sample_a { B as usize } else { 1 };
    let a = rng.vec(a_len * n_a, -1.0, 1.0);
    // The skip is always shared (CDec reads the encoder's features), the residual per sample.
    let b = rng.vec(b_len, -1.0, 1.0);
    let residual = rng.vec(spec.out_len() * B as usize, -1.0, 1.0);
    let w = rng.vec(
        (spec.c_out * spec.c_in() * spec.k * spec.k) as usize,
        -1.0,
        1.0,
    );
    let bias = rng.vec(spec.c_out as usize, -0.5, 0.5);
    let sentinel = 7.5f32;
    let data = ConvData {
        a: &a,
        b: &b,
        w: &w,
        bias: &bias,
        residual: &residual,
    };
    let batch = ConvBatch {
        samples: B,
        a: per_sample_a,
        b: false,
        residual: true,
    };
    let n = spec.out_len();
    for dispatched in 1..=B {
        // As the executor writes it: the real samples of this batch.
        let info = PassInfo {
            samples: dispatched,
            ..PassInfo::new(5, 0x1234_5678_9abc_def0)
        };
        let dst = ctx
            .storage_from("dst", &vec![sentinel; n * B as usize])
            .unwrap();
        let conv = bind_conv(ctx, spec, &data, &dst, info, batch);
        run_conv_dispatch(ctx, &conv, dispatched);
        let got = ctx.read_f32(&dst).unwrap();
        for s in 0..B as usize {
            let what = format!(
                "{:?} conv2d {spec:?}, sample {s} of {B}, {dispatched} dispatched",
                ctx.conv_path()
            );
            let out = &got[s * n..(s + 1) * n];
            if s >= dispatched as usize {
                assert!(
                    out.iter().all(|&v| v == sentinel),
                    "{what}: not dispatched, yet written"
                );
                continue;
            }
            let a_s = if per_sample_a {
                &a[s * a_len..(s + 1) * a_len]
            } else {
                &a[..]
            };
            let r_s = &residual[s * n..(s + 1) * n];
            let pass = PassInfo::new(info.index + s as u32, 0x1234_5678_9abc_def0);
            let want = conv2d::reference(&spec, a_s, &b, &w, &bias, r_s, pass).unwrap();
            check_conv(&what, &spec, out, &want);
        }
    }
}

#[test]
fn batched_conv2d_matches_reference_per_sample() {
    let Some(ctx) = gpu() else { return };
    let dropout = |site, mode| Some(Dropout { site, p: 0.4, mode });
    let cases = [
        // The stem reading the shared input (CEnc: every sample from one image).
        (
            Conv2dSpec {
                act: Activation::Relu,
                dropout: dropout(0, DropoutMode::Element),
                ..Conv2dSpec::plain(7, 2, 3, 3, 8, 18, 22)
            },
            false,
        ),
        // A residual block conv with per-sample input and residual, channel dropout; and
        // one on rows of whole vec4s, whose epilogue adds the residual a vec4 at a time.
        (
            Conv2dSpec {
                act: Activation::Relu,
                residual: true,
                dropout: dropout(3, DropoutMode::Channel),
                ..Conv2dSpec::plain(3, 1, 1, 5, 12, 7, 9)
            },
            true,
        ),
        (
            Conv2dSpec {
                act: Activation::Relu,
                residual: true,
                dropout: dropout(4, DropoutMode::Element),
                ..Conv2dSpec::plain(3, 1, 1, 5, 12, 5, 16)
            },
            true,
        ),
        // A decoder iconv: per-sample upsampled input, shared skip (the CDec case).
        (
            Conv2dSpec {
                padding: Padding::Reflect,
                act: Activation::Elu,
                upsample: true,
                c_b: 4,
                dropout: dropout(20, DropoutMode::Element),
                ..Conv2dSpec::plain(3, 1, 1, 6, 10, 8, 12)
            },
            true,
        ),
        // The same on rows of whole vec4s (loaded four columns at a time on the direct
        // paths): every sample's rows start on a vec4 too.
        (
            Conv2dSpec {
                padding: Padding::Reflect,
                act: Activation::Elu,
                upsample: true,
                c_b: 4,
                dropout: dropout(20, DropoutMode::Element),
                ..Conv2dSpec::plain(3, 1, 1, 6, 10, 8, 16)
            },
            true,
        ),
    ];
    let per_lane = gpu().unwrap().without_subgroup_loads();
    let tiled = gpu()
        .unwrap()
        .with_conv_path(bayesdepth::ConvPath::Tiled)
        .unwrap();
    let other_weights = match ctx.conv_geometry().reads {
        ConvReads::Storage => ConvReads::Texture,
        ConvReads::Texture => ConvReads::Storage,
    };
    let other = direct(other_weights);
    let tiled_large = gpu()
        .unwrap()
        .with_conv_geometry(ConvGeometry::tiled(256).with_register_tile(RegisterTile::LARGE))
        .unwrap();
    for ctx in [&ctx, &other, &per_lane, &tiled, &tiled_large] {
        for (i, (spec, per_sample_a)) in cases.into_iter().enumerate() {
            run_conv_batched(ctx, spec, per_sample_a, 300 + i as u64);
        }
    }
}

#[test]
fn maxpool_matches_reference() {
    let Some(ctx) = gpu() else { return };
    let other = direct(match ctx.conv_geometry().reads {
        ConvReads::Storage => ConvReads::Texture,
        ConvReads::Texture => ConvReads::Storage,
    });
    let mut textured = 0;
    for ctx in [&ctx, &other] {
        // Four outputs per invocation where w % 8 == 0 (the first five; odd heights leave
        // the last output row a missing input row), one elsewhere.
        for (c, h, w) in [
            (3, 8, 8),
            (4, 9, 16),
            (2, 6, 32),
            (1, 2, 8),
            (3, 7, 24),
            (5, 17, 11),
            (1, 2, 3),
            (2, 6, 12),
        ] {
            let src = Rng(c as u64).vec((c * h * w) as usize, -5.0, 5.0);
            let src_buf = ctx.storage_from("src", &src).unwrap();
            let n_out = (c * maxpool::out_size(h) * maxpool::out_size(w)) as usize;
            let dst = ctx.storage_zeroed("dst", n_out).unwrap();
            let pool = maxpool::MaxPool::new(ctx, &src_buf, &dst, c, h, w).unwrap();
            assert_eq!(pool.copies_input(), maxpool::reads_textures(ctx, w));
            textured += usize::from(pool.copies_input());
            ctx.run("test", |enc| {
                pool.encode_input(enc, 1);
                pool.encode(&mut enc.begin_compute_pass(&Default::default()));
            })
            .unwrap();
            // Max selects one of its inputs: exact.
            assert_eq!(
                ctx.read_f32(&dst).unwrap(),
                maxpool::reference(&src, c, h, w),
                "{c}x{h}x{w}, {:?} reads",
                ctx.conv_geometry().reads
            );
        }
        // A batch of 3 whose dispatch pools the first 2 (and copies only theirs into its
        // texture; its last workgroup may write part of the third, which nothing reads).
        let (c, h, w) = (3, 9, 16);
        let plane = (c * h * w) as usize;
        let src = Rng(7).vec(3 * plane, -5.0, 5.0);
        let src_buf = ctx.storage_from("src", &src).unwrap();
        let out = (c * maxpool::out_size(h) * maxpool::out_size(w)) as usize;
        let dst = ctx.storage_from("dst", &vec![f32::NAN; 3 * out]).unwrap();
        let pool = maxpool::MaxPool::batched(ctx, &src_buf, &dst, 3, (c, h, w), None).unwrap();
        ctx.run("test", |enc| {
            pool.encode_input(enc, 2);
            pool.encode_samples(&mut enc.begin_compute_pass(&Default::default()), 2);
        })
        .unwrap();
        let got = ctx.read_f32(&dst).unwrap();
        for s in 0..2 {
            assert_eq!(
                got[s * out..(s + 1) * out],
                maxpool::reference(&src[s * plane..(s + 1) * plane], c, h, w),
                "sample {s} of a batch"
            );
        }
    }
    assert!(textured > 0, "some maxpool case reads a texture");
}

#[test]
fn preprocess_matches_reference() {
    let Some(ctx) = gpu() else { return };
    let norm = Normalization {
        mean: [0.45, 0.4, 0.5],
        std: [0.225, 0.25, 0.2],
    };
    // Down, up, identity and odd sizes whose byte count is not a multiple of 4; the identity
    // on planes of whole vec4s (32x32, 6x10) takes four pixels an invocation, 5x3 does not.
    for (hs, ws, ho, wo) in [
        (37, 53, 32, 64),
        (10, 7, 64, 32),
        (32, 32, 32, 32),
        (6, 10, 6, 10),
        (5, 3, 5, 3),
        (5, 3, 7, 9),
    ] {
        let mut rng = Rng(u64::from(hs * ws));
        let rgb: Vec<u8> = (0..hs * ws * 3)
            .map(|_| (rng.next_u64() & 0xff) as u8)
            .collect();
        let rgb_buf = ctx
            .storage_from("rgb", &preprocess::pack_rgb(&rgb))
            .unwrap();
        let dst = ctx.storage_zeroed("dst", (3 * ho * wo) as usize).unwrap();
        let step = Preprocess::new(&ctx, &rgb_buf, hs, ws, &dst, ho, wo, norm).unwrap();
        run(&ctx, |p| step.encode(p));
        let want = preprocess::reference(&rgb, hs, ws, ho, wo, norm);
        assert_close(
            &format!("preprocess {hs}x{ws}->{ho}x{wo}"),
            &ctx.read_f32(&dst).unwrap(),
            &want,
            RESIZE_TOL,
        );
    }
}

#[test]
fn head_matches_reference_over_passes() {
    let Some(ctx) = gpu() else { return };
    let cases = [
        (
            4,
            8,
            8,
            DepthActivation::Softplus,
            ScaleActivation::Exp,
            2.0,
        ),
        (
            5,
            7,
            13,
            DepthActivation::SigmoidRange { lo: 0.1, hi: 10.0 },
            ScaleActivation::Softplus,
            1.0,
        ),
        (3, 3, 67, DepthActivation::Exp, ScaleActivation::Exp, 2.0),
        // Widths of whole groups of 8 (8 above, 24 here) load their rows as vec4s; at 24 the
        // middle group's edge columns are its neighbours', not reflections.
        (
            3,
            5,
            24,
            DepthActivation::Softplus,
            ScaleActivation::Softplus,
            2.0,
        ),
        // An invocation's 16 pixels (48: three of them) and 32 (64: two), the edge columns
        // between them their neighbours'.
        (
            2,
            3,
            48,
            DepthActivation::Identity,
            ScaleActivation::Softplus,
            2.0,
        ),
        (
            3,
            4,
            64,
            DepthActivation::SigmoidRange { lo: 0.5, hi: 4.0 },
            ScaleActivation::Exp,
            1.0,
        ),
        // Narrower than one invocation's 8 pixels (as is w = 4 below): reflected columns past
        // the row end; 13 and 67 end in a partial group.
        (
            3,
            3,
            2,
            DepthActivation::Exp,
            ScaleActivation::Softplus,
            2.0,
        ),
        (
            2,
            4,
            4,
            DepthActivation::Identity,
            ScaleActivation::Exp,
            2.0,
        ),
    ];
    // The device's own reads and both reads of a direct path (the input through a texture
    // where rows are whole vec4s, see ConvReads).
    let (storage, texture) = (direct(ConvReads::Storage), direct(ConvReads::Texture));
    // And the tiled path's storage reads, where even cases' f16 weights become f16 pairs.
    let tiled = gpu().unwrap().with_conv_path(ConvPath::Tiled).unwrap();
    let mut textured = 0;
    for ctx in [&ctx, &storage, &texture, &tiled] {
        for (i, (c_in, h, w, depth, scale, aleatoric_c)) in cases.into_iter().enumerate() {
            let spec = HeadSpec {
                c_in,
                h,
                w,
                depth,
                scale,
                aleatoric_c,
            };
            let mut rng = Rng(7 + i as u64);
            let mut oihw = rng.vec((2 * c_in * 9) as usize, -0.3, 0.3);
            if i % 2 == 0 {
                // All f16: an f16 texture, or f16 pairs in a storage buffer.
                oihw.iter_mut()
                    .for_each(|v| *v = half::f16::from_f32(*v).to_f32());
            }
            let bias = [0.2, -0.4];
            let plane = (h * w) as usize;
            let src_buf = ctx.storage_zeroed("src", c_in as usize * plane).unwrap();
            let w_buf =
                HeadWeights::new(ctx, "w", &oihw, c_in, w, WeightPrecision::AsStored).unwrap();
            let acc_buf = ctx.storage_zeroed("acc", 3 * plane).unwrap();
            let pass_buf = pass_info(ctx, PassInfo::new(0, 1));
            let head_k = Head::new(
                ctx, spec, &src_buf, 1, &w_buf, bias, &acc_buf, &pass_buf, None,
            )
            .unwrap();
            if head::reads_textures(ctx, w) {
                textured += 1;
            }
            let mut acc = Accumulators::new(plane);
            for m in 0..5 {
                let src = rng.vec(c_in as usize * plane, -1.0, 1.0);
                ctx.queue()
                    .write_buffer(src_buf.buffer(), 0, bytemuck::cast_slice(&src));
                ctx.queue()
                    .write_buffer(&pass_buf, 0, bytemuck::bytes_of(&PassInfo::new(m, 1)));
                ctx.run("test", |enc| {
                    head_k.encode_input(enc);
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    head_k.encode(&mut pass);
                })
                .unwrap();
                head::reference(&spec, &src, &oihw, bias, &mut acc);
            }
            let got = ctx.read_f32(&acc_buf).unwrap();
            let what = format!("head {spec:?}");
            assert_close(&format!("{what} mean"), &got[..plane], &acc.mean, HEAD_TOL);
            assert_close(
                &format!("{what} m2"),
                &got[plane..2 * plane],
                &acc.m2,
                HEAD_TOL,
            );
            assert_close(
                &format!("{what} aleatoric"),
                &got[2 * plane..],
                &acc.alea_mean,
                HEAD_TOL,
            );
        }
    }
    assert!(textured > 0, "some head case reads textures");
    // Each of an invocation's pixel counts on rows of whole vec4 pairs.
    let mut pixels: Vec<u32> = cases
        .iter()
        .filter(|case| head::quads(case.2))
        .map(|case| head::pixels(case.2, true))
        .collect();
    pixels.sort_unstable();
    pixels.dedup();
    assert_eq!(pixels, [8, 16, 32], "the cases' pixels an invocation");
}

/// 64 passes of data with mean 10 and standard deviation 0.01: the catastrophic case for a
/// naive sum of squares in f32. Welford's variance matches an f64 two-pass one to 1e-3.
#[test]
fn welford_matches_f64_two_pass_on_ill_conditioned_data() {
    let Some(ctx) = gpu() else { return };
    let (n, passes) = (1000usize, 64u32);
    let mut rng = Rng(2024);
    let samples: Vec<Vec<f32>> = (0..passes)
        .map(|_| {
            (0..n)
                .map(|_| (10.0 + 0.01 * rng.normal()) as f32)
                .collect()
        })
        .collect();
    let samples_buf = ctx.storage_zeroed("samples", 2 * n).unwrap();
    let acc_buf = ctx.storage_zeroed("acc", 3 * n).unwrap();
    let pass_buf = pass_info(&ctx, PassInfo::new(0, 0));
    let update = WelfordUpdate::new(&ctx, &samples_buf, &acc_buf, &pass_buf, n as u32).unwrap();
    for (m, d) in samples.iter().enumerate() {
        let v: Vec<f32> = d.iter().map(|x| 0.5 * x).collect();
        ctx.queue().write_buffer(
            samples_buf.buffer(),
            0,
            bytemuck::cast_slice(&[d.as_slice(), v.as_slice()].concat()),
        );
        ctx.queue().write_buffer(
            &pass_buf,
            0,
            bytemuck::bytes_of(&PassInfo::new(m as u32, 0)),
        );
        run(&ctx, |p| update.encode(p));
    }
    let acc = ctx.read_f32(&acc_buf).unwrap();
    let mut worst = 0.0f64;
    for i in 0..n {
        let xs: Vec<f64> = samples.iter().map(|s| f64::from(s[i])).collect();
        let mean = xs.iter().sum::<f64>() / f64::from(passes);
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / f64::from(passes);
        let got_var = f64::from(acc[n + i]) / f64::from(passes);
        let err = (got_var - var).abs() / var;
        // A NaN is the worst error, not one that `f64::max` skips.
        worst = worst.max(if err.is_nan() { f64::INFINITY } else { err });
        assert!(
            (f64::from(acc[i]) - mean).abs() < 1e-5 * mean,
            "mean at {i}"
        );
        assert!(
            (f64::from(acc[2 * n + i]) - 0.5 * mean).abs() < 1e-5 * mean,
            "aleatoric mean at {i}"
        );
    }
    assert!(worst < 1e-3, "worst relative variance error {worst}");
}

#[test]
fn finalize_matches_reference() {
    let Some(ctx) = gpu() else { return };
    // The same size on planes of whole vec4s takes the identity path (four pixels an
    // invocation); 5x3 the same size on a plane that is not.
    assert!(preprocess::identity_resize(8, 12, 8, 12) && !preprocess::identity_resize(5, 3, 5, 3));
    for (hs, ws, ho, wo) in [
        (8, 12, 8, 12),
        (5, 3, 5, 3),
        (8, 12, 30, 41),
        (16, 16, 5, 7),
    ] {
        let plane = (hs * ws) as usize;
        let mut rng = Rng(u64::from(ho * wo));
        let mut acc = Accumulators::new(plane);
        for _ in 0..6 {
            let d = rng.vec(plane, 1.0, 5.0);
            let v = rng.vec(plane, 0.0, 0.1);
            acc.update(&d, &v);
        }
        let acc_buf = ctx
            .storage_from(
                "acc",
                &[acc.mean.as_slice(), &acc.m2, &acc.alea_mean].concat(),
            )
            .unwrap();
        let dst = ctx.storage_zeroed("dst", (4 * ho * wo) as usize).unwrap();
        let fin = finalize::Finalize::new(&ctx, &acc_buf, hs, ws, &dst, ho, wo, acc.count).unwrap();
        run(&ctx, |p| fin.encode(p));
        let want = finalize::reference(&acc, hs, ws, ho, wo);
        assert_close(
            &format!("finalize {hs}x{ws}->{ho}x{wo}"),
            &ctx.read_f32(&dst).unwrap(),
            &want,
            RESIZE_TOL,
        );
    }
}

#[test]
fn mismatched_shapes_are_errors() {
    let Some(ctx) = gpu() else { return };
    let spec = Conv2dSpec::plain(3, 1, 1, 4, 8, 8, 8);
    let weights = Conv2dWeights::new(
        &ctx,
        "w",
        &vec![0.0; 8 * 4 * 9],
        &[0.0; 8],
        8,
        4,
        3,
        WeightPrecision::AsStored,
    )
    .unwrap();
    let wrong_input = ctx.storage_zeroed("a", 4 * 8 * 7).unwrap();
    let dst = ctx.storage_zeroed("dst", spec.out_len()).unwrap();
    let pass_buf = pass_info(&ctx, PassInfo::default());
    let io = |a| Conv2dIo {
        a,
        b: None,
        residual: None,
        dst: &dst,
        pass_info: &pass_buf,
        batch: ConvBatch::ONE,
        textures: None,
        scratch: None,
    };
    let err = Conv2d::new(&ctx, "conv", spec, &weights, io(&wrong_input))
        .err()
        .expect("must fail");
    assert!(matches!(err, Error::Shape { .. }), "{err}");
    assert!(
        err.to_string().contains("expected 256 elements, got 224"),
        "{err}"
    );

    let right_input = ctx.storage_zeroed("a", 4 * 8 * 8).unwrap();
    let other = Conv2dSpec { c_out: 9, ..spec };
    let err = Conv2d::new(&ctx, "conv", other, &weights, io(&right_input))
        .err()
        .expect("must fail");
    assert!(
        err.to_string().contains("expected 9x4x3x3, got 8x4x3x3"),
        "{err}"
    );

    let err = Conv2dWeights::new(
        &ctx,
        "w",
        &[0.0; 10],
        &[0.0; 8],
        8,
        4,
        3,
        WeightPrecision::AsStored,
    )
    .err()
    .expect("must fail");
    assert!(matches!(err, Error::Shape { .. }), "{err}");

    let bad_p = Conv2dSpec {
        dropout: Some(Dropout {
            site: 0,
            p: 1.0,
            mode: DropoutMode::Element,
        }),
        ..spec
    };
    assert!(bad_p.validate().is_err());
    let bad_k = Conv2dSpec { k: 5, ..spec };
    assert!(bad_k
        .validate()
        .unwrap_err()
        .to_string()
        .contains("kernel size"));
}

#[test]
fn tensors_beyond_the_binding_limit_are_errors() {
    let Some(ctx) = gpu() else { return };
    let limit = ctx.limits().max_storage_buffer_binding_size;
    let too_many = (limit / 4 + 1) as usize;
    let err = ctx
        .storage_zeroed("huge activation", too_many)
        .expect_err("must fail");
    match err {
        Error::DeviceLimit {
            requested, limit, ..
        } => {
            assert!(requested > limit);
        }
        other => panic!("expected DeviceLimit, got {other}"),
    }
}

#[test]
fn wgpu_validation_errors_become_errors() {
    let Some(ctx) = gpu() else { return };
    // A uniform-only buffer bound where the kernel wants storage: wgpu rejects the bind group.
    let pipeline = ctx
        .pipeline("maxpool", &maxpool::source(false, false).unwrap())
        .unwrap();
    let uniform = ctx.uniform("u", &[0u32; 8]).unwrap();
    let storage: StorageBuffer = ctx.storage_zeroed("s", 16).unwrap();
    let err = ctx
        .bind_group(
            "bad",
            &pipeline,
            &[
                uniform.as_entire_binding(),
                uniform.as_entire_binding(),
                storage.buffer().as_entire_binding(),
            ],
        )
        .expect_err("must fail");
    assert!(matches!(err, Error::Gpu { .. }), "{err}");
    // A broken shader is an error too.
    let err = ctx
        .pipeline(
            "broken",
            "@compute @workgroup_size(1) fn main() { let x: u32 = 1.5; }",
        )
        .expect_err("must fail");
    assert!(matches!(err, Error::Gpu { .. }), "{err}");
}

/// The device's conv geometry follows its subgroup size (lavapipe: 8 lanes at 256 bits, 16
/// with `LP_NATIVE_VECTOR_WIDTH=512`, which scripts/test.sh runs the conv tests under too),
/// and a geometry the device cannot run is refused.
#[test]
fn the_conv_geometry_follows_the_subgroup_size() {
    let Some(ctx) = gpu() else { return };
    let profile = ctx.profile().clone();
    let geometry = ctx.conv_geometry();
    if ctx.adapter_info().name.contains("llvmpipe") && !path_forced() {
        let (min, max) = profile.subgroup_sizes;
        assert_eq!(min, max, "lavapipe has one subgroup size");
        assert_eq!(
            geometry,
            ConvGeometry::subgroup(min)
                .with_reads(geometry.reads)
                .with_pixels(geometry.pixels)
                .with_lane_sets(geometry.lane_sets)
                .with_one_channel_pixels(geometry.one_channel_pixels)
                .with_winograd(geometry.winograd)
                .with_winograd_input(geometry.winograd_input)
        );
        // Lavapipe (Mesa 22.3 and 25 alike) reads through textures; after 22.3 its lanes
        // compute 16 pixels and one channel group, for the compile at the first dispatch,
        // and its Winograd convs keep their transformed input in a storage buffer.
        let mesa = profile.mesa_version().expect("lavapipe is Mesa");
        let after_22 = mesa >= (23, 0);
        let want = if after_22 {
            ConvReads::Storage
        } else {
            ConvReads::Texture
        };
        assert_eq!(geometry.winograd_input, want, "{mesa:?}");
        if std::env::var_os("BAYESDEPTH_CONV_READS").is_none() {
            assert_eq!(geometry.reads, ConvReads::Texture, "{mesa:?}");
        }
        // scripts/test.sh's second Mesa names the release it means to run on, so that a
        // VK_ICD_FILENAMES that did not take fails here instead of testing the system's.
        if let Ok(want) = std::env::var("BAYESDEPTH_EXPECT_MESA") {
            assert_eq!(mesa.0.to_string(), want, "{}", profile.driver_info);
        }
        if std::env::var_os("BAYESDEPTH_CONV_PIXELS").is_none() {
            let want = if after_22 { 16 } else { 64 };
            assert_eq!(geometry.pixels, want, "{mesa:?}");
        }
        // And one channel group a lane of the narrow 1x1 convs after 22.3, two on it.
        assert_eq!(geometry.lane_sets, if after_22 { 1 } else { 2 }, "{mesa:?}");
        // Four times the pixels for a 3x3 conv of one channel a lane on 22.3 only.
        assert_eq!(
            geometry.one_channel_pixels,
            if after_22 { 1 } else { 4 },
            "{mesa:?}"
        );
        let wide = std::env::var("LP_NATIVE_VECTOR_WIDTH").as_deref() == Ok("512");
        assert_eq!(min, if wide { 16 } else { 8 });
        // Winograd at 16 lanes on 22.3 up to 24 x 32 pixels (where the host takes it).
        if mesa.0 == 22 && wide && std::env::var_os("BAYESDEPTH_WINOGRAD").is_none() {
            let measured = [
                bayesdepth::Winograd::Off,
                bayesdepth::Winograd::Auto(bayesdepth::WinogradAuto::MESA_22_16_LANES),
            ];
            assert!(
                measured.contains(&geometry.winograd),
                "{:?}",
                geometry.winograd
            );
        }
    }
    if geometry.path == ConvPath::Subgroup {
        let err = gpu()
            .unwrap()
            .with_conv_geometry(ConvGeometry::subgroup(geometry.lanes * 2))
            .err()
            .expect("a subgroup width the device does not have");
        assert!(matches!(err, Error::InvalidInput { .. }), "{err}");
    }
    let forced = gpu()
        .unwrap()
        .with_conv_geometry(ConvGeometry::PER_LANE)
        .unwrap();
    assert_eq!(forced.conv_geometry(), ConvGeometry::PER_LANE);
}

/// The context's options choose the tiled path's register tile, and refuse one whose tiles the
/// device's workgroup storage cannot hold; the direct paths ignore it.
#[test]
fn the_options_choose_the_register_tile() {
    let Some(_) = gpu() else { return };
    let tiled = |tile| {
        GpuContext::new(
            options()
                .with_conv_path(ConvPath::Tiled)
                .with_register_tile(tile),
        )
    };
    for (_, tile) in RegisterTile::NAMES {
        let ctx = tiled(tile).unwrap();
        assert_eq!(ctx.conv_geometry().register_tile, tile);
    }
    let limits = wgpu::Limits {
        max_compute_workgroup_storage_size: 12288,
        ..Default::default()
    };
    let err = GpuContext::new(
        options()
            .with_conv_path(ConvPath::Tiled)
            .with_register_tile(RegisterTile::LARGE)
            .with_limits(limits),
    )
    .err()
    .expect("16 KiB of tiles in 12 KiB");
    assert!(err.to_string().contains("register tile"), "{err}");
    if !path_forced() {
        let direct = GpuContext::new(options().with_register_tile(RegisterTile::LARGE));
        assert_ne!(direct.unwrap().conv_path(), ConvPath::Tiled);
    }
}

/// Whether BAYESDEPTH_CONV_PATH forces every context's conv path (the tiled run of
/// scripts/test.sh), so that the device's default cannot be checked.
fn path_forced() -> bool {
    std::env::var_os("BAYESDEPTH_CONV_PATH").is_some()
}

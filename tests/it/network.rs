//! The whole network on the GPU against the PyTorch fixtures of weights_tools, and
//! the memory it holds.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bayesdepth::diagnostics::texture_width;
use bayesdepth::graph::OpKind;
use bayesdepth::kernels::conv2d::{lane_channels, packed_shape, TILED_DEPTH};
use bayesdepth::kernels::head;
use bayesdepth::kernels::winograd::{ScratchTextures, Transforms};
use bayesdepth::{ConvPath, ConvReads, RgbImage, WeightPrecision, Winograd};
use bayesdepth::{Model, ModelConfig, RunOptions};
use bayesdepth_eval::io::npy;

use crate::common::{assert_within_range, gpu, session};

/// Acceptance bound of the issue: max abs error < 1e-4 of the output's range.
const FIXTURE_TOL: f32 = 1e-4;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

struct Case {
    sites: Vec<u32>,
    p: f32,
    seed: u64,
    pass: u32,
}

fn case(meta: &serde_json::Value, name: &str) -> Case {
    let c = &meta["cases"][name];
    Case {
        sites: c["sites"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect(),
        p: c["p"].as_f64().unwrap() as f32,
        seed: c["seed"].as_u64().unwrap_or(0),
        pass: c["pass"].as_u64().unwrap_or(0) as u32,
    }
}

fn input_image(dir: &Path, prefix: &str) -> RgbImage {
    let rgb = npy::read_u8(dir.join(format!("{prefix}_input_rgb.npy"))).unwrap();
    RgbImage::new(rgb.shape[1] as u32, rgb.shape[0] as u32, rgb.data).unwrap()
}

fn check_plane(what: &str, got: &[f32], want: &[f32]) {
    let d = assert_within_range(what, got, want, FIXTURE_TOL);
    eprintln!(
        "{what}: max error {:.2e} of the range",
        d.max / d.span.max(f32::MIN_POSITIVE)
    );
}

/// One single-pass case of a fixture: the prediction, the expected depth and scale, the
/// scale got (from the aleatoric plane, c = 2), and the session's weight bytes.
struct FixtureRun {
    name: &'static str,
    pred: bayesdepth::Prediction,
    want_d: Vec<f32>,
    want_b: Vec<f32>,
    got_b: Vec<f32>,
    weight_bytes: u64,
}

/// Runs every single-pass case of the fixture folder `dir` (`prefix`.json) on `ctx` with the
/// weights stored as `precision`.
fn run_fixture_cases(
    ctx: &Arc<bayesdepth::GpuContext>,
    dir: &Path,
    prefix: &str,
    precision: WeightPrecision,
) -> Vec<FixtureRun> {
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{prefix}.json"))).unwrap())
            .unwrap();
    let model = Model::load(dir.join(format!("{prefix}.safetensors"))).unwrap();
    let image = input_image(dir, prefix);
    let read = |name: &str, plane: &str| {
        npy::read_f32(dir.join(format!("{prefix}_{name}_{plane}.npy")))
            .unwrap()
            .data
    };
    ["off", "cenc", "cdec"]
        .into_iter()
        .map(|name| {
            let c = case(&meta, name);
            let config = ModelConfig::default()
                .with_dropout_p(Some(c.p))
                .with_dropout_sites(Some(c.sites.clone()))
                .with_weights(precision);
            let mut s = session(ctx.clone(), std::slice::from_ref(&model), config).unwrap();
            let pred = s
                .predict(
                    &image,
                    RunOptions::new(1).with_seed(c.seed).with_first_pass(c.pass),
                )
                .unwrap();
            let got_b = pred.aleatoric.iter().map(|v| (v / 2.0).sqrt()).collect();
            FixtureRun {
                name,
                weight_bytes: s.memory().weights,
                want_d: read(name, "d"),
                want_b: read(name, "b"),
                got_b,
                pred,
            }
        })
        .collect()
}

/// Runs every single-pass case of a fixture folder against its expected (d, b), on the
/// device's own conv path or on `path`.
fn check_fixture_cases(dir: &Path, prefix: &str, path: Option<ConvPath>) {
    let Some(ctx) = gpu() else { return };
    let ctx = match path {
        Some(path) => ctx.with_conv_path(path).unwrap(),
        None => ctx,
    };
    let ctx = Arc::new(ctx);
    eprintln!("{prefix} fixtures on {:?}", ctx.conv_geometry());
    for run in run_fixture_cases(&ctx, dir, prefix, WeightPrecision::AsStored) {
        let name = run.name;
        // One pass: mean = d, aleatoric = c b^2 with c = 2, epistemic = 0.
        check_plane(
            &format!("{prefix} {name} depth"),
            &run.pred.depth,
            &run.want_d,
        );
        check_plane(&format!("{prefix} {name} scale"), &run.got_b, &run.want_b);
        assert!(
            run.pred.epistemic.iter().all(|&e| e == 0.0),
            "one pass has no epistemic variance"
        );
    }
}

#[test]
fn tiny_model_matches_pytorch_fixtures() {
    check_fixture_cases(&fixtures(), "tiny", None);
}

/// The same through the GPU path (the tiled implicit GEMM), forced on whatever device runs
/// the tests.
#[test]
fn tiny_model_matches_pytorch_fixtures_on_the_tiled_path() {
    check_fixture_cases(&fixtures(), "tiny", Some(ConvPath::Tiled));
}

/// The paper's widths at 192x256. `scripts/test.sh` writes the fixture before the tests and
/// sets BAYESDEPTH_REQUIRE_FULL_FIXTURE=1, so in CI a missing fixture fails.
fn full_fixture() -> Option<PathBuf> {
    let dir = fixtures().join("full");
    if !dir.join("full.safetensors").exists() {
        if std::env::var("BAYESDEPTH_REQUIRE_FULL_FIXTURE").as_deref() == Ok("1") {
            panic!(
                "BAYESDEPTH_REQUIRE_FULL_FIXTURE=1 but {} is missing",
                dir.display()
            );
        }
        eprintln!("!!! FULL-WIDTH FIXTURE TEST SKIPPED: run `weights_tools/.venv/bin/python weights_tools/make_fixtures.py --full --out tests/fixtures/full`");
        return None;
    }
    Some(dir)
}

#[test]
fn full_width_model_matches_pytorch_fixtures() {
    if let Some(dir) = full_fixture() {
        check_fixture_cases(&dir, "full", None);
    }
}

#[test]
fn full_width_model_matches_pytorch_fixtures_on_the_tiled_path() {
    if let Some(dir) = full_fixture() {
        check_fixture_cases(&dir, "full", Some(ConvPath::Tiled));
    }
}

#[test]
fn full_width_activation_memory_is_at_most_half_the_tensors() {
    use bayesdepth::graph::Plan;
    use bayesdepth::meta::{DropoutMode, DropoutSettings, Widths};
    let widths = Widths::PAPER;
    for variant in ["none", "CEnc", "CDec", "LEnc", "LDec"] {
        let dropout = DropoutSettings::variant(variant, 0.3, DropoutMode::Element).unwrap();
        let plan = Plan::new(&widths, 192, 256, &dropout, false).unwrap();
        let (slots, all) = (plan.slot_bytes(), plan.tensor_bytes());
        eprintln!(
            "{variant}: activations after reuse {slots} B of {all} B ({:.1}%), {} slots",
            100.0 * slots as f64 / all as f64,
            plan.slot_len.len()
        );
        assert!(
            2 * slots <= all,
            "{variant}: {slots} B after reuse is more than half of {all} B"
        );
    }
}

#[test]
fn memory_report_matches_the_allocator() {
    let Some(ctx) = gpu() else { return };
    let ctx = Arc::new(ctx);
    let model = Model::load(fixtures().join("tiny.safetensors")).unwrap();
    let image = input_image(&fixtures(), "tiny");
    let before = ctx.device().generate_allocator_report();
    let mut predictor = session(ctx.clone(), &[model], ModelConfig::default()).unwrap();
    predictor
        .predict(&image, RunOptions::new(2).with_seed(1))
        .unwrap();
    let report = predictor.memory();
    let layouts = predictor.model().conv_layouts();
    let winograd_of = |name: &str| {
        layouts
            .iter()
            .find(|(n, _)| n == name)
            .map_or(Winograd::Off, |(_, l)| l.winograd)
    };
    let expected_weights: u64 = {
        // Weights as the context's conv path packs them (packed_shape: per-lane and subgroup
        // loads pad the output channels to whole lane groups, the tiled path pads rows and
        // columns to its tiles; a weight texture holds one texel per group), the bias padded
        // like the columns; the head keeps its own.
        let m = Model::load(fixtures().join("tiny.safetensors")).unwrap();
        m.members()[0]
            .convs
            .iter()
            .map(|(name, t)| {
                if name == "dec.head0" {
                    if head::reads_textures(&ctx, predictor.model().plan().width) {
                        // A texel per tap.
                        let texels = (t.c_in * 9) as usize;
                        (texels.next_multiple_of(texture_width(texels) as usize) * 16) as u64
                    } else {
                        (t.weight.len()) as u64 * 4
                    }
                } else {
                    let geometry = ctx.conv_geometry();
                    // A Winograd conv packs its transformed filters as a 1x1 conv's over
                    // taps x c_in inputs (the tiled path a block of zero rows more).
                    let winograd = winograd_of(name);
                    let (c_in, k) = match Transforms::of(winograd) {
                        Some(tr) => {
                            let spare = if geometry.path == ConvPath::Tiled {
                                TILED_DEPTH
                            } else {
                                0
                            };
                            (tr.taps() * t.c_in + spare, 1)
                        }
                        None => (t.c_in, t.k),
                    };
                    let (rows, columns) = packed_shape(t.c_out, c_in, k, geometry);
                    let (rows, columns) = (u64::from(rows), u64::from(columns));
                    let weights = if geometry.path != ConvPath::Tiled
                        && geometry.reads == ConvReads::Texture
                    {
                        // A texel per group of lane channels, in whole rows of the texture.
                        let per = u64::from(lane_channels(t.c_out, geometry.lanes));
                        let texels = rows * columns / per;
                        let width = u64::from(texture_width(texels as usize));
                        texels.next_multiple_of(width) * 16
                    } else {
                        rows * columns * 4
                    };
                    weights + columns * 4
                }
            })
            .sum()
    };
    assert_eq!(report.weights, expected_weights);
    assert_eq!(report.accumulators, 3 * 64 * 96 * 4);
    // The slots, and where convs read their inputs through textures one texture for the
    // largest input a (the head's input included) and one for the largest skip b of those
    // convs, in rows of 1024 texels.
    let plan = predictor.model().plan();
    let geometry = ctx.conv_geometry();
    let (mut a, mut b) = (0usize, 0usize);
    // The Winograd convs' scratch: the largest transformed input and the largest sums, in
    // textures of 1024 texels a row where the device reads textures (the transformed input
    // in a buffer where the device keeps it there: Mesa 23 and later).
    let (mut v, mut sums, mut in_textures) = (0usize, 0usize, ScratchTextures::default());
    for (i, op) in plan.ops.iter().enumerate() {
        let winograd = match &op.kind {
            OpKind::Conv { spec, .. } => spec.winograd_on(&ctx, plan.samples_of(i)),
            _ => Winograd::Off,
        };
        match &op.kind {
            OpKind::Conv {
                spec, a: ta, b: tb, ..
            } if spec.input_textures(geometry)
                || (winograd != Winograd::Off && spec.winograd_scratch(geometry, 1).2.sums) =>
            {
                a = a.max(plan.tensors[*ta].len);
                b = b.max(tb.map_or(0, |t| plan.tensors[t].len));
            }
            // The head's input goes into texture a too.
            OpKind::Head { src, .. } if head::reads_textures(&ctx, plan.width) => {
                a = a.max(plan.tensors[*src].len);
            }
            _ => {}
        }
        if let OpKind::Conv { spec, .. } = &op.kind {
            if winograd != Winograd::Off {
                let (vi, si, tex) = spec.winograd_scratch(geometry, plan.samples_of(i));
                v = v.max(vi);
                sums = sums.max(si);
                in_textures = tex;
            }
        }
    }
    let texture = |floats: usize| (floats.div_ceil(4).max(1).div_ceil(1024) * 1024 * 16) as u64;
    let bytes = |floats: usize, in_texture: bool| match (floats, in_texture) {
        (0, _) => 0,
        (_, true) => texture(floats),
        (_, false) => floats as u64 * 4,
    };
    let scratch = bytes(v, in_textures.input) + bytes(sums, in_textures.sums);
    assert_eq!(report.winograd, scratch);
    if matches!(geometry.winograd, Winograd::F2 | Winograd::F4) {
        assert!(
            scratch > 0,
            "the tiny network has 3x3 stride-1 convs that run Winograd"
        );
    }
    let textures = if a > 0 { texture(a) + texture(b) } else { 0 };
    if geometry.reads == ConvReads::Texture && geometry.path != ConvPath::Tiled {
        assert!(
            textures > 0,
            "the tiny network has convs that read textures"
        );
    }
    assert_eq!(report.activations, plan.slot_bytes());
    assert_eq!(report.input_textures, textures);
    if let (Some(before), Some(after)) = (before, ctx.device().generate_allocator_report()) {
        let grown = after.total_allocated_bytes - before.total_allocated_bytes;
        // Every buffer we count was allocated; the allocator adds alignment and a few small
        // buffers of wgpu's own (at most 1 KiB per buffer, and well under 25% here).
        assert!(
            grown >= report.total(),
            "allocator grew by {grown} B, report says {} B",
            report.total()
        );
        assert!(
            grown <= report.total() + report.total() / 4,
            "allocator grew by {grown} B, report says {} B: something is not counted",
            report.total()
        );
        eprintln!(
            "memory report {report:?}, total {} B; allocator grew by {grown} B",
            report.total()
        );
    } else {
        eprintln!("this backend gives no allocator report");
    }
}

/// The worst |got - want| over `want`'s range.
fn range_error(got: &[f32], want: &[f32]) -> f32 {
    let (lo, hi) = want
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let worst = got
        .iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0f32, |m, e| {
            if e.is_nan() || m.is_nan() {
                f32::NAN
            } else {
                m.max(e)
            }
        });
    worst / (hi - lo)
}

/// `WeightPrecision::F16` on an f32 file (the full-width fixture's): every conv and head
/// weight rounded to f16 on load. Its error against the PyTorch outputs of the f32 weights,
/// per case and plane, is printed (`cargo nextest run -E 'test(/f16_rounded/)'
/// --no-capture`; docs/performance.md quotes it) and held under 1e-2 of the range; the
/// weights' memory about halves (f16 textures, or f16 pairs in storage buffers).
#[test]
fn f16_rounded_weights_of_an_f32_file_stay_near_its_fixtures() {
    let Some(dir) = full_fixture() else { return };
    let Some(ctx) = gpu() else { return };
    let ctx = Arc::new(ctx);
    let mut bytes = Vec::new();
    for precision in [WeightPrecision::F32, WeightPrecision::F16] {
        let runs = run_fixture_cases(&ctx, &dir, "full", precision);
        bytes.push(runs[0].weight_bytes);
        for run in runs {
            let ed = range_error(&run.pred.depth, &run.want_d);
            let eb = range_error(&run.got_b, &run.want_b);
            let name = run.name;
            println!("{precision:?} weights, {name}: depth {ed:.3e}, scale {eb:.3e} of the range");
            let bound = if precision == WeightPrecision::F16 {
                1e-2
            } else {
                FIXTURE_TOL
            };
            assert!(ed < bound && eb < bound, "{precision:?} {name}: {ed} {eb}");
        }
    }
    println!(
        "weights on the device: f32 {} B, f16 {} B",
        bytes[0], bytes[1]
    );
    // Textures of f16, or f16 pairs in storage buffers where the device unpacks them (but
    // for Winograd convs' transformed filters, which stay f32).
    if ctx.conv_geometry().winograd != bayesdepth::Winograd::Off {
        assert!(bytes[1] < bytes[0], "{bytes:?}");
    } else if ctx.conv_geometry().reads == ConvReads::Texture || ctx.profile().f16_pairs {
        assert!(10 * bytes[1] < 6 * bytes[0], "{bytes:?}");
    } else {
        assert_eq!(bytes[0], bytes[1]);
    }
}

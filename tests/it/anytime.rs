//! Anytime predictions: MC dropout that stops, in whole batches, on a wall-clock budget or
//! once the per-pixel standard deviation settles, giving the prediction of the passes that
//! ran. The budget's time comes from a fake clock (no test depends on the machine's speed).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use bayesdepth::{GpuModel, Model, ModelConfig, Prediction, RgbImage, RunOptions, Session};

use crate::common::{gpu, Rng};

/// Samples per dispatch of these tests.
const BATCH: u32 = 2;

fn session(members: usize) -> Option<Session> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let tiny = Model::load(dir.join("tiny.safetensors")).unwrap();
    let ctx = Arc::new(gpu()?);
    let config = ModelConfig::default().with_batch(Some(BATCH));
    let models = vec![tiny; members];
    Some(
        Arc::new(GpuModel::new(ctx, &models, config).unwrap())
            .session()
            .unwrap(),
    )
}

/// An image at the model's size (the finalize step's resize is the identity there).
fn image(session: &Session, seed: u64) -> RgbImage {
    let meta = session.model().meta();
    let (h, w) = (meta.height, meta.width);
    let mut rng = Rng(seed);
    let data = (0..w * h * 3)
        .map(|_| (rng.next_u64() & 0xff) as u8)
        .collect();
    RgbImage::new(w, h, data).unwrap()
}

/// `opts` with `passes` passes.
fn with_passes(opts: RunOptions, passes: u32) -> RunOptions {
    let mut opts = opts;
    opts.passes = passes;
    opts
}

/// Bit for bit: every plane of `got` is `want`'s.
fn same_bits(what: &str, got: &Prediction, want: &Prediction) {
    assert_eq!(got.samples, want.samples, "{what}");
    for (name, a, b) in [
        ("depth", &got.depth, &want.depth),
        ("epistemic", &got.epistemic, &want.epistemic),
        ("aleatoric", &got.aleatoric, &want.aleatoric),
        ("total", &got.total, &want.total),
    ] {
        assert_eq!(a.len(), b.len(), "{what}: {name}");
        assert!(
            a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{what}: {name} differs"
        );
    }
}

#[test]
fn a_budget_runs_the_batches_that_fit_and_equals_that_many_passes() {
    let Some(mut s) = session(1) else { return };
    let img = image(&s, 1);
    // A clock that reads one second later each time it is read: the start, then once after
    // each batch. With 3.5 s, a fourth batch would end at 4 s: three run.
    let reads = Arc::new(AtomicU64::new(0));
    let counter = reads.clone();
    s.set_clock(move || Duration::from_secs(counter.fetch_add(1, Ordering::SeqCst)));
    let opts = RunOptions::new(64).with_seed(7).with_first_pass(3);
    let got = s
        .predict(&img, opts.with_budget(Duration::from_millis(3500)))
        .unwrap();
    assert_eq!(got.samples, 3 * BATCH);
    assert_eq!(
        reads.load(Ordering::SeqCst),
        4,
        "the start and one read per batch"
    );
    let want = s.predict(&img, with_passes(opts, 3 * BATCH)).unwrap();
    same_bits("budget of 3 batches", &got, &want);
    // The async call awaits the same batches (the clock read as often) and gives the same bits.
    reads.store(0, Ordering::SeqCst);
    let budget = opts.with_budget(Duration::from_millis(3500));
    let awaited = pollster::block_on(s.predict_async(&img, budget)).unwrap();
    assert_eq!(
        reads.load(Ordering::SeqCst),
        4,
        "the async call's clock reads"
    );
    same_bits("budget of 3 batches, awaited", &awaited, &want);
    // A budget shorter than a batch still runs one; one longer than all the passes runs them
    // all (64, not a whole number of anything but batches of 2).
    let one = s.predict(&img, opts.with_budget(Duration::ZERO)).unwrap();
    same_bits(
        "a zero budget",
        &one,
        &s.predict(&img, with_passes(opts, BATCH)).unwrap(),
    );
    let all = s
        .predict(&img, opts.with_budget(Duration::from_secs(1 << 20)))
        .unwrap();
    same_bits(
        "a budget past every pass",
        &all,
        &s.predict(&img, opts).unwrap(),
    );
}

#[test]
fn convergence_stops_at_the_first_batch_whose_change_is_under_the_tolerance() {
    let Some(mut s) = session(1) else { return };
    let img = image(&s, 2);
    let opts = RunOptions::new(40).with_seed(11);
    // The deviation after k batches, from predictions of k batches' passes (the epistemic
    // plane is the population variance), and its mean relative change batch by batch,
    // computed here in f64.
    let deviation = |k: u32| -> Vec<f64> {
        let p = s.predict(&img, with_passes(opts, k * BATCH)).unwrap();
        p.epistemic
            .iter()
            .map(|&v| f64::from(v).max(0.0).sqrt())
            .collect()
    };
    let devs: Vec<Vec<f64>> = (1..=6).map(deviation).collect();
    let change = |k: usize| -> f64 {
        let (before, after) = (&devs[k - 2], &devs[k - 1]);
        let sum: f64 = before
            .iter()
            .zip(after)
            .map(|(&b, &a)| {
                if b > 0.0 {
                    (a - b).abs() / b
                } else if a == 0.0 {
                    0.0
                } else {
                    1.0
                }
            })
            .sum();
        sum / before.len() as f64
    };
    // changes[i] is the change over batch i + 2.
    let changes: Vec<f64> = (2..=6).map(change).collect();
    assert!(
        changes.iter().all(|c| c.is_finite() && *c > 0.0),
        "{changes:?}"
    );
    // A tolerance between the first change that is a new low and every change before it.
    let j = (1..changes.len())
        .find(|&j| changes[j] < changes[..j].iter().cloned().fold(f64::INFINITY, f64::min))
        .expect("the deviation settles over six batches");
    let lowest_before = changes[..j].iter().cloned().fold(f64::INFINITY, f64::min);
    let tol = ((changes[j] + lowest_before) / 2.0) as f32;
    let batches = j as u32 + 2;
    let got = s.predict(&img, opts.with_until_converged(tol)).unwrap();
    assert_eq!(
        got.samples,
        batches * BATCH,
        "tolerance {tol}, changes {changes:?}"
    );
    let want = s.predict(&img, with_passes(opts, batches * BATCH)).unwrap();
    same_bits("converged", &got, &want);
    let awaited =
        pollster::block_on(s.predict_async(&img, opts.with_until_converged(tol))).unwrap();
    same_bits("converged, awaited", &awaited, &want);
    // A tolerance of 0 never stops early; a huge one stops at the first comparison.
    let all = s.predict(&img, opts.with_until_converged(0.0)).unwrap();
    assert_eq!(all.samples, 40);
    let two = s.predict(&img, opts.with_until_converged(1e9)).unwrap();
    assert_eq!(two.samples, 2 * BATCH);
}

#[test]
fn anytime_predictions_are_refused_where_they_cannot_stop() {
    let Some(mut s) = session(1) else { return };
    let img = image(&s, 3);
    let anytime = RunOptions::new(8).with_budget(Duration::from_secs(1));
    let ctx = s.context().clone();
    let mut encoder = ctx
        .device()
        .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
    let err = s.encode(&mut encoder, &img, anytime).err().unwrap();
    assert!(err.to_string().contains("encode"), "{err}");
    for tol in [f32::NAN, -1.0, f32::INFINITY] {
        let err = s
            .predict(&img, RunOptions::new(8).with_until_converged(tol))
            .unwrap_err();
        assert!(err.to_string().contains("tolerance"), "{tol}: {err}");
    }
    // An ensemble's samples are its members: nothing to stop.
    let Some(mut ensemble) = session(2) else {
        return;
    };
    let err = ensemble
        .predict(&img, RunOptions::new(1).with_until_converged(0.1))
        .unwrap_err();
    assert!(err.to_string().contains("ensemble"), "{err}");
    // The session is still usable.
    assert_eq!(s.predict(&img, RunOptions::new(2)).unwrap().samples, 2);
}

//! Metrics accumulated in parts (one per worker, as the Python package's Ray module does) and
//! merged: the same numbers as one accumulator over the whole set, and bytes that carry a
//! part between processes without letting malformed ones through.

use std::path::{Path, PathBuf};

use bayesdepth_eval::io::npy;
use bayesdepth_eval::metrics::{DepthRange, SetAccumulator, SetMetrics};
use bayesdepth_testkit::Rng;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/metrics")
}

/// The numpy reference's images: (ground truth, mean, variance) each.
fn images() -> Vec<[Vec<f32>; 3]> {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).unwrap())
            .unwrap();
    (0..expected["images"].as_u64().unwrap())
        .map(|i| {
            ["gt", "mean", "var"].map(|k| {
                npy::read_f32(dir().join(format!("img{i}_{k}.npy")))
                    .unwrap()
                    .data
            })
        })
        .collect()
}

/// `a` and `b` agree: counts, coverage and the sparsification curves exactly (the kept
/// pixels are the same, and AUSE sorts them), sums over images and Spearman's correlation to
/// 1e-12 (f64 sums in another order).
fn assert_same(a: &SetMetrics, b: &SetMetrics) {
    assert_eq!(a.images, b.images);
    let (ua, ub) = (&a.uncertainty, &b.uncertainty);
    assert_eq!(ua.pixels, ub.pixels);
    assert_eq!(ua.coverage, ub.coverage);
    assert_eq!(ua.coverage_laplace, ub.coverage_laplace);
    assert_eq!(ua.sparsification, ub.sparsification);
    assert_eq!(ua.oracle, ub.oracle);
    assert_eq!((ua.auce, ua.ause_rmse), (ub.auce, ub.ause_rmse));
    for (what, x, y) in [
        ("abs_rel", a.depth.abs_rel, b.depth.abs_rel),
        ("sq_rel", a.depth.sq_rel, b.depth.sq_rel),
        ("rmse", a.depth.rmse, b.depth.rmse),
        ("rmse_log", a.depth.rmse_log, b.depth.rmse_log),
        ("a1", a.depth.a1, b.depth.a1),
        ("spearman", ua.spearman_error_sigma, ub.spearman_error_sigma),
    ] {
        assert!((x - y).abs() <= 1e-12, "{what}: {x} against {y}");
    }
}

#[test]
fn parts_merged_in_any_order_give_the_metrics_of_the_whole() {
    let range = DepthRange::default();
    let images = images();
    assert!(
        images.len() >= 3,
        "the reference needs at least three images"
    );
    let mut whole = SetAccumulator::new(range);
    for [gt, mean, var] in &images {
        whole.add(gt, mean, var).unwrap();
    }
    // One part per image, each through its bytes, merged last to first.
    let mut merged = SetAccumulator::new(range);
    for [gt, mean, var] in images.iter().rev() {
        let mut part = SetAccumulator::new(range);
        part.add(gt, mean, var).unwrap();
        let part = SetAccumulator::from_bytes(&part.to_bytes()).unwrap();
        merged.merge(&part).unwrap();
    }
    // An empty part changes nothing.
    merged.merge(&SetAccumulator::new(range)).unwrap();
    let (w, m) = (whole.finish().unwrap(), merged.finish().unwrap());
    assert!(m.uncertainty.ause_exact);
    assert_same(&w, &m);
    // And the whole is the numpy reference's (the independent check of what is merged).
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).unwrap())
            .unwrap();
    for (name, got) in [
        ("abs_rel", m.depth.abs_rel),
        ("rmse", m.depth.rmse),
        ("a1", m.depth.a1),
    ] {
        let want = expected["depth"][name].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-6, "{name}: {got}, numpy {want}");
    }
    for (name, got) in [
        ("auce", m.uncertainty.auce),
        ("ause_rmse", m.uncertainty.ause_rmse),
    ] {
        let want = expected[name].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-6, "{name}: {got}, numpy {want}");
    }
}

#[test]
fn bytes_round_trip_exactly() {
    let range = DepthRange {
        min_m: 0.5,
        max_m: 8.0,
    };
    let mut acc = SetAccumulator::with_capacity(range, 300);
    let mut rng = Rng(3);
    let gt = rng.vec(1000, 0.0, 9.0);
    let mean = rng.vec(1000, 0.4, 9.0);
    let var = rng.vec(1000, 0.0, 2.0);
    acc.add(&gt, &mean, &var).unwrap();
    let back = SetAccumulator::from_bytes(&acc.to_bytes()).unwrap();
    assert_eq!(back.to_bytes(), acc.to_bytes());
    assert_eq!(back.range(), range);
    let (a, b) = (acc.finish().unwrap(), back.finish().unwrap());
    assert!(!a.uncertainty.ause_exact, "past its capacity of 300");
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn malformed_bytes_are_an_error_that_says_what_is_wrong() {
    let mut acc = SetAccumulator::new(DepthRange::default());
    acc.add(&[1.0, 2.0, 3.0], &[1.1, 2.1, 2.9], &[0.01, 0.02, 0.03])
        .unwrap();
    let good = acc.to_bytes();
    let err = |bytes: &[u8]| SetAccumulator::from_bytes(bytes).unwrap_err().to_string();
    assert!(err(b"").contains("end early"), "{}", err(b""));
    assert!(err(&good[..good.len() - 3]).contains("bytes for 3 kept pixels"));
    let mut wrong = good.clone();
    wrong[0] ^= 1;
    assert!(err(&wrong).contains("marker"));
    let mut longer = good.clone();
    longer.extend_from_slice(&[0; 8]);
    assert!(err(&longer).contains("bytes for 3 kept pixels"));
    // The range's max set below its min (bytes 16..24 hold max_m).
    let mut range = good.clone();
    range[16..24].copy_from_slice(&0.0f64.to_le_bytes());
    assert!(err(&range).contains("depth range"), "{}", err(&range));
    // A pixel count past the pixels kept (bytes 32..40 hold the pixels seen).
    let mut seen = good;
    seen[32..40].copy_from_slice(&2u64.to_le_bytes());
    assert!(err(&seen).contains("coverage count"), "{}", err(&seen));
}

#[test]
fn parts_of_different_ranges_do_not_merge() {
    let mut a = SetAccumulator::new(DepthRange::default());
    let b = SetAccumulator::new(DepthRange {
        min_m: 0.1,
        max_m: 10.0,
    });
    let e = a.merge(&b).unwrap_err().to_string();
    assert!(e.contains("range"), "{e}");
}

#[test]
fn parts_past_the_capacity_merge_into_a_uniform_sample() {
    let range = DepthRange::default();
    let mut rng = Rng(5);
    let mut exact = SetAccumulator::new(range);
    let mut merged = SetAccumulator::with_capacity(range, 8_000);
    // Two parts of 20 000 pixels each, errors growing with sigma in the second only: a
    // sample that favoured either part would move AUSE.
    for part in 0..2 {
        let gt = rng.vec(20_000, 1.0, 9.0);
        let pred: Vec<f32> = gt.iter().map(|g| g + rng.uniform(-0.5, 0.5)).collect();
        let var: Vec<f32> = gt
            .iter()
            .zip(&pred)
            .map(|(g, p)| {
                if part == 0 {
                    rng.uniform(0.0, 0.3)
                } else {
                    (g - p).powi(2) + 0.01
                }
            })
            .collect();
        exact.add(&gt, &pred, &var).unwrap();
        let mut acc = SetAccumulator::with_capacity(range, 8_000);
        acc.add(&gt, &pred, &var).unwrap();
        merged.merge(&acc).unwrap();
    }
    let (e, m) = (exact.finish().unwrap(), merged.finish().unwrap());
    assert!(e.uncertainty.ause_exact && !m.uncertainty.ause_exact);
    assert_eq!(m.uncertainty.pixels, 40_000);
    assert_eq!(
        e.uncertainty.coverage, m.uncertainty.coverage,
        "AUCE counts are exact"
    );
    assert!(
        (e.uncertainty.ause_rmse - m.uncertainty.ause_rmse).abs() < 0.02,
        "AUSE {} of the whole against {} of the merged sample",
        e.uncertainty.ause_rmse,
        m.uncertainty.ause_rmse
    );
}

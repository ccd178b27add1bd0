//! The metrics against the independent numpy reference (weights_tools/metrics_ref.py) and on
//! cases whose answer is known by hand.

use std::path::{Path, PathBuf};

use bayesdepth_eval::io::npy;
use bayesdepth_eval::metrics::{
    depth_metrics, normal_quantile, spearman, DepthAccumulator, DepthRange, UncertaintyAccumulator,
};

use bayesdepth_testkit::Rng;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/metrics")
}

// numpy's f64 sums reorder by CPU at about 1e-15 of a metric; 1e-6 is what separates a
// different definition from the same one summed in another order.
const REF_TOL: f64 = 1e-6;

fn close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= REF_TOL,
        "{what}: got {got}, numpy {want}"
    );
}

#[test]
fn metrics_match_the_numpy_reference() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).unwrap())
            .unwrap();
    let range = DepthRange::default();
    let mut depth = DepthAccumulator::default();
    let mut unc = UncertaintyAccumulator::new(range);
    for i in 0..expected["images"].as_u64().unwrap() {
        let load = |k: &str| {
            npy::read_f32(dir().join(format!("img{i}_{k}.npy")))
                .unwrap()
                .data
        };
        let (gt, mean, var) = (load("gt"), load("mean"), load("var"));
        depth.add(&gt, &mean, range);
        unc.add(&gt, &mean, &var);
    }
    let d = depth.mean().unwrap();
    let e = &expected["depth"];
    for (name, got) in [
        ("abs_rel", d.abs_rel),
        ("sq_rel", d.sq_rel),
        ("rmse", d.rmse),
        ("rmse_log", d.rmse_log),
        ("a1", d.a1),
        ("a2", d.a2),
        ("a3", d.a3),
    ] {
        close(name, got, e[name].as_f64().unwrap());
    }
    let u = unc.finish().unwrap();
    assert!(u.ause_exact);
    close("auce", u.auce, expected["auce"].as_f64().unwrap());
    close(
        "auce_laplace",
        u.auce_laplace,
        expected["auce_laplace"].as_f64().unwrap(),
    );
    close(
        "ause_rmse",
        u.ause_rmse,
        expected["ause_rmse"].as_f64().unwrap(),
    );
    for (curve, got) in [
        ("coverage", &u.coverage),
        ("sparsification", &u.sparsification),
        ("oracle", &u.oracle),
    ] {
        let want: Vec<f64> = expected[curve]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(got.len(), want.len(), "{curve} length");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            close(&format!("{curve}[{k}]"), *g, *w);
        }
    }
}

#[test]
fn a_perfect_prediction() {
    let gt: Vec<f32> = (1..=100).map(|i| i as f32 * 0.05).collect();
    let m = depth_metrics(&gt, &gt, DepthRange::default()).unwrap();
    assert_eq!(
        (m.abs_rel, m.sq_rel, m.rmse, m.rmse_log),
        (0.0, 0.0, 0.0, 0.0)
    );
    assert_eq!((m.a1, m.a2, m.a3), (1.0, 1.0, 1.0));
}

#[test]
fn a_constant_offset() {
    // gt 2 m everywhere, prediction 2.5 m: |e| = 0.5, ratio 1.25 (not < 1.25).
    let gt = vec![2.0f32; 50];
    let pred = vec![2.5f32; 50];
    let m = depth_metrics(&gt, &pred, DepthRange::default()).unwrap();
    assert!((m.abs_rel - 0.25).abs() < 1e-12);
    assert!((m.sq_rel - 0.125).abs() < 1e-12);
    assert!((m.rmse - 0.5).abs() < 1e-12);
    assert!((m.rmse_log - 1.25f64.ln()).abs() < 1e-7);
    assert_eq!((m.a1, m.a2, m.a3), (0.0, 1.0, 1.0));
    // Invalid pixels are ignored; an image with none is not averaged in.
    assert!(depth_metrics(&[0.0, 20.0], &[1.0, 1.0], DepthRange::default()).is_none());
    let mut acc = DepthAccumulator::default();
    acc.add(&[0.0, 20.0], &[1.0, 1.0], DepthRange::default());
    acc.add(&gt, &pred, DepthRange::default());
    assert_eq!((acc.images, acc.images_without_valid_pixels), (1, 1));
}

#[test]
fn a_calibrated_gaussian_has_auce_near_zero() {
    let mut rng = Rng(5);
    let n = 1_000_000;
    let gt: Vec<f32> = (0..n).map(|_| rng.uniform(1.0, 9.0)).collect();
    let sigma: Vec<f64> = (0..n).map(|_| f64::from(rng.uniform(0.01, 0.3))).collect();
    let pred: Vec<f32> = gt
        .iter()
        .zip(&sigma)
        .map(|(g, s)| (f64::from(*g) + s * rng.normal()) as f32)
        .collect();
    let var: Vec<f32> = sigma.iter().map(|s| (s * s) as f32).collect();
    let mut acc = UncertaintyAccumulator::new(DepthRange::default());
    acc.add(&gt, &pred, &var);
    let u = acc.finish().unwrap();
    // Sampling error of each coverage is at most 0.5 / sqrt(n) = 5e-4.
    assert!(u.auce < 2e-3, "AUCE of a calibrated Gaussian: {}", u.auce);
    assert!(
        u.auce_laplace > 0.02,
        "the Laplace intervals of a Gaussian are miscalibrated: {}",
        u.auce_laplace
    );
}

#[test]
fn uncertainty_proportional_to_the_error_has_ause_zero() {
    let mut rng = Rng(9);
    let gt: Vec<f32> = (0..20_000).map(|_| rng.uniform(1.0, 9.0)).collect();
    let pred: Vec<f32> = gt.iter().map(|g| g + rng.uniform(-0.5, 0.5)).collect();
    let var: Vec<f32> = gt
        .iter()
        .zip(&pred)
        .map(|(g, p)| (3.0 * (g - p)).powi(2))
        .collect();
    let mut acc = UncertaintyAccumulator::new(DepthRange::default());
    acc.add(&gt, &pred, &var);
    let u = acc.finish().unwrap();
    assert!(u.ause_rmse.abs() < 1e-6, "AUSE {}", u.ause_rmse);
    // Random uncertainty is far from the oracle.
    let noise: Vec<f32> = (0..gt.len()).map(|_| rng.uniform(0.01, 1.0)).collect();
    let mut acc = UncertaintyAccumulator::new(DepthRange::default());
    acc.add(&gt, &pred, &noise);
    assert!(acc.finish().unwrap().ause_rmse > 0.1);
}

#[test]
fn a_reservoir_keeps_ause_close_past_its_capacity() {
    let mut rng = Rng(11);
    let gt: Vec<f32> = (0..50_000).map(|_| rng.uniform(1.0, 9.0)).collect();
    let pred: Vec<f32> = gt.iter().map(|g| g + rng.uniform(-0.5, 0.5)).collect();
    let var: Vec<f32> = gt
        .iter()
        .zip(&pred)
        .map(|(g, p)| (g - p).powi(2) + rng.uniform(0.0, 0.05))
        .collect();
    let mut exact = UncertaintyAccumulator::new(DepthRange::default());
    let mut sampled = UncertaintyAccumulator::with_capacity(DepthRange::default(), 10_000);
    exact.add(&gt, &pred, &var);
    sampled.add(&gt, &pred, &var);
    let (e, s) = (exact.finish().unwrap(), sampled.finish().unwrap());
    assert!(e.ause_exact && !s.ause_exact);
    assert_eq!(e.auce, s.auce, "AUCE is exact whatever the capacity");
    assert!(
        (e.ause_rmse - s.ause_rmse).abs() < 0.02,
        "{} vs {}",
        e.ause_rmse,
        s.ause_rmse
    );
}

#[test]
fn normal_quantiles() {
    assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-12);
    assert!((normal_quantile(0.5)).abs() < 1e-12);
    assert!((normal_quantile(0.995) - 2.575_829_303_548_901).abs() < 1e-12);
}

#[test]
fn spearman_by_hand() {
    assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 35.0, 100.0]) - 1.0).abs() < 1e-12);
    assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
    // ranks a = 1 2 3 4, b = 2 1 4 3: d^2 sums to 4, rho = 1 - 6*4/(4*15) = 0.6
    assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[5.0, 1.0, 9.0, 7.0]) - 0.6).abs() < 1e-12);
    // ties: b ranks 1.5 1.5 3 4
    let r = spearman(&[1.0, 2.0, 3.0, 4.0], &[1.0, 1.0, 2.0, 3.0]);
    assert!((r - 0.948_683_298_050_513_8).abs() < 1e-12, "{r}");
    assert_eq!(spearman(&[1.0, 2.0], &[3.0, 3.0]), 0.0);
}

//! ICP against known transforms and against Open3D (weights_tools/icp_ref.py).

use std::path::{Path, PathBuf};

use bayesdepth_eval::icp::{
    estimate_normals, icp, lowest_variance, pose_error, DAffine3, IcpParams, Method,
};
use bayesdepth_eval::io::npy;

use bayesdepth_testkit::Rng;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/icp")
}

fn cloud(path: &str) -> Vec<[f64; 3]> {
    // The fixture stores f64; read it through its raw bytes.
    let bytes = std::fs::read(dir().join(path)).unwrap();
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
    assert!(header.contains("'<f8'"), "{header}");
    bytes[10 + header_len..]
        .chunks_exact(24)
        .map(|c| [0, 1, 2].map(|k| f64::from_le_bytes(c[k * 8..k * 8 + 8].try_into().unwrap())))
        .collect()
}

/// Row-major 4x4 rows (as Open3D writes them) as a rigid transform.
fn from_rows(rows: [[f64; 4]; 4]) -> DAffine3 {
    DAffine3::from_mat4(glam::DMat4::from_cols_array_2d(&rows).transpose())
}

fn matrix(v: &serde_json::Value) -> DAffine3 {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in v.as_array().unwrap().iter().enumerate() {
        for (j, x) in row.as_array().unwrap().iter().enumerate() {
            m[i][j] = x.as_f64().unwrap();
        }
    }
    from_rows(m)
}

fn max_diff(a: &DAffine3, b: &DAffine3) -> f64 {
    let (a, b) = (a.to_cols_array(), b.to_cols_array());
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        // A NaN (on either side) is an infinite difference, not one that `f64::max` skips.
        .map(|d| if d.is_nan() { f64::INFINITY } else { d })
        .fold(0.0, f64::max)
}

fn transform(t: &DAffine3, p: &[f64; 3]) -> [f64; 3] {
    t.transform_point3(glam::DVec3::from_array(*p)).to_array()
}

/// Points on a floor, two walls and a slanted panel: a cloud that constrains all 6 DoF.
fn room(rng: &mut Rng, n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|k| {
            let (u, v) = (
                f64::from(rng.uniform(0.0, 1.0)),
                f64::from(rng.uniform(0.0, 1.0)),
            );
            match k % 4 {
                0 => [3.0 * u, 0.0, 3.0 * v],
                1 => [0.0, 2.5 * u, 3.0 * v],
                2 => [3.0 * u, 2.5 * v, 3.0],
                _ => [1.0 + u, 0.3 + 0.5 * v, 1.0 + 0.6 * u + 0.3 * v],
            }
        })
        .collect()
}

fn small_motion() -> DAffine3 {
    let (a, b, c) = (0.01f64, -0.02f64, 0.015f64);
    let (ca, sa, cb, sb, cc, sc) = (a.cos(), a.sin(), b.cos(), b.sin(), c.cos(), c.sin());
    from_rows([
        [
            cc * cb,
            cc * sb * sa - sc * ca,
            cc * sb * ca + sc * sa,
            0.03,
        ],
        [
            sc * cb,
            sc * sb * sa + cc * ca,
            sc * sb * ca - cc * sa,
            -0.02,
        ],
        [-sb, cb * sa, cb * ca, 0.025],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

#[test]
fn a_known_rigid_transform_is_recovered_exactly_without_noise() {
    let mut rng = Rng(31);
    let source = room(&mut rng, 4000);
    let motion = small_motion();
    let target: Vec<[f64; 3]> = source.iter().map(|p| transform(&motion, p)).collect();
    let normals = estimate_normals(&target, 30);
    for method in [Method::PointToPoint, Method::PointToPlane] {
        let params = IcpParams {
            method,
            max_correspondence_distance: 0.3,
            ..Default::default()
        };
        let r = icp(
            &source,
            &target,
            Some(&normals),
            DAffine3::IDENTITY,
            &params,
        )
        .unwrap();
        let err = max_diff(&r.transformation, &motion);
        assert!(
            r.converged,
            "{method:?} did not converge in {} iterations",
            r.iterations
        );
        assert!(
            err < 1e-9,
            "{method:?}: max |T - T_true| = {err:e} after {} iterations",
            r.iterations
        );
        let (et, er) = pose_error(&motion, &r.transformation);
        assert!(et < 1e-9 && er < 1e-6, "{method:?}: {et} m, {er} deg");
    }
}

#[test]
fn results_match_open3d_on_the_fixture() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).unwrap())
            .unwrap();
    let (source, target) = (cloud("source.npy"), cloud("target.npy"));
    let normals = estimate_normals(&target, 30);
    let max_dist = expected["max_correspondence_distance"].as_f64().unwrap();
    // Open3D works in f64 (its sums reorder by CPU at about 1e-15); 1e-9 is far above that
    // for point-to-point. Point-to-plane also runs on each side's own estimate of the target
    // normals, and is held to 2e-3.
    for (name, method, tol) in [
        ("point_to_point", Method::PointToPoint, 1e-9),
        ("point_to_plane", Method::PointToPlane, 2e-3),
    ] {
        let params = IcpParams {
            method,
            max_correspondence_distance: max_dist,
            ..Default::default()
        };
        let r = icp(
            &source,
            &target,
            Some(&normals),
            DAffine3::IDENTITY,
            &params,
        )
        .unwrap();
        let want = matrix(&expected[name]["transformation"]);
        let err = max_diff(&r.transformation, &want);
        eprintln!(
            "{name}: max |T - T_open3d| = {err:e}, fitness {} vs {}, rmse {} vs {}",
            r.fitness, expected[name]["fitness"], r.inlier_rmse, expected[name]["inlier_rmse"]
        );
        assert!(
            err < tol,
            "{name}: max |T - T_open3d| = {err:e} (tolerance {tol:e})"
        );
        assert!((r.fitness - expected[name]["fitness"].as_f64().unwrap()).abs() < tol.max(1e-9));
    }
}

#[test]
fn normals_are_unit_and_perpendicular_to_planes() {
    let pts: Vec<[f64; 3]> = (0..400)
        .map(|k| [f64::from(k % 20) * 0.05, 0.0, f64::from(k / 20) * 0.05])
        .collect();
    for n in estimate_normals(&pts, 30) {
        assert!((n[1].abs() - 1.0).abs() < 1e-12, "{n:?}");
    }
}

#[test]
fn lowest_variance_keeps_the_requested_fraction() {
    let pts: Vec<[f64; 3]> = (0..10).map(|k| [f64::from(k), 0.0, 1.0]).collect();
    let var: Vec<f64> = vec![5.0, 1.0, 9.0, 0.5, 3.0, 7.0, 2.0, 8.0, 4.0, 6.0];
    let kept = lowest_variance(&pts, &var, 0.3);
    assert_eq!(
        kept.iter().map(|p| p[0] as usize).collect::<Vec<_>>(),
        vec![1, 3, 6]
    );
    assert_eq!(lowest_variance(&pts, &var, 1.0).len(), 10);
}

#[test]
fn errors_instead_of_panics() {
    let pts = vec![[0.0, 0.0, 1.0]; 5];
    assert!(icp(&pts, &[], None, DAffine3::IDENTITY, &IcpParams::default()).is_err());
    assert!(
        icp(&pts, &pts, None, DAffine3::IDENTITY, &IcpParams::default()).is_err(),
        "point-to-plane without normals"
    );
    let (t, r) = pose_error(&DAffine3::IDENTITY, &DAffine3::IDENTITY);
    assert_eq!((t, r), (0.0, 0.0));
    let _ = npy::encode_f32(&[1], &[0.0]);
}

//! Pseudo-RGBD ICP (docs/specification.md section 8): point clouds from predicted depth, selection of the
//! least uncertain points, point-to-plane (or point-to-point) ICP with the defaults and
//! convergence test of Open3D's `registration_icp`, and pose errors. Pure CPU code, f64.
//!
//! The loop follows Open3D: correspondences are each source point's nearest target point
//! within `max_correspondence_distance`; each iteration solves for an update from the current
//! correspondences, applies it to the (already moved) source points and to the transformation
//! (`T = update * T`), and stops once both fitness and inlier RMSE change by less than their
//! relative thresholds (1e-6), or after `max_iteration` (30) iterations. Point-to-point solves
//! the rigid alignment in closed form (Horn's quaternion method, the optimum Umeyama's SVD
//! gives); point-to-plane takes one Gauss-Newton step on sum ((R s + t - q) . n_q)^2 with the
//! rotation linearized as Rz(c) Ry(b) Rx(a). Target normals come from the 30 nearest
//! neighbours (smallest-eigenvalue eigenvector of their covariance), as Open3D's
//! `estimate_normals()` default.

mod linalg;

pub use glam::DAffine3;

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// Which error ICP minimizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Method {
    PointToPoint,
    PointToPlane,
}

/// ICP settings; defaults as Open3D's `ICPConvergenceCriteria` (30 iterations, 1e-6 relative
/// fitness and RMSE) with a correspondence distance of 0.2 m.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct IcpParams {
    pub method: Method,
    pub max_correspondence_distance: f64,
    pub max_iteration: usize,
    pub relative_fitness: f64,
    pub relative_rmse: f64,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            method: Method::PointToPlane,
            max_correspondence_distance: 0.2,
            max_iteration: 30,
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
        }
    }
}

/// The outcome of one registration.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct IcpResult {
    /// Maps source points onto the target (serialized as the row-major 4x4 matrix).
    #[serde(serialize_with = "row_major")]
    pub transformation: DAffine3,
    /// Share of source points with a correspondence.
    pub fitness: f64,
    /// RMSE of the correspondence distances.
    pub inlier_rmse: f64,
    pub iterations: usize,
    /// Whether the convergence test was met before `max_iteration`.
    pub converged: bool,
}

/// Estimates a unit normal per point from its `knn` nearest neighbours (itself included).
pub fn estimate_normals(points: &[[f64; 3]], knn: usize) -> Vec<[f64; 3]> {
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(points);
    let k = std::num::NonZeroUsize::new(knn.min(points.len()).max(1))
        .unwrap_or(std::num::NonZeroUsize::MIN);
    points
        .iter()
        .map(|p| {
            let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
            let mut mean = [0.0; 3];
            for n in &nn {
                let q = points[n.item as usize];
                (0..3).for_each(|a| mean[a] += q[a]);
            }
            let c = nn.len() as f64;
            mean.iter_mut().for_each(|m| *m /= c);
            let mut cov = [[0.0; 3]; 3];
            for n in &nn {
                let q = points[n.item as usize];
                let d = [q[0] - mean[0], q[1] - mean[1], q[2] - mean[2]];
                for i in 0..3 {
                    for j in 0..3 {
                        cov[i][j] += d[i] * d[j] / c;
                    }
                }
            }
            linalg::smallest_eigenvector3(cov)
        })
        .collect()
}

struct Correspondences {
    pairs: Vec<(usize, usize)>,
    fitness: f64,
    inlier_rmse: f64,
}

fn correspond(
    tree: &ImmutableKdTree<f64, 3>,
    source: &[[f64; 3]],
    max_dist: f64,
) -> Correspondences {
    let mut pairs = Vec::with_capacity(source.len());
    let mut err2 = 0.0;
    for (i, p) in source.iter().enumerate() {
        let nn = tree.nearest_one::<SquaredEuclidean>(p);
        if nn.distance <= max_dist * max_dist {
            pairs.push((i, nn.item as usize));
            err2 += nn.distance;
        }
    }
    let n = pairs.len();
    Correspondences {
        fitness: if source.is_empty() {
            0.0
        } else {
            n as f64 / source.len() as f64
        },
        inlier_rmse: if n == 0 {
            0.0
        } else {
            (err2 / n as f64).sqrt()
        },
        pairs,
    }
}

/// A rigid transform as its row-major 4x4 matrix, the form Open3D prints.
fn row_major<S: serde::Serializer>(t: &DAffine3, s: S) -> Result<S::Ok, S::Error> {
    let rows = glam::DMat4::from(*t).transpose().to_cols_array_2d();
    serde::Serialize::serialize(&rows, s)
}

/// Registers `source` onto `target` starting from `init`. Point-to-plane needs
/// `target_normals`.
pub fn icp(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    target_normals: Option<&[[f64; 3]]>,
    init: DAffine3,
    params: &IcpParams,
) -> crate::Result<IcpResult> {
    if params.method == Method::PointToPlane
        && target_normals.is_none_or(|n| n.len() != target.len())
    {
        return Err(crate::Error::invalid(
            "icp",
            "point-to-plane needs one normal per target point",
        ));
    }
    if target.is_empty() {
        return Err(crate::Error::invalid("icp", "the target cloud is empty"));
    }
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(target);
    let mut moved: Vec<[f64; 3]> = source.iter().map(|p| linalg::apply(&init, p)).collect();
    let mut transformation = init;
    let mut result = correspond(&tree, &moved, params.max_correspondence_distance);
    let mut iterations = 0;
    let mut converged = false;
    for _ in 0..params.max_iteration {
        let update = match params.method {
            Method::PointToPoint => linalg::rigid_point_to_point(&moved, target, &result.pairs),
            Method::PointToPlane => linalg::point_to_plane_step(
                &moved,
                target,
                target_normals.unwrap_or(&[]),
                &result.pairs,
            ),
        };
        transformation = update * transformation;
        for p in moved.iter_mut() {
            *p = linalg::apply(&update, p);
        }
        let backup = result;
        result = correspond(&tree, &moved, params.max_correspondence_distance);
        iterations += 1;
        if (backup.fitness - result.fitness).abs() < params.relative_fitness
            && (backup.inlier_rmse - result.inlier_rmse).abs() < params.relative_rmse
        {
            converged = true;
            break;
        }
    }
    Ok(IcpResult {
        transformation,
        fitness: result.fitness,
        inlier_rmse: result.inlier_rmse,
        iterations,
        converged,
    })
}

/// Translation error (m) and rotation error (degrees) of `estimate` against `truth`:
/// E = truth^-1 estimate, e_t = |t_E|, e_r = angle of R_E.
pub fn pose_error(truth: &DAffine3, estimate: &DAffine3) -> (f64, f64) {
    let e = truth.inverse() * *estimate;
    let (c0, c1, c2) = (e.matrix3.x_axis, e.matrix3.y_axis, e.matrix3.z_axis);
    // atan2 of sin and cos of the angle: accurate near 0 and 180 degrees, where acos is not.
    // The columns c_j hold R_E[i][j] = c_j[i].
    let cos = (c0.x + c1.y + c2.z - 1.0) / 2.0;
    let axis = DVec3::new(c1.z - c2.y, c2.x - c0.z, c0.y - c1.x);
    let sin = 0.5 * axis.length();
    (e.translation.length(), sin.atan2(cos).to_degrees())
}

/// Keeps the fraction `q` (0 < q <= 1) of points with the lowest variance: the
/// round(q * n) least uncertain, ties broken by index.
pub fn lowest_variance(points: &[[f64; 3]], variance: &[f64], q: f64) -> Vec<[f64; 3]> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| variance[a].total_cmp(&variance[b]).then(a.cmp(&b)));
    let keep = ((q * points.len() as f64).round() as usize).min(points.len());
    let mut kept: Vec<usize> = order[..keep].to_vec();
    kept.sort_unstable();
    kept.into_iter().map(|i| points[i]).collect()
}

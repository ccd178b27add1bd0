//! The linear algebra of ICP, in f64: rigid transforms are glam's `DAffine3` (rotation and
//! translation), rotations come from glam's quaternions and Euler angles; the symmetric
//! eigen-decompositions (Horn's method, normals) and the 6x6 solve are nalgebra's, which glam
//! has no counterpart for. Points are `[f64; 3]`, as the kd-tree stores them.

use glam::{DAffine3, DMat3, DQuat, DVec3, EulerRot};
use nalgebra::{Matrix3, Matrix4, Matrix6, SymmetricEigen, Vector6};

/// `t` applied to the point `p`.
pub fn apply(t: &DAffine3, p: &[f64; 3]) -> [f64; 3] {
    t.transform_point3(DVec3::from_array(*p)).to_array()
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix (row-major).
pub fn smallest_eigenvector3(m: [[f64; 3]; 3]) -> [f64; 3] {
    let eig = SymmetricEigen::new(Matrix3::from_fn(|i, j| m[i][j]));
    let k = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(k);
    let len = n.norm();
    if len > 0.0 {
        [n[0] / len, n[1] / len, n[2] / len]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// The rigid transform minimizing sum |R s + t - q|^2 over the pairs (Horn 1987: the rotation
/// is the unit quaternion of the largest eigenvalue of a symmetric 4x4 matrix).
pub fn rigid_point_to_point(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> DAffine3 {
    if pairs.is_empty() {
        return DAffine3::IDENTITY;
    }
    let n = pairs.len() as f64;
    let (mut ms, mut mt) = (DVec3::ZERO, DVec3::ZERO);
    for &(i, j) in pairs {
        ms += DVec3::from_array(source[i]) / n;
        mt += DVec3::from_array(target[j]) / n;
    }
    // S_ab = sum (s_a - ms_a)(q_b - mt_b)
    let mut s = [[0.0; 3]; 3];
    for &(i, j) in pairs {
        let (ds, dt) = (
            DVec3::from_array(source[i]) - ms,
            DVec3::from_array(target[j]) - mt,
        );
        for (a, row) in s.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v += ds[a] * dt[b];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let nmat = Matrix4::new(
        sxx + syy + szz,
        syz - szy,
        szx - sxz,
        sxy - syx,
        syz - szy,
        sxx - syy - szz,
        sxy + syx,
        szx + sxz,
        szx - sxz,
        sxy + syx,
        -sxx + syy - szz,
        syz + szy,
        sxy - syx,
        szx + sxz,
        syz + szy,
        -sxx - syy + szz,
    );
    let eig = SymmetricEigen::new(nmat);
    let q = eig.eigenvectors.column(eig.eigenvalues.imax());
    // The eigenvector is (w, x, y, z).
    let rotation = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
    DAffine3::from_mat3_translation(rotation, mt - rotation * ms)
}

/// One Gauss-Newton step of point-to-plane ICP (Open3D's TransformationEstimationPointToPlane).
pub fn point_to_plane_step(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    normals: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> DAffine3 {
    let mut jtj = Matrix6::<f64>::zeros();
    let mut jtr = Vector6::<f64>::zeros();
    for &(i, j) in pairs {
        let (s, q, n) = (
            DVec3::from_array(source[i]),
            DVec3::from_array(target[j]),
            DVec3::from_array(normals[j]),
        );
        let r = (s - q).dot(n);
        let c = s.cross(n);
        let jrow = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
        jtr += jrow * r;
        jtj += jrow * jrow.transpose();
    }
    let Some(x) = jtj.lu().solve(&-jtr) else {
        return DAffine3::IDENTITY;
    };
    // R = Rz(x2) Ry(x1) Rx(x0)
    let rotation = DMat3::from_euler(EulerRot::ZYX, x[2], x[1], x[0]);
    DAffine3::from_mat3_translation(rotation, DVec3::new(x[3], x[4], x[5]))
}

//! The small dense linear algebra ICP needs, in f64: 4x4 rigid transforms, a 4x4 symmetric
//! Jacobi eigensolver (Horn's method), a 3x3 smallest eigenvector and a 6x6 solve.

// Index loops mirror the matrix formulas they implement.
#![allow(clippy::needless_range_loop)]

/// Row-major 4x4 matrix.
pub type Mat4 = [[f64; 4]; 4];

pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

pub fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

pub fn apply(t: &Mat4, p: &[f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        *o = t[i][0] * p[0] + t[i][1] * p[1] + t[i][2] * p[2] + t[i][3];
    }
    out
}

/// Inverse of a rigid transform.
pub fn rigid_inverse(t: &Mat4) -> Mat4 {
    let mut out = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = t[j][i];
        }
        out[i][3] = -(0..3).map(|k| t[k][i] * t[k][3]).sum::<f64>();
    }
    out
}

/// From a rotation (row-major 3x3) and a translation.
pub fn from_rt(r: [[f64; 3]; 3], t: [f64; 3]) -> Mat4 {
    let mut out = IDENTITY;
    for i in 0..3 {
        out[i][..3].copy_from_slice(&r[i]);
        out[i][3] = t[i];
    }
    out
}

/// Eigen-decomposition of a symmetric n x n matrix by cyclic Jacobi rotations: (eigenvalues,
/// eigenvectors as columns).
fn jacobi<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..100 {
        let off: f64 = (0..N)
            .flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..N).map(|i| a[i][i] * a[i][i]).sum::<f64>().max(1e-300);
        if off <= 1e-30 * scale {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut values = [0.0; N];
    for (i, val) in values.iter_mut().enumerate() {
        *val = a[i][i];
    }
    (values, v)
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix.
pub fn smallest_eigenvector3(m: [[f64; 3]; 3]) -> [f64; 3] {
    let (vals, vecs) = jacobi(m);
    let k = (0..3)
        .min_by(|&a, &b| vals[a].total_cmp(&vals[b]))
        .unwrap_or(0);
    let n = [vecs[0][k], vecs[1][k], vecs[2][k]];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        [n[0] / len, n[1] / len, n[2] / len]
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// The rigid transform minimizing sum |R s + t - q|^2 over the pairs (Horn 1987).
pub fn rigid_point_to_point(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> Mat4 {
    if pairs.is_empty() {
        return IDENTITY;
    }
    let n = pairs.len() as f64;
    let (mut ms, mut mt) = ([0.0; 3], [0.0; 3]);
    for &(i, j) in pairs {
        for a in 0..3 {
            ms[a] += source[i][a] / n;
            mt[a] += target[j][a] / n;
        }
    }
    let mut s = [[0.0; 3]; 3]; // S_ab = sum (s_a - ms_a)(q_b - mt_b)
    for &(i, j) in pairs {
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += (source[i][a] - ms[a]) * (target[j][b] - mt[b]);
            }
        }
    }
    let (sxx, sxy, sxz, syx, syy, syz, szx, szy, szz) = (
        s[0][0], s[0][1], s[0][2], s[1][0], s[1][1], s[1][2], s[2][0], s[2][1], s[2][2],
    );
    let nmat = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (vals, vecs) = jacobi(nmat);
    let k = (0..4)
        .max_by(|&a, &b| vals[a].total_cmp(&vals[b]))
        .unwrap_or(0);
    let (w, x, y, z) = (vecs[0][k], vecs[1][k], vecs[2][k], vecs[3][k]);
    let r = [
        [
            w * w + x * x - y * y - z * z,
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            w * w - x * x + y * y - z * z,
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            w * w - x * x - y * y + z * z,
        ],
    ];
    let t = [0, 1, 2].map(|a| mt[a] - (r[a][0] * ms[0] + r[a][1] * ms[1] + r[a][2] * ms[2]));
    from_rt(r, t)
}

/// One Gauss-Newton step of point-to-plane ICP (Open3D's TransformationEstimationPointToPlane).
pub fn point_to_plane_step(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    normals: &[[f64; 3]],
    pairs: &[(usize, usize)],
) -> Mat4 {
    let mut jtj = [[0.0; 6]; 6];
    let mut jtr = [0.0; 6];
    for &(i, j) in pairs {
        let (s, q, n) = (source[i], target[j], normals[j]);
        let r = (s[0] - q[0]) * n[0] + (s[1] - q[1]) * n[1] + (s[2] - q[2]) * n[2];
        let c = [
            s[1] * n[2] - s[2] * n[1],
            s[2] * n[0] - s[0] * n[2],
            s[0] * n[1] - s[1] * n[0],
        ];
        let jrow = [c[0], c[1], c[2], n[0], n[1], n[2]];
        for a in 0..6 {
            jtr[a] += jrow[a] * r;
            for b in 0..6 {
                jtj[a][b] += jrow[a] * jrow[b];
            }
        }
    }
    let Some(x) = solve6(jtj, jtr.map(|v| -v)) else {
        return IDENTITY;
    };
    let (ca, sa, cb, sb, cc, sc) = (
        x[0].cos(),
        x[0].sin(),
        x[1].cos(),
        x[1].sin(),
        x[2].cos(),
        x[2].sin(),
    );
    // R = Rz(x2) Ry(x1) Rx(x0)
    let r = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ];
    from_rt(r, [x[3], x[4], x[5]])
}

/// Solves a 6x6 system by Gaussian elimination with partial pivoting; None if singular.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for k in col..6 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

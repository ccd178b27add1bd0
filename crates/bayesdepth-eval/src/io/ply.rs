//! Point clouds: back-projection of a depth map through pinhole intrinsics, and binary PLY
//! output with the total variance per point.

use std::io::Write;

use serde::Deserialize;

use crate::{Error, Result};

/// Pinhole intrinsics for an image of `width` x `height` (docs/specification.md section 9's intrinsics.json).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    /// Whether stored depth is the z coordinate (`z`, default) or the length of the ray (`ray`).
    #[serde(default = "z_depth")]
    pub depth: DepthKind,
}

/// What a depth value measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    Z,
    Ray,
}

fn z_depth() -> DepthKind {
    DepthKind::Z
}

/// The default horizontal field of view when no intrinsics are given, degrees.
pub const DEFAULT_FOV_X_DEG: f64 = 60.0;

impl Intrinsics {
    /// Reads an intrinsics.json file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let k: Intrinsics = serde_json::from_str(&text).map_err(|e| {
            Error::invalid(format!("intrinsics `{}`", path.display()), e.to_string())
        })?;
        if !(k.fx > 0.0 && k.fy > 0.0 && k.width > 0 && k.height > 0) {
            return Err(Error::invalid(
                format!("intrinsics `{}`", path.display()),
                "expected fx, fy, width, height > 0",
            ));
        }
        Ok(k)
    }

    /// A centred pinhole with horizontal field of view `fov_x_deg` and square pixels.
    pub fn from_fov(width: u32, height: u32, fov_x_deg: f64) -> Self {
        let fx = (f64::from(width) / 2.0) / (fov_x_deg.to_radians() / 2.0).tan();
        Self {
            fx,
            fy: fx,
            cx: f64::from(width) / 2.0 - 0.5,
            cy: f64::from(height) / 2.0 - 0.5,
            width,
            height,
            depth: DepthKind::Z,
        }
    }

    /// The same camera for an image resized to `width` x `height` (pixel centres scale).
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
            depth: self.depth,
        }
    }

    /// The camera-frame point of pixel (u, v) with depth value `d` (z or ray length).
    pub fn back_project(&self, u: u32, v: u32, d: f64) -> [f64; 3] {
        let x = (f64::from(u) - self.cx) / self.fx;
        let y = (f64::from(v) - self.cy) / self.fy;
        let z = match self.depth {
            DepthKind::Z => d,
            DepthKind::Ray => d / (x * x + y * y + 1.0).sqrt(),
        };
        [x * z, y * z, z]
    }
}

/// One point of a cloud: camera-frame position, the input pixel's colour, total variance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlyPoint {
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub variance: f32,
}

/// Writes a binary little-endian PLY of `count` points to `out`, one point at a time as
/// `points` yields them (a cloud is never held in memory): float x, y, z, uchar red, green,
/// blue (the names Open3D and MeshLab read as colour) and float total_variance per vertex.
/// `points` must yield exactly `count` points; otherwise the file is wrong and this says so.
pub fn write_ply(
    out: &mut dyn Write,
    count: usize,
    points: impl IntoIterator<Item = PlyPoint>,
) -> std::io::Result<()> {
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment bayesdepth: camera frame (x right, y down, z forward), metres\n\
         element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float total_variance\nend_header\n"
    )?;
    let mut written = 0usize;
    let mut vertex = [0u8; 19];
    for p in points {
        for (k, c) in p.xyz.iter().enumerate() {
            vertex[4 * k..4 * k + 4].copy_from_slice(&(*c as f32).to_le_bytes());
        }
        vertex[12..15].copy_from_slice(&p.rgb);
        vertex[15..19].copy_from_slice(&p.variance.to_le_bytes());
        out.write_all(&vertex)?;
        written += 1;
    }
    if written != count {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("the PLY header announces {count} points, {written} were given"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_projection_inverts_projection() {
        let k = Intrinsics::from_fov(160, 120, 60.0);
        let p = k.back_project(10, 100, 2.0);
        let u = k.fx * p[0] / p[2] + k.cx;
        let v = k.fy * p[1] / p[2] + k.cy;
        assert!((u - 10.0).abs() < 1e-9 && (v - 100.0).abs() < 1e-9 && (p[2] - 2.0).abs() < 1e-12);
        let ray = Intrinsics {
            depth: DepthKind::Ray,
            ..k
        };
        let q = ray.back_project(10, 100, 2.0);
        assert!(((q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() - 2.0).abs() < 1e-12);
        let half = k.scaled_to(80, 60);
        assert!((half.fx - k.fx / 2.0).abs() < 1e-12 && (half.cx - 39.5).abs() < 1e-12);
    }

    #[test]
    fn ply_has_its_header_and_19_bytes_a_point() {
        let p = PlyPoint {
            xyz: [1.0, -2.0, 3.5],
            rgb: [7, 8, 9],
            variance: 0.25,
        };
        let mut out = Vec::new();
        write_ply(&mut out, 2, [p, p]).unwrap();
        let end = b"end_header\n";
        let body = out.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&out[..body]).unwrap();
        assert!(header.contains("element vertex 2\n"), "{header}");
        assert_eq!(out.len() - body, 2 * 19);
        let v = &out[body..body + 19];
        assert_eq!(f32::from_le_bytes(v[4..8].try_into().unwrap()), -2.0);
        assert_eq!(&v[12..15], &[7, 8, 9]);
        assert_eq!(f32::from_le_bytes(v[15..19].try_into().unwrap()), 0.25);
        let short = write_ply(&mut Vec::new(), 3, [p]).unwrap_err();
        assert!(
            short
                .to_string()
                .contains("announces 3 points, 1 were given"),
            "{short}"
        );
    }
}

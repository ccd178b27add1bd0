//! A dataset folder (docs/specification.md section 9): intrinsics.json, rgb/*.png, depth/*.png (16-bit
//! millimetres, 0 = no measurement), optional poses.txt and pairs.txt.

use std::path::{Path, PathBuf};

use crate::io::ply::Intrinsics;
use crate::{Error, Result};
use bayesdepth::RgbImage;

/// A camera-to-world pose (rotation and translation, f64).
pub type Pose = glam::DAffine3;

/// The pose of a translation and a quaternion (qx, qy, qz, qw), normalized.
pub fn pose_from_quaternion(t: [f64; 3], q: [f64; 4]) -> Pose {
    let rotation = glam::DQuat::from_array(q).normalize();
    Pose::from_rotation_translation(rotation, glam::DVec3::from_array(t))
}

/// An opened dataset folder.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub intrinsics: Intrinsics,
    /// File names (in rgb/ and depth/), sorted.
    pub frames: Vec<String>,
    /// Poses by frame index, where poses.txt exists.
    pub poses: Option<Vec<Pose>>,
    /// ICP pairs (i, j) of frame indices, where pairs.txt exists.
    pub pairs: Vec<(usize, usize)>,
}

fn invalid(path: &Path, reason: impl Into<String>) -> Error {
    Error::Invalid {
        what: format!("dataset file `{}`", path.display()),
        reason: reason.into(),
    }
}

impl Dataset {
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let intrinsics = Intrinsics::load(&root.join("intrinsics.json"))?;
        let rgb_dir = root.join("rgb");
        let read_dir = std::fs::read_dir(&rgb_dir).map_err(|source| Error::Io {
            path: rgb_dir.clone(),
            source,
        })?;
        let mut frames: Vec<String> = read_dir
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().to_str().map(str::to_string))
            .filter(|n| n.ends_with(".png") || n.ends_with(".jpg"))
            .collect();
        frames.sort();
        if frames.is_empty() {
            return Err(invalid(&rgb_dir, "no images"));
        }
        let poses_path = root.join("poses.txt");
        let poses = if poses_path.exists() {
            Some(read_poses(&poses_path, frames.len())?)
        } else {
            None
        };
        let pairs_path = root.join("pairs.txt");
        let pairs = if pairs_path.exists() {
            read_pairs(&pairs_path, frames.len())?
        } else {
            vec![]
        };
        Ok(Self {
            root,
            intrinsics,
            frames,
            poses,
            pairs,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn rgb(&self, i: usize) -> Result<RgbImage> {
        crate::io::read_rgb(self.root.join("rgb").join(&self.frames[i]))
    }

    /// Ground-truth depth of frame i in metres (0 = no measurement), row-major, with its size.
    pub fn depth(&self, i: usize) -> Result<(u32, u32, Vec<f32>)> {
        let name = self.frames[i].replace(".jpg", ".png");
        let path = self.root.join("depth").join(name);
        let img = image::open(&path).map_err(|e| Error::Image {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let img = img.into_luma16();
        let (w, h) = img.dimensions();
        Ok((
            w,
            h,
            img.into_raw()
                .into_iter()
                .map(|mm| f32::from(mm) / 1000.0)
                .collect(),
        ))
    }
}

fn read_lines(path: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_string)
        .collect())
}

fn read_poses(path: &Path, n: usize) -> Result<Vec<Pose>> {
    let mut poses = vec![None; n];
    for (k, line) in read_lines(path)?.iter().enumerate() {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|s| s.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| invalid(path, format!("line {}: expected numbers", k + 1)))?;
        if v.len() != 8 {
            return Err(invalid(
                path,
                format!(
                    "line {}: expected `index tx ty tz qx qy qz qw`, got {} values",
                    k + 1,
                    v.len()
                ),
            ));
        }
        let i = v[0] as usize;
        if i >= n || v[0].fract() != 0.0 {
            return Err(invalid(
                path,
                format!(
                    "line {}: frame index {} is not one of the {n} frames",
                    k + 1,
                    v[0]
                ),
            ));
        }
        poses[i] = Some(pose_from_quaternion(
            [v[1], v[2], v[3]],
            [v[4], v[5], v[6], v[7]],
        ));
    }
    poses
        .into_iter()
        .enumerate()
        .map(|(i, p)| p.ok_or_else(|| invalid(path, format!("no pose for frame {i}"))))
        .collect()
}

fn read_pairs(path: &Path, n: usize) -> Result<Vec<(usize, usize)>> {
    read_lines(path)?
        .iter()
        .enumerate()
        .map(|(k, line)| {
            let v: Vec<usize> = line
                .split_whitespace()
                .filter_map(|s| s.parse().ok())
                .collect();
            match v[..] {
                [i, j] if i < n && j < n => Ok((i, j)),
                _ => Err(invalid(
                    path,
                    format!(
                        "line {}: expected two frame indices below {n}, got `{line}`",
                        k + 1
                    ),
                )),
            }
        })
        .collect()
}

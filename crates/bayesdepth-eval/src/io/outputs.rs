//! The files of one prediction, as `bayesdepth predict` writes them (docs/specification.md
//! section 10), written all or nothing. The CLI and the Python package (its Ray module
//! included) write through here, so that their files are the same bytes.

use std::path::{Path, PathBuf};

use crate::io::ply::{write_ply, Intrinsics, PlyPoint};
use crate::io::{npy, png};
use crate::{Error, Result};

/// Files that appear together or not at all. [`AllOrNothing::add`] writes each to a temporary
/// name in its folder at once, so that its bytes need not stay in memory (a 48 MP prediction's
/// outputs are over 1 GB); [`AllOrNothing::commit`] renames them all. Dropped before the
/// commit, it removes the temporaries.
#[derive(Default)]
pub struct AllOrNothing {
    /// (temporary, final) paths.
    files: Vec<(PathBuf, PathBuf)>,
}

fn write_error(path: &Path, source: std::io::Error) -> Error {
    Error::Write {
        path: path.to_path_buf(),
        source,
    }
}

impl AllOrNothing {
    pub fn add(&mut self, path: PathBuf, bytes: &[u8]) -> Result<()> {
        self.add_with(path, |w| w.write_all(bytes))
    }

    /// [`AllOrNothing::add`] of a file that `write` streams into a buffered writer, so that
    /// its bytes are never all in memory (a point cloud).
    pub fn add_with(
        &mut self,
        path: PathBuf,
        write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
    ) -> Result<()> {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
        let tmp = path.with_file_name(format!(".{name}.partial"));
        let written = std::fs::File::create(&tmp).and_then(|file| {
            let mut out = std::io::BufWriter::new(file);
            write(&mut out)?;
            std::io::Write::flush(&mut out)
        });
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(write_error(&path, e));
        }
        self.files.push((tmp, path));
        Ok(())
    }

    /// Renames every file to its final name; returns the final paths.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let files = std::mem::take(&mut self.files);
        let mut done = Vec::with_capacity(files.len());
        for (i, (tmp, path)) in files.iter().enumerate() {
            if let Err(e) = std::fs::rename(tmp, path) {
                for (t, _) in &files[i..] {
                    let _ = std::fs::remove_file(t);
                }
                return Err(write_error(path, e));
            }
            done.push(path.clone());
        }
        Ok(done)
    }
}

impl Drop for AllOrNothing {
    fn drop(&mut self) {
        for (tmp, _) in &self.files {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Writes several files so that either all of them appear or none.
pub fn write_all_or_nothing(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    let mut set = AllOrNothing::default();
    for (path, bytes) in files {
        set.add(path.clone(), bytes)?;
    }
    set.commit().map(|_| ())
}

/// The planes of one prediction, borrowed: from a [`bayesdepth::Prediction`] or from arrays
/// a caller holds (the Python package's numpy arrays).
#[derive(Clone, Copy, Debug)]
pub struct Planes<'a> {
    pub width: u32,
    pub height: u32,
    pub depth: &'a [f32],
    pub epistemic: &'a [f32],
    pub aleatoric: &'a [f32],
    pub total: &'a [f32],
}

impl<'a> Planes<'a> {
    pub fn of(p: &'a bayesdepth::Prediction) -> Self {
        Self {
            width: p.width,
            height: p.height,
            depth: &p.depth,
            epistemic: &p.epistemic,
            aleatoric: &p.aleatoric,
            total: &p.total,
        }
    }

    /// Planes that must each hold width x height values.
    pub fn checked(self) -> Result<Self> {
        let n = self.width as usize * self.height as usize;
        for (name, plane) in [
            ("depth", self.depth),
            ("epistemic", self.epistemic),
            ("aleatoric", self.aleatoric),
            ("total", self.total),
        ] {
            if plane.len() != n {
                return Err(Error::invalid(
                    format!("{name} plane"),
                    format!(
                        "{} values for a {}x{} prediction ({n})",
                        plane.len(),
                        self.width,
                        self.height
                    ),
                ));
            }
        }
        Ok(self)
    }
}

/// What the point cloud of one image is made of.
#[derive(Clone, Copy, Debug)]
pub struct Ply<'a> {
    pub intrinsics: &'a Intrinsics,
    /// The input's RGB bytes, at the prediction's size.
    pub rgb: &'a [u8],
    /// Fraction of the valid points kept, lowest total variance first.
    pub keep: f64,
}

/// Every file of one prediction in `dir`, named `{stem}_{suffix}` (and `{stem}.ply` with
/// `ply`), each encoded and handed to `set` in turn (so that only one encoded file is in
/// memory at a time): depth.png (16-bit millimetres), depth.npy, epistemic.npy,
/// aleatoric.npy, total.npy (float32), depth_color.png and uncertainty_color.png.
pub fn write_prediction(
    set: &mut AllOrNothing,
    dir: &Path,
    stem: &str,
    p: Planes<'_>,
    ply: Option<Ply<'_>>,
) -> Result<()> {
    let p = p.checked()?;
    let (w, h) = (p.width, p.height);
    let shape = [h as usize, w as usize];
    let path = |suffix: &str| dir.join(format!("{stem}_{suffix}"));
    set.add(path("depth.png"), &png::encode_depth_mm(w, h, p.depth)?)?;
    set.add(path("depth.npy"), &npy::encode_f32(&shape, p.depth))?;
    set.add(path("epistemic.npy"), &npy::encode_f32(&shape, p.epistemic))?;
    set.add(path("aleatoric.npy"), &npy::encode_f32(&shape, p.aleatoric))?;
    set.add(path("total.npy"), &npy::encode_f32(&shape, p.total))?;
    let (rgb, lo, hi) = png::colorize(p.depth);
    set.add(
        path("depth_color.png"),
        &png::encode_rgb(w, h, &rgb, &range_text("depth", "m", lo, hi))?,
    )?;
    drop(rgb);
    let std: Vec<f32> = p.total.iter().map(|v| v.max(0.0).sqrt()).collect();
    let (rgb, lo, hi) = png::colorize(&std);
    drop(std);
    set.add(
        path("uncertainty_color.png"),
        &png::encode_rgb(
            w,
            h,
            &rgb,
            &range_text("total standard deviation", "m", lo, hi),
        )?,
    )?;
    drop(rgb);
    if let Some(ply) = ply {
        let (count, keep) = ply_points(p, ply.keep);
        let points = (0..p.depth.len()).filter(|&i| keep(i)).map(|i| {
            let (u, v) = ((i % w as usize) as u32, (i / w as usize) as u32);
            PlyPoint {
                xyz: ply.intrinsics.back_project(u, v, f64::from(p.depth[i])),
                rgb: [ply.rgb[3 * i], ply.rgb[3 * i + 1], ply.rgb[3 * i + 2]],
                variance: p.total[i],
            }
        });
        set.add_with(dir.join(format!("{stem}.ply")), |out| {
            write_ply(out, count, points)
        })?;
    }
    Ok(())
}

/// Which pixels the point cloud keeps, as their count and a test by pixel index, so that the
/// cloud can be streamed in pixel order: the valid ones (finite, positive depth and a finite
/// variance), and with `keep` < 1 only the fraction `keep` of them with the lowest total
/// variance (ties in pixel order).
pub fn ply_points(p: Planes<'_>, keep: f64) -> (usize, impl Fn(usize) -> bool + '_) {
    let valid = |i: usize| p.depth[i].is_finite() && p.depth[i] > 0.0 && p.total[i].is_finite();
    let order = |a: usize, b: usize| p.total[a].total_cmp(&p.total[b]).then(a.cmp(&b));
    let n_valid = (0..p.depth.len()).filter(|&i| valid(i)).count();
    let kept = if keep < 1.0 {
        ((keep * n_valid as f64).round() as usize).min(n_valid)
    } else {
        n_valid
    };
    // The last pixel kept in (variance, index) order, found without sorting them all; None
    // keeps every valid pixel.
    let last = (kept < n_valid && kept > 0).then(|| {
        let mut pixels: Vec<usize> = (0..p.depth.len()).filter(|&i| valid(i)).collect();
        *pixels
            .select_nth_unstable_by(kept - 1, |&a, &b| order(a, b))
            .1
    });
    let test = move |i: usize| {
        valid(i) && kept > 0 && last.is_none_or(|l| order(i, l) != std::cmp::Ordering::Greater)
    };
    (kept, test)
}

/// The tEXt chunks of a colormap PNG: what it shows and the range its colours span.
fn range_text(quantity: &str, unit: &str, lo: f32, hi: f32) -> Vec<(&'static str, String)> {
    vec![
        ("bayesdepth.quantity", quantity.to_string()),
        ("bayesdepth.unit", unit.to_string()),
        ("bayesdepth.min", format!("{lo}")),
        ("bayesdepth.max", format!("{hi}")),
        (
            "bayesdepth.colormap",
            "linear from min (dark blue) to max (yellow), clamped".to_string(),
        ),
    ]
}

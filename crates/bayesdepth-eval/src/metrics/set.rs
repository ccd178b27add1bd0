//! The metrics of one evaluation row (one model, one M) over a set of images, accumulated in
//! parts that merge and travel between processes as bytes.

use serde::Serialize;

use super::{
    DepthAccumulator, DepthMetrics, DepthRange, UncertaintyAccumulator, UncertaintyMetrics,
};
use crate::{Error, Result};

/// Depth metrics (averaged over images) and uncertainty metrics (pooled over pixels) of a
/// set, as `bayesdepth eval` accumulates them; [`SetAccumulator::merge`] folds in another
/// part of the set.
#[derive(Clone, Debug)]
pub struct SetAccumulator {
    pub depth: DepthAccumulator,
    pub uncertainty: UncertaintyAccumulator,
}

/// The metrics of a set: what `bayesdepth eval --json` writes per row, less the row's model
/// and M.
#[derive(Clone, Debug, Serialize)]
pub struct SetMetrics {
    pub images: usize,
    pub depth: DepthMetrics,
    pub uncertainty: UncertaintyMetrics,
}

/// The name of a row of models in `bayesdepth eval`'s table and JSON: `ensemble(N)` for N > 1
/// members in all, else the weight file's stem.
pub fn model_name(models: &[bayesdepth::Model]) -> String {
    let members: usize = models.iter().map(|m| m.member_count()).sum();
    if members > 1 {
        return format!("ensemble({members})");
    }
    models
        .first()
        .and_then(|m| m.path.file_stem())
        .and_then(|s| s.to_str())
        .unwrap_or("model")
        .to_string()
}

const MAGIC: &[u8; 8] = b"bdset\x00\x00\x01";

fn bad(reason: impl Into<String>) -> Error {
    Error::invalid("metrics accumulator bytes", reason)
}

/// Reads little-endian fields off the front of a byte slice.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        let (head, rest) = self
            .0
            .split_first_chunk::<N>()
            .ok_or_else(|| bad("they end early"))?;
        self.0 = rest;
        Ok(*head)
    }

    fn u64(&mut self) -> Result<u64> {
        self.take().map(u64::from_le_bytes)
    }

    fn f64(&mut self) -> Result<f64> {
        self.take().map(f64::from_le_bytes)
    }

    fn f32(&mut self) -> Result<f32> {
        self.take().map(f32::from_le_bytes)
    }

    fn count(&mut self, what: &str, at_most: u64) -> Result<usize> {
        let n = self.u64()?;
        if n > at_most {
            return Err(bad(format!("{what} is {n}, more than {at_most}")));
        }
        Ok(n as usize)
    }
}

impl SetAccumulator {
    pub fn new(range: DepthRange) -> Self {
        Self {
            depth: DepthAccumulator::default(),
            uncertainty: UncertaintyAccumulator::new(range),
        }
    }

    /// An accumulator exact for AUSE up to `capacity` pixels.
    pub fn with_capacity(range: DepthRange, capacity: usize) -> Self {
        Self {
            depth: DepthAccumulator::default(),
            uncertainty: UncertaintyAccumulator::with_capacity(range, capacity),
        }
    }

    pub fn range(&self) -> DepthRange {
        self.uncertainty.range
    }

    /// Adds an image: its ground truth, predicted mean and predicted total variance.
    pub fn add(&mut self, gt: &[f32], mean: &[f32], variance: &[f32]) -> Result<()> {
        if mean.len() != gt.len() || variance.len() != gt.len() {
            return Err(Error::invalid(
                "image to evaluate",
                format!(
                    "ground truth of {} pixels, a mean of {} and a variance of {}",
                    gt.len(),
                    mean.len(),
                    variance.len()
                ),
            ));
        }
        self.depth.add(gt, mean, self.range());
        self.uncertainty.add(gt, mean, variance);
        Ok(())
    }

    /// Folds in another part of the set (of the same range and capacity).
    pub fn merge(&mut self, other: &SetAccumulator) -> Result<()> {
        self.uncertainty.merge(&other.uncertainty)?;
        self.depth.merge(&other.depth);
        Ok(())
    }

    /// The metrics; None without an image that has a valid pixel.
    pub fn finish(&self) -> Option<SetMetrics> {
        Some(SetMetrics {
            images: self.depth.images,
            depth: self.depth.mean()?,
            uncertainty: self.uncertainty.finish()?,
        })
    }

    /// The state as bytes (little-endian; 8 bytes a kept pixel), for
    /// [`SetAccumulator::from_bytes`] in another process.
    pub fn to_bytes(&self) -> Vec<u8> {
        let (d, u) = (&self.depth, &self.uncertainty);
        let mut out = Vec::with_capacity(64 + 8 * (7 + 2 * u.inside_gauss.len() + u.pairs.len()));
        out.extend_from_slice(MAGIC);
        for v in [u.range.min_m, u.range.max_m] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in [
            u.capacity as u64,
            u.seen,
            u.rng,
            d.images as u64,
            d.images_without_valid_pixels as u64,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in d.sum {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&(u.inside_gauss.len() as u64).to_le_bytes());
        for v in u.inside_gauss.iter().chain(&u.inside_laplace) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&(u.pairs.len() as u64).to_le_bytes());
        for (sigma, e2) in &u.pairs {
            out.extend_from_slice(&sigma.to_le_bytes());
            out.extend_from_slice(&e2.to_le_bytes());
        }
        out
    }

    /// The accumulator [`SetAccumulator::to_bytes`] wrote; bytes of anything else are an
    /// error that says what is wrong with them.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let mut r = Reader(bytes);
        if &r.take::<8>()? != MAGIC {
            return Err(bad("they do not start with bayesdepth's marker"));
        }
        let range = DepthRange {
            min_m: r.f64()?,
            max_m: r.f64()?,
        };
        if !(range.min_m.is_finite() && range.max_m.is_finite() && range.min_m < range.max_m) {
            return Err(bad(format!("the depth range is {range:?}")));
        }
        let capacity = r.count("the capacity", 1 << 40)?.max(1);
        let mut acc = Self::with_capacity(range, capacity);
        let (d, u) = (&mut acc.depth, &mut acc.uncertainty);
        u.seen = r.u64()?;
        u.rng = r.u64()?;
        if u.rng == 0 {
            return Err(bad("the sampler's state is 0"));
        }
        d.images = r.count("the image count", u64::MAX >> 1)?;
        d.images_without_valid_pixels =
            r.count("the count of images without a valid pixel", u64::MAX >> 1)?;
        for s in &mut d.sum {
            *s = r.f64()?;
        }
        let levels = r.count("the number of coverage levels", 1 << 16)?;
        if levels != u.inside_gauss.len() {
            return Err(bad(format!(
                "{levels} coverage levels, not {}",
                u.inside_gauss.len()
            )));
        }
        for v in u.inside_gauss.iter_mut().chain(u.inside_laplace.iter_mut()) {
            *v = r.u64()?;
            if *v > u.seen {
                return Err(bad(format!("a coverage count of {v} of {} pixels", u.seen)));
            }
        }
        let kept = r.count("the number of kept pixels", capacity as u64)?;
        if kept as u64 != u.seen.min(capacity as u64) {
            return Err(bad(format!(
                "{kept} kept pixels of {} seen with a capacity of {capacity}",
                u.seen
            )));
        }
        if r.0.len() != 8 * kept {
            return Err(bad(format!(
                "{} bytes for {kept} kept pixels (8 each)",
                r.0.len()
            )));
        }
        u.pairs.reserve_exact(kept);
        for _ in 0..kept {
            u.pairs.push((r.f32()?, r.f32()?));
        }
        Ok(acc)
    }
}

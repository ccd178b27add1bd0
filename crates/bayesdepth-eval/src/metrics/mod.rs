//! Depth and uncertainty metrics (docs/specification.md section 7). Pure CPU code, f64 accumulation.
//!
//! - Depth metrics are computed per image over its valid pixels (min_depth < gt < max_depth),
//!   predictions clamped to [min_depth, max_depth], then averaged over images.
//! - AUCE (Gustafsson et al. 2019) is pooled over every valid pixel of the set. It needs only
//!   the share of pixels with |gt - mean| <= z sigma for each of the 99 interval half-widths z,
//!   so it is accumulated exactly with 99 counters per interval family (Gaussian and Laplace):
//!   O(1) memory for any set size.
//! - AUSE needs the pixels sorted by sigma and by error. [`UncertaintyAccumulator`] keeps
//!   (sigma, squared error) pairs, 8 bytes per pixel, exactly up to `capacity` pixels (default
//!   2^24 = 16.8 M pixels, 128 MiB, e.g. 870 images of 160x120); past that it keeps a uniform
//!   reservoir sample of `capacity` pixels (Algorithm R, fixed seed), and AUSE becomes an
//!   estimate (`ause_exact` says which).
//! - Accumulators merge ([`DepthAccumulator::merge`], [`UncertaintyAccumulator::merge`]):
//!   sums, counts and the kept pixels add up, so that a set evaluated in parts (the Python
//!   package's Ray module, one part per worker) gives the metrics of the whole, never an
//!   average of averages. [`SetAccumulator`] holds both and travels as bytes.

mod set;

pub use set::{model_name, SetAccumulator, SetMetrics};

use serde::Serialize;

/// The valid depth range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthRange {
    pub min_m: f64,
    pub max_m: f64,
}

impl Default for DepthRange {
    fn default() -> Self {
        Self {
            min_m: 1e-3,
            max_m: 10.0,
        }
    }
}

/// The depth metrics of docs/specification.md section 7.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DepthMetrics {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
}

impl DepthMetrics {
    fn as_array(&self) -> [f64; 7] {
        [
            self.abs_rel,
            self.sq_rel,
            self.rmse,
            self.rmse_log,
            self.a1,
            self.a2,
            self.a3,
        ]
    }

    fn from_array(a: [f64; 7]) -> Self {
        Self {
            abs_rel: a[0],
            sq_rel: a[1],
            rmse: a[2],
            rmse_log: a[3],
            a1: a[4],
            a2: a[5],
            a3: a[6],
        }
    }
}

/// Depth metrics of one image; None when it has no valid pixel.
pub fn depth_metrics(gt: &[f32], pred: &[f32], range: DepthRange) -> Option<DepthMetrics> {
    assert_eq!(gt.len(), pred.len(), "gt and prediction differ in size");
    let (mut n, mut abs_rel, mut sq_rel, mut se, mut sle) = (0usize, 0.0, 0.0, 0.0, 0.0);
    let mut a = [0usize; 3];
    for (&g, &d) in gt.iter().zip(pred) {
        let g = f64::from(g);
        if !(g > range.min_m && g < range.max_m) {
            continue;
        }
        let d = if d.is_nan() {
            range.max_m
        } else {
            f64::from(d).clamp(range.min_m, range.max_m)
        };
        n += 1;
        let e = g - d;
        abs_rel += e.abs() / g;
        sq_rel += e * e / g;
        se += e * e;
        sle += (g.ln() - d.ln()).powi(2);
        let ratio = (g / d).max(d / g);
        for (k, count) in a.iter_mut().enumerate() {
            if ratio < 1.25f64.powi(k as i32 + 1) {
                *count += 1;
            }
        }
    }
    if n == 0 {
        return None;
    }
    let n = n as f64;
    Some(DepthMetrics {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (se / n).sqrt(),
        rmse_log: (sle / n).sqrt(),
        a1: a[0] as f64 / n,
        a2: a[1] as f64 / n,
        a3: a[2] as f64 / n,
    })
}

/// Averages per-image depth metrics.
#[derive(Clone, Debug, Default)]
pub struct DepthAccumulator {
    sum: [f64; 7],
    pub images: usize,
    pub images_without_valid_pixels: usize,
}

impl DepthAccumulator {
    pub fn add(&mut self, gt: &[f32], pred: &[f32], range: DepthRange) {
        match depth_metrics(gt, pred, range) {
            Some(m) => {
                for (s, v) in self.sum.iter_mut().zip(m.as_array()) {
                    *s += v;
                }
                self.images += 1;
            }
            None => self.images_without_valid_pixels += 1,
        }
    }

    /// Folds in the images of `other`, as if they had been added here.
    pub fn merge(&mut self, other: &DepthAccumulator) {
        for (s, o) in self.sum.iter_mut().zip(other.sum) {
            *s += o;
        }
        self.images += other.images;
        self.images_without_valid_pixels += other.images_without_valid_pixels;
    }

    pub fn mean(&self) -> Option<DepthMetrics> {
        (self.images > 0)
            .then(|| DepthMetrics::from_array(self.sum.map(|s| s / self.images as f64)))
    }
}

/// Standard normal CDF.
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z / std::f64::consts::SQRT_2)
}

/// Standard normal quantile, to ~1e-15 (bisection then Newton on `normal_cdf`).
pub fn normal_quantile(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "quantile of {p}");
    let (mut lo, mut hi) = (-40.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-13 {
            break;
        }
    }
    let mut z = 0.5 * (lo + hi);
    for _ in 0..3 {
        let pdf = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
        if pdf > 0.0 {
            z -= (normal_cdf(z) - p) / pdf;
        }
    }
    z
}

/// The 99 miscoverage levels alpha = 0.01..0.99.
pub fn alphas() -> Vec<f64> {
    (1..=99).map(|i| f64::from(i) / 100.0).collect()
}

/// Trapezoid rule with uniform spacing `h`.
fn trapezoid(ys: &[f64], h: f64) -> f64 {
    if ys.len() < 2 {
        return 0.0;
    }
    h * (ys.iter().sum::<f64>() - 0.5 * (ys[0] + ys[ys.len() - 1]))
}

/// Pooled uncertainty metrics of a set: calibration (AUCE) and sparsification (AUSE).
#[derive(Clone, Debug, Serialize)]
pub struct UncertaintyMetrics {
    pub pixels: u64,
    pub auce: f64,
    pub auce_laplace: f64,
    pub ause_rmse: f64,
    pub ause_exact: bool,
    pub alphas: Vec<f64>,
    /// Share of pixels inside the Gaussian interval mean +- z(alpha) sigma, per alpha.
    pub coverage: Vec<f64>,
    /// The same for a Laplace of the same variance.
    pub coverage_laplace: Vec<f64>,
    /// Fractions removed, 0.00..0.99.
    pub fractions: Vec<f64>,
    /// RMSE of the kept pixels (lowest sigma first) / full RMSE, per fraction.
    pub sparsification: Vec<f64>,
    /// The same keeping the lowest squared errors (the oracle).
    pub oracle: Vec<f64>,
    /// Spearman rank correlation between the absolute error and sigma over the pixels kept
    /// for AUSE (all of them while `ause_exact`).
    pub spearman_error_sigma: f64,
}

/// Ranks 1..n of `values` (ties get their average rank).
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut r = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of two samples (Pearson's r of their tie-averaged ranks); 0
/// when either is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Accumulates valid pixels of a set for [`UncertaintyMetrics`].
#[derive(Clone, Debug)]
pub struct UncertaintyAccumulator {
    range: DepthRange,
    gauss_half: Vec<f64>,
    laplace_half: Vec<f64>,
    inside_gauss: Vec<u64>,
    inside_laplace: Vec<u64>,
    pairs: Vec<(f32, f32)>,
    capacity: usize,
    seen: u64,
    rng: u64,
}

impl UncertaintyAccumulator {
    pub fn new(range: DepthRange) -> Self {
        Self::with_capacity(range, 1 << 24)
    }

    /// An accumulator exact for AUSE up to `capacity` pixels.
    pub fn with_capacity(range: DepthRange, capacity: usize) -> Self {
        let a = alphas();
        Self {
            range,
            // Gaussian: |e| <= z sigma with z = Phi^-1(1 - alpha / 2).
            gauss_half: a
                .iter()
                .map(|&al| normal_quantile(1.0 - al / 2.0))
                .collect(),
            // Laplace with variance sigma^2 (scale b = sigma / sqrt 2): |e| <= b ln(1 / alpha).
            laplace_half: a
                .iter()
                .map(|&al| (1.0 / al).ln() / std::f64::consts::SQRT_2)
                .collect(),
            inside_gauss: vec![0; a.len()],
            inside_laplace: vec![0; a.len()],
            pairs: Vec::new(),
            capacity: capacity.max(1),
            seen: 0,
            rng: 0x853c_49e6_748f_ea9b,
        }
    }

    /// Adds an image: ground truth, predicted mean and predicted (total) variance.
    pub fn add(&mut self, gt: &[f32], mean: &[f32], variance: &[f32]) {
        for i in 0..gt.len() {
            let g = f64::from(gt[i]);
            if !(g > self.range.min_m && g < self.range.max_m) {
                continue;
            }
            let d = f64::from(mean[i]).clamp(self.range.min_m, self.range.max_m);
            let sigma = f64::from(variance[i]).max(0.0).sqrt();
            let e = (g - d).abs();
            for (k, half) in self.gauss_half.iter().enumerate() {
                self.inside_gauss[k] += u64::from(e <= half * sigma);
            }
            for (k, half) in self.laplace_half.iter().enumerate() {
                self.inside_laplace[k] += u64::from(e <= half * sigma);
            }
            self.push_pair(sigma as f32, (e * e) as f32);
        }
    }

    fn push_pair(&mut self, sigma: f32, e2: f32) {
        self.seen += 1;
        if self.pairs.len() < self.capacity {
            self.pairs.push((sigma, e2));
            return;
        }
        // Algorithm R: replace a random kept pixel with probability capacity / seen.
        let j = self.next_random() % self.seen;
        if (j as usize) < self.capacity {
            self.pairs[j as usize] = (sigma, e2);
        }
    }

    /// xorshift64.
    fn next_random(&mut self) -> u64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng
    }

    /// Folds in the pixels of `other` (of the same range and capacity), as if they had been
    /// added here. The counters add up. While the two sets' pixels fit in the capacity, the
    /// kept pixels are all of them, and the metrics equal those of one accumulator that saw
    /// every image (AUSE sorts the pixels, so their order does not matter). Past it, the
    /// kept pixels become a uniform sample of the union: how many come from each side is
    /// drawn as from an urn of both sets' pixels, and those are drawn uniformly from that
    /// side's (uniform) sample.
    pub fn merge(&mut self, other: &UncertaintyAccumulator) -> crate::Result<()> {
        if self.range != other.range || self.capacity != other.capacity {
            return Err(crate::Error::invalid(
                "uncertainty accumulators to merge",
                format!(
                    "range {:?} and capacity {} against range {:?} and capacity {}",
                    self.range, self.capacity, other.range, other.capacity
                ),
            ));
        }
        for (a, b) in self.inside_gauss.iter_mut().zip(&other.inside_gauss) {
            *a += b;
        }
        for (a, b) in self.inside_laplace.iter_mut().zip(&other.inside_laplace) {
            *a += b;
        }
        let seen = self.seen + other.seen;
        if seen as usize <= self.capacity {
            self.pairs.extend_from_slice(&other.pairs);
            self.seen = seen;
            return Ok(());
        }
        let mut mine = std::mem::take(&mut self.pairs);
        let mut theirs = other.pairs.clone();
        // The urn: `left_a` of A's pixels and `left_b` of B's; each draw takes one at random.
        let (mut left_a, mut left_b) = (self.seen, other.seen);
        let mut from_a = 0usize;
        for _ in 0..self.capacity {
            if self.next_random() % (left_a + left_b) < left_a {
                left_a -= 1;
                from_a += 1;
            } else {
                left_b -= 1;
            }
        }
        let from_b = self.capacity - from_a;
        self.pick_uniform(&mut mine, from_a);
        self.pick_uniform(&mut theirs, from_b);
        mine.extend_from_slice(&theirs);
        self.pairs = mine;
        self.seen = seen;
        Ok(())
    }

    /// Keeps `k` of `pairs`, chosen uniformly (a partial Fisher-Yates shuffle).
    fn pick_uniform(&mut self, pairs: &mut Vec<(f32, f32)>, k: usize) {
        let k = k.min(pairs.len());
        for i in 0..k {
            let j = i + (self.next_random() % (pairs.len() - i) as u64) as usize;
            pairs.swap(i, j);
        }
        pairs.truncate(k);
    }

    /// The metrics; None without a valid pixel.
    pub fn finish(&self) -> Option<UncertaintyMetrics> {
        if self.seen == 0 {
            return None;
        }
        let a = alphas();
        let n = self.seen as f64;
        let coverage: Vec<f64> = self.inside_gauss.iter().map(|&c| c as f64 / n).collect();
        let coverage_laplace: Vec<f64> =
            self.inside_laplace.iter().map(|&c| c as f64 / n).collect();
        let gap = |cov: &[f64]| -> Vec<f64> {
            cov.iter()
                .zip(&a)
                .map(|(c, al)| (c - (1.0 - al)).abs())
                .collect()
        };
        let fractions: Vec<f64> = (0..100).map(|i| f64::from(i) / 100.0).collect();
        let curve = |mut keys: Vec<(f32, f32)>, by_error: bool| -> Vec<f64> {
            if by_error {
                keys.sort_by(|x, y| x.1.total_cmp(&y.1));
            } else {
                keys.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
            }
            let mut prefix = Vec::with_capacity(keys.len() + 1);
            prefix.push(0.0f64);
            for (_, e2) in &keys {
                prefix.push(prefix[prefix.len() - 1] + f64::from(*e2));
            }
            let m = keys.len();
            let full = (prefix[m] / m as f64).sqrt();
            fractions
                .iter()
                .map(|f| {
                    let k = ((1.0 - f) * m as f64) as usize;
                    if k == 0 || full == 0.0 {
                        0.0
                    } else {
                        (prefix[k] / k as f64).sqrt() / full
                    }
                })
                .collect()
        };
        let sparsification = curve(self.pairs.clone(), false);
        let oracle = curve(self.pairs.clone(), true);
        let sigmas: Vec<f64> = self.pairs.iter().map(|p| f64::from(p.0)).collect();
        let errors: Vec<f64> = self.pairs.iter().map(|p| f64::from(p.1)).collect();
        let diff: Vec<f64> = sparsification
            .iter()
            .zip(&oracle)
            .map(|(s, o)| s - o)
            .collect();
        Some(UncertaintyMetrics {
            pixels: self.seen,
            auce: trapezoid(&gap(&coverage), 0.01),
            auce_laplace: trapezoid(&gap(&coverage_laplace), 0.01),
            ause_rmse: trapezoid(&diff, 0.01),
            ause_exact: self.seen as usize <= self.capacity,
            alphas: a,
            coverage,
            coverage_laplace,
            fractions,
            sparsification,
            oracle,
            spearman_error_sigma: spearman(&errors, &sigmas),
        })
    }
}

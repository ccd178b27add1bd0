//! What the tests of the bayesdepth crates share: SplitMix64 test data and float comparisons
//! in which a NaN or an unmatched infinity fails every tolerance.

/// SplitMix64: a small deterministic generator for test data.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32)
    }

    pub fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }

    /// Standard normal (Box-Muller), f64.
    pub fn normal(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// How far `got` lies from `want`: the largest absolute difference, where it is, and the
/// largest magnitude and the range of `want`. A NaN on either side, or an infinity that the
/// other side does not have at the same place, is an infinite difference, so that no
/// tolerance accepts it (`f32::max` alone would skip a NaN).
#[derive(Debug, Clone, Copy)]
pub struct Diff {
    pub max: f32,
    pub at: usize,
    pub scale: f32,
    pub span: f32,
}

pub fn diff(got: &[f32], want: &[f32]) -> Diff {
    assert_eq!(got.len(), want.len(), "lengths differ");
    let mut d = Diff {
        max: 0.0,
        at: 0,
        scale: 0.0,
        span: 0.0,
    };
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let e = if g == w { 0.0 } else { (g - w).abs() };
        let e = if e.is_nan() { f32::INFINITY } else { e };
        if e > d.max {
            d.max = e;
            d.at = i;
        }
        if w.is_finite() {
            d.scale = d.scale.max(w.abs());
            lo = lo.min(w);
            hi = hi.max(w);
        }
    }
    d.span = if hi >= lo { hi - lo } else { 0.0 };
    d
}

/// `Ok` when `got` matches `want` within `tol` times max(1, max |want|), else why not.
pub fn check_close(what: &str, got: &[f32], want: &[f32], tol: f32) -> Result<(), String> {
    let d = diff(got, want);
    if d.max <= tol * d.scale.max(1.0) {
        return Ok(());
    }
    Err(format!(
        "{what}: max abs diff {} at {} (got {}, want {}) exceeds {tol} x max(1, {})",
        d.max, d.at, got[d.at], want[d.at], d.scale
    ))
}

/// Asserts `got` matches `want` within `tol` times max(1, max |want|), naming `what`.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    if let Err(e) = check_close(what, got, want, tol) {
        panic!("{e}");
    }
}

/// `Ok` when `got` matches `want` within `tol` times the range of `want` (at least
/// `min_span`), else why not.
pub fn check_within_range(
    what: &str,
    got: &[f32],
    want: &[f32],
    tol: f32,
    min_span: f32,
) -> Result<Diff, String> {
    let d = diff(got, want);
    if d.max <= tol * d.span.max(min_span) {
        return Ok(d);
    }
    Err(format!(
        "{what}: max abs error {} at {} (got {}, want {}) exceeds {tol} x range {}",
        d.max, d.at, got[d.at], want[d.at], d.span
    ))
}

/// Asserts `got` matches `want` within `tol` times the range of `want`, naming `what`, and
/// returns the difference.
pub fn assert_within_range(what: &str, got: &[f32], want: &[f32], tol: f32) -> Diff {
    check_within_range(what, got, want, tol, 0.0).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparisons_fail_on_nan_and_infinity() {
        let want = [1.0f32, 2.0, 3.0, 4.0];
        assert!(check_close("same", &want, &want, 0.0).is_ok());
        assert!(check_within_range("same", &want, &want, 0.0, 0.0).is_ok());
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut got = want;
            got[2] = bad;
            // A tolerance so loose that any finite error passes.
            assert!(
                check_close("got", &got, &want, 1e30).is_err(),
                "{bad} in got"
            );
            assert!(
                check_close("want", &want, &got, 1e30).is_err(),
                "{bad} in want"
            );
            assert!(check_within_range("got", &got, &want, 1e30, 1.0).is_err());
            assert!(check_within_range("want", &want, &got, 1e30, 1.0).is_err());
            assert_eq!(diff(&got, &want).at, 2);
        }
        // NaN against NaN is no match either; the same infinity is.
        assert!(check_close("nan", &[f32::NAN], &[f32::NAN], 1e30).is_err());
        assert!(check_close("inf", &[f32::INFINITY], &[f32::INFINITY], 0.0).is_ok());
        // A NaN tolerance accepts nothing.
        assert!(check_close("tol", &[1.0], &[1.5], f32::NAN).is_err());
        let d = diff(&[1.0, 2.5, 3.0], &[1.0, 2.0, -1.0]);
        assert_eq!((d.max, d.at, d.scale, d.span), (4.0, 2, 2.0, 3.0));
    }
}

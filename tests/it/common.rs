//! Helpers shared by the integration tests.

use bayesdepth::GpuContext;

/// A device, or None (with a loud message) where there is no adapter. Panics when
/// `BAYESDEPTH_REQUIRE_GPU=1`, so that CI cannot pass by skipping.
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("BAYESDEPTH_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("BAYESDEPTH_REQUIRE_GPU=1 but no gpu context: {e}");
            }
            eprintln!("!!! GPU TEST SKIPPED: no adapter ({e}); set BAYESDEPTH_REQUIRE_GPU=1 to fail instead");
            None
        }
    }
}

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

/// Largest absolute difference, and the largest magnitude of `want`.
pub fn max_abs_diff(got: &[f32], want: &[f32]) -> (f32, f32) {
    assert_eq!(got.len(), want.len(), "lengths differ");
    let diff = got
        .iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0f32, f32::max);
    let scale = want.iter().map(|w| w.abs()).fold(0.0f32, f32::max);
    (diff, scale)
}

/// Asserts `got` matches `want` within `tol` times max(1, max |want|), naming `what`.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    let (diff, scale) = max_abs_diff(got, want);
    assert!(
        diff <= tol * scale.max(1.0),
        "{what}: max abs diff {diff} exceeds {tol} x max(1, {scale})"
    );
}

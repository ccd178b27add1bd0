//! Anytime predictions: MC dropout that stops before its passes, in whole batches, once a
//! wall-clock budget would be exceeded ([`RunOptions::with_budget`]) or once the per-pixel
//! standard deviation has settled ([`RunOptions::with_until_converged`]). The decision is
//! taken here from what the session measured after each batch; the session then finalizes
//! with the samples done, so the result is the prediction of that many passes.
//!
//! [`RunOptions::with_budget`]: super::RunOptions::with_budget
//! [`RunOptions::with_until_converged`]: super::RunOptions::with_until_converged
// The browser cannot wait between batches: there a session refuses anytime options.
#![cfg_attr(target_arch = "wasm32", allow(dead_code))]

use std::time::Duration;

/// Whether to go on after a batch: the state of one anytime prediction.
pub(crate) struct StopRule {
    budget: Option<Duration>,
    tolerance: Option<f32>,
    /// The clock's reading when the prediction started, and after the latest batch.
    start: Duration,
    last: Duration,
    /// The per-pixel standard deviation after the previous batch.
    previous: Option<Vec<f32>>,
}

impl StopRule {
    /// A rule for a prediction that started at `start` (a reading of the session's clock).
    pub(crate) fn new(budget: Option<Duration>, tolerance: Option<f32>, start: Duration) -> Self {
        Self {
            budget,
            tolerance,
            start,
            last: start,
            previous: None,
        }
    }

    /// Whether [`StopRule::after_batch`] wants the standard deviation.
    pub(crate) fn needs_deviation(&self) -> bool {
        self.tolerance.is_some()
    }

    /// After a batch that finished at clock reading `now`, with the per-pixel standard
    /// deviation of every sample so far (where [`StopRule::needs_deviation`]): true to stop.
    /// The budget stops where one more batch, as long as the latest took, would end past it;
    /// the tolerance where the mean relative change of the deviation over the latest batch
    /// ([`mean_relative_change`]) fell below it (from the second batch on).
    pub(crate) fn after_batch(&mut self, now: Duration, deviation: Option<Vec<f32>>) -> bool {
        let latest = now.saturating_sub(self.last);
        self.last = now;
        let over_budget = self
            .budget
            .is_some_and(|b| now.saturating_sub(self.start) + latest > b);
        let converged = match (self.tolerance, deviation) {
            (Some(tol), Some(now_dev)) => {
                let settled = self
                    .previous
                    .as_deref()
                    .is_some_and(|before| mean_relative_change(before, &now_dev) < f64::from(tol));
                self.previous = Some(now_dev);
                settled
            }
            _ => false,
        };
        over_budget || converged
    }
}

/// The mean over pixels of |after - before| / before: a pixel whose deviation was 0 counts 0
/// if it still is, else 1 (all of it changed). Empty planes: 0.
pub(crate) fn mean_relative_change(before: &[f32], after: &[f32]) -> f64 {
    if before.is_empty() {
        return 0.0;
    }
    let sum: f64 = before
        .iter()
        .zip(after)
        .map(|(&b, &a)| {
            let (b, a) = (f64::from(b), f64::from(a));
            if b > 0.0 {
                (a - b).abs() / b
            } else if a == 0.0 {
                0.0
            } else {
                1.0
            }
        })
        .sum();
    sum / before.len() as f64
}

/// The per-pixel standard deviation of `count` samples from their Welford M2 plane (the
/// population variance m2 / count, as the finalize step divides it).
pub(crate) fn deviation(m2: &[f32], count: u32) -> Vec<f32> {
    m2.iter().map(|&v| (v / count as f32).max(0.0).sqrt()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: fn(u64) -> Duration = Duration::from_secs;

    #[test]
    fn a_budget_stops_where_one_more_batch_would_end_past_it() {
        // Batches of 1 s from t = 10 s with a budget of 3.5 s: after the third (t = 13) a
        // fourth would end at 14 > 13.5.
        let mut rule = StopRule::new(Some(Duration::from_millis(3500)), None, S(10));
        assert!(!rule.after_batch(S(11), None));
        assert!(!rule.after_batch(S(12), None));
        assert!(rule.after_batch(S(13), None));
        // A batch that takes longer than the rest of the budget stops at once.
        let mut rule = StopRule::new(Some(S(5)), None, S(0));
        assert!(rule.after_batch(S(3), None));
        // No budget, no tolerance: never.
        let mut rule = StopRule::new(None, None, S(0));
        assert!(!rule.after_batch(S(1_000_000), None));
    }

    #[test]
    fn a_tolerance_stops_once_the_deviation_settles() {
        let mut rule = StopRule::new(None, Some(0.1), S(0));
        assert!(rule.needs_deviation());
        // The first batch has nothing to compare with.
        assert!(!rule.after_batch(S(1), Some(vec![1.0, 2.0])));
        // Changes of 50% and 25%: mean 0.375.
        assert!(!rule.after_batch(S(2), Some(vec![1.5, 2.5])));
        // 1/15 and 0.04: mean 0.053 < 0.1.
        assert!(rule.after_batch(S(3), Some(vec![1.6, 2.6])));
    }

    #[test]
    fn the_relative_change_counts_pixels_that_were_zero() {
        assert_eq!(mean_relative_change(&[0.0, 0.0], &[0.0, 0.0]), 0.0);
        assert_eq!(mean_relative_change(&[0.0, 2.0], &[1.0, 2.0]), 0.5);
        assert_eq!(mean_relative_change(&[], &[]), 0.0);
        // A NaN deviation never counts as settled.
        assert!(mean_relative_change(&[1.0], &[f32::NAN]).is_nan());
        assert_eq!(deviation(&[8.0, 0.0], 2), vec![2.0, 0.0]);
    }
}

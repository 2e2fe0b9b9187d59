//! The L-SA rules (SPEC §5) and their baselines, as pure functions of counts and rates.

use std::collections::VecDeque;

/// Success rate of each instruction over its last `window` training episodes: `w_t^x`.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessWindows {
    window: usize,
    outcomes: Vec<VecDeque<bool>>,
}

impl SuccessWindows {
    /// Windows of `window` episodes (SPEC default 100) for `targets` instructions.
    pub fn new(targets: usize, window: usize) -> SuccessWindows {
        assert!(window > 0, "a success window holds at least one episode");
        SuccessWindows {
            window,
            outcomes: vec![VecDeque::with_capacity(window); targets],
        }
    }

    /// Records one training episode with instruction `target`.
    pub fn record(&mut self, target: usize, success: bool) {
        let w = &mut self.outcomes[target];
        if w.len() == self.window {
            w.pop_front();
        }
        w.push_back(success);
    }

    /// Episodes each window holds at most.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The outcomes in `target`'s window, oldest first (what a snapshot keeps).
    pub fn history(&self, target: usize) -> impl Iterator<Item = bool> + '_ {
        self.outcomes[target].iter().copied()
    }

    /// The current rate of every instruction; 0 for one with no episode yet.
    pub fn rates(&self) -> Vec<f64> {
        self.outcomes
            .iter()
            .map(|w| {
                if w.is_empty() {
                    0.0
                } else {
                    w.iter().filter(|&&s| s).count() as f64 / w.len() as f64
                }
            })
            .collect()
    }
}

/// The focused target of adaptive sampling, `argmax_x w_t^x / w_{t−1}^x`, or `None` when every
/// current rate is zero (sampling is then uniform).
///
/// Guards: a target that went from 0 to a positive rate has an infinite ratio (the largest);
/// one at 0 both times has ratio 0. Ties go to the target with the higher current rate, then
/// to the lower index.
pub fn focused_target(previous: &[f64], current: &[f64]) -> Option<usize> {
    assert_eq!(
        previous.len(),
        current.len(),
        "rates of {} and {} targets",
        previous.len(),
        current.len()
    );
    if current.iter().all(|&r| r <= 0.0) {
        return None;
    }
    let ratio = |x: usize| match (previous[x] > 0.0, current[x] > 0.0) {
        (true, _) => current[x] / previous[x],
        (false, true) => f64::INFINITY,
        (false, false) => 0.0,
    };
    (0..current.len()).fold(None, |best: Option<usize>, x| match best {
        Some(b) if (ratio(b), current[b]) >= (ratio(x), current[x]) => Some(b),
        _ => Some(x),
    })
}

/// Adaptive sampling's ratio `B(x) = m·[x = x̃] + (1 − m)/N`; uniform without a focus.
pub fn sampling_ratio(targets: usize, focus: Option<usize>, m: f64) -> Vec<f64> {
    assert!((0.0..=1.0).contains(&m), "m = {m} outside [0, 1]");
    let base = match focus {
        Some(_) => (1.0 - m) / targets as f64,
        None => 1.0 / targets as f64,
    };
    (0..targets)
        .map(|x| base + if Some(x) == focus { m } else { 0.0 })
        .collect()
}

/// Splits a batch of `batch` stacks by `shares`: targets with no stored state (`stored[x] ==
/// 0`) give their share to the others in proportion; counts are the shares rounded by largest
/// remainder (ties to the lower index), so they sum to `batch` exactly and each is within one
/// of `batch · share`. All zeros when nothing is stored.
pub fn batch_counts(shares: &[f64], stored: &[u64], batch: usize) -> Vec<usize> {
    assert_eq!(
        shares.len(),
        stored.len(),
        "{} shares for {} targets",
        shares.len(),
        stored.len()
    );
    let available: f64 = shares
        .iter()
        .zip(stored)
        .filter(|(_, n)| **n > 0)
        .map(|(s, _)| s)
        .sum();
    if available <= 0.0 {
        // Nothing stored, or every stored target has share 0: fall back to the stored ones.
        let n = stored.iter().filter(|&&n| n > 0).count();
        if n == 0 {
            return vec![0; shares.len()];
        }
        let uniform: Vec<f64> = stored
            .iter()
            .map(|&k| if k > 0 { 1.0 } else { 0.0 })
            .collect();
        return batch_counts(&uniform, stored, batch);
    }
    let exact: Vec<f64> = shares
        .iter()
        .zip(stored)
        .map(|(s, &n)| {
            if n > 0 {
                batch as f64 * s / available
            } else {
                0.0
            }
        })
        .collect();
    let mut counts: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut order: Vec<usize> = (0..exact.len()).filter(|&x| stored[x] > 0).collect();
    order.sort_by(|&a, &b| {
        (exact[b] - exact[b].floor())
            .total_cmp(&(exact[a] - exact[a].floor()))
            .then(a.cmp(&b))
    });
    let missing = batch - counts.iter().sum::<usize>();
    for &x in order.iter().take(missing) {
        counts[x] += 1;
    }
    counts
}

/// Active querying's distribution `A(x) = softmax_x(1 / (d^x · τa))` over storage shares `d`,
/// in f64 with the maximum subtracted; a target with nothing stored counts as `d = 1/capacity`
/// and so is queried the most.
pub fn querying_distribution(stored: &[u64], capacity: u64, tau_a: f64) -> Vec<f64> {
    assert!(tau_a > 0.0, "τa = {tau_a} must be positive");
    assert!(capacity > 0, "capacity must be positive");
    let total: u64 = stored.iter().sum();
    let logits: Vec<f64> = stored
        .iter()
        .map(|&n| {
            let share = if n == 0 || total == 0 {
                1.0 / capacity as f64
            } else {
                n as f64 / total as f64
            };
            1.0 / (share * tau_a)
        })
        .collect();
    softmax(&logits)
}

/// Numerically stable softmax.
pub fn softmax(logits: &[f64]) -> Vec<f64> {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exp: Vec<f64> = logits.iter().map(|&l| (l - max).exp()).collect();
    let sum: f64 = exp.iter().sum();
    exp.iter().map(|e| e / sum).collect()
}

/// A5C's distribution (Sharma et al., 2017): `p(x) ∝ exp(((ref_x − score_x) / ref_x) / τ)`, so
/// the targets furthest below their reference score get the most. Used for both sampling and
/// querying in the `a5c` preset, with the scores being the success rates.
pub fn a5c_distribution(scores: &[f64], reference: &[f64], tau: f64) -> Vec<f64> {
    assert_eq!(
        scores.len(),
        reference.len(),
        "{} scores, {} references",
        scores.len(),
        reference.len()
    );
    assert!(tau > 0.0, "τ = {tau} must be positive");
    let logits: Vec<f64> = scores
        .iter()
        .zip(reference)
        .map(|(s, r)| ((r - s) / r) / tau)
        .collect();
    softmax(&logits)
}

/// A5C defaults chosen here (the paper gives none): every target's reference score is a
/// success rate of 1, and τ = 0.1.
pub const A5C_REFERENCE_SCORE: f64 = 1.0;
/// See [`A5C_REFERENCE_SCORE`].
pub const A5C_TAU: f64 = 0.1;

/// GDAN's sampling: proportional to what is stored (a uniform draw from the storage).
pub fn proportional_ratio(stored: &[u64]) -> Vec<f64> {
    let total: u64 = stored.iter().sum();
    if total == 0 {
        return vec![1.0 / stored.len() as f64; stored.len()];
    }
    stored.iter().map(|&n| n as f64 / total as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    /// Shares (0.5, 0.3, 0.15, 0.05), τa = 60: logits 1/(d·60) = 1/30, 1/18, 1/9, 1/3
    /// = 0.033333, 0.055556, 0.111111, 0.333333; minus the max: −0.3, −0.277778, −0.222222, 0;
    /// exp: 0.740818, 0.757465, 0.800737, 1; sum 3.299021; A = 0.224557, 0.229603, 0.242720,
    /// 0.303120.
    #[test]
    fn querying_matches_the_hand_computed_softmax() {
        let a = querying_distribution(&[5_000, 3_000, 1_500, 500], 100_000, 60.0);
        assert!(
            close(&a, &[0.224557, 0.229603, 0.242720, 0.303120], 1e-6),
            "{a:?}"
        );
    }

    /// A target with nothing stored counts as d = 1/100,000: logit 1/(1e-5·60) = 1666.7 against
    /// at most 1/(0.2·60) = 0.083 for the others, so it takes essentially all the mass; no
    /// overflow, since the max is subtracted.
    #[test]
    fn a_target_with_no_stored_state_is_queried_the_most() {
        let a = querying_distribution(&[500, 300, 200, 0], 100_000, 60.0);
        assert!(a[3] > 0.999_999 && a.iter().all(|p| p.is_finite()), "{a:?}");
        assert_eq!(
            querying_distribution(&[0, 0, 0, 0], 100_000, 60.0),
            vec![0.25; 4]
        );
    }

    /// Rates (0.2, 0.1, 0, 0) → (0.3, 0.1, 0.05, 0): ratios 1.5, 1, ∞ (0 → 0.05), 0 (0 → 0):
    /// the third target is focused.
    #[test]
    fn the_target_that_improved_most_is_focused() {
        assert_eq!(
            focused_target(&[0.2, 0.1, 0.0, 0.0], &[0.3, 0.1, 0.05, 0.0]),
            Some(2)
        );
        // Without a 0 → positive jump: ratios 1.5, 2, 1 → the second.
        assert_eq!(focused_target(&[0.2, 0.1, 0.1], &[0.3, 0.2, 0.1]), Some(1));
        assert_eq!(focused_target(&[0.5, 0.5], &[0.0, 0.0]), None);
    }

    /// m = 0.7, N = 4, focus 1: B = (0.075, 0.775, 0.075, 0.075); × 80 = 6, 62, 6, 6 exactly.
    #[test]
    fn a_batch_of_80_follows_the_sampling_ratio() {
        let b = sampling_ratio(4, Some(1), 0.7);
        assert!(close(&b, &[0.075, 0.775, 0.075, 0.075], 1e-12), "{b:?}");
        assert_eq!(batch_counts(&b, &[10, 10, 10, 10], 80), vec![6, 62, 6, 6]);
        assert_eq!(sampling_ratio(4, None, 0.7), vec![0.25; 4]);
    }

    /// With the fourth target empty its 0.075 goes to the others in proportion:
    /// 80·(0.075, 0.775, 0.075)/0.925 = 6.486, 67.027, 6.486 → floors 6, 67, 6 (79), and the
    /// one left goes to the largest remainder, the first of the two tied at 0.486: 7, 67, 6.
    #[test]
    fn an_empty_target_gives_its_share_to_the_others_and_never_fails() {
        let b = sampling_ratio(4, Some(1), 0.7);
        assert_eq!(batch_counts(&b, &[10, 10, 10, 0], 80), vec![7, 67, 6, 0]);
        // The focused target itself empty: uniform over the rest.
        assert_eq!(batch_counts(&b, &[10, 0, 10, 10], 80), vec![27, 0, 27, 26]);
        assert_eq!(batch_counts(&b, &[0, 0, 0, 0], 80), vec![0, 0, 0, 0]);
    }

    #[test]
    fn success_windows_keep_the_last_w_episodes() {
        let mut w = SuccessWindows::new(2, 4);
        for s in [true, true, false, false, false] {
            w.record(0, s);
        }
        // The window holds the last four: true, false, false, false.
        assert_eq!(w.rates(), vec![0.25, 0.0]);
    }

    /// Scores (0.9, 0.5, 0.0) against reference 1, τ = 0.1: logits 1, 5, 10; minus 10: −9, −5,
    /// 0; exp 0.00012341, 0.0067379, 1; sum 1.0068613; p = 0.00012257, 0.0066920, 0.9931855.
    #[test]
    fn a5c_favours_the_targets_furthest_below_reference() {
        let p = a5c_distribution(&[0.9, 0.5, 0.0], &[A5C_REFERENCE_SCORE; 3], A5C_TAU);
        assert!(
            close(&p, &[0.00012257, 0.0066920, 0.9931855], 1e-6),
            "{p:?}"
        );
    }

    #[test]
    fn gdan_samples_in_proportion_to_the_storage() {
        assert_eq!(
            proportional_ratio(&[30, 10, 0, 60]),
            vec![0.3, 0.1, 0.0, 0.6]
        );
        assert_eq!(proportional_ratio(&[0, 0]), vec![0.5, 0.5]);
    }
}

//! Success-rate statistics with 95 % confidence intervals.

/// The 95 % Wilson score interval of `successes` out of `trials` (Wilson, 1927). Unlike the
/// normal approximation it stays inside [0, 1] and is sensible for rates near 0, such as a
/// random agent's 0.2 % on hard targets. `(0, 1)` when there are no trials.
pub fn wilson_interval(successes: u64, trials: u64) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    const Z: f64 = 1.959_963_984_540_054;
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z * Z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 (or all) successes the bound is exactly 0 (or 1); rounding would leave 1e-19.
    let lo = if successes == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if successes == trials {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference values computed by hand from the formula with z = 1.959964:
    /// 10/100: p = 0.1, z²/n = 0.038415, centre = (0.1 + 0.0192073)/1.038415 = 0.114797,
    /// half = 1.959964/1.038415 · sqrt(0.0009 + 0.0000960) = 1.887452 · 0.031560 = 0.059568,
    /// so (0.055229, 0.174365).
    #[test]
    fn wilson_matches_a_hand_computed_case() {
        let (lo, hi) = wilson_interval(10, 100);
        assert!((lo - 0.055229).abs() < 2e-5, "{lo}");
        assert!((hi - 0.174365).abs() < 2e-5, "{hi}");
    }

    /// 0/1000: centre = (z²/2n)/(1+z²/n) = 0.0019208/1.0038415 = 0.0019134 = half, so the
    /// interval is [0, 0.0038268].
    #[test]
    fn wilson_handles_zero_successes_and_no_trials() {
        let (lo, hi) = wilson_interval(0, 1000);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.0038268).abs() < 2e-6, "{hi}");
        assert_eq!(wilson_interval(0, 0), (0.0, 1.0));
    }
}

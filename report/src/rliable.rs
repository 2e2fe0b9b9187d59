//! Comparing methods over few seeds as the field now does (Agarwal et al. 2021, "Deep
//! Reinforcement Learning at the Edge of the Statistical Precipice", and its `rliable`
//! library): the interquartile mean of the runs' scores, with a 95 % interval from a
//! stratified bootstrap (runs resampled with replacement within each task; here a task is a
//! map) and the percentile method.
//!
//! The definitions follow rliable's: the IQM is SciPy's `trim_mean(scores, 0.25)` over all
//! runs of all tasks (a quarter of the scores, rounded down, cut from each end), and the
//! interval is NumPy's linear-interpolation percentiles 2.5 and 97.5 of the statistic over the
//! bootstrap resamples.

use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

/// Resamples for an interval (rliable's default is 50,000; fewer move its ends by well under
/// a percentage point on the success rates here).
pub const REPS: usize = 20_000;

/// The interquartile mean: the mean of the scores left after a quarter of them (rounded down)
/// is cut from each end of their sorted order.
pub fn iqm(scores: &[f64]) -> f64 {
    let mut sorted: Vec<f64> = scores.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    let kept = &sorted[cut..sorted.len() - cut];
    kept.iter().sum::<f64>() / kept.len().max(1) as f64
}

/// The `q`-th percentile (0–100) of `values`, interpolated linearly between the order
/// statistics as NumPy's default does.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut sorted: Vec<f64> = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let at = q / 100.0 * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (at - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The IQM of `tasks` (each task's run scores) and its 95 % stratified-bootstrap interval
/// from `reps` resamples, seeded by `seed` so a summary is the same every time it is made.
pub fn iqm_interval(tasks: &[Vec<f64>], reps: usize, seed: u64) -> (f64, (f64, f64)) {
    let all: Vec<f64> = tasks.iter().flatten().copied().collect();
    let mut rng = Pcg64Mcg::new(u128::from(seed) << 1 | 1);
    let mut sample = Vec::with_capacity(all.len());
    let statistics: Vec<f64> = (0..reps)
        .map(|_| {
            sample.clear();
            for runs in tasks {
                resample(runs, &mut rng, &mut sample);
            }
            iqm(&sample)
        })
        .collect();
    (iqm(&all), interval(&statistics))
}

/// How much method `a`'s IQM lies above method `b`'s, `iqm(a) − iqm(b)`, and its 95 %
/// interval from `reps` resamples of each method's runs apart (the methods are the strata, as
/// rliable's comparisons of two algorithms resample each one's runs).
pub fn iqm_difference_interval(a: &[f64], b: &[f64], reps: usize, seed: u64) -> (f64, (f64, f64)) {
    let mut rng = Pcg64Mcg::new(u128::from(seed) << 1 | 1);
    let (mut sample_a, mut sample_b) = (Vec::with_capacity(a.len()), Vec::with_capacity(b.len()));
    let statistics: Vec<f64> = (0..reps)
        .map(|_| {
            sample_a.clear();
            sample_b.clear();
            resample(a, &mut rng, &mut sample_a);
            resample(b, &mut rng, &mut sample_b);
            iqm(&sample_a) - iqm(&sample_b)
        })
        .collect();
    (iqm(a) - iqm(b), interval(&statistics))
}

/// Draws `runs.len()` of `runs` with replacement onto `out`.
fn resample(runs: &[f64], rng: &mut Pcg64Mcg, out: &mut Vec<f64>) {
    for _ in 0..runs.len() {
        // The top bits of a 64-bit draw, scaled: unbiased to well below 2^-32 for the few runs
        // a task has.
        let k = ((rng.next_u64() >> 32) * runs.len() as u64) >> 32;
        out.push(runs[k as usize]);
    }
}

/// The percentile interval of bootstrap statistics: their 2.5th and 97.5th percentiles.
fn interval(statistics: &[f64]) -> (f64, f64) {
    (percentile(statistics, 2.5), percentile(statistics, 97.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worked by hand: of 1..8, two are cut from each end, leaving 3, 4, 5, 6 (mean 4.5); of
    /// four, one from each end; of two, none; of five, one (the middle three).
    #[test]
    fn the_iqm_cuts_a_quarter_from_each_end() {
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), 4.5);
        assert_eq!(iqm(&[1.0, 2.0, 3.0, 100.0]), 2.5);
        assert_eq!(iqm(&[0.2, 0.4]), 0.30000000000000004);
        assert_eq!(iqm(&[10.0, 0.0, 1.0, 2.0, 3.0]), 2.0);
    }

    /// NumPy's percentile of [1, 2, 3, 4]: 25 → index 0.75 → 1.75; 50 → 2.5; 100 → 4.
    #[test]
    fn percentiles_interpolate_as_numpy_does() {
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(percentile(&v, 25.0), 1.75);
        assert_eq!(percentile(&v, 50.0), 2.5);
        assert_eq!(percentile(&v, 100.0), 4.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
    }

    /// Seeds that agree give a point interval; two seeds at 0 and 1 resample to 0, ½ or 1
    /// with chances ¼, ½, ¼, so the interval is [0, 1] around an IQM of ½; tasks are
    /// resampled apart (two tasks of one constant run each have no spread at all).
    #[test]
    fn the_interval_comes_from_resampling_runs_within_tasks() {
        assert_eq!(iqm_interval(&[vec![0.3; 3]], 2_000, 1), (0.3, (0.3, 0.3)));
        let (point, (lo, hi)) = iqm_interval(&[vec![0.0, 1.0]], 2_000, 1);
        assert_eq!((point, lo, hi), (0.5, 0.0, 1.0));
        assert_eq!(
            iqm_interval(&[vec![0.0], vec![1.0]], 2_000, 1),
            (0.5, (0.5, 0.5))
        );
        // Five runs of one task: the interval lies inside the scores' range and holds the IQM.
        let runs = vec![0.1, 0.2, 0.25, 0.3, 0.6];
        let (point, (lo, hi)) = iqm_interval(&[runs], 5_000, 7);
        assert!((point - 0.25).abs() < 1e-12);
        assert!(
            0.1 <= lo && lo < point && point < hi && hi <= 0.6,
            "{lo} {hi}"
        );
    }

    /// Worked by hand: `a` = {0, 1} resamples to an IQM of 0, ½ or 1 with chances ¼, ½, ¼,
    /// and `b` = {½} always to ½, so the difference is 0 within [−½, ½]; with `b` = {0, 1} as
    /// well the difference runs from −1 to 1 (each end with chance 1/16, inside the 2.5 %
    /// tails); seeds that agree give a point.
    #[test]
    fn a_difference_resamples_each_methods_runs_apart() {
        assert_eq!(
            iqm_difference_interval(&[0.0, 1.0], &[0.5], 2_000, 1),
            (0.0, (-0.5, 0.5))
        );
        assert_eq!(
            iqm_difference_interval(&[0.0, 1.0], &[0.0, 1.0], 2_000, 1),
            (0.0, (-1.0, 1.0))
        );
        let (d, (lo, hi)) = iqm_difference_interval(&[0.3; 3], &[0.1; 2], 2_000, 1);
        assert!(
            (d - 0.2).abs() < 1e-12 && lo == d && hi == d,
            "{d} {lo} {hi}"
        );
    }
}

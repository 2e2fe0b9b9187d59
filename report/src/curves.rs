//! One run's evaluation curves as read from its directory (with how the run was made), and the
//! arithmetic on curves over seeds that the summary and the diagnostics share.
//!
//! Seeds are evaluated at checkpoints that need not line up, so each seed's curve is read
//! between its evaluations by linear interpolation (and not past its last one) before the mean
//! is taken.

use std::path::{Path, PathBuf};

use crate::error::ReportError;
use crate::figures::Table;
use proto::manifest::RunManifest;

/// One run's evaluation curve.
#[derive(Debug, Clone, PartialEq)]
pub struct RunCurve {
    /// The run directory.
    pub dir: PathBuf,
    /// Its map.
    pub map: String,
    /// Its method.
    pub method: String,
    /// Its seed.
    pub seed: u64,
    /// (updates, overall greedy success rate), in update order.
    pub overall: Vec<(f64, f64)>,
    /// (updates, mean greedy success rate over the hard targets); empty on maps without any.
    pub hard: Vec<(f64, f64)>,
    /// (target name, its (updates, greedy success rate) curve), in instruction order.
    pub targets: Vec<(String, Vec<(f64, f64)>)>,
    /// How the run was made.
    pub info: RunInfo,
}

/// How a run was made, from its `run.json`, `learner.json` and `learner.csv`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunInfo {
    /// The update budget.
    pub updates_budget: Option<u64>,
    /// The wall-clock limit (`none` for none).
    pub wall_clock: String,
    /// Actor processes.
    pub actors: Option<u64>,
    /// When it started (UTC).
    pub started: String,
    /// The machine, when the run recorded it.
    pub machine: Option<String>,
    /// Updates between checkpoints.
    pub checkpoint_every: Option<u64>,
    /// Seconds of training: between the learner's rows, without the gaps between parts.
    pub training_secs: Option<f64>,
    /// Whether the last part was a `--resume`: `run.json` then holds that part's budget and
    /// start.
    pub resumed: bool,
    /// Threads of the learner's matrix products (of the last part).
    pub learner_threads: Option<u32>,
    /// The commits the run's parts ran, first part first, as short hashes (none recorded by
    /// the bash launcher's runs).
    pub commits: Vec<String>,
    /// What the learner stepped with, its clip and AMSGrad's epsilon (`run.json`).
    pub gradients: Option<GradientSettings>,
    /// The engine the actors played in, `builtin` or `vizdoom`.
    pub engine: Option<String>,
}

/// A run's gradient settings, the ones `deploy/run.sh` takes as `--gradients`,
/// `--max-grad-norm` and `--adam-eps`.
#[derive(Debug, Clone, PartialEq)]
pub struct GradientSettings {
    /// `plain` or `authors`.
    pub kind: String,
    /// The clip's global norm, or `off`.
    pub max_grad_norm: String,
    /// AMSGrad's epsilon.
    pub adam_eps: f64,
}

impl RunInfo {
    fn read(dir: &Path, run: &RunManifest) -> RunInfo {
        let learner: serde_json::Value = std::fs::read_to_string(dir.join("learner.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        let training_secs = Table::read(&dir.join(proto::run_files::LEARNER_CSV))
            .ok()
            .and_then(|t| {
                let c = t.column("unix_time").ok()?;
                let times: Vec<f64> = t.rows().iter().map(|r| Table::number(r, c)).collect();
                Some(training_time(&times))
            });
        let mut commits: Vec<String> = Vec::new();
        for part in &run.parts {
            let short: String = part.commit.chars().take(7).collect();
            let short = if part.dirty { short + "+" } else { short };
            if commits.last() != Some(&short) {
                commits.push(short);
            }
        }
        RunInfo {
            updates_budget: Some(run.updates),
            wall_clock: run.wall_clock.clone(),
            actors: Some(u64::from(run.actors)),
            started: run.started.clone(),
            machine: (!run.machine.is_empty()).then(|| run.machine.clone()),
            checkpoint_every: learner["checkpoint_every"].as_u64(),
            training_secs,
            resumed: run.resumed,
            learner_threads: Some(run.learner_threads),
            commits,
            gradients: Some(GradientSettings {
                kind: run.gradients.clone(),
                max_grad_norm: run.max_grad_norm.clone(),
                adam_eps: run.adam_eps,
            }),
            engine: Some(run.env.clone()),
        }
    }
}

/// Seconds of training in a learner.csv's row times: the sum of the gaps between rows, less
/// the gaps of over a minute (the learner writes a row every 5 s, so a longer gap is a run
/// stopped and resumed later, not training).
pub fn training_time(times: &[f64]) -> f64 {
    times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|gap| (0.0..=60.0).contains(gap))
        .sum()
}

/// A curve's value at `x`: linear between its points, `None` before the first or after the
/// last.
pub fn value_at(curve: &[(f64, f64)], x: f64) -> Option<f64> {
    let (first, last) = (curve.first()?, curve.last()?);
    if x < first.0 || x > last.0 {
        return None;
    }
    for w in curve.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if x >= x0 && x <= x1 {
            return Some(if x1 > x0 {
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            } else {
                y1
            });
        }
    }
    Some(last.1)
}

/// Mean and sample standard deviation (0 for one value).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// Each update count of several seeds' curves (their union, in order) with the values of the
/// seeds whose curve covers it.
pub(crate) fn across_seeds<'a>(
    curves: &'a [&[(f64, f64)]],
) -> impl Iterator<Item = (f64, Vec<f64>)> + 'a {
    let mut xs: Vec<f64> = curves.iter().flat_map(|c| c.iter().map(|p| p.0)).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    xs.into_iter().filter_map(move |x| {
        let ys: Vec<f64> = curves.iter().filter_map(|c| value_at(c, x)).collect();
        (!ys.is_empty()).then_some((x, ys))
    })
}

/// The mean ± std curve of several seeds on the union of their update counts, each point over
/// the seeds whose curve covers it.
pub fn mean_std_curve(curves: &[&[(f64, f64)]]) -> Vec<(f64, f64, f64)> {
    across_seeds(curves)
        .map(|(x, ys)| {
            let (m, s) = mean_std(&ys);
            (x, m, s)
        })
        .collect()
}

/// The first update count at which `curve` reaches `rate` (interpolated between evaluations),
/// or `None` if it never does.
pub fn updates_to_reach(curve: &[(f64, f64)], rate: f64) -> Option<f64> {
    if let Some(&(x, y)) = curve.first()
        && y >= rate
    {
        return Some(x);
    }
    for w in curve.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if y1 >= rate && y0 < rate {
            return Some(x0 + (x1 - x0) * (rate - y0) / (y1 - y0));
        }
    }
    None
}

/// SEI of method A against baseline B (SPEC §6): `n_A / n_B`, the updates A needs to reach B's
/// best rate over the updates B needed. Below 1, A is more sample-efficient. `None` when A
/// never reaches it or B's best is 0.
pub fn sei(method: &[(f64, f64)], baseline: &[(f64, f64)]) -> Option<f64> {
    let best = baseline
        .iter()
        .map(|p| p.1)
        .fold(f64::NEG_INFINITY, f64::max);
    if best <= 0.0 {
        return None;
    }
    let n_b = updates_to_reach(baseline, best)?;
    let n_a = updates_to_reach(method, best)?;
    (n_b > 0.0).then(|| n_a / n_b)
}

/// Reads a run directory's method, map, seed and evaluation curve.
pub fn read_run(dir: &Path) -> Result<RunCurve, ReportError> {
    if !proto::manifest::manifest_path(dir).exists() {
        return Err(ReportError::NotARun {
            dir: dir.to_path_buf(),
        });
    }
    let run = RunManifest::read(dir)?;
    let (map, method, seed) = (run.map.clone(), run.method.clone(), run.seed);
    let eval = dir.join(proto::run_files::EVAL_CSV);
    if !eval.exists() {
        return Err(ReportError::NoEvaluation {
            dir: dir.to_path_buf(),
        });
    }
    let table = Table::read(&eval)?;
    let (u, sr) = (table.column("updates")?, table.column("success_rate")?);
    let map_name: proto::MapName = map.parse().map_err(|source| ReportError::UnknownMap {
        dir: dir.to_path_buf(),
        source,
    })?;
    let hard: Vec<usize> = map_name
        .targets()
        .iter()
        .filter(|t| t.difficulty == proto::Difficulty::Hard)
        .map(|t| table.column(&format!("sr_{}", t.class.name())))
        .collect::<Result<_, _>>()?;
    let columns: Vec<usize> = map_name
        .targets()
        .iter()
        .map(|t| table.column(&format!("sr_{}", t.class.name())))
        .collect::<Result<_, _>>()?;
    let mut targets: Vec<(String, Vec<(f64, f64)>)> = map_name
        .targets()
        .iter()
        .map(|t| (t.class.name().to_string(), Vec::new()))
        .collect();
    let mut overall = Vec::new();
    let mut hard_curve = Vec::new();
    for row in table.rows() {
        let x = Table::number(row, u);
        overall.push((x, Table::number(row, sr)));
        for ((_, curve), &column) in targets.iter_mut().zip(&columns) {
            curve.push((x, Table::number(row, column)));
        }
        if !hard.is_empty() {
            let h = hard.iter().map(|&c| Table::number(row, c)).sum::<f64>() / hard.len() as f64;
            hard_curve.push((x, h));
        }
    }
    overall.sort_by(|a, b| a.0.total_cmp(&b.0));
    hard_curve.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, curve) in &mut targets {
        curve.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Ok(RunCurve {
        dir: dir.to_path_buf(),
        info: RunInfo::read(dir, &run),
        map,
        method,
        seed,
        overall,
        hard: hard_curve,
        targets,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A resumed run's hours of training leave out the night between its parts.
    #[test]
    fn training_time_leaves_out_the_gaps_between_parts() {
        let times = [0.0, 5.0, 10.0, 15.0, 3_615.0, 3_620.0, 3_625.0];
        assert_eq!(training_time(&times), 25.0);
        assert_eq!(training_time(&[7.0]), 0.0);
    }

    #[test]
    fn curves_are_read_between_their_points_and_not_beyond() {
        let c = [(0.0, 0.0), (100.0, 0.5), (200.0, 0.5)];
        assert_eq!(value_at(&c, 50.0), Some(0.25));
        assert_eq!(value_at(&c, 150.0), Some(0.5));
        assert_eq!(value_at(&c, 250.0), None);
        assert_eq!(value_at(&c, -1.0), None);
    }

    /// Seeds evaluated at different updates: A at 0, 100, 200 with 0, 0.2, 0.4; B at 0, 50,
    /// 150 with 0, 0.3, 0.3. At 50: A reads 0.1 and B 0.3 → mean 0.2, std √((0.1² + 0.1²)/1)
    /// = 0.141421; at 200 only A covers it → 0.4 ± 0.
    #[test]
    fn the_mean_curve_interpolates_each_seed() {
        let a = [(0.0, 0.0), (100.0, 0.2), (200.0, 0.4)];
        let b = [(0.0, 0.0), (50.0, 0.3), (150.0, 0.3)];
        let m = mean_std_curve(&[&a, &b]);
        let at = |x: f64| m.iter().find(|p| p.0 == x).copied().unwrap();
        let (_, mean, std) = at(50.0);
        assert!((mean - 0.2).abs() < 1e-12 && (std - 0.141_421).abs() < 1e-6);
        assert_eq!(at(200.0), (200.0, 0.4, 0.0));
        let (m, sd) = mean_std(&[0.2, 0.4]);
        assert!((m - 0.3).abs() < 1e-12 && (sd - 0.141_421).abs() < 1e-6);
    }

    /// Baseline B: 0.1 at 100, 0.3 at 200 (its best), 0.25 at 300 → n_B = 200. Method A: 0.2 at
    /// 100, 0.4 at 150 → reaches 0.3 half way, at 125: SEI = 125 / 200 = 0.625. A method that
    /// never reaches 0.3 has no SEI.
    #[test]
    fn sei_is_the_ratio_of_updates_to_the_baselines_best() {
        let b = [(100.0, 0.1), (200.0, 0.3), (300.0, 0.25)];
        let a = [(100.0, 0.2), (150.0, 0.4)];
        assert_eq!(updates_to_reach(&b, 0.3), Some(200.0));
        assert_eq!(updates_to_reach(&a, 0.3), Some(125.0));
        assert_eq!(sei(&a, &b), Some(0.625));
        assert_eq!(sei(&[(100.0, 0.1), (200.0, 0.2)], &b), None);
        assert_eq!(sei(&a, &[(100.0, 0.0)]), None);
    }
}

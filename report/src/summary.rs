//! `actor summary`: the runs of an experiment, grouped by map and method, reduced to what the
//! paper reports: evaluation curves as mean ± std over seeds, the final success rate, the best
//! rate and when it was reached, and the sample-efficiency improvement (SEI) against a
//! baseline; with comparison figures, one curve per method. The runs' curves and the
//! arithmetic on them are module [`crate::curves`]'s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::curves::{
    RunCurve, across_seeds, mean_std, mean_std_curve, read_run, sei, updates_to_reach,
};
use crate::error::{ReportError, io};
use crate::plot::{Chart, Series};
use crate::rliable;
use serde::Serialize;

/// One method on one map, over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Seeds (runs) summarised.
    pub seeds: usize,
    /// Final success rate: mean and std over the seeds' last evaluations.
    pub final_success: (f64, f64),
    /// The same as rliable gives it: the IQM over the seeds and its 95 % stratified-bootstrap
    /// interval.
    pub final_iqm: (f64, (f64, f64)),
    /// Updates of those last evaluations (mean).
    pub final_updates: f64,
    /// Hard targets' final success rate, mean and std.
    pub final_hard_success: Option<(f64, f64)>,
    /// The best point of the mean curve: (rate, first updates reaching it).
    pub best: (f64, f64),
    /// SEI against the baseline (`n_method / n_baseline`), if defined.
    pub sei: Option<f64>,
    /// How far the final IQM lies above the baseline's, with its interval; `None` for the
    /// baseline itself or without one.
    pub against_baseline: Option<Against>,
    /// The mean ± std curve: (updates, mean, std).
    pub curve: Vec<(f64, f64, f64)>,
    /// The IQM curve with its interval: (updates, IQM, lower, upper).
    pub iqm_curve: Vec<(f64, f64, f64, f64)>,
    /// The same for the hard targets.
    pub hard_curve: Vec<(f64, f64, f64)>,
    /// Per target, in instruction order.
    pub targets: Vec<TargetSummary>,
}

/// A method's final IQM less the baseline's, each with its 95 % bootstrap interval (the two
/// methods' seeds resampled apart).
#[derive(Debug, Clone, Serialize)]
pub struct Against {
    /// Overall success.
    pub overall: (f64, (f64, f64)),
    /// The hard targets' mean success, on maps with hard targets.
    pub hard: Option<(f64, (f64, f64))>,
}

/// One target of one method, over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct TargetSummary {
    /// The target's class name.
    pub name: String,
    /// Final success: mean and std over the seeds' last evaluations.
    pub final_success: (f64, f64),
    /// The mean ± std curve: (updates, mean, std).
    pub curve: Vec<(f64, f64, f64)>,
}

/// Summarises the runs of one map; `baseline` names the method SEI is measured against.
pub fn summarise(runs: &[RunCurve], baseline: &str) -> Vec<MethodSummary> {
    let mut by: BTreeMap<&str, Vec<&RunCurve>> = BTreeMap::new();
    for r in runs {
        by.entry(r.method.as_str()).or_default().push(r);
    }
    let means: BTreeMap<&str, Vec<(f64, f64)>> = by
        .iter()
        .map(|(m, rs)| {
            let curves: Vec<&[(f64, f64)]> = rs.iter().map(|r| r.overall.as_slice()).collect();
            let mean = mean_std_curve(&curves)
                .into_iter()
                .map(|(x, m, _)| (x, m))
                .collect();
            (*m, mean)
        })
        .collect();
    // Each method's seeds' last evaluations: overall and on the hard targets.
    let last_evaluations: BTreeMap<&str, (Vec<f64>, Vec<f64>)> = by
        .iter()
        .map(|(m, rs)| {
            let last = |c: &[(f64, f64)]| c.last().map(|p| p.1);
            let overall = rs.iter().filter_map(|r| last(&r.overall)).collect();
            let hard = rs.iter().filter_map(|r| last(&r.hard)).collect();
            (*m, (overall, hard))
        })
        .collect();
    by.iter()
        .map(|(method, rs)| {
            let curves: Vec<&[(f64, f64)]> = rs.iter().map(|r| r.overall.as_slice()).collect();
            let hard: Vec<&[(f64, f64)]> = rs.iter().map(|r| r.hard.as_slice()).collect();
            let (finals, hard_finals) = &last_evaluations[method];
            let difference =
                |a: &[f64], b: &[f64]| rliable::iqm_difference_interval(a, b, rliable::REPS, 1);
            let against_baseline = last_evaluations
                .get(baseline)
                .filter(|_| *method != baseline)
                .map(|(base, base_hard)| Against {
                    overall: difference(finals, base),
                    hard: (!hard_finals.is_empty() && !base_hard.is_empty())
                        .then(|| difference(hard_finals, base_hard)),
                });
            let mean = &means[method];
            let best = mean.iter().fold(
                (f64::NEG_INFINITY, 0.0),
                |b, &(x, y)| {
                    if y > b.0 { (y, x) } else { b }
                },
            );
            MethodSummary {
                method: method.to_string(),
                seeds: rs.len(),
                final_success: mean_std(finals),
                final_iqm: rliable::iqm_interval(std::slice::from_ref(finals), rliable::REPS, 1),
                final_updates: rs
                    .iter()
                    .filter_map(|r| r.overall.last().map(|p| p.0))
                    .sum::<f64>()
                    / rs.len() as f64,
                final_hard_success: (!hard_finals.is_empty()).then(|| mean_std(hard_finals)),
                best,
                sei: means.get(baseline).and_then(|b| sei(mean, b)),
                against_baseline,
                curve: mean_std_curve(&curves),
                iqm_curve: iqm_curve(&curves),
                hard_curve: if hard.iter().all(|h| h.is_empty()) {
                    Vec::new()
                } else {
                    mean_std_curve(&hard)
                },
                targets: rs[0]
                    .targets
                    .iter()
                    .enumerate()
                    .map(|(x, (name, _))| {
                        let curves: Vec<&[(f64, f64)]> =
                            rs.iter().map(|r| r.targets[x].1.as_slice()).collect();
                        let finals: Vec<f64> = curves
                            .iter()
                            .filter_map(|c| c.last().map(|p| p.1))
                            .collect();
                        TargetSummary {
                            name: name.clone(),
                            final_success: mean_std(&finals),
                            curve: mean_std_curve(&curves),
                        }
                    })
                    .collect(),
            }
        })
        .collect()
}

/// A mean ± std curve: (updates, mean, std).
type Band = [(f64, f64, f64)];

fn band(name: &str, curve: &Band) -> Series {
    Series {
        name: name.to_string(),
        points: curve.iter().map(|p| (p.0, p.1)).collect(),
        band: Some(curve.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect()),
    }
}

/// The IQM curve of several seeds with its 95 % stratified-bootstrap interval, on the union
/// of their update counts (each point over the seeds whose curve covers it): (updates, IQM,
/// lower, upper).
pub fn iqm_curve(curves: &[&[(f64, f64)]]) -> Vec<(f64, f64, f64, f64)> {
    across_seeds(curves)
        .map(|(x, ys)| {
            let (m, (lo, hi)) = rliable::iqm_interval(&[ys], CURVE_REPS, x as u64);
            (x, m, lo, hi)
        })
        .collect()
}

/// Resamples per point of an IQM curve (fewer than a final number's: its ends are drawn).
const CURVE_REPS: usize = 2_000;

/// Writes `summary.json`, `comparison.png` and (on maps with hard targets) `hard_targets.png`
/// for one map into `out`; returns the markdown table of the map.
pub fn write_map(
    map: &str,
    summaries: &[MethodSummary],
    baseline: &str,
    out: &Path,
) -> Result<String, ReportError> {
    std::fs::create_dir_all(out).map_err(io("create", out))?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "map": map, "baseline": baseline, "methods": summaries,
    }))
    .expect("numbers and strings serialise");
    let path = out.join("summary.json");
    std::fs::write(&path, json + "\n").map_err(io("write", &path))?;
    let success_figure = |title: String, curve: &dyn Fn(&MethodSummary) -> &Band, file: &str| {
        Chart {
            title,
            x_label: "learner updates".into(),
            y_label: "success rate".into(),
            series: summaries
                .iter()
                .map(|s| band(&s.method, curve(s)))
                .collect(),
            y_range: Some((0.0, 1.0)),
        }
        .save(&out.join(file))
    };
    success_figure(
        format!("{map}: greedy success rate, mean and std over seeds"),
        &|s| &s.curve,
        "comparison.png",
    )?;
    Chart {
        title: format!("{map}: greedy success rate, IQM and 95 % bootstrap interval over seeds"),
        x_label: "learner updates".into(),
        y_label: "success rate".into(),
        series: summaries
            .iter()
            .map(|s| Series {
                name: s.method.clone(),
                points: s.iqm_curve.iter().map(|p| (p.0, p.1)).collect(),
                band: Some(s.iqm_curve.iter().map(|p| (p.2, p.3)).collect()),
            })
            .collect(),
        y_range: Some((0.0, 1.0)),
    }
    .save(&out.join("comparison_iqm.png"))?;
    if summaries.iter().any(|s| !s.hard_curve.is_empty()) {
        success_figure(
            format!("{map}: hard targets' greedy success rate"),
            &|s| &s.hard_curve,
            "hard_targets.png",
        )?;
    }
    let pct = |(m, s): (f64, f64)| format!("{:.1} ± {:.1} %", 100.0 * m, 100.0 * s);
    let interval = |(m, (lo, hi)): (f64, (f64, f64))| {
        format!("{:.1} % [{:.1}, {:.1}]", 100.0 * m, 100.0 * lo, 100.0 * hi)
    };
    let mut md = format!(
        "| method | seeds | updates (mean) | final success | final IQM [95 % CI] | final, hard targets | best (at updates) | updates to 45 % | updates to {baseline}'s best | SEI vs {baseline} |\n|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let base = summaries.iter().find(|s| s.method == baseline);
    let reached = |n: Option<f64>| n.map_or("not reached".to_string(), |n| format!("{n:.0}"));
    for s in summaries {
        let mean: Vec<(f64, f64)> = s.curve.iter().map(|&(x, y, _)| (x, y)).collect();
        md += &format!(
            "| {} | {} | {:.0} | {} | {} | {} | {:.1} % ({:.0}) | {} | {} | {} |\n",
            s.method,
            s.seeds,
            s.final_updates,
            pct(s.final_success),
            interval(s.final_iqm),
            s.final_hard_success.map_or("n/a".to_string(), pct),
            100.0 * s.best.0,
            s.best.1,
            reached(updates_to_reach(&mean, 0.45)),
            base.map_or("n/a".to_string(), |b| reached(paper_sei(s, b).0)),
            s.sei.map_or("undefined".to_string(), |v| format!("{v:.2}")),
        );
    }
    let differences: Vec<(&str, &Against)> = summaries
        .iter()
        .filter_map(|s| Some((s.method.as_str(), s.against_baseline.as_ref()?)))
        .collect();
    if !differences.is_empty() {
        let points = |(d, (lo, hi)): (f64, (f64, f64))| {
            format!("{:+.1} [{:+.1}, {:+.1}]", 100.0 * d, 100.0 * lo, 100.0 * hi)
        };
        md += &format!(
            "\nFinal IQM less {baseline}'s, in percentage points, with its 95 % interval (each \
             method's seeds resampled apart):\n\n| method | overall | hard targets |\n|---|---|---|\n"
        );
        for (method, d) in differences {
            md += &format!(
                "| {method} | {} | {} |\n",
                points(d.overall),
                d.hard.map_or("n/a".to_string(), points)
            );
        }
    }
    let names: Vec<&str> = summaries
        .first()
        .map(|s| s.targets.iter().map(|t| t.name.as_str()).collect())
        .unwrap_or_default();
    md += &format!(
        "\nFinal greedy success per target:\n\n| method | {} |\n|---|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    );
    for s in summaries {
        let cells: Vec<String> = s.targets.iter().map(|t| pct(t.final_success)).collect();
        md += &format!("| {} | {} |\n", s.method, cells.join(" | "));
    }
    for (x, name) in names.iter().enumerate() {
        success_figure(
            format!("{map}: {name}, greedy success rate"),
            &|s| &s.targets[x].curve,
            &target_figure(name),
        )?;
    }
    Ok(md)
}

/// The file name of a target's comparison figure.
fn target_figure(name: &str) -> String {
    format!("target_{}.png", name.to_lowercase())
}

/// Updates `method`'s mean curve needs to reach `baseline`'s best rate, and the SEI as the
/// paper's tables print it, `100 · n_baseline / n_method`; `None`s where undefined.
pub fn paper_sei(method: &MethodSummary, baseline: &MethodSummary) -> (Option<f64>, Option<f64>) {
    let points = |m: &MethodSummary| -> Vec<(f64, f64)> {
        m.curve.iter().map(|&(x, y, _)| (x, y)).collect()
    };
    let best = baseline.best.0;
    if best <= 0.0 {
        return (None, None);
    }
    let n_b = updates_to_reach(&points(baseline), best);
    let n_m = updates_to_reach(&points(method), best);
    let sei = match (n_b, n_m) {
        (Some(b), Some(m)) if m > 0.0 => Some(100.0 * b / m),
        _ => None,
    };
    (n_m, sei)
}

fn updates_text(n: f64) -> String {
    if n >= 1e5 {
        format!("{:.2} M", n / 1e6)
    } else {
        format!("{:.1} k", n / 1e3)
    }
}

/// The paper's Tables 1–4 in its layout, its numbers beside ours (from `by_map`'s summaries).
pub fn paper_tables(by_map: &BTreeMap<String, Vec<MethodSummary>>) -> String {
    let mut md = String::from(
        "\n## The paper's tables, our numbers beside them\n\n\
         SR is the greedy success rate of 500 episodes, mean ± std over seeds, at the end of \
         each run (the paper's at its full budget of about 2 M updates with 20 processes; \
         ours at the budget given beside it). \"updates\" is what a method's mean curve needs \
         to reach the table's baseline's best rate. SEI is printed as the paper's tables \
         print it, 100 · n_baseline / n_method (for example 1.96 M / 0.4 M = 490 %), the \
         inverse of SPEC §6's n_A / n_B used in the tables above.\n\n\
         Besides the budget, two settings may differ from the paper's; the last table gives \
         them per run. The gradients: the paper's code adds each worker's gradient to one of 20 \
         running sums, never zeroed, and steps with that sum clipped at 10 (`authors`); \
         `plain` steps with each episode's own gradient (docs/learning-check compares the \
         two). The engine: the paper's is ViZDoom; `builtin` is this project's simulator, \
         calibrated against it (docs/learning-check/simulators.md, docs/vizdoom).\n",
    );
    for table in crate::paper::TABLES {
        md += &format!("\n### Table {}: {}\n", table.number, table.caption);
        for block in table.blocks {
            let ours = by_map.get(block.map).map(Vec::as_slice).unwrap_or(&[]);
            let find = |m: Option<&str>| m.and_then(|m| ours.iter().find(|s| s.method == m));
            let base = find(table.baseline);
            md += &format!("\n{}\n\n", block.map);
            if table.baseline.is_some() {
                md += "| algorithm | SR % (paper) | SR % (here) | updates (paper) | updates (here) | SEI % (paper) | SEI % (here) |\n|---|---|---|---|---|---|---|\n";
            } else {
                md += "| algorithm | SR % (paper) | SR % (here) |\n|---|---|---|\n";
            }
            for r in block.rows {
                let here = find(Some(r.method));
                let sr = match here {
                    None => "not run".to_string(),
                    Some(h) => format!(
                        "{:.1} ± {:.1} ({} seed{} at {})",
                        100.0 * h.final_success.0,
                        100.0 * h.final_success.1,
                        h.seeds,
                        if h.seeds == 1 { "" } else { "s" },
                        updates_text(h.final_updates)
                    ),
                };
                let paper_sr = format!("{:.1} ± {:.1}", r.success.0, r.success.1);
                if table.baseline.is_none() {
                    md += &format!("| {} | {paper_sr} | {sr} |\n", r.label);
                    continue;
                }
                let (n, sei) = match (here, base) {
                    (Some(h), Some(b)) => {
                        let (n, sei) = paper_sei(h, b);
                        (
                            n.map_or("not reached".to_string(), updates_text),
                            sei.map_or("—".to_string(), |v| format!("{v:.1}")),
                        )
                    }
                    (Some(_), None) => ("no baseline run".to_string(), "—".to_string()),
                    (None, _) => ("—".to_string(), "—".to_string()),
                };
                md += &format!(
                    "| {} | {paper_sr} | {sr} | {} | {n} | {} | {sei} |\n",
                    r.label,
                    r.updates.map_or("-".to_string(), updates_text),
                    r.sei_percent.map_or("-".to_string(), |v| format!("{v:.2}")),
                );
            }
        }
    }
    md
}

/// How the runs were made: the machine, each run's budget and what it reached, and the
/// command that makes each again.
pub fn provenance(runs: &[&RunCurve], shown: &dyn Fn(&Path) -> String) -> String {
    let mut md = String::from(
        "\n## How these numbers were made\n\n\
         | run | method | seed | budget | reached | training time | actors | learner threads | gradients | engine | commit | started (UTC) | machine |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let i = &r.info;
        let budget = format!(
            "{} updates{}{}",
            i.updates_budget.map_or("?".to_string(), |u| u.to_string()),
            if i.wall_clock == "none" {
                String::new()
            } else {
                format!(" or {}", i.wall_clock)
            },
            if i.resumed {
                " (its last part, resumed)"
            } else {
                ""
            }
        );
        md += &format!(
            "| `{}` | {} | {} | {budget} | {} updates | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            shown(&r.dir),
            r.method,
            r.seed,
            r.overall.last().map_or(0.0, |p| p.0),
            i.training_secs
                .map_or("?".to_string(), |t| format!("{:.1} h", t / 3600.0)),
            i.actors.map_or("?".to_string(), |a| a.to_string()),
            i.learner_threads.map_or("?".to_string(), |t| t.to_string()),
            i.gradients.as_ref().map_or("?".to_string(), |g| format!(
                "{}, clip {}, ε {}",
                g.kind, g.max_grad_norm, g.adam_eps
            )),
            i.engine.as_deref().unwrap_or("?"),
            if i.commits.is_empty() {
                "not recorded".to_string()
            } else {
                i.commits.join(", ")
            },
            i.started,
            i.machine.as_deref().unwrap_or("not recorded"),
        );
    }
    md += "\nEach run again (the evaluator scores every checkpoint as it appears):\n\n```sh\n";
    for r in runs {
        let i = &r.info;
        let mut cmd = format!(
            "deploy/run.sh --map {} --method {} --seed {}",
            r.map, r.method, r.seed
        );
        if let Some(u) = i.updates_budget {
            cmd += &format!(" --updates {u}");
        }
        if i.wall_clock != "none" {
            cmd += &format!(" --wall-clock {}", i.wall_clock);
        }
        if let Some(a) = i.actors {
            cmd += &format!(" --actors {a}");
        }
        if let Some(c) = i.checkpoint_every {
            cmd += &format!(" --checkpoint-every {c}");
        }
        if i.resumed {
            // A resumed run keeps its own gradient settings and engine.
            cmd += &format!(" --run-dir {} --resume", shown(&r.dir));
            md +=
                "# the last part of a resumed run; the parts before it had budgets of their own\n";
        } else {
            if let Some(g) = &i.gradients {
                cmd += &format!(
                    " --gradients {} --max-grad-norm {} --adam-eps {}",
                    g.kind, g.max_grad_norm, g.adam_eps
                );
            }
            if let Some(engine) = i.engine.as_deref().filter(|&e| e != "builtin") {
                cmd += &format!(" --env {engine}");
            }
        }
        md += &format!("{cmd}\n");
    }
    md += "```\n";
    md
}

/// Summarises `runs` (run directories) map by map into `out/<map>/`, and writes the markdown of
/// all maps to `markdown` if given; returns that markdown.
pub fn run(
    dirs: &[PathBuf],
    baseline: &str,
    out: &Path,
    markdown: Option<&Path>,
) -> Result<String, ReportError> {
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    for d in dirs {
        match read_run(d) {
            Ok(r) => runs.push(r),
            Err(e) => skipped.push(e.to_string()),
        }
    }
    if runs.is_empty() {
        return Err(ReportError::NothingToSummarise {
            count: dirs.len(),
            skipped: skipped.join("; "),
        });
    }
    let mut maps: BTreeMap<String, Vec<RunCurve>> = BTreeMap::new();
    for r in runs {
        maps.entry(r.map.clone()).or_default().push(r);
    }
    // Paths in the markdown are relative to its folder when they lie under it.
    let base = markdown.and_then(Path::parent).map(Path::to_path_buf);
    let shown = |p: &Path| -> String {
        base.as_ref()
            .and_then(|b| p.strip_prefix(b).ok())
            .unwrap_or(p)
            .display()
            .to_string()
    };
    let command: Vec<String> = std::env::args().skip(1).collect();
    let mut md = format!(
        "# Results\n\nGenerated by `actor {}` on {}, from the runs' CSV files (the machine each \
         run trained on is in the last table).\n",
        command.join(" "),
        proto::manifest::this_machine()
    );
    let mut by_map = BTreeMap::new();
    for (map, runs) in &maps {
        let summaries = summarise(runs, baseline);
        let dir = out.join(map);
        let table = write_map(map, &summaries, baseline, &dir)?;
        by_map.insert(map.clone(), summaries);
        md += &format!(
            "\n## {map}\n\n{table}\nRuns: {}\n",
            runs.iter()
                .map(|r| format!("`{}` ({} seed {})", shown(&r.dir), r.method, r.seed))
                .collect::<Vec<_>>()
                .join(", ")
        );
        md += &format!("\n![comparison]({}/comparison.png)\n", shown(&dir));
        md += &format!("![comparison, IQM]({}/comparison_iqm.png)\n", shown(&dir));
        if dir.join("hard_targets.png").exists() {
            md += &format!("![hard targets]({}/hard_targets.png)\n", shown(&dir));
        }
        for (name, _) in &runs[0].targets {
            md += &format!("![{name}]({}/{})\n", shown(&dir), target_figure(name));
        }
        md += &crate::diagnostics::write(map, runs, &dir, &shown)?;
    }
    md += &paper_tables(&by_map);
    let all: Vec<&RunCurve> = maps.values().flatten().collect();
    md += &provenance(&all, &shown);
    if !skipped.is_empty() {
        md += &format!("\nNot summarised (no evaluation): {}\n", skipped.join("; "));
    }
    if let Some(path) = markdown {
        std::fs::write(path, &md).map_err(io("write", path))?;
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curves::{GradientSettings, RunInfo};

    fn method(name: &str, points: &[(f64, f64)]) -> MethodSummary {
        let run = RunCurve {
            dir: PathBuf::from(name),
            map: "studio-2n2h".into(),
            method: name.into(),
            seed: 1,
            overall: points.to_vec(),
            hard: Vec::new(),
            targets: Vec::new(),
            info: RunInfo::default(),
        };
        summarise(&[run], name).remove(0)
    }

    /// Two seeds of one method whose Card curves end at 0.2 (at 200) and 0.4 (at 300): Card's
    /// final is 0.3 ± 0.141421 (as in the_mean_curve_interpolates_each_seed), and its mean
    /// curve at 100 is the mean of 0.1 and 0.0.
    #[test]
    fn each_target_is_summarised_over_the_seeds() {
        let run = |seed, card: &[(f64, f64)]| RunCurve {
            dir: PathBuf::from(format!("s{seed}")),
            map: "studio-2n2h".into(),
            method: "lsa".into(),
            seed,
            overall: card.to_vec(),
            hard: Vec::new(),
            targets: vec![("Card".into(), card.to_vec())],
            info: RunInfo::default(),
        };
        let runs = [
            run(1, &[(100.0, 0.1), (200.0, 0.2)]),
            run(2, &[(100.0, 0.0), (300.0, 0.4)]),
        ];
        let s = summarise(&runs, "lsa").remove(0);
        let TargetSummary {
            name,
            final_success: (mean, std),
            curve,
        } = &s.targets[0];
        assert_eq!(name, "Card");
        assert!((mean - 0.3).abs() < 1e-12 && (std - 0.141_421).abs() < 1e-6);
        let (x, m, sd) = curve[0];
        assert!(x == 100.0 && (m - 0.05).abs() < 1e-12 && (sd - 0.070_710_678).abs() < 1e-9);
    }

    /// Worked by hand: `lsa`'s two seeds end at 0.2 and 0.4 (hard targets 0.1 and 0.3), the
    /// baseline's one at 0.3 (0.2). Resampling `lsa`'s seeds gives an IQM of 0.2, 0.3 or 0.4,
    /// so the difference is 0 within [−0.1, +0.1] (±10 points) on both; the baseline has none.
    #[test]
    fn each_method_is_set_against_the_baseline_with_an_interval() {
        let run = |method: &str, seed, overall: f64, hard: f64| RunCurve {
            dir: PathBuf::from(format!("{method}{seed}")),
            map: "studio-2n2h".into(),
            method: method.into(),
            seed,
            overall: vec![(100.0, 0.0), (200.0, overall)],
            hard: vec![(100.0, 0.0), (200.0, hard)],
            targets: Vec::new(),
            info: RunInfo::default(),
        };
        let runs = [
            run("gdan", 1, 0.3, 0.2),
            run("lsa", 1, 0.2, 0.1),
            run("lsa", 2, 0.4, 0.3),
        ];
        let summaries = summarise(&runs, "gdan");
        assert!(summaries[0].against_baseline.is_none());
        let d = summaries[1].against_baseline.as_ref().unwrap();
        let close = |(p, (lo, hi)): (f64, (f64, f64))| {
            p.abs() < 1e-12 && (lo + 0.1).abs() < 1e-12 && (hi - 0.1).abs() < 1e-12
        };
        assert!(close(d.overall), "{:?}", d.overall);
        assert!(close(d.hard.unwrap()), "{:?}", d.hard);
        let out = std::env::temp_dir().join(format!("lsa-against-{}", std::process::id()));
        let md = write_map("studio-2n2h", &summaries, "gdan", &out).unwrap();
        assert!(
            md.contains("| lsa | +0.0 [-10.0, +10.0] | +0.0 [-10.0, +10.0] |"),
            "{md}"
        );
        assert!(!md.contains("| gdan | +"), "{md}");
        std::fs::remove_dir_all(&out).unwrap();
    }

    /// A resumed run's row says its budget is its last part's, and its command resumes it.
    #[test]
    fn provenance_marks_a_resumed_run() {
        let run = RunCurve {
            dir: PathBuf::from("runs/r"),
            map: "studio-2n2h".into(),
            method: "lsa".into(),
            seed: 2,
            overall: vec![(60_000.0, 0.25)],
            hard: Vec::new(),
            targets: Vec::new(),
            info: RunInfo {
                updates_budget: Some(70_000),
                wall_clock: "52m".into(),
                actors: Some(4),
                resumed: true,
                training_secs: Some(5_400.0),
                learner_threads: Some(1),
                commits: vec!["4dbdedc".into(), "5539047+".into()],
                ..RunInfo::default()
            },
        };
        let md = provenance(&[&run], &|p: &Path| p.display().to_string());
        assert!(
            md.contains(
                "| 70000 updates or 52m (its last part, resumed) | 60000 updates | 1.5 h | 4 | 1 \
                 | ? | ? | 4dbdedc, 5539047+ |"
            ),
            "{md}"
        );
        assert!(
            md.contains(
                "deploy/run.sh --map studio-2n2h --method lsa --seed 2 --updates 70000 \
                 --wall-clock 52m --actors 4 --run-dir runs/r --resume\n"
            ),
            "{md}"
        );
    }

    /// A run's gradient settings and engine are in its row, and its command sets them, so that
    /// it runs again with them whatever the defaults have become.
    #[test]
    fn provenance_gives_the_gradient_settings_and_the_engine() {
        let run = RunCurve {
            dir: PathBuf::from("runs/v"),
            map: "studio".into(),
            method: "a3c".into(),
            seed: 1,
            overall: vec![(20_000.0, 0.5)],
            hard: Vec::new(),
            targets: Vec::new(),
            info: RunInfo {
                updates_budget: Some(20_000),
                wall_clock: "none".into(),
                gradients: Some(GradientSettings {
                    kind: "authors".into(),
                    max_grad_norm: "10".into(),
                    adam_eps: 1e-3,
                }),
                engine: Some("vizdoom".into()),
                ..RunInfo::default()
            },
        };
        let md = provenance(&[&run], &|p: &Path| p.display().to_string());
        assert!(
            md.contains("| authors, clip 10, ε 0.001 | vizdoom |"),
            "{md}"
        );
        assert!(
            md.contains(
                "deploy/run.sh --map studio --method a3c --seed 1 --updates 20000 \
                 --gradients authors --max-grad-norm 10 --adam-eps 0.001 --env vizdoom\n"
            ),
            "{md}"
        );
    }

    /// The paper's convention on the same made-up curves as below: baseline B's best 0.3 at
    /// 200, A reaches 0.3 at 125 → SEI 100 · 200 / 125 = 160 %; B against itself 100 %.
    #[test]
    fn the_papers_sei_is_the_inverse_ratio_in_percent() {
        let b = method("gdan", &[(100.0, 0.1), (200.0, 0.3), (300.0, 0.25)]);
        let a = method("lsa", &[(100.0, 0.2), (150.0, 0.4)]);
        assert_eq!(paper_sei(&a, &b), (Some(125.0), Some(160.0)));
        assert_eq!(paper_sei(&b, &b), (Some(200.0), Some(100.0)));
        let never = method("a3c", &[(100.0, 0.1)]);
        assert_eq!(paper_sei(&never, &b), (None, None));
    }

    /// The tables show the paper's rows whatever was run; ours where a method ran, "not run"
    /// where it did not, and no SEI without the table's baseline.
    #[test]
    fn paper_tables_put_our_numbers_beside_the_papers() {
        let mut by_map = BTreeMap::new();
        by_map.insert(
            "studio-2n2h".to_string(),
            vec![
                method("gdan", &[(100.0, 0.1), (200.0, 0.3), (300.0, 0.25)]),
                method("lsa", &[(100.0, 0.2), (150.0, 0.4)]),
                method("ngu", &[(100.0, 0.05), (300.0, 0.15)]),
            ],
        );
        let md = paper_tables(&by_map);
        for n in 1..=4 {
            assert!(md.contains(&format!("### Table {n}:")), "{md}");
        }
        // Table 2 (ablation): GDAN's final 25 % from one seed at 300 updates.
        assert!(
            md.contains("| A3C + SupCon (GDAN) | 44.0 ± 1.3 | 25.0 ± 0.0 (1 seed at 0.3 k) |"),
            "{md}"
        );
        assert!(
            md.contains("| + uniform sampling | 49.6 ± 7.1 | not run |"),
            "{md}"
        );
        // Table 3 measures SEI against A3C, which did not run here.
        assert!(
            md.contains("| + L-SA | 86.6 ± 1.5 | 40.0 ± 0.0 (1 seed at 0.1 k) | 0.40 M | no baseline run | 490.00 | — |"),
            "{md}"
        );
        // NGU's row of Table 3 (Studio-2N2H) from its run; Maze-2N2H's, with no run, "not run".
        assert!(
            md.contains("| + NGU | 45.0 ± 2.2 | 15.0 ± 0.0 (1 seed at 0.3 k) | 1.72 M |"),
            "{md}"
        );
        assert!(md.contains("| + NGU | 28.6 ± 2.2 | not run |"), "{md}");
    }
}

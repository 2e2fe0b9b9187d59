//! The L-SA diagnostics of an experiment, per method over its seeds (the paper's Figures 5, 6
//! and 9): from each run's `storage.csv`, each target's share of the goal storage, cumulative
//! sampling and querying ratios, sample richness and goal states collected per 10,000 updates
//! against learner updates; from its `eval.csv`, the value each checkpoint gives each target's
//! newest goal states.

use std::collections::BTreeMap;
use std::path::Path;

use proto::run_files::{EVAL_CSV, STORAGE_CSV};

use crate::curves::{RunCurve, mean_std_curve};
use crate::error::ReportError;
use crate::figures::{Table, column_series, grouped_series};
use crate::plot::{Chart, Series};

/// Points of a run's curve kept for averaging (the figures are 960 pixels wide).
const POINTS: usize = 400;

/// A diagnostic: its column, what the figure says it is, and whether it is a share (0 to 1).
struct Diagnostic {
    column: &'static str,
    title: &'static str,
    share: bool,
}

const FROM_STORAGE: [Diagnostic; 4] = [
    Diagnostic {
        column: "storage_share",
        title: "share of the goal storage",
        share: true,
    },
    Diagnostic {
        column: "sampling_ratio",
        title: "cumulative sampling ratio",
        share: true,
    },
    Diagnostic {
        column: "querying_ratio",
        title: "cumulative querying ratio",
        share: true,
    },
    Diagnostic {
        column: "richness",
        title: "sample richness",
        share: false,
    },
];

/// The goal-state values' figure's file stem.
const VALUES: &str = "goal_state_value";
/// The collection rate's figure's file stem, and its window in learner updates.
const COLLECTED: &str = "collected";
const WINDOW: f64 = 10_000.0;

/// The rate of a cumulative count per `window` updates: at each point at least `window` after
/// the first, the count's growth since the last point `window` or more before it, scaled to
/// `window`.
fn per_window(curve: &[(f64, f64)], window: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut j = 0;
    for &(u, c) in curve {
        if u - curve[0].0 < window {
            continue;
        }
        while curve[j + 1].0 <= u - window {
            j += 1;
        }
        let (u0, c0) = curve[j];
        out.push((u, (c - c0) / (u - u0) * window));
    }
    out
}

/// `curve` with at most about `POINTS` points, its first and last kept.
fn thinned(curve: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let every = curve.len().div_ceil(POINTS).max(1);
    let last = curve.len().saturating_sub(1);
    curve
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % every == 0 || *i == last)
        .map(|(_, p)| p)
        .collect()
}

/// Per target (in `names`' order), the mean ± std curve over `per_run`'s curves of it.
fn over_seeds(names: &[String], per_run: &[BTreeMap<String, Vec<(f64, f64)>>]) -> Vec<Series> {
    names
        .iter()
        .filter_map(|name| {
            let curves: Vec<&[(f64, f64)]> = per_run
                .iter()
                .filter_map(|run| run.get(name).map(Vec::as_slice))
                .collect();
            if curves.is_empty() {
                return None;
            }
            let band = mean_std_curve(&curves);
            Some(Series {
                name: name.clone(),
                points: band.iter().map(|p| (p.0, p.1)).collect(),
                band: Some(band.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect()),
            })
        })
        .collect()
}

/// The file name of `method`'s figure of `stem`.
pub fn figure(method: &str, stem: &str) -> String {
    format!("{method}_{stem}.png")
}

/// Draws each method's diagnostics of `runs` (one map's) into `out`; returns the markdown
/// section that shows them side by side, the figures' paths written with `shown`. Runs
/// without a `storage.csv` (or, for the values, an `eval.csv` with them) are left out of those
/// figures; a method none of whose runs has one gets none.
pub fn write(
    map: &str,
    runs: &[RunCurve],
    out: &Path,
    shown: &dyn Fn(&Path) -> String,
) -> Result<String, ReportError> {
    let names: Vec<String> = runs
        .first()
        .map(|r| r.targets.iter().map(|t| t.0.clone()).collect())
        .unwrap_or_default();
    let mut by: BTreeMap<&str, Vec<&RunCurve>> = BTreeMap::new();
    for r in runs {
        by.entry(r.method.as_str()).or_default().push(r);
    }
    // (row title, file stem) → the methods that have the figure.
    let mut rows: Vec<(String, &str, Vec<&str>)> = FROM_STORAGE
        .iter()
        .map(|d| (d.title.to_string(), d.column, Vec::new()))
        .chain([
            (
                "goal states collected per 10,000 updates".to_string(),
                COLLECTED,
                Vec::new(),
            ),
            (
                "value of the newest goal states".to_string(),
                VALUES,
                Vec::new(),
            ),
        ])
        .collect();
    for (method, runs) in &by {
        let storage: Vec<Table> = runs
            .iter()
            .filter(|r| r.dir.join(STORAGE_CSV).exists())
            .map(|r| Table::read(&r.dir.join(STORAGE_CSV)))
            .collect::<Result<_, _>>()?;
        for (k, d) in FROM_STORAGE.iter().enumerate() {
            let per_run: Vec<BTreeMap<String, Vec<(f64, f64)>>> = storage
                .iter()
                .map(|t| {
                    let series = grouped_series(t, "name", "learner_updates", d.column)?;
                    Ok(series
                        .into_iter()
                        .map(|s| (s.name, thinned(s.points)))
                        .collect())
                })
                .collect::<Result<_, ReportError>>()?;
            if per_run.is_empty() {
                continue;
            }
            Chart {
                title: format!("{map}, {method}: {}, mean and std over seeds", d.title),
                x_label: "learner updates".into(),
                y_label: d.title.into(),
                series: over_seeds(&names, &per_run),
                y_range: d.share.then_some((0.0, 1.0)),
            }
            .save(&out.join(figure(method, d.column)))?;
            rows[k].2.push(method);
        }
        // Files of the versions before the `collected` column have no collection rate.
        let per_run: Vec<BTreeMap<String, Vec<(f64, f64)>>> = storage
            .iter()
            .filter_map(|t| grouped_series(t, "name", "learner_updates", COLLECTED).ok())
            .map(|series| {
                series
                    .into_iter()
                    .map(|s| {
                        let counted: Vec<(f64, f64)> =
                            s.points.into_iter().filter(|p| p.1.is_finite()).collect();
                        (s.name, thinned(per_window(&counted, WINDOW)))
                    })
                    .filter(|(_, curve)| !curve.is_empty())
                    .collect::<BTreeMap<_, _>>()
            })
            .filter(|run| !run.is_empty())
            .collect();
        if !per_run.is_empty() {
            Chart {
                title: format!(
                    "{map}, {method}: goal states collected per 10,000 updates, mean and std over seeds"
                ),
                x_label: "learner updates".into(),
                y_label: "goal states".into(),
                series: over_seeds(&names, &per_run),
                y_range: None,
            }
            .save(&out.join(figure(method, COLLECTED)))?;
            rows[FROM_STORAGE.len()].2.push(method);
        }
        let mut per_run = Vec::new();
        for r in runs {
            let table = Table::read(&r.dir.join(EVAL_CSV))?;
            let columns: Vec<(String, String)> = names
                .iter()
                .filter(|n| table.column(&format!("v_{n}")).is_ok())
                .map(|n| (n.clone(), format!("v_{n}")))
                .collect();
            if columns.is_empty() {
                continue;
            }
            let pairs: Vec<(&str, &str)> = columns
                .iter()
                .map(|(n, c)| (n.as_str(), c.as_str()))
                .collect();
            let series = column_series(&table, "updates", &pairs)?;
            // Checkpoints evaluated before the snapshot held a target have no value for it.
            let run: BTreeMap<String, Vec<(f64, f64)>> = series
                .into_iter()
                .map(|s| {
                    let points = s.points.into_iter().filter(|p| p.1.is_finite()).collect();
                    (s.name, points)
                })
                .collect();
            per_run.push(run);
        }
        if !per_run.is_empty() {
            Chart {
                title: format!("{map}, {method}: value of each target's newest goal states, mean and std over seeds"),
                x_label: "learner updates".into(),
                y_label: "value".into(),
                series: over_seeds(&names, &per_run),
                y_range: None,
            }
            .save(&out.join(figure(method, VALUES)))?;
            rows[FROM_STORAGE.len() + 1].2.push(method);
        }
    }
    let methods: Vec<&str> = by.keys().copied().collect();
    if rows.iter().all(|r| r.2.is_empty()) {
        return Ok(String::new());
    }
    let mut md = format!(
        "\n### The L-SA diagnostics, per method (the paper's Figures 5, 6 and 9), mean and std \
         over seeds\n\n| | {} |\n|---|{}\n",
        methods.join(" | "),
        "---|".repeat(methods.len())
    );
    for (title, stem, have) in &rows {
        let cells: Vec<String> = methods
            .iter()
            .map(|m| {
                if have.contains(m) {
                    format!("![{m}: {title}]({})", shown(&out.join(figure(m, stem))))
                } else {
                    "–".to_string()
                }
            })
            .collect();
        md += &format!("| {title} | {} |\n", cells.join(" | "));
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worked by hand: counts 0, 10, 30, 30, 70 at 0, 5k, 10k, 15k, 20k updates give, per 10k
    /// updates, 30 at 10k (since 0), 20 at 15k (since 5k) and 40 at 20k (since 10k); uneven
    /// spacing scales: 12 more over the 12k since the last point 10k back is 10 per 10k.
    #[test]
    fn collection_rates_are_per_window() {
        let counts = [
            (0.0, 0.0),
            (5e3, 10.0),
            (1e4, 30.0),
            (1.5e4, 30.0),
            (2e4, 70.0),
        ];
        assert_eq!(
            per_window(&counts, 1e4),
            vec![(1e4, 30.0), (1.5e4, 20.0), (2e4, 40.0)]
        );
        let uneven = [(0.0, 0.0), (2e3, 3.0), (1.4e4, 15.0)];
        assert_eq!(per_window(&uneven, 1e4), vec![(1.4e4, 10.0)]);
        assert!(per_window(&[(0.0, 1.0), (5e3, 2.0)], 1e4).is_empty());
    }

    /// A long curve keeps about `POINTS` points, its ends included; a short one all.
    #[test]
    fn long_curves_are_thinned_to_their_ends() {
        let long: Vec<(f64, f64)> = (0..1001).map(|i| (i as f64, 0.0)).collect();
        let kept = thinned(long);
        assert!(kept.len() <= POINTS + 1, "{}", kept.len());
        assert_eq!((kept[0].0, kept.last().unwrap().0), (0.0, 1000.0));
        let short = vec![(0.0, 1.0), (5.0, 2.0)];
        assert_eq!(thinned(short.clone()), short);
    }

    /// Two seeds of one target, read 0.2 and 0.4 at both ends: the mean is 0.3, the band
    /// ± 0.1414 (the sample std of 0.2 and 0.4); a target only one seed has is its curve.
    #[test]
    fn each_target_is_averaged_over_the_seeds_that_have_it() {
        let run =
            |card: f64| BTreeMap::from([("Card".to_string(), vec![(0.0, card), (10.0, card)])]);
        let mut third = run(0.2);
        third.insert("Skull".to_string(), vec![(0.0, 0.5), (10.0, 0.7)]);
        let names = vec!["Card".to_string(), "Skull".to_string(), "Bonus".to_string()];
        let series = over_seeds(&names, &[run(0.4), third]);
        assert_eq!(series.len(), 2, "Bonus has no curve");
        assert!((series[0].points[1].1 - 0.3).abs() < 1e-12);
        let (lo, hi) = series[0].band.as_ref().unwrap()[0];
        assert!((hi - lo - 2.0 * 0.02f64.sqrt()).abs() < 1e-12);
        assert_eq!(series[1].points, vec![(0.0, 0.5), (10.0, 0.7)]);
    }
}

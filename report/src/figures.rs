//! The figures of a run directory, drawn from its CSV files into `plots/`: the L-SA diagnostics
//! of `storage.csv` (per target against learner updates: training success rate, storage share,
//! cumulative sampling and querying ratios, sample richness), and the learner's and the
//! evaluation's curves when `learner.csv` and `eval.csv` are there.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{ReportError, io};
use crate::plot::{Chart, Series};
use proto::run_files::{EVAL_CSV, LEARNER_CSV, PLOTS_DIR, STORAGE_CSV};

/// A CSV file read by column name.
pub struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// Reads a CSV file by column name (a last row cut short by a writer that is still
    /// running is left out).
    pub fn read(path: &Path) -> Result<Table, ReportError> {
        let csv_error = |source| ReportError::Csv {
            path: path.to_path_buf(),
            source,
        };
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .from_path(path)
            .map_err(csv_error)?;
        let header: Vec<String> = reader
            .headers()
            .map_err(csv_error)?
            .iter()
            .map(str::to_string)
            .collect();
        if header.iter().all(String::is_empty) {
            return Err(ReportError::Empty {
                path: path.to_path_buf(),
            });
        }
        let mut rows: Vec<Vec<String>> = Vec::new();
        for record in reader.records() {
            rows.push(
                record
                    .map_err(csv_error)?
                    .iter()
                    .map(str::to_string)
                    .collect(),
            );
        }
        if rows.last().is_some_and(|r| r.len() != header.len()) {
            rows.pop();
        }
        Ok(Table { header, rows })
    }

    /// A table of `header` and `rows` (read elsewhere, as by [`crate::tail::Tail`]).
    pub fn new(header: Vec<String>, rows: Vec<Vec<String>>) -> Table {
        Table { header, rows }
    }

    /// The index of column `name`.
    pub fn column(&self, name: &str) -> Result<usize, ReportError> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| ReportError::NoColumn {
                column: name.to_string(),
                columns: self.header.join(", "),
            })
    }

    /// The column names.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The rows.
    pub fn rows(&self) -> &[Vec<String>] {
        &self.rows
    }

    /// Column `col` of `row` as a number (NaN when it is not one).
    pub fn number(row: &[String], col: usize) -> f64 {
        row[col].parse().unwrap_or(f64::NAN)
    }
}

/// One series per value of `group`'s column, of `y` against `x`.
pub fn grouped_series(
    table: &Table,
    group: &str,
    x: &str,
    y: &str,
) -> Result<Vec<Series>, ReportError> {
    let (g, xi, yi) = (table.column(group)?, table.column(x)?, table.column(y)?);
    let mut by: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut order = Vec::new();
    for row in table.rows() {
        let key = row[g].clone();
        if !by.contains_key(&key) {
            order.push(key.clone());
        }
        by.entry(key)
            .or_default()
            .push((Table::number(row, xi), Table::number(row, yi)));
    }
    Ok(order
        .into_iter()
        .map(|name| Series {
            points: by.remove(&name).unwrap_or_default(),
            name,
            band: None,
        })
        .collect())
}

/// Draws every figure the run directory has data for; returns the files written.
pub fn draw_all(run_dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let plots = run_dir.join(PLOTS_DIR);
    std::fs::create_dir_all(&plots).map_err(io("create", &plots))?;
    let mut written = Vec::new();
    if run_dir.join(STORAGE_CSV).exists() {
        written.extend(storage_figures(run_dir, &plots)?);
    }
    if run_dir.join(LEARNER_CSV).exists() {
        written.extend(learner_figures(run_dir, &plots)?);
    }
    if run_dir.join(EVAL_CSV).exists() {
        written.extend(eval_figures(run_dir, &plots)?);
    }
    Ok(written)
}

/// One series per column of `table`, against column `x`.
pub fn column_series(
    table: &Table,
    x: &str,
    columns: &[(&str, &str)],
) -> Result<Vec<Series>, ReportError> {
    let xi = table.column(x)?;
    columns
        .iter()
        .map(|(name, column)| {
            let yi = table.column(column)?;
            Ok(Series {
                name: name.to_string(),
                points: table
                    .rows()
                    .iter()
                    .map(|r| (Table::number(r, xi), Table::number(r, yi)))
                    .collect(),
                band: None,
            })
        })
        .collect()
}

/// The learner's losses, policy entropy, speed, policy lag and (from learners with gradient
/// workers) gradient staleness against updates; for an NGU run
/// also its intrinsic reward and its two losses.
pub fn learner_figures(run_dir: &Path, plots: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let table = Table::read(&run_dir.join(LEARNER_CSV))?;
    let mut written = Vec::new();
    for (file, title, y_label, columns) in [
        (
            "learner_losses.png",
            "learner losses (mean per update)",
            "loss",
            &[
                ("value", "loss_value"),
                ("policy", "loss_policy"),
                ("supcon", "loss_supcon"),
            ][..],
        ),
        (
            "policy_entropy.png",
            "policy entropy per agent step, nats (uniform over 3 actions: 1.099)",
            "nats",
            &[("entropy", "entropy_per_step")][..],
        ),
        (
            "learner_speed.png",
            "learner updates per second",
            "updates/s",
            &[("updates/s", "episodes_per_s")][..],
        ),
        (
            "policy_lag.png",
            "policy lag (learner version - behaviour version)",
            "weights versions",
            &[("mean", "policy_lag_mean"), ("max", "policy_lag_max")][..],
        ),
        (
            "gradient_staleness.png",
            "gradient staleness (version applied to - version computed on)",
            "weights versions",
            &[
                ("mean", "gradient_staleness_mean"),
                ("max", "gradient_staleness_max"),
            ][..],
        ),
        (
            "ngu_intrinsic_reward.png",
            "ngu: intrinsic reward per episode (before the 0.3 weight)",
            "reward",
            &[("intrinsic", "intrinsic_reward")][..],
        ),
        (
            "ngu_losses.png",
            "ngu losses (mean per update)",
            "loss",
            &[("inverse dynamics", "loss_inverse"), ("rnd", "loss_rnd")][..],
        ),
    ] {
        // A column older learners did not write (`entropy_per_step`), or that only NGU runs
        // fill: no figure without values.
        let filled = |column: &str| {
            table
                .column(column)
                .is_ok_and(|c| table.rows().iter().any(|r| Table::number(r, c).is_finite()))
        };
        if !filled(columns[0].1) {
            continue;
        }
        let chart = Chart {
            title: title.into(),
            x_label: "learner updates".into(),
            y_label: y_label.into(),
            series: column_series(&table, "updates", columns)?,
            y_range: None,
        };
        let path = plots.join(file);
        chart.save(&path)?;
        written.push(path);
    }
    Ok(written)
}

/// Greedy success of each evaluated checkpoint, overall and per target; and, once evaluations
/// hold them, the value of each target's newest goal states (the paper's figures 6 and 13).
pub fn eval_figures(run_dir: &Path, plots: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let table = Table::read(&run_dir.join(EVAL_CSV))?;
    let targets: Vec<(String, String)> = table
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("sr_"))
        .map(|name| (name.to_string(), format!("sr_{name}")))
        .collect();
    let mut columns = vec![("overall", "success_rate")];
    columns.extend(targets.iter().map(|(n, c)| (n.as_str(), c.as_str())));
    let chart = Chart {
        title: "greedy success rate of each checkpoint".into(),
        x_label: "learner updates".into(),
        y_label: "success rate".into(),
        series: column_series(&table, "updates", &columns)?,
        y_range: Some((0.0, 1.0)),
    };
    let path = plots.join("eval_success.png");
    chart.save(&path)?;
    let mut written = vec![path];
    let values: Vec<(String, String)> = table
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("v_"))
        .map(|name| (name.to_string(), format!("v_{name}")))
        .collect();
    let columns: Vec<(&str, &str)> = values
        .iter()
        .map(|(n, c)| (n.as_str(), c.as_str()))
        .collect();
    let series = column_series(&table, "updates", &columns)?;
    if series
        .iter()
        .any(|s| s.points.iter().any(|p| p.1.is_finite()))
    {
        let chart = Chart {
            title: "value of each target's newest 10 goal states".into(),
            x_label: "learner updates".into(),
            y_label: "value".into(),
            series,
            y_range: None,
        };
        let path = plots.join("goal_state_values.png");
        chart.save(&path)?;
        written.push(path);
    }
    Ok(written)
}

/// The storage diagnostics, one figure per measure, one line per target.
pub fn storage_figures(run_dir: &Path, plots: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let table = Table::read(&run_dir.join(STORAGE_CSV))?;
    let mut written = Vec::new();
    for (column, title, y_label, range) in [
        (
            "success_rate",
            "training success rate per target (last W episodes)",
            "success rate",
            Some((0.0, 1.0)),
        ),
        (
            "storage_share",
            "share of the goal storage",
            "share",
            Some((0.0, 1.0)),
        ),
        (
            "sampling_ratio",
            "cumulative sampling ratio (share of supcon stacks)",
            "ratio",
            Some((0.0, 1.0)),
        ),
        (
            "querying_ratio",
            "cumulative querying ratio (share of training episodes)",
            "ratio",
            Some((0.0, 1.0)),
        ),
        (
            "richness",
            "sample richness M/k",
            "collected / sampled",
            None,
        ),
    ] {
        let chart = Chart {
            title: title.into(),
            x_label: "learner updates".into(),
            y_label: y_label.into(),
            series: grouped_series(&table, "name", "learner_updates", column)?,
            y_range: range,
        };
        let path = plots.join(format!("{column}.png"));
        chart.save(&path)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use proto::rows::{StorageRow, header};

    use super::*;

    /// A storage.csv of two reports for two targets gives five figures, and each figure's
    /// series are the targets with their two points; with eval.csv's two (success, and the
    /// goal-state values, Skull's first missing), seven.
    #[test]
    fn storage_csv_becomes_five_figures_with_a_line_per_target() {
        let dir = std::env::temp_dir().join(format!("lsa-figures-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let header = header::<StorageRow>();
        let rows = [
            "1.0,0,10,0,Card,6,0.6,0.5,0.5,2.0,0.1,none",
            "1.0,0,10,1,Skull,4,0.4,0.5,0.5,2.0,0.0,none",
            "2.0,50,20,0,Card,12,0.6,0.4,0.5,1.5,0.2,Skull",
            "2.0,50,20,1,Skull,8,0.4,0.6,0.5,1.0,0.05,Skull",
            "2.0,50,20,1,Sku", // cut short by a writer still running
        ];
        std::fs::write(
            dir.join(STORAGE_CSV),
            format!("{header}\n{}\n", rows.join("\n")),
        )
        .unwrap();
        let table = Table::read(&dir.join(STORAGE_CSV)).unwrap();
        let series = grouped_series(&table, "name", "learner_updates", "success_rate").unwrap();
        assert_eq!(series.len(), 2);
        assert_eq!(series[1].name, "Skull");
        assert_eq!(series[1].points, vec![(0.0, 0.0), (50.0, 0.05)]);
        std::fs::write(
            dir.join(EVAL_CSV),
            "updates,episodes,success_rate,ci_low,ci_high,sr_Card,sr_Skull,v_Card,v_Skull\n\
             5000,500,0.1,0.08,0.13,0.2,0.0,0.41,\n10000,500,0.3,0.26,0.34,0.5,0.1,0.52,0.07\n",
        )
        .unwrap();
        let eval = Table::read(&dir.join(EVAL_CSV)).unwrap();
        let curves = column_series(
            &eval,
            "updates",
            &[("overall", "success_rate"), ("Skull", "sr_Skull")],
        )
        .unwrap();
        assert_eq!(curves[1].points, vec![(5000.0, 0.0), (10000.0, 0.1)]);
        let written = draw_all(&dir).unwrap();
        assert_eq!(written.len(), 7);
        assert!(written[6].ends_with("goal_state_values.png"));
        for path in written {
            let img = image::open(&path).unwrap();
            assert_eq!(
                (img.width(), img.height()),
                (960, 560),
                "{}",
                path.display()
            );
        }
        let err = grouped_series(&table, "name", "updates", "success_rate").unwrap_err();
        assert!(err.to_string().contains("no column `updates`"), "{err}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// learner.csv gives four figures, and a run of an NGU learner with gradient workers (its
    /// staleness, intrinsic reward and losses filled) three more; one of a run made before `entropy_per_step` (the column removed)
    /// gives the other three, and no error.
    #[test]
    fn learner_figures_draw_entropy_where_the_column_is() {
        let dir = std::env::temp_dir().join(format!("lsa-learner-figs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let header = "updates,episodes_per_s,loss_value,loss_policy,entropy,entropy_per_step,\
                      loss_supcon,policy_lag_mean,policy_lag_max";
        std::fs::write(
            dir.join(LEARNER_CSV),
            format!(
                "{header}\n10,5.0,1.0,0.5,20.0,1.09,,2.0,3\n20,5.5,0.8,0.4,19.0,1.07,3.9,2.5,4\n"
            ),
        )
        .unwrap();
        let names = |written: Vec<PathBuf>| -> Vec<String> {
            written
                .iter()
                .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
                .collect()
        };
        let written = names(learner_figures(&dir, &dir).unwrap());
        assert_eq!(
            written,
            [
                "learner_losses.png",
                "policy_entropy.png",
                "learner_speed.png",
                "policy_lag.png"
            ]
        );
        std::fs::write(
            dir.join(LEARNER_CSV),
            format!(
                "{header},intrinsic_reward,loss_inverse,loss_rnd,gradient_staleness_mean,\
                 gradient_staleness_max\n\
                 10,5.0,1.0,0.5,20.0,1.09,,2.0,3,650.5,1.05,0.002,0.9,1\n"
            ),
        )
        .unwrap();
        let written = names(learner_figures(&dir, &dir).unwrap());
        assert_eq!(
            written[4..],
            [
                "gradient_staleness.png",
                "ngu_intrinsic_reward.png",
                "ngu_losses.png"
            ]
        );
        let old_header = header.replace("entropy_per_step,", "");
        std::fs::write(
            dir.join(LEARNER_CSV),
            format!("{old_header}\n10,5.0,1.0,0.5,20.0,,2.0,3\n"),
        )
        .unwrap();
        let written = names(learner_figures(&dir, &dir).unwrap());
        assert_eq!(
            written,
            ["learner_losses.png", "learner_speed.png", "policy_lag.png"]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}

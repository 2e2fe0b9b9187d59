//! The rows of a run's CSV files, typed: what the learner, the storage daemon and the
//! evaluator write, and what the reports read back, through the `csv` crate and serde.
//!
//! - [`LearnerRow`]: `learner.csv`, one row every few seconds;
//! - [`StorageRow`]: `storage.csv`, one row per target per daemon report;
//! - [`EvalRow`]: `eval.csv`, one row per evaluated checkpoint, with a success-rate and a
//!   goal-state-value column per target of the map (named after it, so its header is made
//!   by [`EvalRow::header`] rather than by serde).
//!
//! Numbers are rounded to the decimals people read ([`rounded`]) before they are stored, so
//! a cell is `0.624`, not `0.6240000000000001`. Readers take columns by name: a file written by
//! an older version, with fewer columns, still reads ([`crate::run_files::upgrade_csv_columns`]
//! gives it the new ones before a writer appends to it).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::MapName;

/// A row of `learner.csv`: the learner's counters and the means over the updates since the
/// previous row. `entropy` is the policy's entropy summed over an episode's steps (mean per
/// update); `entropy_per_step` is the mean per agent step, at most ln 3 = 1.0986 nats, where a
/// policy that has learned nothing stays.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerRow {
    /// Seconds since the Unix epoch.
    pub unix_time: f64,
    /// Updates done.
    pub updates: u64,
    /// Episodes trained on.
    pub episodes: u64,
    /// Version of the weights last broadcast.
    pub weights_version: u64,
    /// Training episodes per second.
    pub episodes_per_s: f64,
    /// Environment steps per second.
    pub env_steps_per_s: f64,
    /// The whole loss.
    pub loss_total: f64,
    /// Its policy-gradient part.
    pub loss_policy: f64,
    /// Its value part.
    pub loss_value: f64,
    /// Entropy per episode.
    pub entropy: f64,
    /// Entropy per agent step.
    #[serde(default)]
    pub entropy_per_step: Option<f64>,
    /// The SupCon loss; empty while it is off (no update of the interval had a batch).
    #[serde(default)]
    pub loss_supcon: Option<f64>,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Mean policy lag of the episodes (weight versions behind).
    pub policy_lag_mean: f64,
    /// Largest policy lag.
    pub policy_lag_max: u64,
    /// Share of the training episodes that succeeded.
    pub training_success: f64,
    /// Share of the updates with a SupCon batch.
    #[serde(default)]
    pub supcon_share: Option<f64>,
    /// Milliseconds per update.
    #[serde(default)]
    pub update_ms: Option<f64>,
    /// `--method ngu`: the intrinsic reward r_i summed over an episode (before β), mean over
    /// the interval's episodes; empty for every other method.
    #[serde(default)]
    pub intrinsic_reward: Option<f64>,
    /// `--method ngu`: the inverse-dynamics loss (cross-entropy per transition).
    #[serde(default)]
    pub loss_inverse: Option<f64>,
    /// `--method ngu`: the RND predictor's loss (squared error per frame and output).
    #[serde(default)]
    pub loss_rnd: Option<f64>,
    /// Mean gradient staleness of the updates: the weights version a gradient was applied to
    /// minus the version it was computed on (0 with one gradient worker, at most K − 1 with K).
    #[serde(default)]
    pub gradient_staleness_mean: Option<f64>,
    /// Largest gradient staleness.
    #[serde(default)]
    pub gradient_staleness_max: Option<u64>,
}

/// A row of `storage.csv`: one target's L-SA statistics (SPEC §5) at one report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StorageRow {
    /// Seconds since the Unix epoch.
    pub unix_time: f64,
    /// The learner's updates as the daemon last heard.
    pub learner_updates: u64,
    /// Goal states in the storage, all targets.
    pub goal_states: u64,
    /// The target's index on the map.
    pub target: usize,
    /// Its name.
    pub name: String,
    /// Its goal states in the storage.
    pub stored: u64,
    /// Its share of the storage.
    pub storage_share: f64,
    /// Its cumulative sampling ratio.
    pub sampling_ratio: f64,
    /// Its cumulative querying ratio.
    pub querying_ratio: f64,
    /// Its sample richness.
    pub richness: f64,
    /// Its recent training success rate.
    pub success_rate: f64,
    /// The name of the target adaptive sampling focuses on, or `none`.
    pub focused: String,
    /// Its goal states collected since the run began (empty in files of the versions before).
    #[serde(default)]
    pub collected: Option<u64>,
}

/// A row of `eval.csv`: one checkpoint's greedy evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalRow {
    /// The checkpoint's updates.
    pub updates: u64,
    /// Greedy episodes played.
    pub episodes: u64,
    /// Share of them that succeeded.
    pub success_rate: f64,
    /// Lower end of its 95 % Wilson interval.
    pub ci_low: f64,
    /// Upper end.
    pub ci_high: f64,
    /// Success rate per target, in the map's order (columns `sr_<name>`).
    pub target_success: Vec<f64>,
    /// Value of each target's newest goal states, when the snapshot had them (`v_<name>`).
    pub goal_state_values: Vec<Option<f64>>,
}

impl EvalRow {
    /// The header of `eval.csv` on `map`.
    pub fn header(map: MapName) -> String {
        let names = || map.targets().iter().map(|t| t.class.name());
        ["updates", "episodes", "success_rate", "ci_low", "ci_high"]
            .map(str::to_string)
            .into_iter()
            .chain(names().map(|n| format!("sr_{n}")))
            .chain(names().map(|n| format!("v_{n}")))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// The header serde gives rows of type `R` (`R::default()` stands in for a row).
pub fn header<R: Serialize + Default>() -> String {
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer
        .serialize(R::default())
        .expect("a row type of this module serialises");
    let bytes = writer.into_inner().expect("writing to memory");
    let text = String::from_utf8(bytes).expect("CSV of UTF-8 names");
    text.lines().next().unwrap_or_default().to_string()
}

/// `rows` as complete CSV lines, without a header.
pub fn lines<R: Serialize>(rows: &[R]) -> Result<Vec<u8>, csv::Error> {
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    for row in rows {
        writer.serialize(row)?;
    }
    writer.into_inner().map_err(|e| e.into_error().into())
}

/// `x` rounded to `decimals` decimals (so it prints short); NaN and infinities unchanged.
pub fn rounded(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    if x.is_finite() {
        (x * scale).round() / scale
    } else {
        x
    }
}

/// Why a run's CSV file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("cannot read {}: {source}", path.display())]
pub struct ReadError {
    /// The file.
    pub path: std::path::PathBuf,
    /// What the `csv` crate said (the line is in it).
    pub source: csv::Error,
}

/// The rows of the CSV file `path` as `R`, by column name. A last row cut short (a writer that
/// is still running, or one stopped mid-write by an older version) is left out; any other bad
/// row is an error naming its line.
pub fn read<R: DeserializeOwned>(path: &std::path::Path) -> Result<Vec<R>, ReadError> {
    let error = |source| ReadError {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(error)?;
    let width = reader.headers().map_err(error)?.len();
    let records: Vec<csv::StringRecord> =
        reader.records().collect::<Result<_, _>>().map_err(error)?;
    let headers = reader.headers().map_err(error)?.clone();
    let last = records.len().saturating_sub(1);
    records
        .iter()
        .enumerate()
        .filter(|(i, r)| !(*i == last && r.len() != width))
        .map(|(_, r)| r.deserialize(Some(&headers)).map_err(error))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The headers the files have always had, written out by hand.
    #[test]
    fn headers_are_the_files_columns() {
        assert_eq!(
            header::<LearnerRow>(),
            "unix_time,updates,episodes,weights_version,episodes_per_s,env_steps_per_s,\
             loss_total,loss_policy,loss_value,entropy,entropy_per_step,loss_supcon,grad_norm,\
             policy_lag_mean,policy_lag_max,training_success,supcon_share,update_ms,\
             intrinsic_reward,loss_inverse,loss_rnd,gradient_staleness_mean,\
             gradient_staleness_max"
        );
        assert_eq!(
            header::<StorageRow>(),
            "unix_time,learner_updates,goal_states,target,name,stored,storage_share,\
             sampling_ratio,querying_ratio,richness,success_rate,focused,collected"
        );
        assert_eq!(
            EvalRow::header(MapName::Studio2N2H),
            "updates,episodes,success_rate,ci_low,ci_high,sr_Card,sr_Armor,sr_Skull,sr_Bonus,\
             v_Card,v_Armor,v_Skull,v_Bonus"
        );
    }

    /// An eval row is its fixed cells, then one success rate and one value per target, a
    /// missing value an empty cell; numbers print as short as they were rounded.
    #[test]
    fn an_eval_row_is_one_line_of_cells() {
        let row = EvalRow {
            updates: 7,
            episodes: 4,
            success_rate: 0.5,
            ci_low: rounded(0.150_05, 4),
            ci_high: 0.85,
            target_success: vec![1.0, 0.0],
            goal_state_values: vec![Some(-0.25), None],
        };
        let text = String::from_utf8(lines(&[row]).unwrap()).unwrap();
        assert_eq!(text, "7,4,0.5,0.1501,0.85,1.0,0.0,-0.25,\n");
    }

    /// Rows read back by name, from a file whose columns are in another order and that lacks
    /// the newer optional ones; a half-written last line is left out.
    #[test]
    fn rows_read_by_name_and_a_cut_last_line_is_skipped() {
        let path = std::env::temp_dir().join(format!("proto-rows-{}.csv", std::process::id()));
        std::fs::write(
            &path,
            "name,target,unix_time,learner_updates,goal_states,stored,storage_share,\
             sampling_ratio,querying_ratio,richness,success_rate,focused\n\
             Card,0,1.5,10,3,2,0.6667,0.5,0.25,1.0,0.1,none\n\
             Skull,2,1.5,10,3,1,0.3333,0.5",
        )
        .unwrap();
        let rows: Vec<StorageRow> = read(&path).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].name, "Card");
        assert_eq!(rows[0].target, 0);
        assert_eq!(rows[0].stored, 2);
        assert_eq!(rows[0].focused, "none");
        std::fs::write(
            &path,
            "unix_time,updates,episodes,weights_version,episodes_per_s,env_steps_per_s,\
             loss_total,loss_policy,loss_value,entropy,loss_supcon,grad_norm,policy_lag_mean,\
             policy_lag_max,training_success\n\
             1.0,5,6,7,1.5,30.0,0.5,0.1,0.4,2.0,,8.0,1.5,3,0.25\n",
        )
        .unwrap();
        let rows: Vec<LearnerRow> = read(&path).unwrap();
        assert_eq!(rows[0].updates, 5);
        assert_eq!(rows[0].loss_supcon, None);
        assert_eq!(rows[0].entropy_per_step, None);
        assert_eq!(rows[0].policy_lag_max, 3);
        #[derive(Debug, Deserialize)]
        struct Pair {
            updates: u64,
            episodes: u64,
        }
        std::fs::write(&path, "updates,episodes\n5,6\n").unwrap();
        let pairs: Vec<Pair> = read(&path).unwrap();
        assert_eq!((pairs[0].updates, pairs[0].episodes), (5, 6));
        std::fs::write(&path, "updates,episodes\n5,x\n6,7\n").unwrap();
        let error = read::<Pair>(&path).unwrap_err().to_string();
        assert!(
            error.contains("proto-rows") && error.contains("line: 2"),
            "{error}"
        );
        std::fs::remove_file(path).unwrap();
    }
}

//! `actor eval`: a checkpoint's greedy success rate, as the authors' GDAN code measures it.
//!
//! Episodes with uniformly random instructions, actions the arg-max of the policy's logits.
//! Episode `i` is seeded by (seed, i) — its start, the targets' places and its instruction —
//! so every checkpoint of a run is scored on the same episodes and two scores differ only by
//! the policy. Episodes are played `batch` at a time through one batched forward pass.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use candle_core::{Device, Tensor};
use model::{LstmState, Policy};
use proto::rollout::Outcome;
use proto::rows::{EvalRow, rounded};
use proto::run_files::{latest_checkpoint, updates_of};
use proto::{Action, MapName, STACK_BYTES};
use serde::Serialize;

use crate::stats::wilson_interval;
use crate::world::World;
use sim::{Env, seeded_rng, uniform_index};

/// The score of one target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetScore {
    /// Instruction index.
    pub target: usize,
    /// Class name.
    pub name: String,
    /// `normal` or `hard`.
    pub difficulty: String,
    /// Episodes with this instruction.
    pub episodes: u64,
    /// Of which reached the target.
    pub successes: u64,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// 95 % Wilson interval.
    pub ci95: (f64, f64),
    /// The policy's mean value of the target's newest goal states in the run's storage
    /// snapshot ([`goal_state_values`]); `None` without any.
    pub goal_state_value: Option<f64>,
}

/// A checkpoint's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The map.
    pub map: String,
    /// The checkpoint file.
    pub checkpoint: PathBuf,
    /// Learner updates behind it.
    pub updates: u64,
    /// Episodes played.
    pub episodes: u64,
    /// Of which succeeded.
    pub successes: u64,
    /// Overall success rate.
    #[serde(rename = "overall_success_rate")]
    pub success_rate: f64,
    /// 95 % Wilson interval.
    pub ci95: (f64, f64),
    /// Per target.
    pub targets: Vec<TargetScore>,
}

/// Finds the checkpoint to evaluate: `PATH`, or the run's newest with `latest`.
pub fn resolve_checkpoint(run_dir: &Path, which: &str) -> Result<PathBuf> {
    if which != "latest" {
        let path = PathBuf::from(which);
        if !path.exists() {
            bail!("no checkpoint {}", path.display());
        }
        return Ok(path);
    }
    if !run_dir.is_dir() {
        bail!("no run directory {}", run_dir.display());
    }
    match latest_checkpoint(run_dir)? {
        Some((_, path)) => Ok(path),
        None => bail!(
            "{} holds no checkpoint yet (the learner writes one every --checkpoint-every updates \
             and when it stops)",
            run_dir.display()
        ),
    }
}

/// Loads the policy of a checkpoint for acting, with its map and the updates behind it (from
/// its name, as the evaluator counts them, or else from the file).
pub fn load_policy(path: &Path) -> Result<(Policy, MapName, u64)> {
    let trained = model::checkpoint::load_policy(path, &Device::Cpu)?;
    let updates = updates_of(path).unwrap_or(trained.counters.updates);
    Ok((trained.policy, trained.map, updates))
}

/// (instruction, success) of each episode played, in episode order.
pub type Outcomes = Vec<(usize, bool)>;

/// Plays `episodes` greedy episodes of `map` with `policy` in the built-in simulator.
pub fn play_greedy(
    policy: &Policy,
    map: MapName,
    episodes: u64,
    seed: u64,
    batch: usize,
) -> Result<Outcomes> {
    let mut pool: Vec<Env> = (0..batch).map(|_| Env::new(map, seed)).collect();
    play_greedy_watched(policy, map, episodes, seed, &mut pool, &mut |_, _, _| {})
}

/// [`play_greedy`] in any [`World`], as many episodes at a time as `pool` has worlds, calling
/// `watch(episode, world, outcome)` after each episode's reset and after each of its steps
/// (with the outcome on the step that ends it).
pub fn play_greedy_watched<W: World>(
    policy: &Policy,
    map: MapName,
    episodes: u64,
    seed: u64,
    pool: &mut [W],
    watch: &mut dyn FnMut(u64, &W, Option<Outcome>),
) -> Result<Outcomes> {
    assert!(!pool.is_empty(), "at least one world");
    let device = Device::Cpu;
    let n_targets = map.targets().len();
    let config = policy.config().clone();
    let mut results = Vec::with_capacity(episodes as usize);
    let mut first = 0u64;
    while first < episodes {
        let count = (episodes - first).min(pool.len() as u64) as usize;
        let envs = &mut pool[..count];
        let mut instructions = Vec::with_capacity(count);
        for (k, env) in envs.iter_mut().enumerate() {
            let i = first + k as u64;
            env.reseed(seed, i);
            let mut rng = seeded_rng(seed, (1 << 40) | i);
            let instruction = uniform_index(&mut rng, n_targets);
            env.reset(instruction)?;
            watch(i, env, None);
            instructions.push(instruction as u32);
        }
        let mut h = vec![0f32; count * config.lstm];
        let mut c = vec![0f32; count * config.lstm];
        let mut outcome: Vec<Option<Outcome>> = vec![None; count];
        loop {
            let active: Vec<usize> = (0..count).filter(|&k| outcome[k].is_none()).collect();
            if active.is_empty() {
                break;
            }
            let b = active.len();
            let mut stacks = Vec::with_capacity(b * STACK_BYTES);
            let (mut hb, mut cb) = (Vec::with_capacity(b * config.lstm), Vec::new());
            for &k in &active {
                stacks.extend_from_slice(envs[k].observation());
                hb.extend_from_slice(&h[k * config.lstm..(k + 1) * config.lstm]);
                cb.extend_from_slice(&c[k * config.lstm..(k + 1) * config.lstm]);
            }
            let which: Vec<u32> = active.iter().map(|&k| instructions[k]).collect();
            let out = policy.step(
                &Tensor::from_vec(stacks, (b, 16, 42, 42), &device)?,
                &Tensor::from_vec(which, b, &device)?,
                &LstmState {
                    h: Tensor::from_vec(hb, (b, config.lstm), &device)?,
                    c: Tensor::from_vec(cb, (b, config.lstm), &device)?,
                },
            )?;
            let logits = out.logits.to_vec2::<f32>()?;
            let hn = out.state.h.to_vec2::<f32>()?;
            let cn = out.state.c.to_vec2::<f32>()?;
            for (i, &k) in active.iter().enumerate() {
                h[k * config.lstm..(k + 1) * config.lstm].copy_from_slice(&hn[i]);
                c[k * config.lstm..(k + 1) * config.lstm].copy_from_slice(&cn[i]);
                let best = (0..logits[i].len())
                    .max_by(|&a, &b| logits[i][a].total_cmp(&logits[i][b]))
                    .expect("three logits");
                let action = Action::from_index(best).expect("action index");
                outcome[k] = envs[k].step(action)?.outcome;
                watch(first + k as u64, &envs[k], outcome[k]);
            }
        }
        for k in 0..count {
            results.push((
                instructions[k] as usize,
                outcome[k] == Some(Outcome::Success),
            ));
        }
        first += count as u64;
    }
    Ok(results)
}

/// Goal states per target whose value an evaluation reports, as in the paper's figures 6 and 13.
pub const VALUE_GOAL_STATES: usize = 10;

/// The policy's value of the newest `per_target` goal states of each target in the run's
/// goal-storage snapshot, averaged per target: each stack is fed with its own target as the
/// instruction and a fresh LSTM state, as if the episode began there. `None` for a target with
/// no goal state; all `None` while the run has no snapshot yet.
pub fn goal_state_values(
    policy: &Policy,
    run_dir: &Path,
    map: MapName,
    per_target: usize,
) -> Result<Vec<Option<f64>>> {
    let n = map.targets().len();
    if !proto::snapshot::exists(run_dir) {
        return Ok(vec![None; n]);
    }
    let newest = proto::snapshot::newest_goal_states(run_dir, per_target)?;
    if newest.map != map.as_str() {
        bail!(
            "the goal storage of {} is of map {}, the checkpoint of {map}",
            run_dir.display(),
            newest.map
        );
    }
    let device = Device::Cpu;
    let lstm = policy.config().lstm;
    newest
        .stacks
        .iter()
        .enumerate()
        .map(|(x, stacks)| {
            if stacks.is_empty() {
                return Ok(None);
            }
            let b = stacks.len();
            let out = policy.step(
                &Tensor::from_vec(stacks.concat(), (b, 16, 42, 42), &device)?,
                &Tensor::from_vec(vec![x as u32; b], b, &device)?,
                &LstmState {
                    h: Tensor::zeros((b, lstm), candle_core::DType::F32, &device)?,
                    c: Tensor::zeros((b, lstm), candle_core::DType::F32, &device)?,
                },
            )?;
            let values = out.value.to_vec1::<f32>()?;
            Ok(Some(
                values.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64,
            ))
        })
        .collect()
}

/// Scores `results` per target and overall; `values` are the targets' goal-state values.
pub fn score(
    map: MapName,
    checkpoint: &Path,
    updates: u64,
    results: &[(usize, bool)],
    values: &[Option<f64>],
) -> Evaluation {
    let specs = map.targets();
    let targets: Vec<TargetScore> = specs
        .iter()
        .enumerate()
        .map(|(x, spec)| {
            let episodes = results.iter().filter(|r| r.0 == x).count() as u64;
            let successes = results.iter().filter(|r| r.0 == x && r.1).count() as u64;
            TargetScore {
                target: x,
                name: spec.class.name().to_string(),
                difficulty: spec.difficulty.name().to_string(),
                episodes,
                successes,
                success_rate: if episodes == 0 {
                    0.0
                } else {
                    successes as f64 / episodes as f64
                },
                ci95: wilson_interval(successes, episodes),
                goal_state_value: values.get(x).copied().flatten(),
            }
        })
        .collect();
    let episodes = results.len() as u64;
    let successes = results.iter().filter(|r| r.1).count() as u64;
    Evaluation {
        map: map.to_string(),
        checkpoint: checkpoint.to_path_buf(),
        updates,
        episodes,
        successes,
        success_rate: successes as f64 / episodes.max(1) as f64,
        ci95: wilson_interval(successes, episodes),
        targets,
    }
}

impl Evaluation {
    /// A table for people.
    pub fn to_table(&self) -> String {
        let mut out = format!(
            "{} after {} updates ({}): {:.1}% of {} greedy episodes [{:.1}, {:.1}]\n",
            self.map,
            self.updates,
            self.checkpoint.display(),
            100.0 * self.success_rate,
            self.episodes,
            100.0 * self.ci95.0,
            100.0 * self.ci95.1
        );
        out += &format!(
            "{:<10} {:>7} {:>9} {:>10} {:>9}  {:<14} {:>10}\n",
            "target", "kind", "episodes", "successes", "success", "95% interval", "goal value"
        );
        for t in &self.targets {
            out += &format!(
                "{:<10} {:>7} {:>9} {:>10} {:>8.1}%  {:<14} {:>10}\n",
                t.name,
                t.difficulty,
                t.episodes,
                t.successes,
                100.0 * t.success_rate,
                format!("[{:.1}, {:.1}]", 100.0 * t.ci95.0, 100.0 * t.ci95.1),
                t.goal_state_value
                    .map_or("-".to_string(), |v| format!("{v:.4}"))
            );
        }
        out
    }

    /// This evaluation as a row of `eval.csv`.
    pub fn csv_row(&self) -> EvalRow {
        EvalRow {
            updates: self.updates,
            episodes: self.episodes,
            success_rate: rounded(self.success_rate, 4),
            ci_low: rounded(self.ci95.0, 4),
            ci_high: rounded(self.ci95.1, 4),
            target_success: self
                .targets
                .iter()
                .map(|t| rounded(t.success_rate, 4))
                .collect(),
            goal_state_values: self
                .targets
                .iter()
                .map(|t| t.goal_state_value.map(|v| rounded(v, 5)))
                .collect(),
        }
    }
}

/// Appends `evaluation` to the run's `eval.csv`, creating it with its header, or first giving
/// an older file the columns it lacks.
pub fn record(run_dir: &Path, map: MapName, evaluation: &Evaluation) -> Result<()> {
    let path = run_dir.join(proto::run_files::EVAL_CSV);
    let (mut csv, upgraded) = proto::run_files::continue_csv(&path, &EvalRow::header(map))?;
    if upgraded {
        tracing::info!("{}: added the columns of this version", path.display());
    }
    csv.append_rows(&[evaluation.csv_row()])?;
    Ok(())
}

/// [`goal_state_values`] of the run, or none with a warning when its snapshot cannot be read:
/// the success rates are the evaluation, the values an extra.
pub fn values_or_warn(policy: &Policy, run_dir: &Path, map: MapName) -> Vec<Option<f64>> {
    goal_state_values(policy, run_dir, map, VALUE_GOAL_STATES).unwrap_or_else(|e| {
        tracing::warn!("no goal-state values this evaluation: {e:#}");
        vec![None; map.targets().len()]
    })
}

/// The update counts already in the run's `eval.csv`.
pub fn recorded_updates(run_dir: &Path) -> Result<Vec<u64>> {
    #[derive(serde::Deserialize)]
    struct Updates {
        updates: u64,
    }
    let path = run_dir.join(proto::run_files::EVAL_CSV);
    if !path.exists() {
        return Ok(Vec::new());
    }
    let rows: Vec<Updates> = proto::rows::read(&path)?;
    Ok(rows.into_iter().map(|r| r.updates).collect())
}

/// Evaluates, oldest first, every checkpoint of the run that `eval.csv` does not hold yet
/// (found by the update count in its name, so an evaluated checkpoint is never opened again),
/// `play`ing its `episodes` greedy episodes and appending each result; with `watch`, keeps
/// looking every 5 s until `stop` says so. Returns the evaluations made.
pub fn evaluate_all(
    run_dir: &Path,
    episodes: u64,
    watch: bool,
    stop: &dyn Fn() -> bool,
    play: &mut dyn FnMut(&Policy, MapName) -> Result<Outcomes>,
) -> Result<Vec<Evaluation>> {
    let mut made = Vec::new();
    loop {
        let done = recorded_updates(run_dir)?;
        for (updates, path) in proto::run_files::list_checkpoints(run_dir)? {
            if done.contains(&updates) {
                continue;
            }
            if stop() {
                return Ok(made);
            }
            let (policy, map, updates) = load_policy(&path)?;
            let results = play(&policy, map)?;
            let values = values_or_warn(&policy, run_dir, map);
            let evaluation = score(map, &path, updates, &results, &values);
            record(run_dir, map, &evaluation)?;
            tracing::info!(
                "checkpoint of {updates} updates: {:.1}% of {episodes} greedy episodes ({})",
                100.0 * evaluation.success_rate,
                evaluation
                    .targets
                    .iter()
                    .map(|t| format!("{} {:.0}%", t.name, 100.0 * t.success_rate))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            made.push(evaluation);
        }
        if !watch {
            return Ok(made);
        }
        for _ in 0..50 {
            if stop() {
                return Ok(made);
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }
}

#[cfg(test)]
mod tests {
    use model::{ModelConfig, SeededInit};

    use super::*;

    /// Four results on Studio-2N2H: Card 1 of 2, Skull 1 of 1, Armor 0 of 1 → 2 of 4 overall;
    /// Bonus has no episode (rate 0, interval [0, 1]).
    #[test]
    fn scores_count_per_target_and_overall() {
        let results = [(0, true), (0, false), (2, true), (1, false)];
        let values = [Some(0.5), None, Some(-0.25), None];
        let e = score(MapName::Studio2N2H, Path::new("c"), 7, &results, &values);
        assert_eq!((e.episodes, e.successes, e.success_rate), (4, 2, 0.5));
        let t = &e.targets;
        assert_eq!(
            (t[0].episodes, t[0].successes, t[0].success_rate),
            (2, 1, 0.5)
        );
        assert_eq!(
            (t[2].name.as_str(), t[2].difficulty.as_str()),
            ("Skull", "hard")
        );
        assert_eq!((t[3].episodes, t[3].ci95), (0, (0.0, 1.0)));
        let row = e.csv_row();
        assert_eq!((row.updates, row.episodes, row.success_rate), (7, 4, 0.5));
        assert_eq!(row.target_success, [0.5, 0.0, 1.0, 0.0]);
        assert_eq!(row.goal_state_values, [Some(0.5), None, Some(-0.25), None]);
        assert_eq!(t[2].goal_state_value, Some(-0.25));
    }

    /// An eval.csv of the version before the goal-state values (9 columns) gains the four
    /// value columns, empty in its rows, before a new row is appended; one with a column this
    /// version does not write is refused and left as it is.
    #[test]
    fn an_older_eval_csv_gains_the_value_columns() {
        let dir = std::env::temp_dir().join(format!("lsa-upgrade-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(proto::run_files::EVAL_CSV);
        std::fs::write(
            &path,
            "updates,episodes,success_rate,ci_low,ci_high,sr_Card,sr_Armor,sr_Skull,sr_Bonus\n\
             2500,500,0.0100,0.0040,0.0230,0.0400,0.0000,0.0000,0.0000\n",
        )
        .unwrap();
        let map = MapName::Studio2N2H;
        let values = [Some(0.25), None, None, None];
        let e = score(map, Path::new("c"), 5000, &[(0, true)], &values);
        record(&dir, map, &e).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], EvalRow::header(map));
        assert_eq!(
            lines[1],
            "2500,500,0.0100,0.0040,0.0230,0.0400,0.0000,0.0000,0.0000,,,,"
        );
        assert!(lines[2].starts_with("5000,1,1.0,") && lines[2].ends_with(",0.25,,,"));
        assert_eq!(recorded_updates(&dir).unwrap(), [2500, 5000]);

        std::fs::write(&path, "updates,episodes,mood\n1,1,good\n").unwrap();
        let err = record(&dir, map, &e).unwrap_err().to_string();
        assert!(err.contains("a column `mood`"), "{err}");
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "updates,episodes,mood\n1,1,good\n"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// The same seed gives the same instructions and episodes whatever the batch size: a
    /// fresh network is scored identically played 1 or 7 at a time.
    #[test]
    fn batching_does_not_change_the_episodes() {
        let policy = Policy::new(
            &ModelConfig::paper(4),
            SeededInit::inference_builder(3, &Device::Cpu),
        )
        .unwrap();
        let one = play_greedy(&policy, MapName::Studio2N2H, 12, 5, 1).unwrap();
        let seven = play_greedy(&policy, MapName::Studio2N2H, 12, 5, 7).unwrap();
        assert_eq!(one, seven);
        let instructions: Vec<usize> = one.iter().map(|r| r.0).collect();
        assert!(
            instructions.iter().any(|&x| x != instructions[0]),
            "instructions vary"
        );
    }
}

//! `storage-daemon inspect RUN_DIR`: what a run's snapshot holds, read without a daemon.

use std::fmt::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde_json::json;

use crate::config::DaemonConfig;
use crate::snapshot;
use crate::state::State;
use proto::run_files::DAEMON_JSON;

/// Reads the run's configuration and snapshot.
pub fn load(run_dir: &Path) -> Result<State> {
    let config_path = run_dir.join(DAEMON_JSON);
    if !run_dir.is_dir() {
        bail!("no run directory {}", run_dir.display());
    }
    let text = std::fs::read_to_string(&config_path)
        .with_context(|| format!("cannot read {}", config_path.display()))?;
    let config: DaemonConfig = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a daemon configuration", config_path.display()))?;
    if !snapshot::exists(run_dir) {
        bail!(
            "{} holds no {} yet (the daemon writes one every {} s and when it stops)",
            run_dir.display(),
            proto::run_files::SNAPSHOT_FILE,
            config.snapshot_secs
        );
    }
    Ok(snapshot::read(run_dir, &config)?)
}

/// Stored goal states that are an earlier slot's again: the same actor's same episode, sent
/// twice or replayed.
pub fn duplicates(state: &State) -> usize {
    let mut seen = std::collections::HashSet::new();
    state
        .storage()
        .entries()
        .iter()
        .filter(|e| !seen.insert((e.actor_id, e.episode_id)))
        .count()
}

/// Stored goal states whose stack is the same as an earlier slot's, whatever episode it came
/// from (two episodes can end on the same frames in a small room). Equal stacks pack to equal
/// bytes (zstd is deterministic at one level), so the packed bytes are compared.
pub fn identical_stacks(state: &State) -> usize {
    let mut seen = std::collections::HashSet::new();
    state
        .storage()
        .packed_stacks()
        .iter()
        .filter(|p| !seen.insert(&p[..]))
        .count()
}

/// The snapshot's content as JSON.
pub fn to_json(state: &State) -> serde_json::Value {
    let config = state.config();
    let targets = config.map.targets();
    let totals = state.storage().totals();
    let rows: Vec<_> = state
        .report()
        .into_iter()
        .map(|r| {
            json!({
                "target": r.target,
                "name": targets[r.target].class.name(),
                "difficulty": targets[r.target].difficulty.name(),
                "stored": r.stored,
                "storage_share": r.storage_share,
                "collected": totals.collected[r.target],
                "sampled": totals.sampled[r.target],
                "training_episodes": state.queried()[r.target],
                "sampling_ratio": r.sampling_ratio,
                "querying_ratio": r.querying_ratio,
                "richness": if r.richness.is_nan() { None } else { Some(r.richness) },
                "success_rate": r.success_rate,
            })
        })
        .collect();
    json!({
        "map": config.map.as_str(),
        "method": config.method,
        "sampling": config.sampling.to_string(),
        "querying": config.querying.to_string(),
        "capacity": config.capacity,
        "goal_states": state.storage().len(),
        "inserted": state.storage().inserted(),
        "duplicates": duplicates(state),
        "identical_stacks": identical_stacks(state),
        "compression_level": state.storage().level(),
        "packed_mb": state.storage().packed_bytes() as f64 / 1e6,
        "warming_up": state.warming_up(),
        "learner_updates": state.learner_updates(),
        "focused_target": state.focus().map(|f| targets[f].class.name()),
        "targets": rows,
    })
}

/// Prints the snapshot of `run_dir` as a table or as JSON.
pub fn render(run_dir: &Path, json: bool) -> Result<String> {
    let state = load(run_dir)?;
    if json {
        return Ok(serde_json::to_string_pretty(&to_json(&state))? + "\n");
    }
    let mut out = String::new();
    let config = state.config();
    let targets = config.map.targets();
    writeln!(
        out,
        "{}: map {}, method {} (sampling {}, querying {})",
        run_dir.display(),
        config.map,
        config.method,
        config.sampling,
        config.querying
    )?;
    writeln!(
        out,
        "{} of {} goal states ({} ever inserted){}, {} learner updates seen, focus {}",
        state.storage().len(),
        config.capacity,
        state.storage().inserted(),
        if state.warming_up() {
            ", warming up"
        } else {
            ""
        },
        state.learner_updates(),
        state.focus().map_or("none", |f| targets[f].class.name())
    )?;
    let raw = (state.storage().len() * proto::STACK_BYTES) as f64 / 1e6;
    let packed = state.storage().packed_bytes() as f64 / 1e6;
    writeln!(
        out,
        "stacks {packed:.1} MB packed at zstd level {} ({raw:.1} MB raw); {} stored twice (an \
         actor's episode again), {} the same stack as another",
        state.storage().level(),
        duplicates(&state),
        identical_stacks(&state)
    )?;
    writeln!(
        out,
        "{:<8} {:>6} {:>8} {:>7} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "target",
        "kind",
        "stored",
        "share",
        "collected",
        "sampled",
        "sampling",
        "querying",
        "richness",
        "success"
    )?;
    let totals = state.storage().totals();
    for r in state.report() {
        writeln!(
            out,
            "{:<8} {:>6} {:>8} {:>6.1}% {:>9} {:>9} {:>7.1}% {:>7.1}% {:>8.2e} {:>7.1}%",
            targets[r.target].class.name(),
            targets[r.target].difficulty.name(),
            r.stored,
            100.0 * r.storage_share,
            totals.collected[r.target],
            totals.sampled[r.target],
            100.0 * r.sampling_ratio,
            100.0 * r.querying_ratio,
            r.richness,
            100.0 * r.success_rate
        )?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use proto::{MapName, STACK_BYTES};

    use super::*;
    use crate::storage::Entry;

    /// Five goal states (actor, episode, stack byte): (0, 0, 1), (0, 1, 2), (1, 0, 1),
    /// (0, 1, 3), (1, 0, 2). The fourth and fifth are earlier episodes again; the third and
    /// the fifth repeat an earlier stack.
    #[test]
    fn episodes_stored_twice_and_repeated_stacks_are_counted_apart() {
        let mut state = State::new(DaemonConfig::new(MapName::Studio2N2H, "gdan").unwrap());
        for (actor_id, episode_id, byte) in
            [(0, 0, 1u8), (0, 1, 2), (1, 0, 1), (0, 1, 3), (1, 0, 2)]
        {
            let entry = Entry {
                label: 0,
                actor_id,
                episode_id,
                arrival_update: 0,
            };
            state.add_goal(entry, &[byte; STACK_BYTES]).unwrap();
        }
        assert_eq!((duplicates(&state), identical_stacks(&state)), (2, 2));
        let j = to_json(&state);
        assert_eq!(
            (&j["duplicates"], &j["identical_stacks"]),
            (&2.into(), &2.into())
        );
    }
}

//! The learner learns: in a short run of the real processes on `tiny-2n` (2 targets in a
//! 256×256 room, 12 steps) some checkpoint must reach a greedy success rate far above a random
//! agent's.
//!
//! This is the check that catches an agent that learns nothing at all (a reversed sign, a reward
//! or instruction lost between actor and learner). It does not catch the paper's clip at 10,
//! which learns here (both targets are touched equally often); the studio curves of
//! `docs/learning-check/` show that one. Its budget is counted in updates and its verdict is the
//! evaluator's greedy success, never a time.

use tests::{Scratch, bin_dir, csv_column, csv_rows, run_script, unique_prefix};

/// The budget, in updates, and how often the evaluator scores a checkpoint.
const UPDATES: &str = "5000";
const CHECKPOINT_EVERY: &str = "1000";
/// A random agent succeeds in 16.7 % of `tiny-2n` episodes
/// (`actor random --map tiny-2n --episodes 100000 --seed 1`), a greedy policy that has learned
/// nothing (it walks one way) in 22.5 % of the evaluator's; seven runs that learned passed 33 %
/// after 1,500 to 4,000 updates (`docs/learning-check/README.md`, section 4).
const MIN_BEST_GREEDY_SUCCESS: f64 = 0.33;

#[test]
fn plain_a3c_masters_the_tiny_room_within_a_few_thousand_updates() {
    let scratch = Scratch::new("learns");
    let prefix = unique_prefix("learns");
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let out = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        dir.to_str().unwrap(),
        "--prefix",
        &prefix,
        "--map",
        "tiny-2n",
        "--method",
        "a3c",
        "--updates",
        UPDATES,
        "--checkpoint-every",
        CHECKPOINT_EVERY,
        "--eval-episodes",
        "200",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Every checkpoint was scored, and the best of them is far above an agent that learned
    // nothing. The best rather than the last: A3C's policy can slump for a few hundred updates.
    let eval = dir.join("eval.csv");
    let (updates, success) = (
        csv_column(&eval, "updates"),
        csv_column(&eval, "success_rate"),
    );
    let mut scored: Vec<(u64, f64)> = csv_rows(&eval)
        .iter()
        .map(|row| (row[updates].parse().unwrap(), row[success].parse().unwrap()))
        .collect();
    scored.sort_by_key(|(u, _)| *u);
    let at: Vec<u64> = scored.iter().map(|(u, _)| *u).collect();
    assert_eq!(at, [1000, 2000, 3000, 4000, 5000], "{stdout}");
    let best = scored.iter().map(|(_, s)| *s).fold(0.0, f64::max);
    assert!(
        best >= MIN_BEST_GREEDY_SUCCESS,
        "best greedy success {best} in {scored:?} (a random agent: 0.167)"
    );
}

//! What both sides of the bridge share about the link: the zenoh keys, the bound on rollouts
//! in flight, and what each side counts and says between its progress lines.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use anyhow::anyhow;
use tracing::warn;

/// The learner host's answer to a probe.
pub const KEY_RUN: &str = "lsa/run";
pub(super) const KEY_ROLLOUT: &str = "lsa/rollout";
pub(super) const KEY_GOAL: &str = "lsa/goal";
pub(super) const KEY_RESULT: &str = "lsa/result";
pub(super) const KEY_WEIGHTS: &str = "lsa/weights";
pub(super) const KEY_QUERYING: &str = "lsa/querying";

/// Rollouts an actor host sends before the learner host has answered for the first: about what
/// waits on one host (a rollout in each actor's queue).
pub const ROLLOUTS_IN_FLIGHT: usize = 4;
/// Between two progress lines.
pub(super) const REPORT_EVERY: Duration = Duration::from_secs(10);
/// How the learner host's refusal of a probe begins.
pub(super) const REFUSAL: &str = "the run has room for";

/// What one side counts between progress lines.
#[derive(Default)]
pub(super) struct Traffic {
    pub(super) messages: u64,
    pub(super) bytes: u64,
    pub(super) actors: BTreeSet<u32>,
    /// Rollouts by actor (the learner host's side).
    pub(super) rollouts: BTreeMap<u32, u64>,
    pub(super) refused: u64,
}

/// Says a refused message (or a turned-away host) once per reason and sender kind.
#[derive(Default)]
pub(super) struct Refused(BTreeSet<String>);

impl Refused {
    pub(super) fn say(&mut self, what: &str, why: &str) {
        self.once(format!(
            "refused a {what} of {why}; such messages are dropped, not mixed in"
        ));
    }

    /// Warns with `line` unless it was said before.
    pub(super) fn once(&mut self, line: String) {
        if !self.0.contains(&line) {
            warn!("{line}");
            self.0.insert(line);
        }
    }
}

/// A zenoh error as one line naming what failed.
pub(super) fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> anyhow::Error {
    move |e| anyhow!("zenoh {what}: {e}")
}

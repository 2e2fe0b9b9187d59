//! Everything the daemon knows and decides, without the IPC around it: the goal storage, the
//! success windows, the focused target and the counts behind every ratio it reports. This is
//! also what a snapshot holds.

use proto::packed::Packer;
use rand_pcg::Pcg64Mcg;

use crate::config::{DaemonConfig, Querying, Sampling};
use crate::rules::{self, SuccessWindows};
use crate::storage::{Entry, GoalStorage, Totals};

/// The daemon's state.
pub struct State {
    pub(crate) config: DaemonConfig,
    pub(crate) storage: GoalStorage,
    pub(crate) windows: SuccessWindows,
    /// Rates at the last focus decision, `w_{t−1}`.
    pub(crate) previous_rates: Vec<f64>,
    pub(crate) focus: Option<usize>,
    /// Training episodes (acted by the policy, not warm-up) per instruction.
    pub(crate) queried: Vec<u64>,
    pub(crate) learner_updates: u64,
    /// Learner updates at the last focus decision.
    pub(crate) decided_at: u64,
    /// Restored from a snapshot and not yet told the learner's count: the next count is taken
    /// as it is, even below the snapshot's ([`State::observe_updates`]).
    pub(crate) restored: bool,
    pub(crate) rng: Pcg64Mcg,
    scratch: Vec<u32>,
}

/// One line of `storage.csv`: a target at one report.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportRow {
    /// Instruction index.
    pub target: usize,
    /// Stacks of this target held now.
    pub stored: u64,
    /// Stacks of this target collected since the run began (held or since replaced).
    pub collected: u64,
    /// Its share of the storage.
    pub storage_share: f64,
    /// `k_x / Σ k`: its share of every stack sampled so far.
    pub sampling_ratio: f64,
    /// Its share of every training episode so far.
    pub querying_ratio: f64,
    /// Sample richness `M_x / k_x` (NaN before it was first sampled).
    pub richness: f64,
    /// `w_t^x`.
    pub success_rate: f64,
}

fn share(part: u64, total: u64) -> f64 {
    if total == 0 {
        0.0
    } else {
        part as f64 / total as f64
    }
}

impl State {
    /// An empty state for a validated configuration.
    pub fn new(config: DaemonConfig) -> State {
        let n = config.targets();
        State {
            storage: GoalStorage::new(
                n,
                config.capacity,
                Packer::new(config.compression_level).expect("a validated compression level"),
            ),
            windows: SuccessWindows::new(n, config.window),
            previous_rates: vec![0.0; n],
            focus: None,
            queried: vec![0; n],
            learner_updates: 0,
            decided_at: 0,
            restored: false,
            rng: Pcg64Mcg::new(0xcafe_f00d_d15e_a5e5 ^ ((config.seed as u128) << 64) | 1),
            scratch: Vec::new(),
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DaemonConfig {
        &self.config
    }

    /// The goal storage.
    pub fn storage(&self) -> &GoalStorage {
        &self.storage
    }

    /// Whether the storage is still short of the warm-up's goal states.
    pub fn warming_up(&self) -> bool {
        self.storage.len() < self.config.warmup
    }

    /// The focused target of adaptive sampling.
    pub fn focus(&self) -> Option<usize> {
        self.focus
    }

    /// Learner updates seen.
    pub fn learner_updates(&self) -> u64 {
        self.learner_updates
    }

    /// Training episodes per instruction.
    pub fn queried(&self) -> &[u64] {
        &self.queried
    }

    /// Success rate of every instruction over its window.
    pub fn success_rates(&self) -> Vec<f64> {
        self.windows.rates()
    }

    /// Stores a goal state; a label the map does not have is refused.
    pub fn add_goal(&mut self, entry: Entry, stack: &[u8]) -> Result<(), String> {
        if entry.label as usize >= self.config.targets() {
            return Err(format!(
                "label {} is not a target of {} ({} targets)",
                entry.label,
                self.config.map,
                self.config.targets()
            ));
        }
        let entry = Entry {
            arrival_update: self.learner_updates,
            ..entry
        };
        self.storage.insert(entry, stack);
        Ok(())
    }

    /// Counts a training episode: warm-up episodes (played at random, `behaviour_version`
    /// 0) only feed the storage, the others the success windows and the querying counts.
    pub fn record_episode(
        &mut self,
        instruction: u32,
        success: bool,
        behaviour_version: u64,
    ) -> Result<(), String> {
        let x = instruction as usize;
        if x >= self.config.targets() {
            return Err(format!(
                "instruction {x} is not a target of {} ({} targets)",
                self.config.map,
                self.config.targets()
            ));
        }
        if behaviour_version > 0 {
            self.windows.record(x, success);
            self.queried[x] += 1;
        }
        Ok(())
    }

    /// Takes the learner's count of updates from a SupCon request; the count only grows, and
    /// adaptive sampling decides its focus at every boundary it passes. The first count after
    /// a restore is the exception: a learner resumed from a checkpoint older than the daemon's
    /// snapshot (after an unclean stop) counts from that checkpoint, and the daemon follows
    /// it, keeping its goal states (real experience) and deciding again from there. Returns
    /// the snapshot's count when it was ahead of the learner's.
    pub fn observe_updates(&mut self, updates: u64) -> Option<u64> {
        let interval = self.config.focus_interval;
        let mut ahead = None;
        if std::mem::take(&mut self.restored) && updates < self.learner_updates {
            ahead = Some(self.learner_updates);
            self.learner_updates = updates;
            self.decided_at = updates / interval * interval;
        }
        self.learner_updates = self.learner_updates.max(updates);
        let boundary = self.learner_updates / interval * interval;
        if boundary > self.decided_at {
            let current = self.windows.rates();
            self.focus = rules::focused_target(&self.previous_rates, &current);
            self.previous_rates = current;
            self.decided_at = boundary;
        }
        ahead
    }

    /// The share of a SupCon batch each target should get under the sampling rule.
    pub fn sampling_shares(&self) -> Vec<f64> {
        let n = self.config.targets();
        match self.config.sampling {
            Sampling::None => vec![0.0; n],
            Sampling::Random => rules::proportional_ratio(&self.storage.stored()),
            Sampling::Uniform => vec![1.0 / n as f64; n],
            Sampling::A5c => rules::a5c_distribution(
                &self.windows.rates(),
                &vec![rules::A5C_REFERENCE_SCORE; n],
                rules::A5C_TAU,
            ),
            Sampling::Adaptive => rules::sampling_ratio(n, self.focus, self.config.focus_share),
        }
    }

    /// The distribution the next episodes' instructions are drawn from (uniform while warming
    /// up).
    pub fn querying(&self) -> Vec<f64> {
        let n = self.config.targets();
        if self.warming_up() {
            return vec![1.0 / n as f64; n];
        }
        match self.config.querying {
            Querying::Random => vec![1.0 / n as f64; n],
            Querying::A5c => rules::a5c_distribution(
                &self.windows.rates(),
                &vec![rules::A5C_REFERENCE_SCORE; n],
                rules::A5C_TAU,
            ),
            Querying::Active => rules::querying_distribution(
                &self.storage.stored(),
                self.config.capacity as u64,
                self.config.tau_a,
            ),
        }
    }

    /// Draws a SupCon batch of `batch` stacks by the sampling rule; returns their slots, label
    /// by label (empty for plain A3C or an empty storage).
    pub fn draw_batch(&mut self, batch: usize) -> &[u32] {
        if self.config.sampling == Sampling::None {
            self.scratch.clear();
            return &self.scratch;
        }
        let counts = rules::batch_counts(&self.sampling_shares(), &self.storage.stored(), batch);
        self.storage
            .sample(&counts, &mut self.rng, &mut self.scratch);
        &self.scratch
    }

    /// One row per target: what `storage.csv` records at a report.
    pub fn report(&self) -> Vec<ReportRow> {
        let stored = self.storage.stored();
        let Totals { collected, sampled } = self.storage.totals();
        let held: u64 = stored.iter().sum();
        let drawn: u64 = sampled.iter().sum();
        let played: u64 = self.queried.iter().sum();
        let rates = self.windows.rates();
        (0..self.config.targets())
            .map(|x| ReportRow {
                target: x,
                stored: stored[x],
                collected: collected[x],
                storage_share: share(stored[x], held),
                sampling_ratio: share(sampled[x], drawn),
                querying_ratio: share(self.queried[x], played),
                richness: if sampled[x] == 0 {
                    f64::NAN
                } else {
                    collected[x] as f64 / sampled[x] as f64
                },
                success_rate: rates[x],
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use proto::{MapName, STACK_BYTES};

    use super::*;

    fn state(method: &str) -> State {
        let mut c = DaemonConfig::new(MapName::Studio2N2H, method).unwrap();
        c.capacity = 100;
        c.warmup = 4;
        c.window = 10;
        State::new(c)
    }

    fn goal(label: u32) -> Entry {
        Entry {
            label,
            actor_id: 0,
            episode_id: 0,
            arrival_update: 0,
        }
    }

    fn play(s: &mut State, target: u32, successes: usize, failures: usize) {
        for i in 0..successes + failures {
            s.record_episode(target, i < successes, 1).unwrap();
        }
    }

    #[test]
    fn warm_up_lasts_until_the_storage_holds_its_goal_states() {
        let mut s = state("lsa");
        let stack = [0u8; STACK_BYTES];
        for _ in 0..3 {
            s.add_goal(goal(0), &stack).unwrap();
        }
        assert!(s.warming_up());
        assert_eq!(s.querying(), vec![0.25; 4]);
        s.add_goal(goal(1), &stack).unwrap();
        assert!(!s.warming_up());
        // Active querying now, shares (0.75, 0.25) and d = 1/100 for the empty 2 and 3:
        // logits 1/45, 1/15, 1/0.6, 1/0.6 = 0.02222, 0.06667, 1.66667, 1.66667; minus the max
        // −1.64444, −1.6, 0, 0; exp 0.193120, 0.201897, 1, 1; sum 2.395016;
        // A = 0.080634, 0.084299, 0.417534, 0.417534.
        let a = s.querying();
        let hand = [0.080634, 0.084299, 0.417534, 0.417534];
        assert!(
            a.iter().zip(hand).all(|(x, y)| (x - y).abs() < 1e-6),
            "{a:?}"
        );
    }

    /// Rates over windows of 10: (2/10, 1/10, 0, 0) at the decision of update 50 (from all
    /// zeros: ratios ∞, ∞, 0, 0, the tie to the higher rate, target 0), then (3/10, 1/10,
    /// 1/10, 0) at update 100: ratios 1.5, 1, ∞, 0 → target 2. Update 149 decides nothing new.
    #[test]
    fn the_focus_moves_every_fifty_learner_updates() {
        let mut s = state("lsa");
        play(&mut s, 0, 2, 8);
        play(&mut s, 1, 1, 9);
        play(&mut s, 2, 0, 10);
        s.observe_updates(49);
        assert_eq!(s.focus(), None, "no decision before update 50");
        s.observe_updates(50);
        assert_eq!(
            s.focus(),
            Some(0),
            "0 → 0.2 and 0 → 0.1: the higher rate wins the tie"
        );
        // Target 0's window is S S F×8: two more successes push out the two old ones (still
        // 2/10), a third pushes out a failure (3/10); one success for target 2 makes it 1/10.
        play(&mut s, 0, 3, 0);
        play(&mut s, 2, 1, 0);
        assert_eq!(s.success_rates(), vec![0.3, 0.1, 0.1, 0.0]);
        s.observe_updates(99);
        assert_eq!(s.focus(), Some(0));
        s.observe_updates(100);
        assert_eq!(s.focus(), Some(2));
        s.observe_updates(149);
        assert_eq!(s.focus(), Some(2));
    }

    /// A restored daemon whose snapshot (7,561 updates) is ahead of the resumed learner (5,000)
    /// takes the learner's count once and says how far ahead it was, keeps its goal states, and
    /// decides its next focus at 5,050; later counts only grow. A daemon that was not restored
    /// never goes back.
    #[test]
    fn after_a_restore_the_learners_count_is_taken_once_even_when_lower() {
        let mut s = state("lsa");
        let stack = [0u8; STACK_BYTES];
        s.add_goal(goal(0), &stack).unwrap();
        s.add_goal(goal(1), &stack).unwrap();
        s.observe_updates(7_561);
        let held = s.storage().len();
        assert_eq!(held, 2);
        assert_eq!(
            s.observe_updates(5_000),
            None,
            "not restored: the count stays"
        );
        assert_eq!(s.learner_updates(), 7_561);

        s.restored = true;
        assert_eq!(s.observe_updates(5_000), Some(7_561));
        assert_eq!((s.learner_updates(), s.decided_at), (5_000, 5_000));
        assert_eq!(s.storage().len(), held);
        assert_eq!(s.observe_updates(4_000), None);
        assert_eq!(s.learner_updates(), 5_000);
        s.observe_updates(5_050);
        assert_eq!(s.decided_at, 5_050);

        s.restored = true;
        assert_eq!(
            s.observe_updates(6_000),
            None,
            "a learner ahead is simply followed"
        );
        assert_eq!(s.learner_updates(), 6_000);
    }

    /// LSA with focus on target 1 and m = 0.7: B = 0.075 + 0.7 for it; with all four targets
    /// stored the batch of 80 is 6 / 62 / 6 / 6.
    #[test]
    fn batches_follow_the_sampling_rule() {
        let mut s = state("lsa");
        let stack = [0u8; STACK_BYTES];
        for i in 0..40 {
            s.add_goal(goal(i % 4), &stack).unwrap();
        }
        play(&mut s, 1, 1, 0);
        s.observe_updates(50);
        assert_eq!(s.focus(), Some(1));
        let labels: Vec<u32> = {
            let slots = s.draw_batch(80).to_vec();
            slots
                .iter()
                .map(|&x| s.storage().entry(x as usize).label)
                .collect()
        };
        let count = |l| labels.iter().filter(|&&x| x == l).count();
        assert_eq!([count(0), count(1), count(2), count(3)], [6, 62, 6, 6]);
        assert_eq!(s.storage().totals().sampled, vec![6, 62, 6, 6]);
        // GDAN draws in proportion to the storage: 10 each of 40 → 20 each of 80.
        let mut g = state("gdan");
        for i in 0..40 {
            g.add_goal(goal(i % 4), &stack).unwrap();
        }
        assert_eq!(g.draw_batch(80).len(), 80);
        assert_eq!(g.storage().totals().sampled, vec![20, 20, 20, 20]);
        // A3C asks for nothing.
        assert!(state("a3c").draw_batch(80).is_empty());
    }

    /// Stored (3, 1, 0, 0) of 4; sampled (2, 2, 0, 0); played 3, 1, 0, 0 episodes of which
    /// 1, 0, 0, 0 succeeded; collected equals stored. Shares 0.75, 0.25; sampling ratios 0.5,
    /// 0.5; querying ratios 0.75, 0.25; richness 3/2 = 1.5 and 1/2 = 0.5; rates 1/3 and 0.
    #[test]
    fn report_rows_are_the_ratios_of_the_counts() {
        let mut s = state("uniform-sampling");
        let stack = [0u8; STACK_BYTES];
        for l in [0, 0, 0, 1] {
            s.add_goal(goal(l), &stack).unwrap();
        }
        s.draw_batch(4); // uniform over stored targets 0 and 1: 2 and 2
        play(&mut s, 0, 1, 2);
        play(&mut s, 1, 0, 1);
        s.record_episode(3, true, 0).unwrap(); // warm-up: not counted
        let rows = s.report();
        let r0 = &rows[0];
        let r1 = &rows[1];
        assert_eq!((r0.stored, r1.stored), (3, 1));
        assert_eq!((r0.storage_share, r1.storage_share), (0.75, 0.25));
        assert_eq!((r0.sampling_ratio, r1.sampling_ratio), (0.5, 0.5));
        assert_eq!((r0.querying_ratio, r1.querying_ratio), (0.75, 0.25));
        assert_eq!((r0.richness, r1.richness), (1.5, 0.5));
        assert!((r0.success_rate - 1.0 / 3.0).abs() < 1e-12);
        assert!(rows[3].richness.is_nan() && rows[3].querying_ratio == 0.0);
    }

    #[test]
    fn labels_outside_the_map_are_refused() {
        let mut s = state("lsa");
        let err = s.add_goal(goal(4), &[0u8; STACK_BYTES]).unwrap_err();
        assert!(
            err.contains("label 4") && err.contains("studio-2n2h"),
            "{err}"
        );
        assert!(s.record_episode(9, true, 1).is_err());
        assert!(s.storage().is_empty());
    }
}

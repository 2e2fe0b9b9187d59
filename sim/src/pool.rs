//! A batch of simulators stepped together, EnvPool-style: the shape the Python package (`sim-py`)
//! exposes. Each env finishes its episode, reports how it ended, and (with auto-reset) starts
//! the next one in the same step, so the observation a step returns is always one to act on.
//!
//! Determinism: env `i` of a pool seeded `s` draws its layouts from `seeded_rng(s, i)` (as
//! [`Env::reseed`] does) and its instructions from `seeded_rng(s, INSTRUCTION_STREAM | i)`, so
//! a pool's episodes do not depend on the number of threads that steps it.

use nalgebra::Point2;
use proto::rollout::Outcome;
use proto::{Action, MapName, NUM_ACTIONS, STACK_BYTES};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::{Env, seeded_rng, uniform_index};

/// The stream bit that separates an env's instruction generator from its layout generator.
pub const INSTRUCTION_STREAM: u64 = 1 << 50;

/// Why a pool refused a call; each prints as one line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PoolError {
    /// A pool needs at least one env.
    NoEnvs,
    /// The thread pool could not be made, or 0 threads were asked for.
    Threads(String),
    /// `step` got a number of actions other than the pool's envs.
    ActionCount {
        /// Actions given.
        got: usize,
        /// Envs in the pool.
        envs: usize,
    },
    /// An action index outside `0..3`.
    Action {
        /// The env it was meant for.
        env: usize,
        /// The value given.
        value: i64,
    },
    /// An instruction outside the map's targets (and not −1, "draw one").
    Instruction {
        /// The env it was meant for.
        env: usize,
        /// The value given.
        value: i64,
        /// Targets of the map.
        targets: usize,
    },
    /// `set_instructions` got a number of instructions other than the pool's envs.
    InstructionCount {
        /// Instructions given.
        got: usize,
        /// Envs in the pool.
        envs: usize,
    },
    /// Without auto-reset, an env whose episode is over was stepped before `reset`.
    EpisodeOver {
        /// The env.
        env: usize,
    },
    /// `step` before the first `reset`.
    NotReset,
}

impl std::fmt::Display for PoolError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PoolError::NoEnvs => write!(f, "num_envs must be at least 1"),
            PoolError::Threads(why) => write!(f, "num_threads: {why}"),
            PoolError::ActionCount { got, envs } => {
                write!(f, "got {got} actions for {envs} envs")
            }
            PoolError::Action { env, value } => write!(
                f,
                "action {value} of env {env} is not one of 0 (turn left), 1 (turn right), 2 (forward)"
            ),
            PoolError::Instruction {
                env,
                value,
                targets,
            } => write!(
                f,
                "instruction {value} of env {env} is not a target index 0..{targets} (or -1 to draw one)"
            ),
            PoolError::InstructionCount { got, envs } => {
                write!(f, "got {got} instructions for {envs} envs")
            }
            PoolError::EpisodeOver { env } => write!(
                f,
                "the episode of env {env} is over and auto-reset is off: call reset first"
            ),
            PoolError::NotReset => write!(f, "call reset before step"),
        }
    }
}

impl std::error::Error for PoolError {}

/// What one env reports after a step (or a reset).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Report {
    /// The instruction of the episode the returned observation belongs to (after an auto-reset,
    /// the new episode's).
    pub instruction: usize,
    /// The step's reward (0 after a reset).
    pub reward: f32,
    /// The episode ended by touching a target, the instructed one or another.
    pub terminated: bool,
    /// The episode ended by running out of time.
    pub truncated: bool,
    /// The episode ended on the instructed target.
    pub success: bool,
    /// The instruction of the episode this step belonged to.
    pub target: usize,
    /// Steps of that episode so far (its length when it ended).
    pub elapsed: usize,
}

/// How a pool is made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PoolConfig {
    /// The map every env plays.
    pub map: MapName,
    /// Envs in the pool.
    pub num_envs: usize,
    /// The seed of every generator of the pool.
    pub seed: u64,
    /// Threads that step the envs (1: the calling thread alone).
    pub num_threads: usize,
    /// Start each episode with a uniformly random heading.
    pub random_heading: bool,
    /// Start the next episode in the step that ends one.
    pub autoreset: bool,
}

struct Slot {
    env: Env,
    instructions: Pcg64Mcg,
    pending: Option<usize>,
    path: Vec<Point2<f64>>,
    over: bool,
}

impl Slot {
    fn start(&mut self, n_targets: usize) -> usize {
        let instruction = self
            .pending
            .take()
            .unwrap_or_else(|| uniform_index(&mut self.instructions, n_targets));
        self.env.reset(instruction);
        self.path.clear();
        self.path.push(self.env.position());
        self.over = false;
        instruction
    }

    fn step(&mut self, action: Action, autoreset: bool, n_targets: usize) -> Report {
        let target = self.env.instruction();
        let result = self.env.step(action);
        self.path.push(self.env.position());
        let mut report = Report {
            instruction: target,
            reward: result.reward,
            target,
            elapsed: self.env.steps(),
            ..Report::default()
        };
        if let Some(outcome) = result.outcome {
            report.terminated = outcome != Outcome::Timeout;
            report.truncated = outcome == Outcome::Timeout;
            report.success = outcome == Outcome::Success;
            if autoreset {
                report.instruction = self.start(n_targets);
            } else {
                self.over = true;
            }
        }
        report
    }
}

/// `num_envs` simulators of one map, stepped as a batch.
pub struct Pool {
    map: MapName,
    autoreset: bool,
    slots: Vec<Slot>,
    reports: Vec<Report>,
    threads: Option<rayon::ThreadPool>,
    started: bool,
}

impl Pool {
    /// A pool as `config` says; no episode has started yet (call [`Pool::reset`]).
    pub fn new(config: &PoolConfig) -> Result<Pool, PoolError> {
        if config.num_envs == 0 {
            return Err(PoolError::NoEnvs);
        }
        let threads = match config.num_threads {
            0 => return Err(PoolError::Threads("must be at least 1".into())),
            1 => None,
            n => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| PoolError::Threads(e.to_string()))?,
            ),
        };
        let slots = (0..config.num_envs)
            .map(|i| {
                let mut env = Env::new(config.map, config.seed);
                env.set_random_heading(config.random_heading);
                env.reseed(config.seed, i as u64);
                Slot {
                    env,
                    instructions: seeded_rng(config.seed, INSTRUCTION_STREAM | i as u64),
                    pending: None,
                    path: Vec::with_capacity(config.map.max_steps() + 2),
                    over: false,
                }
            })
            .collect();
        Ok(Pool {
            map: config.map,
            autoreset: config.autoreset,
            slots,
            reports: vec![Report::default(); config.num_envs],
            threads,
            started: false,
        })
    }

    /// Envs in the pool.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Always `false`: a pool has at least one env.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The map.
    pub fn map(&self) -> MapName {
        self.map
    }

    /// Env `i` (for pictures and tests).
    pub fn env(&self, i: usize) -> &Env {
        &self.slots[i].env
    }

    /// The positions env `i` has passed through in its current episode, the start first.
    pub fn path(&self, i: usize) -> &[Point2<f64>] {
        &self.slots[i].path
    }

    /// The reports of the last [`Pool::reset`] or [`Pool::step`], one per env.
    pub fn reports(&self) -> &[Report] {
        &self.reports
    }

    /// Sets the instruction of each env's next episode: an index into the map's targets, or −1
    /// to draw it uniformly as usual. Each is used once, by the next episode the env starts.
    pub fn set_instructions(&mut self, instructions: &[i64]) -> Result<(), PoolError> {
        if instructions.len() != self.slots.len() {
            return Err(PoolError::InstructionCount {
                got: instructions.len(),
                envs: self.slots.len(),
            });
        }
        let targets = self.map.targets().len();
        for (env, &value) in instructions.iter().enumerate() {
            if value != -1 && !(0..targets as i64).contains(&value) {
                return Err(PoolError::Instruction {
                    env,
                    value,
                    targets,
                });
            }
        }
        for (slot, &value) in self.slots.iter_mut().zip(instructions) {
            slot.pending = usize::try_from(value).ok();
        }
        Ok(())
    }

    /// Starts a new episode in every env and writes their first observations into `obs`
    /// (`num_envs × 16 × 42 × 42` bytes). With `seed`, every generator is drawn anew from it
    /// first, as [`Pool::new`] does, so the pool replays its episodes from the start.
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [u8]) {
        assert_eq!(
            obs.len(),
            self.slots.len() * STACK_BYTES,
            "observation buffer"
        );
        if let Some(seed) = seed {
            for (i, slot) in self.slots.iter_mut().enumerate() {
                slot.env.reseed(seed, i as u64);
                slot.instructions = seeded_rng(seed, INSTRUCTION_STREAM | i as u64);
            }
        }
        let n_targets = self.map.targets().len();
        let run = |(slot, (out, report)): (&mut Slot, (&mut [u8], &mut Report))| {
            let instruction = slot.start(n_targets);
            *report = Report {
                instruction,
                target: instruction,
                ..Report::default()
            };
            out.copy_from_slice(slot.env.observation());
        };
        let (slots, reports) = (&mut self.slots, &mut self.reports);
        match &self.threads {
            Some(pool) => pool.install(|| {
                slots
                    .par_iter_mut()
                    .zip(obs.par_chunks_mut(STACK_BYTES).zip(reports.par_iter_mut()))
                    .for_each(run)
            }),
            None => slots
                .iter_mut()
                .zip(obs.chunks_mut(STACK_BYTES).zip(reports.iter_mut()))
                .for_each(run),
        }
        self.started = true;
    }

    /// Plays `actions[i]` in env `i` and writes the observation to act on next into `obs`;
    /// [`Pool::reports`] then says what each step gave. Checks every action before any env
    /// moves, so a refused call changes nothing.
    pub fn step(&mut self, actions: &[i64], obs: &mut [u8]) -> Result<(), PoolError> {
        assert_eq!(
            obs.len(),
            self.slots.len() * STACK_BYTES,
            "observation buffer"
        );
        if !self.started {
            return Err(PoolError::NotReset);
        }
        if actions.len() != self.slots.len() {
            return Err(PoolError::ActionCount {
                got: actions.len(),
                envs: self.slots.len(),
            });
        }
        for (env, &value) in actions.iter().enumerate() {
            if !(0..NUM_ACTIONS as i64).contains(&value) {
                return Err(PoolError::Action { env, value });
            }
        }
        if let Some(env) = self.slots.iter().position(|s| s.over) {
            return Err(PoolError::EpisodeOver { env });
        }
        let (autoreset, n_targets) = (self.autoreset, self.map.targets().len());
        let run =
            |((slot, &action), (out, report)): ((&mut Slot, &i64), (&mut [u8], &mut Report))| {
                *report = slot.step(Action::ALL[action as usize], autoreset, n_targets);
                out.copy_from_slice(slot.env.observation());
            };
        let (slots, reports) = (&mut self.slots, &mut self.reports);
        match &self.threads {
            Some(pool) => pool.install(|| {
                slots
                    .par_iter_mut()
                    .zip(actions.par_iter())
                    .zip(obs.par_chunks_mut(STACK_BYTES).zip(reports.par_iter_mut()))
                    .for_each(run)
            }),
            None => slots
                .iter_mut()
                .zip(actions.iter())
                .zip(obs.chunks_mut(STACK_BYTES).zip(reports.iter_mut()))
                .for_each(run),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pool(num_envs: usize, num_threads: usize, autoreset: bool) -> Pool {
        Pool::new(&PoolConfig {
            map: MapName::Studio2N2H,
            num_envs,
            seed: 5,
            num_threads,
            random_heading: false,
            autoreset,
        })
        .unwrap()
    }

    /// Plays `steps` steps of fixed pseudo-random actions; returns every observation and report.
    fn play(pool: &mut Pool, steps: usize) -> (Vec<u8>, Vec<Report>) {
        let n = pool.len();
        let mut obs = vec![0u8; n * STACK_BYTES];
        pool.reset(None, &mut obs);
        let (mut all_obs, mut all) = (obs.clone(), pool.reports().to_vec());
        let mut rng = seeded_rng(99, 0);
        for _ in 0..steps {
            let actions: Vec<i64> = (0..n).map(|_| uniform_index(&mut rng, 3) as i64).collect();
            pool.step(&actions, &mut obs).unwrap();
            all_obs.extend_from_slice(&obs);
            all.extend_from_slice(pool.reports());
        }
        (all_obs, all)
    }

    #[test]
    fn threads_do_not_change_the_episodes() {
        let one = play(&mut pool(6, 1, true), 120);
        let three = play(&mut pool(6, 3, true), 120);
        assert!(one == three, "1 and 3 threads gave different episodes");
    }

    #[test]
    fn env_i_plays_the_episodes_of_a_lone_env_with_stream_i() {
        // Env 2 of the pool against an Env made by hand as the module docs say.
        let mut p = pool(3, 1, false);
        let mut obs = vec![0u8; 3 * STACK_BYTES];
        p.reset(None, &mut obs);
        let mut env = Env::new(MapName::Studio2N2H, 5);
        env.reseed(5, 2);
        let instruction = uniform_index(&mut seeded_rng(5, INSTRUCTION_STREAM | 2), 4);
        env.reset(instruction);
        assert_eq!(p.reports()[2].instruction, instruction);
        assert!(obs[2 * STACK_BYTES..] == *env.observation());
        for _ in 0..5 {
            p.step(&[2, 2, 2], &mut obs).unwrap();
            let r = env.step(Action::MoveForward);
            assert_eq!(p.reports()[2].reward, r.reward);
            assert!(obs[2 * STACK_BYTES..] == *env.observation());
            if r.done() {
                break;
            }
        }
    }

    #[test]
    fn an_ended_episode_is_reported_and_the_next_one_starts() {
        let (_, reports) = play(&mut pool(4, 1, true), 400);
        let ended: Vec<&Report> = reports
            .iter()
            .filter(|r| r.terminated || r.truncated)
            .collect();
        assert!(ended.len() > 40, "{} episodes ended", ended.len());
        for r in &ended {
            assert!(!(r.terminated && r.truncated));
            assert_eq!(r.success, r.terminated && r.reward > 0.0);
            if r.truncated {
                assert_eq!(r.elapsed, MapName::Studio2N2H.max_steps());
                assert!((r.reward - (-0.01 - 0.1)).abs() < 1e-6, "{}", r.reward);
            }
        }
        // A step that ends nothing keeps the instruction it was given.
        assert!(
            reports
                .iter()
                .filter(|r| !r.terminated && !r.truncated)
                .all(|r| r.instruction == r.target)
        );
    }

    #[test]
    fn set_instructions_sets_the_next_episode_once() {
        let mut p = pool(2, 1, true);
        let mut obs = vec![0u8; 2 * STACK_BYTES];
        p.set_instructions(&[3, -1]).unwrap();
        p.reset(None, &mut obs);
        assert_eq!(p.reports()[0].instruction, 3);
        let drawn = uniform_index(&mut seeded_rng(5, INSTRUCTION_STREAM | 1), 4);
        assert_eq!(p.reports()[1].instruction, drawn);
        let err = p.set_instructions(&[4, 0]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "instruction 4 of env 0 is not a target index 0..4 (or -1 to draw one)"
        );
        assert_eq!(
            p.set_instructions(&[0]).unwrap_err(),
            PoolError::InstructionCount { got: 1, envs: 2 }
        );
    }

    #[test]
    fn bad_calls_are_refused_before_anything_moves() {
        let mut p = pool(2, 1, false);
        let mut obs = vec![0u8; 2 * STACK_BYTES];
        assert_eq!(p.step(&[0, 0], &mut obs), Err(PoolError::NotReset));
        p.reset(None, &mut obs);
        assert_eq!(
            p.step(&[0, 3], &mut obs).unwrap_err().to_string(),
            "action 3 of env 1 is not one of 0 (turn left), 1 (turn right), 2 (forward)"
        );
        assert_eq!(
            p.step(&[0], &mut obs),
            Err(PoolError::ActionCount { got: 1, envs: 2 })
        );
        assert_eq!(p.env(0).steps(), 0);
        // Without auto-reset, stepping past the end is refused until reset.
        for _ in 0..MapName::Studio2N2H.max_steps() {
            if p.reports().iter().any(|r| r.terminated || r.truncated) {
                break;
            }
            p.step(&[0, 0], &mut obs).unwrap();
        }
        assert_eq!(
            p.step(&[0, 0], &mut obs),
            Err(PoolError::EpisodeOver { env: 0 })
        );
        assert!(matches!(
            Pool::new(&PoolConfig {
                num_envs: 0,
                ..config()
            }),
            Err(PoolError::NoEnvs)
        ));
    }

    fn config() -> PoolConfig {
        PoolConfig {
            map: MapName::Studio,
            num_envs: 1,
            seed: 0,
            num_threads: 1,
            random_heading: false,
            autoreset: true,
        }
    }
}

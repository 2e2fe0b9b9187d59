//! A3C's parallelism: K gradient workers compute the gradients of K episodes side by side, and
//! the applier makes one AMSGrad step per episode, in the order the episodes were taken.
//!
//! The paper's 20 workers each compute the gradient of their own episode on the shared weights
//! as they were when the worker read them, and apply it as one optimizer step. Here the learner
//! thread is the applier: it hands a taken episode (with its SupCon batch) to a free worker
//! together with the weights of the newest version v, and steps with the gradients as they come
//! back, in the order the episodes were handed out. An update stays one episode's gradient
//! (SPEC §4): nothing is folded or averaged, only computed at an earlier version.
//!
//! The schedule that makes it deterministic, and bounds the staleness:
//! - At most K episodes are out (handed out and not yet applied). A worker takes an episode only
//!   when fewer than K are out, so when episode j is handed out every episode before j − K + 1
//!   has been applied, and its gradient is at most K − 1 versions old when it is applied.
//! - The weights go with the episode (the same flat vector the learner broadcasts, shared), so
//!   the gradient depends on the version named in the episode's job and on nothing else: K
//!   workers give, bit for bit, the weights of applying one by one the gradients computed at the
//!   versions the jobs name (`tests` below hold it).
//! - With K = 1 nothing is copied: the gradient is computed on the learner's own weights in the
//!   learner thread, as [`Trainer::update`] does, so one worker is today's learner exactly.
//!
//! Workers compute on one core each (`learner run` sets `RAYON_NUM_THREADS=1` when K > 1):
//! K single-threaded gradients beat one gradient split over K threads, because the A3C part
//! (the episode's LSTM) does not split.

use std::collections::{BTreeMap, VecDeque};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use candle_core::{Result, Tensor};

use crate::train::{Episode, Snapshot, SupconBatch, Trainer, UpdateStats};

/// One episode as a worker owns it.
#[derive(Debug, Clone)]
pub struct OwnedEpisode {
    /// The stacks the policy acted on, `[T, 16, 42, 42]` `u8`.
    pub stacks: Tensor,
    /// The instruction index.
    pub instruction: u32,
    /// The action taken at each step.
    pub actions: Vec<u8>,
    /// The reward after each step.
    pub rewards: Vec<f32>,
}

impl OwnedEpisode {
    /// The borrowed view the trainer reads.
    pub fn view(&self) -> Episode<'_> {
        Episode {
            stacks: &self.stacks,
            instruction: self.instruction,
            actions: &self.actions,
            rewards: &self.rewards,
        }
    }
}

/// What one update is computed from: its episodes (one, unless `--episodes-per-step` folds
/// more) and its SupCon batch, if the daemon gave one.
#[derive(Debug, Clone)]
pub struct Work {
    /// The episodes.
    pub episodes: Vec<OwnedEpisode>,
    /// Goal-state stacks `[B, 16, 42, 42]` and their labels.
    pub supcon: Option<(Tensor, Vec<u32>)>,
}

impl Work {
    /// Its gradient on `trainer`'s weights.
    fn gradients(&self, trainer: &Trainer) -> Result<(Vec<Option<Tensor>>, UpdateStats)> {
        let episodes: Vec<Episode> = self.episodes.iter().map(OwnedEpisode::view).collect();
        let supcon = self
            .supcon
            .as_ref()
            .map(|(stacks, labels)| SupconBatch { stacks, labels });
        trainer.gradients(&episodes, supcon.as_ref())
    }
}

/// A gradient back from a worker, in the order its episode was handed out.
#[derive(Debug)]
pub struct Computed<T> {
    /// What the caller handed out with the work (what it needs when it applies).
    pub tag: T,
    /// The weights version the gradient was computed on.
    pub version: u64,
    /// One gradient per parameter, in [`Trainer::params`] order.
    pub grads: Vec<Option<Tensor>>,
    /// The losses (the gradient norm is filled in when it is applied).
    pub stats: UpdateStats,
    /// Seconds the worker spent on it (bringing its replica to the version included).
    pub seconds: f64,
}

struct Job {
    seq: u64,
    weights: Arc<Snapshot>,
    work: Work,
}

/// A gradient as a worker sends it back.
struct Done {
    seq: u64,
    version: u64,
    seconds: f64,
    result: Result<(Vec<Option<Tensor>>, UpdateStats)>,
}

/// The threads of K > 1 workers and their queues.
struct Threads {
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    handles: Vec<JoinHandle<()>>,
    /// Gradients that came back before an earlier episode's, by sequence number.
    early: BTreeMap<u64, Done>,
}

/// K gradient workers and the order their gradients are applied in.
pub struct GradientWorkers<T> {
    threads: Option<Threads>,
    count: usize,
    /// What was handed out and not yet returned, oldest first: sequence number, tag, and with
    /// one worker the gradient itself (computed at once).
    out: VecDeque<(u64, T, Option<Computed<()>>)>,
    next_seq: u64,
}

impl<T> GradientWorkers<T> {
    /// `count` workers for `trainer`'s networks. With one, gradients are computed in the
    /// calling thread on the trainer itself; with more, each worker thread holds a replica of
    /// the networks (on the trainer's device) that takes the weights each job brings.
    pub fn new(count: usize, trainer: &Trainer) -> Result<GradientWorkers<T>> {
        if count == 0 {
            candle_core::bail!("at least one gradient worker");
        }
        let threads = if count == 1 {
            None
        } else {
            let first = Arc::new(trainer.snapshot(0)?);
            let (jobs, queue) = mpsc::channel::<Job>();
            let queue = Arc::new(Mutex::new(queue));
            let (results, done) = mpsc::channel();
            let mut handles = Vec::with_capacity(count);
            for i in 0..count {
                let replica = trainer.replica(&first)?;
                let (queue, results) = (Arc::clone(&queue), results.clone());
                let handle = std::thread::Builder::new()
                    .name(format!("gradient-{i}"))
                    .spawn(move || work_loop(replica, &queue, &results))
                    .map_err(|e| candle_core::Error::Msg(format!("cannot start a worker: {e}")))?;
                handles.push(handle);
            }
            Some(Threads {
                jobs: Some(jobs),
                done,
                handles,
                early: BTreeMap::new(),
            })
        };
        Ok(GradientWorkers {
            threads,
            count,
            out: VecDeque::new(),
            next_seq: 0,
        })
    }

    /// The number of workers.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether the workers compute on copies of the weights (K > 1): then each job needs the
    /// [`Snapshot`] of the newest version.
    pub fn need_snapshots(&self) -> bool {
        self.threads.is_some()
    }

    /// Episodes handed out and not yet returned by [`GradientWorkers::next`].
    pub fn out(&self) -> usize {
        self.out.len()
    }

    /// Whether another job may be handed out now (fewer than K are out).
    pub fn has_room(&self) -> bool {
        self.out.len() < self.count
    }

    /// Hands `work` out, to be computed on the weights of `trainer` as they are now: version
    /// `version`, whose snapshot is `weights` (needed with K > 1). With one worker the gradient
    /// is computed here, before this returns.
    pub fn submit(
        &mut self,
        trainer: &Trainer,
        version: u64,
        weights: Option<&Arc<Snapshot>>,
        work: Work,
        tag: T,
    ) -> Result<()> {
        if !self.has_room() {
            candle_core::bail!("{} gradients are out already", self.out.len());
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        match &self.threads {
            None => {
                let started = Instant::now();
                let (grads, stats) = work.gradients(trainer)?;
                let computed = Computed {
                    tag: (),
                    version,
                    grads,
                    stats,
                    seconds: started.elapsed().as_secs_f64(),
                };
                self.out.push_back((seq, tag, Some(computed)));
            }
            Some(threads) => {
                let Some(weights) = weights.filter(|w| w.version == version) else {
                    candle_core::bail!("a job for version {version} without its snapshot");
                };
                let job = Job {
                    seq,
                    weights: Arc::clone(weights),
                    work,
                };
                let sent = threads.jobs.as_ref().map(|jobs| jobs.send(job));
                if !matches!(sent, Some(Ok(()))) {
                    candle_core::bail!("the gradient workers have stopped");
                }
                self.out.push_back((seq, tag, None));
            }
        }
        Ok(())
    }

    /// The gradient of the oldest episode out, once it is back, waiting for it at most `wait`;
    /// `None` when nothing is out or it is not back yet. Gradients come out in the order their
    /// episodes were handed out, whatever order the workers finish in.
    pub fn next(&mut self, wait: Duration) -> Result<Option<Computed<T>>> {
        let Some(&(seq, _, _)) = self.out.front() else {
            return Ok(None);
        };
        let done = match &mut self.threads {
            None => {
                let (_, tag, computed) = self.out.pop_front().expect("one is out");
                let c = computed.expect("computed when handed out");
                return Ok(Some(Computed {
                    tag,
                    version: c.version,
                    grads: c.grads,
                    stats: c.stats,
                    seconds: c.seconds,
                }));
            }
            Some(threads) => loop {
                if let Some(back) = threads.early.remove(&seq) {
                    break back;
                }
                match threads.done.recv_timeout(wait) {
                    Ok(done) => {
                        threads.early.insert(done.seq, done);
                    }
                    Err(RecvTimeoutError::Timeout) => return Ok(None),
                    Err(RecvTimeoutError::Disconnected) => {
                        candle_core::bail!("the gradient workers have stopped")
                    }
                }
            },
        };
        let (_, tag, _) = self.out.pop_front().expect("one is out");
        let (grads, stats) = done.result?;
        Ok(Some(Computed {
            tag,
            version: done.version,
            grads,
            stats,
            seconds: done.seconds,
        }))
    }
}

impl GradientWorkers<usize> {
    /// Computes and applies `works` in order, as the learner does when episodes are always
    /// waiting: hand out while a worker is free, apply each gradient as it comes back in turn.
    /// `version` is the trainer's weights version, counted up by each step. Returns the version
    /// each update's gradient was computed on.
    pub fn run_all(
        &mut self,
        trainer: &mut Trainer,
        version: &mut u64,
        works: impl IntoIterator<Item = Work>,
    ) -> Result<Vec<u64>> {
        let mut works = works.into_iter().enumerate().peekable();
        let mut versions = Vec::new();
        let mut snapshot = Arc::new(trainer.snapshot(*version)?);
        while works.peek().is_some() || self.out() > 0 {
            while self.has_room()
                && let Some((i, work)) = works.next()
            {
                self.submit(trainer, *version, Some(&snapshot), work, i)?;
            }
            let Some(mut c) = self.next(Duration::from_secs(600))? else {
                candle_core::bail!("a gradient worker took over ten minutes");
            };
            versions.resize(versions.len().max(c.tag + 1), 0);
            versions[c.tag] = c.version;
            trainer.apply(&c.grads, &mut c.stats)?;
            *version += 1;
            // Every version is exported, with one worker too, as `learner run` exports each
            // for its broadcast.
            snapshot = Arc::new(trainer.snapshot(*version)?);
        }
        Ok(versions)
    }
}

impl<T> Drop for GradientWorkers<T> {
    /// Closes the job queue and waits for the workers (each finishes the job it has).
    fn drop(&mut self) {
        if let Some(threads) = &mut self.threads {
            threads.jobs = None;
            for handle in threads.handles.drain(..) {
                let _ = handle.join();
            }
        }
    }
}

/// A worker: takes the next job, brings its replica to the job's weights (unless it holds them
/// already) and sends the gradient back, until the queue closes.
fn work_loop(replica: Trainer, queue: &Mutex<Receiver<Job>>, results: &Sender<Done>) {
    let mut holds = 0u64;
    loop {
        let job = match queue.lock() {
            Ok(queue) => queue.recv(),
            Err(_) => return,
        };
        let Ok(job) = job else { return };
        let started = Instant::now();
        let version = job.weights.version;
        let result = if holds == version {
            job.work.gradients(&replica)
        } else {
            replica.load(&job.weights).and_then(|()| {
                holds = version;
                job.work.gradients(&replica)
            })
        };
        let done = Done {
            seq: job.seq,
            version,
            seconds: started.elapsed().as_secs_f64(),
            result,
        };
        if results.send(done).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::AmsGradConfig;
    use model::testing::{policy, random_stacks};

    /// A fixed sequence of updates: episodes of 3 to 7 steps (every third a success) and a
    /// SupCon batch of 6 goal states with every other update.
    fn works(n: usize) -> Vec<Work> {
        (0..n)
            .map(|i| {
                let steps = 3 + i % 5;
                let mut rewards = vec![-0.01f32; steps];
                if i % 3 == 0 {
                    rewards[steps - 1] = 10.0;
                }
                let episode = OwnedEpisode {
                    stacks: random_stacks(steps, 100 + i as u64),
                    instruction: (i % 4) as u32,
                    actions: (0..steps).map(|t| ((t + i) % 3) as u8).collect(),
                    rewards,
                };
                let supcon = (i % 2 == 0)
                    .then(|| (random_stacks(6, 200 + i as u64), vec![0, 1, 2, 0, 1, 2]));
                Work {
                    episodes: vec![episode],
                    supcon,
                }
            })
            .collect()
    }

    fn trainer() -> Trainer {
        let config = AmsGradConfig {
            lr: 1e-3,
            ..AmsGradConfig::default()
        };
        Trainer::new(policy(4), config)
    }

    fn bits(trainer: &Trainer) -> Vec<u32> {
        let mut bits = crate::train::weight_bits(trainer);
        for m in trainer.optimizer.moments().unwrap() {
            bits.extend(m.m.iter().chain(&m.v).chain(&m.v_max).map(|v| v.to_bits()));
        }
        bits
    }

    /// Runs `works` through `count` workers as the learner does (hand out while there is
    /// room, apply in order); the final weights and optimiser state as bits, and the version
    /// each update's gradient was computed on.
    fn through_workers(count: usize, works: Vec<Work>) -> (Vec<u32>, Vec<u64>) {
        let mut trainer = trainer();
        let mut workers = GradientWorkers::<usize>::new(count, &trainer).unwrap();
        let mut version = 1;
        let versions = workers.run_all(&mut trainer, &mut version, works).unwrap();
        assert_eq!(version, 1 + versions.len() as u64);
        (bits(&trainer), versions)
    }

    /// The same updates applied one by one, each gradient computed on a fresh replica holding
    /// the weights of the version `versions` names (kept from the steps before).
    fn replayed(works: &[Work], versions: &[u64]) -> Vec<u32> {
        let mut trainer = trainer();
        let mut history = vec![trainer.snapshot(1).unwrap()];
        for (work, &version) in works.iter().zip(versions) {
            let at = &history[(version - 1) as usize];
            let replica = trainer.replica(at).unwrap();
            let (grads, mut stats) = work.gradients(&replica).unwrap();
            trainer.apply(&grads, &mut stats).unwrap();
            let next = history.len() as u64 + 1;
            history.push(trainer.snapshot(next).unwrap());
        }
        bits(&trainer)
    }

    #[test]
    fn two_workers_give_the_weights_of_their_schedule_applied_one_by_one() {
        let n = 9;
        let (weights, versions) = through_workers(2, works(n));
        // The first two updates are computed on the first weights, every later one a version
        // behind: the staleness is K − 1 = 1 throughout, never more.
        let expected: Vec<u64> = (0..n as u64).map(|j| j.max(1)).collect();
        assert_eq!(versions, expected);
        assert_eq!(weights, replayed(&works(n), &versions));
        // And the stale schedule is another result than today's (version j + 1 for update j).
        let fresh: Vec<u64> = (1..=n as u64).collect();
        assert_ne!(weights, replayed(&works(n), &fresh));
    }

    #[test]
    fn three_workers_stay_within_two_versions() {
        let n = 8;
        let (weights, versions) = through_workers(3, works(n));
        for (j, &v) in versions.iter().enumerate() {
            let applied_at = j as u64 + 1;
            assert!(applied_at - v <= 2, "update {j}: computed on {v}");
        }
        assert_eq!(weights, replayed(&works(n), &versions));
    }

    #[test]
    fn one_worker_is_the_plain_update_bit_for_bit() {
        let n = 6;
        let (weights, versions) = through_workers(1, works(n));
        assert_eq!(versions, (1..=n as u64).collect::<Vec<_>>());
        // Replicas holding each version compute the gradients the trainer itself computes.
        assert_eq!(weights, replayed(&works(n), &versions));
        let mut plain = trainer();
        for work in works(n) {
            let episodes: Vec<Episode> = work.episodes.iter().map(OwnedEpisode::view).collect();
            let supcon = work
                .supcon
                .as_ref()
                .map(|(stacks, labels)| SupconBatch { stacks, labels });
            plain.update(&episodes, supcon.as_ref()).unwrap();
        }
        assert_eq!(weights, bits(&plain));
    }

    #[test]
    fn a_job_without_its_snapshot_is_refused() {
        let trainer = trainer();
        let mut workers = GradientWorkers::<()>::new(2, &trainer).unwrap();
        let work = works(1).pop().unwrap();
        let stale = Arc::new(trainer.snapshot(3).unwrap());
        let e = workers
            .submit(&trainer, 4, Some(&stale), work, ())
            .unwrap_err();
        assert!(e.to_string().contains("without its snapshot"), "{e}");
        assert!(GradientWorkers::<()>::new(0, &trainer).is_err());
    }
}

//! `learner run`: the learner process of a training run.
//!
//! It takes every rollout waiting in shared memory, copies each out once (into the tensor the
//! network reads) and checks it; every `episodes_per_step` episodes it asks the storage daemon
//! for a SupCon batch (the daemon learns the update count from the request) and hands both to
//! a free gradient worker ([`crate::workers`]) with the newest weights; each gradient that
//! comes back, in the order handed out, is one optimizer step, and the new weights are
//! published with their version and update count. Updates are counted in episodes (SPEC §4). Checkpoints are written every `checkpoint_every`
//! updates, at the budget and on SIGINT/SIGTERM; `learner.csv` gets a row every 5 s.

use std::collections::BTreeSet;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, anyhow, bail};
use candle_core::{Device, Tensor};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::gradients::Gradients;
use proto::rollout::{Outcome, Rollout};
use proto::rows::{LearnerRow, header, rounded};
use proto::run_files::{CsvFile, LEARNER_CSV, LEARNER_JSON, checkpoint_path, list_checkpoints};
use proto::sampling_client::DaemonClient;
use proto::usage::Refusals;
use proto::weights::WeightsHeader;
use proto::{
    MAX_EPISODE_STEPS, MapName, NUM_ACTIONS, PROTOCOL_VERSION, STACK_BYTES, ServiceNames,
    Versioned, run_config,
};
use serde::Serialize;
use tracing::{info, warn};

use crate::accumulate::{AUTHORS_WORKERS, Accumulators};
use crate::checkpoint::{self, Counters};
use crate::loss::NGU_BETA;
use crate::optim::AmsGradConfig;
use crate::train::{Trainer, UpdateStats};
use crate::workers::{Computed, GradientWorkers, OwnedEpisode, Work};
use model::runtime::DeviceKind;
use model::{ModelConfig, Ngu, Policy, SeededInit};

/// What `learner run` is told.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerOptions {
    /// The run directory.
    pub run_dir: PathBuf,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run's id: rollouts of another run are refused.
    pub run_id: u64,
    /// The map.
    pub map: MapName,
    /// Train with SupCon (every method but A3C and A3C + NGU).
    pub supcon: bool,
    /// Train NGU's networks and on its intrinsic reward (`--method ngu`).
    pub ngu: bool,
    /// Stacks per SupCon batch (SPEC: 80).
    pub supcon_batch: usize,
    /// Episodes folded into one optimizer step.
    pub episodes_per_step: usize,
    /// Gradient workers: updates computed side by side, applied one by one in the order
    /// their episodes were taken (1: in the learner thread).
    pub gradient_workers: usize,
    /// What each step is taken with: the episode's gradient, or the authors' running sums
    /// ([`crate::accumulate`]).
    pub gradients: Gradients,
    /// Clip each step's gradient (or the authors' running sum) to this global norm (`None`:
    /// no clip, the default of plain gradients; the paper's 10 with `--max-grad-norm 10`).
    pub max_grad_norm: Option<f64>,
    /// AMSGrad's epsilon.
    pub adam_eps: f64,
    /// Stop after this many updates (0: run until stopped).
    pub updates: u64,
    /// Updates between checkpoints.
    pub checkpoint_every: u64,
    /// Seed of the initial network.
    pub seed: u64,
    /// Continue from the run directory's newest checkpoint.
    pub resume: bool,
    /// Where the training maths runs.
    pub device: DeviceKind,
    /// With actor hosts (`run.sh --listen`): the ids below this are this host's actors, the
    /// others came through the bridge. The progress line counts both.
    pub local_actors: Option<u32>,
}

const REPORT_EVERY: Duration = Duration::from_secs(5);
const SUPCON_TIMEOUT: Duration = Duration::from_secs(2);
/// The shortest time between two weight broadcasts of a GPU learner.
const BROADCAST_EVERY_GPU: Duration = Duration::from_millis(10);

/// Whether [`starting_point`] may change the run directory: a `--check` only looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Damaged {
    /// Rename a damaged checkpoint to `<name>.damaged` before trying the one before it.
    MoveAside,
    /// Leave it where it is and try the one before it.
    Leave,
}

/// The trainer and counters a run starts from: fresh, or its newest good checkpoint with
/// `resume`. Refuses to overwrite a run that has checkpoints without `resume`, and to resume
/// one that has none.
pub fn starting_point(options: &LearnerOptions, damaged: Damaged) -> Result<(Trainer, Counters)> {
    let config = ModelConfig::paper(options.map.targets().len());
    let device = options.device.open()?;
    let policy = Policy::new(&config, SeededInit::var_builder(options.seed, &device))?;
    let adam = AmsGradConfig {
        eps: options.adam_eps,
        ..AmsGradConfig::default()
    };
    let mut trainer = if options.ngu {
        let nets = Ngu::new(options.seed, &device, true)?;
        Trainer::with_ngu(policy, nets, adam)
    } else {
        Trainer::new(policy, adam)
    };
    trainer.max_grad_norm = options.max_grad_norm;
    let checkpoints = list_checkpoints(&options.run_dir).with_context(|| {
        format!(
            "cannot list the checkpoints of {}",
            options.run_dir.display()
        )
    })?;
    match (checkpoints.last(), options.resume) {
        (Some((_, path)), false) => bail!(
            "{} already holds checkpoints (newest {}); pass --resume to continue it or choose \
             another run directory",
            options.run_dir.display(),
            path.display()
        ),
        (None, true) => bail!(
            "cannot resume {}: it holds no checkpoint",
            options.run_dir.display()
        ),
        (None, false) => {
            if options.gradients == Gradients::Authors {
                let params: Vec<_> = trainer.params().into_iter().map(|(_, t)| t).collect();
                trainer.accumulators = Some(Accumulators::zeros(AUTHORS_WORKERS, &params)?);
            }
            Ok((trainer, Counters::default()))
        }
        (Some(_), true) => {
            let loaded = resume_from_newest_good(options, checkpoints, &trainer, damaged)?;
            let recorded = match &loaded.accumulators {
                Some(_) => Gradients::Authors,
                None => Gradients::Plain,
            };
            if recorded != options.gradients {
                bail!(
                    "the run was trained with --gradients {recorded}; it resumes only with \
                     them, not --gradients {}",
                    options.gradients
                );
            }
            let eps = loaded.optimizer.config().eps;
            if eps != options.adam_eps {
                bail!(
                    "the run was trained with --adam-eps {eps:e}; it resumes only with it, \
                     not {:e}",
                    options.adam_eps
                );
            }
            trainer.accumulators = loaded.accumulators;
            trainer.optimizer = loaded.optimizer;
            if let (Some(ngu), Some(frames)) = (&mut trainer.ngu, loaded.frames) {
                let (mean, std) = frames.normalisation();
                ngu.nets.set_normalisation(&mean, &std)?;
                ngu.frames = frames;
            }
            Ok((trainer, loaded.counters))
        }
    }
}

/// Loads the newest checkpoint that reads back whole. A damaged one (bad checksum, truncated)
/// is skipped with a warning, and with [`Damaged::MoveAside`] renamed to `<name>.damaged`
/// (kept for a look, out of every listing); a checkpoint of another map or network stops the
/// resume.
fn resume_from_newest_good(
    options: &LearnerOptions,
    mut checkpoints: Vec<(u64, PathBuf)>,
    trainer: &Trainer,
    damaged: Damaged,
) -> Result<checkpoint::Loaded> {
    let mut newest_error = None;
    while let Some((_, path)) = checkpoints.pop() {
        match checkpoint::load(&path, trainer, options.map.as_str()) {
            Ok(loaded) => {
                info!(
                    "resumed from {} ({} updates, weights version {})",
                    path.display(),
                    loaded.counters.updates,
                    loaded.counters.weights_version
                );
                return Ok(loaded);
            }
            Err(e @ checkpoint::CheckpointError::Corrupt { .. }) => {
                if damaged == Damaged::MoveAside {
                    let mut aside = path.clone().into_os_string();
                    aside.push(".damaged");
                    std::fs::rename(&path, &aside)
                        .with_context(|| format!("cannot move {} aside", path.display()))?;
                    warn!(
                        "{e}; moved it to {} and trying the checkpoint before it",
                        Path::new(&aside).display()
                    );
                } else {
                    warn!("{e}; a run would resume from the checkpoint before it");
                }
                newest_error.get_or_insert(e);
            }
            Err(e) => return Err(e.into()),
        }
    }
    bail!(
        "cannot resume {}: none of its checkpoints is readable (the newest: {})",
        options.run_dir.display(),
        newest_error.map(|e| e.to_string()).unwrap_or_default()
    )
}

/// One rollout copied out of shared memory.
struct Copied {
    /// What the learner trains on; its rewards are the rollout's plus β times the intrinsic
    /// rewards with NGU.
    episode: OwnedEpisode,
    taken: Taken,
}

/// What the learner counts of an episode once its update is applied.
struct Taken {
    /// The episode's intrinsic rewards summed (before β; 0 without NGU).
    intrinsic: f64,
    behaviour_version: u64,
    success: bool,
    actor_id: u32,
    steps: u64,
}

/// Copies a rollout of this build and run out (with `ngu`, adding β times its intrinsic
/// rewards to its rewards); the reason when it is refused.
fn copy_rollout(
    r: &Rollout,
    n_targets: usize,
    ngu: bool,
    device: &Device,
) -> Result<Copied, String> {
    let steps = r.steps as usize;
    if !(1..=MAX_EPISODE_STEPS).contains(&steps) {
        return Err(format!(
            "a rollout of {steps} steps (1 to {MAX_EPISODE_STEPS})"
        ));
    }
    if r.instruction as usize >= n_targets {
        return Err(format!(
            "instruction {} of a map with {n_targets} targets",
            r.instruction
        ));
    }
    if let Some(a) = r.actions[..steps]
        .iter()
        .find(|&&a| a as usize >= NUM_ACTIONS)
    {
        return Err(format!("action {a} (there are {NUM_ACTIONS})"));
    }
    let stacks = Tensor::from_slice(
        &r.observations[..steps * STACK_BYTES],
        (steps, 16, 42, 42),
        device,
    )
    .map_err(|e| e.to_string())?;
    let intrinsic = &r.intrinsic[..steps];
    if let Some(bad) = intrinsic.iter().find(|v| !v.is_finite()) {
        return Err(format!("an intrinsic reward of {bad}"));
    }
    let rewards = if ngu {
        let beta = NGU_BETA as f32;
        r.rewards[..steps]
            .iter()
            .zip(intrinsic)
            .map(|(e, i)| e + beta * i)
            .collect()
    } else {
        r.rewards[..steps].to_vec()
    };
    Ok(Copied {
        episode: OwnedEpisode {
            stacks,
            instruction: r.instruction,
            actions: r.actions[..steps].to_vec(),
            rewards,
        },
        taken: Taken {
            intrinsic: intrinsic.iter().map(|&v| f64::from(v)).sum(),
            behaviour_version: r.behaviour_version,
            success: Outcome::from_code(r.outcome) == Some(Outcome::Success),
            actor_id: r.actor_id,
            steps: steps as u64,
        },
    })
}

/// Sums over a reporting interval.
#[derive(Default)]
struct Interval {
    updates: u64,
    steps: u64,
    stats: UpdateStats,
    supcon: u64,
    supcon_steps: u64,
    lag_sum: u64,
    lag_max: u64,
    /// Over the updates: the version applied to minus the version computed on.
    staleness_sum: u64,
    staleness_max: u64,
    successes: u64,
    update_s: f64,
    intrinsic: f64,
    /// The actors whose episodes were trained on.
    actors: BTreeSet<u32>,
}

impl Interval {
    /// Adds one update's losses.
    fn add(&mut self, stats: &UpdateStats) {
        self.supcon_steps += 1;
        self.supcon += u64::from(stats.supcon.is_some());
        let sum = |a: Option<f64>, b: Option<f64>| b.map(|b| a.unwrap_or(0.0) + b).or(a);
        let s = &mut self.stats;
        s.total += stats.total;
        s.policy += stats.policy;
        s.value += stats.value;
        s.entropy += stats.entropy;
        s.supcon = Some(s.supcon.unwrap_or(0.0) + stats.supcon.unwrap_or(0.0));
        s.grad_norm += stats.grad_norm;
        s.inverse = sum(s.inverse, stats.inverse);
        s.rnd = sum(s.rnd, stats.rnd);
    }
}

/// Asks the daemon for a SupCon batch at `updates` (it learns the count from the request);
/// `None` when it does not answer in time (said once, and once when it answers again) or has
/// fewer than two goal states to give.
fn supcon_batch(
    client: &mut DaemonClient,
    options: &LearnerOptions,
    updates: u64,
    device: &Device,
    silent: &mut bool,
) -> Result<Option<(Tensor, Vec<u32>)>> {
    let response = client
        .request(options.supcon_batch, updates, SUPCON_TIMEOUT)
        .map_err(anyhow::Error::msg)?;
    match (&response, *silent) {
        (None, false) => {
            warn!("the storage daemon does not answer; training without SupCon");
            *silent = true;
        }
        (Some(_), true) => {
            info!("the storage daemon answers again; SupCon is back");
            *silent = false;
        }
        _ => {}
    }
    let Some(b) = response.filter(|b| b.count >= 2) else {
        return Ok(None);
    };
    let n = b.count as usize;
    let stacks = Tensor::from_slice(&b.observations[..n * STACK_BYTES], (n, 16, 42, 42), device)?;
    Ok(Some((stacks, b.labels[..n].to_vec())))
}

fn write_checkpoint(
    trainer: &Trainer,
    counters: &Counters,
    options: &LearnerOptions,
) -> Result<()> {
    let path = checkpoint_path(&options.run_dir, counters.updates);
    std::fs::create_dir_all(path.parent().expect("checkpoints folder"))?;
    checkpoint::save(&path, trainer, counters, options.map.as_str())?;
    info!(
        "checkpoint {} ({} updates)",
        path.display(),
        counters.updates
    );
    Ok(())
}

fn open_csv(path: &Path, resume: bool) -> Result<CsvFile> {
    if !resume {
        File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    }
    let (csv, upgraded) = proto::run_files::continue_csv(path, &header::<LearnerRow>())
        .context("cannot continue learner.csv")?;
    if upgraded {
        info!("{}: added the columns of this version", path.display());
    }
    Ok(csv)
}

/// The learner's iceoryx2 ports, opened together (the node last, so it outlives them).
struct Ports {
    rollouts: Subscriber<ipc::Service, Rollout, ()>,
    weights: Publisher<ipc::Service, [f32], WeightsHeader>,
    node: Node<ipc::Service>,
}

impl Ports {
    /// Creates the run `prefix`'s node and opens the rollout subscriber and the weights
    /// publisher (for `n_params` floats) on it.
    fn open(prefix: &str, n_params: usize) -> Result<Ports> {
        let names = ServiceNames::new(prefix)?;
        let node = NodeBuilder::new()
            .config(&run_config(prefix)?)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("cannot create the learner's iceoryx2 node: {e:?}"))?;
        let rollouts = proto::rollout::open_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("cannot subscribe to rollouts: {e:?}"))?;
        let weights = proto::weights::open_service(&node, &names)?
            .publisher_builder()
            .initial_max_slice_len(n_params)
            .create()
            .map_err(|e| anyhow!("cannot publish weights: {e:?}"))?;
        Ok(Ports {
            rollouts,
            weights,
            node,
        })
    }
}

/// How a learner run ended; both after a final checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// The update budget was reached.
    Budget,
    /// SIGINT or SIGTERM came first: the run can be resumed.
    Signal,
}

/// Runs the learner until its budget, SIGINT or SIGTERM.
pub fn run(options: LearnerOptions) -> Result<Stopped> {
    std::fs::create_dir_all(&options.run_dir)
        .with_context(|| format!("cannot create {}", options.run_dir.display()))?;
    let (mut trainer, mut counters) = starting_point(&options, Damaged::MoveAside)?;
    std::fs::write(
        options.run_dir.join(LEARNER_JSON),
        serde_json::to_string_pretty(&options)? + "\n",
    )?;
    let mut csv = open_csv(&options.run_dir.join(LEARNER_CSV), options.resume)?;
    let device = trainer.policy.device().clone();
    let n_targets = options.map.targets().len();
    let n_params = trainer.policy.n_params();
    let n_values = trainer.export_flat()?.len();

    // The node is bound first, so it is dropped after the ports made from it.
    let Ports {
        node,
        rollouts,
        weights,
    } = Ports::open(&options.prefix, n_values)?;
    let mut daemon = if options.supcon {
        Some(DaemonClient::open(&options.prefix, options.run_id).map_err(anyhow::Error::msg)?)
    } else {
        None
    };
    let publish = |flat: &[f32], counters: &Counters| -> Result<()> {
        let mut sample = weights
            .loan_slice_uninit(flat.len())
            .map_err(|e| anyhow!("cannot loan a weights sample: {e:?}"))?;
        *sample.user_header_mut() = WeightsHeader {
            version: PROTOCOL_VERSION,
            reserved: 0,
            run_id: options.run_id,
            weights_version: counters.weights_version,
            learner_updates: counters.updates,
            n_params: flat.len() as u64,
        };
        sample
            .write_from_slice(flat)
            .send()
            .map_err(|e| anyhow!("cannot publish weights: {e:?}"))?;
        Ok(())
    };
    if counters.weights_version == 0 {
        counters.weights_version = 1;
    }
    let mut workers =
        GradientWorkers::<(Vec<Taken>, f64)>::new(options.gradient_workers, &trainer)?;
    // With K > 1 workers the newest weights go to them as the snapshot that is also broadcast.
    let mut snapshot = match workers.need_snapshots() {
        true => Some(Arc::new(trainer.snapshot(counters.weights_version)?)),
        false => None,
    };
    // iceoryx2 installs its SIGINT/SIGTERM handler at the node's first wait: wait once before
    // the first weights go out, so that a signal from then on stops the learner cleanly (with
    // its checkpoint) instead of killing it.
    let signalled_early = node.wait(Duration::ZERO).is_err();
    match &snapshot {
        Some(s) => publish(&s.flat, &counters)?,
        None => publish(&trainer.export_flat()?, &counters)?,
    }
    let mut last_publish = Instant::now();
    info!(
        "learning {} ({} parameters, SupCon {}{}), {} episode(s) per step, {} gradient \
         worker(s), {} gradients, clip {}, Adam's epsilon {:e}, budget {}",
        options.map,
        n_params,
        if options.supcon { "on" } else { "off" },
        if options.ngu {
            format!(
                ", NGU on: {} more values in the weights message, β = {NGU_BETA}",
                n_values - n_params
            )
        } else {
            String::new()
        },
        options.episodes_per_step,
        workers.count(),
        options.gradients,
        options
            .max_grad_norm
            .map_or("off".to_string(), |c| c.to_string()),
        options.adam_eps,
        if options.updates == 0 {
            "none".to_string()
        } else {
            format!("{} updates", options.updates)
        }
    );

    let eps = options.episodes_per_step;
    let mut pending: Vec<Copied> = Vec::new();
    let mut refused = 0u64;
    let mut refusals = Refusals::new("rollout");
    let mut interval = Interval::default();
    let mut since = Instant::now();
    let mut last_connect = Instant::now();
    let mut daemon_silent = false;
    let mut last_checkpoint = counters.updates;
    // Set at a signal or the budget; the loop ends once the gradients out are applied.
    let mut stopping: Option<Stopped> = signalled_early.then_some(Stopped::Signal);
    let stopped = loop {
        if stopping.is_none() {
            if node.wait(Duration::ZERO).is_err() {
                stopping = Some(Stopped::Signal);
            } else if options.updates > 0 && counters.updates >= options.updates {
                stopping = Some(Stopped::Budget);
            }
        }
        if let Some(why) = stopping
            && workers.out() == 0
        {
            break why;
        }
        let mut progressed = false;
        if stopping.is_none() {
            // Take every waiting rollout at once, and no more until they are handed out: each
            // actor's queue holds one, so the policy lag stays bounded by the actors' queues,
            // and no actor's queue is served before another's.
            let mut draining = pending.len() < eps;
            while draining {
                let Some(sample) = rollouts
                    .receive()
                    .map_err(|e| anyhow!("cannot receive a rollout: {e:?}"))?
                else {
                    draining = false;
                    continue;
                };
                // Another build, another run and a malformed rollout are each said on their own.
                let copied = match sample.payload().check(options.run_id) {
                    Err(e) => Err(refusals.protocol(&e)),
                    Ok(()) => copy_rollout(sample.payload(), n_targets, options.ngu, &device)
                        .map_err(|why| refusals.content(&why)),
                };
                match copied {
                    Ok(c) => {
                        let r = sample.payload();
                        trainer.observe(&r.observations[..r.steps as usize * STACK_BYTES])?;
                        pending.push(c);
                    }
                    Err(line) => {
                        refused += 1;
                        if let Some(line) = line {
                            warn!("{line} ({refused} refused so far)");
                        }
                    }
                }
            }
            if last_connect.elapsed() >= Duration::from_secs(1) {
                // Late-joining actors get the newest weights from the history at once.
                let _ = weights.update_connections();
                last_connect = Instant::now();
            }
            // Hand episodes to the free workers, never past the budget.
            while workers.has_room()
                && pending.len() >= eps
                && (options.updates == 0
                    || counters.updates + ((workers.out() * eps) as u64) < options.updates)
            {
                let started = Instant::now();
                let batch: Vec<Copied> = pending.drain(..eps).collect();
                let supcon = match &mut daemon {
                    Some(client) => supcon_batch(
                        client,
                        &options,
                        counters.updates,
                        &device,
                        &mut daemon_silent,
                    )?,
                    None => None,
                };
                let (episodes, taken) = batch.into_iter().map(|c| (c.episode, c.taken)).unzip();
                let work = Work { episodes, supcon };
                let tag = (taken, started.elapsed().as_secs_f64());
                workers.submit(
                    &trainer,
                    counters.weights_version,
                    snapshot.as_ref(),
                    work,
                    tag,
                )?;
                progressed = true;
            }
        }
        // Apply the gradients back, in the order their episodes were handed out; wait for one
        // only when no worker is free (or at the end), while the actors keep playing.
        let mut wait = if workers.has_room() && stopping.is_none() {
            Duration::ZERO
        } else {
            Duration::from_micros(500)
        };
        while let Some(computed) = workers.next(wait)? {
            wait = Duration::ZERO;
            progressed = true;
            let started = Instant::now();
            let Computed {
                tag: (taken, request_s),
                version,
                grads,
                mut stats,
                seconds,
            } = computed;
            trainer.apply(&grads, &mut stats)?;
            counters.updates += taken.len() as u64;
            counters.episodes += taken.len() as u64;
            let staleness = counters.weights_version - version;
            interval.staleness_sum += staleness;
            interval.staleness_max = interval.staleness_max.max(staleness);
            for t in &taken {
                let lag = counters.weights_version.saturating_sub(t.behaviour_version);
                interval.lag_sum += lag;
                interval.lag_max = interval.lag_max.max(lag);
                interval.successes += u64::from(t.success);
                interval.steps += t.steps;
                interval.intrinsic += t.intrinsic;
                interval.actors.insert(t.actor_id);
            }
            counters.weights_version += 1;
            if workers.need_snapshots() {
                snapshot = Some(Arc::new(trainer.snapshot(counters.weights_version)?));
            }
            // On the CPU every update is broadcast. A GPU learner can step far more often than
            // actors start episodes (they take new weights per episode), so its weights come to
            // the host at most every BROADCAST_EVERY_GPU; the versions in between are skipped.
            if device.is_cpu() || last_publish.elapsed() >= BROADCAST_EVERY_GPU {
                match &snapshot {
                    Some(s) => publish(&s.flat, &counters)?,
                    None => publish(&trainer.export_flat()?, &counters)?,
                }
                last_publish = Instant::now();
            }
            interval.update_s += request_s + seconds + started.elapsed().as_secs_f64();
            interval.updates += taken.len() as u64;
            interval.add(&stats);

            if counters.updates / options.checkpoint_every
                > last_checkpoint / options.checkpoint_every
            {
                write_checkpoint(&trainer, &counters, &options)?;
                last_checkpoint = counters.updates;
            }
            if since.elapsed() >= REPORT_EVERY {
                report(
                    &mut csv,
                    &counters,
                    &interval,
                    since.elapsed().as_secs_f64(),
                    options.local_actors,
                )?;
                interval = Interval::default();
                since = Instant::now();
            }
        }
        if !progressed && stopping.is_none() && node.wait(Duration::from_micros(500)).is_err() {
            stopping = Some(Stopped::Signal);
        }
    };
    if interval.updates > 0 {
        report(
            &mut csv,
            &counters,
            &interval,
            since.elapsed().as_secs_f64(),
            options.local_actors,
        )?;
    }
    if counters.updates != last_checkpoint || list_checkpoints(&options.run_dir)?.is_empty() {
        write_checkpoint(&trainer, &counters, &options)?;
    }
    info!(
        "{} after {} updates",
        match stopped {
            Stopped::Signal => "stopped by a signal",
            Stopped::Budget => "reached the budget",
        },
        counters.updates
    );
    Ok(stopped)
}

/// The actors an interval trained on, in words: with actor hosts, how many are this host's
/// (ids below `local`) and how many came through the bridge.
fn actors_text(actors: &BTreeSet<u32>, local: Option<u32>) -> String {
    match local {
        None => format!("{} actors", actors.len()),
        Some(local) => {
            let here = actors.range(..local).count();
            format!("{here} local + {} remote actors", actors.len() - here)
        }
    }
}

fn report(
    csv: &mut CsvFile,
    c: &Counters,
    i: &Interval,
    seconds: f64,
    local_actors: Option<u32>,
) -> Result<()> {
    let steps = i.supcon_steps.max(1) as f64;
    let n = i.updates.max(1) as f64;
    let supcon = (i.supcon > 0).then(|| i.stats.supcon.unwrap_or(0.0) / i.supcon as f64);
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    let row = LearnerRow {
        unix_time: rounded(now, 3),
        updates: c.updates,
        episodes: c.episodes,
        weights_version: c.weights_version,
        episodes_per_s: rounded(i.updates as f64 / seconds, 3),
        env_steps_per_s: rounded(i.steps as f64 / seconds, 1),
        loss_total: rounded(i.stats.total / steps, 5),
        loss_policy: rounded(i.stats.policy / steps, 5),
        loss_value: rounded(i.stats.value / steps, 5),
        entropy: rounded(i.stats.entropy / steps, 5),
        entropy_per_step: Some(rounded(i.stats.entropy / i.steps.max(1) as f64, 5)),
        loss_supcon: supcon.map(|s| rounded(s, 5)),
        grad_norm: rounded(i.stats.grad_norm / steps, 4),
        policy_lag_mean: rounded(i.lag_sum as f64 / n, 2),
        policy_lag_max: i.lag_max,
        gradient_staleness_mean: Some(rounded(i.staleness_sum as f64 / steps, 2)),
        gradient_staleness_max: Some(i.staleness_max),
        training_success: rounded(i.successes as f64 / n, 4),
        supcon_share: Some(rounded(i.supcon as f64 / steps, 3)),
        update_ms: Some(rounded(1e3 * i.update_s / steps, 2)),
        intrinsic_reward: i.stats.rnd.is_some().then(|| rounded(i.intrinsic / n, 4)),
        loss_inverse: i.stats.inverse.map(|l| rounded(l / steps, 5)),
        loss_rnd: i.stats.rnd.map(|l| rounded(l / steps, 6)),
    };
    csv.append_rows(&[row])?;
    let supcon = supcon.map_or("off".to_string(), |s| format!("{s:.5}"));
    let ngu = match (i.stats.rnd, i.stats.inverse) {
        (Some(rnd), inverse) => format!(
            ", intrinsic {:.2}/episode, inverse {:.3}, rnd {:.4}",
            i.intrinsic / n,
            inverse.unwrap_or(0.0) / steps,
            rnd / steps
        ),
        (None, _) => String::new(),
    };
    info!(
        "{} updates · {:.1} updates/s · {:.0} env steps/s · loss {:.3} (supcon {}{}) · entropy \
         {:.3} nats/step · grad norm {:.2} · policy lag {:.1} (max {}) · gradient staleness \
         {:.1} (max {}) · training success {:.1}% · {:.1} ms/update · {}",
        c.updates,
        i.updates as f64 / seconds,
        i.steps as f64 / seconds,
        i.stats.total / steps,
        supcon,
        ngu,
        i.stats.entropy / i.steps.max(1) as f64,
        i.stats.grad_norm / steps,
        i.lag_sum as f64 / n,
        i.lag_max,
        i.staleness_sum as f64 / steps,
        i.staleness_max,
        100.0 * i.successes as f64 / n,
        1e3 * i.update_s / steps,
        actors_text(&i.actors, local_actors),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_counts_local_and_remote_actors() {
        let actors: BTreeSet<u32> = [0, 1, 2, 5, 7].into_iter().collect();
        assert_eq!(actors_text(&actors, None), "5 actors");
        // Ids 0 and 1 are this host's; 2, 5 and 7 came through the bridge.
        assert_eq!(actors_text(&actors, Some(2)), "2 local + 3 remote actors");
        // A run of remote actors only.
        assert_eq!(actors_text(&actors, Some(0)), "0 local + 5 remote actors");
        assert_eq!(
            actors_text(&BTreeSet::new(), Some(3)),
            "0 local + 0 remote actors"
        );
    }
}

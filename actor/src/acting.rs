//! `actor run`: simulators and a read-only copy of the policy, talking to the daemon and the
//! learner over iceoryx2.
//!
//! One process plays `envs` episodes side by side and runs the policy once per step for all of
//! them (batched inference), each in a [`World`] of its own: the built-in simulator, or a
//! ViZDoom game with `--env vizdoom` (an engine that fails, its env process dead, ends the
//! actor with its error, and the supervisor restarts it as it does a dead actor). Each
//! episode's instruction is drawn from the daemon's querying distribution. While the daemon
//! says it is warming up, actions are uniformly random and the episode only feeds the storage
//! (its goal state, if any, and its result); afterwards actions are sampled from the policy,
//! and the whole episode goes to the learner as one rollout, the goal state (the stack acted on
//! at the last step) to the daemon on success, and the result to the daemon always. New weights
//! are taken when an episode starts (with several envs, the others' running episodes continue
//! under them); each rollout carries the version of the weights it began with.
//!
//! With `--method ngu` the actor also runs NGU's networks (broadcast in the same weights
//! message, after the policy's): after every step of a policy episode one batched pass gives
//! each new state's embedding and RND error, and [`crate::novelty`] turns them into the
//! step's intrinsic reward, which travels in the rollout; the episode's first observation seeds
//! its memory. The progress line gives that pass's cost per step beside the policy's.
//!
//! Nothing is published into the void: a channel with no reader (daemon or learner not up, or
//! restarting) makes the actor wait, saying so once, until the reader is back; a full queue
//! makes it wait too (iceoryx2 blocks the publisher), and both waits are counted in the
//! progress line.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use candle_core::{Device, Tensor};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory;
use model::{LstmState, ModelConfig, Ngu, Policy, SeededInit};
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::querying::QueryingDistribution;
use proto::rollout::{Outcome, Rollout, RolloutHeader};
use proto::usage::Refusals;
use proto::{
    Action, MAX_EPISODE_STEPS, MapName, NUM_ACTIONS, PROTOCOL_VERSION, STACK_BYTES, ServiceNames,
    Versioned, run_config,
};
use rand_core::Rng;
use rand_pcg::Pcg64Mcg;
use tracing::{info, warn};

use crate::novelty::{self, EpisodicMemory, NoveltyStats};
use crate::world::World;
use sim::{seeded_rng, uniform, uniform_index};

/// What `actor run` is told.
#[derive(Debug, Clone)]
pub struct ActOptions {
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The map.
    pub map: MapName,
    /// This actor's id (distinct per actor of a run).
    pub actor_id: u32,
    /// Episodes played side by side.
    pub envs: usize,
    /// Seed; env `k` of actor `a` in its life `l` plays from stream (seed, a·1000 + k + l·2³²).
    pub seed: u64,
    /// Which start of this actor in the run this is (0: the first of a fresh run): each life
    /// draws its layouts and actions from streams of its own and numbers its episodes from
    /// `l·2³²`, so a restarted actor neither replays nor renumbers the episodes it played.
    pub life: u64,
    /// The run's id: the weights and querying distributions of another run are refused, and
    /// every message sent carries it.
    pub run_id: u64,
    /// Compute NGU's intrinsic reward (`--method ngu`).
    pub ngu: bool,
}

/// One world and the episode it is playing.
struct Slot {
    env: Box<dyn World>,
    instruction: u32,
    behaviour_version: u64,
    random: bool,
    steps: usize,
    rewards: [f32; MAX_EPISODE_STEPS],
    intrinsic: [f32; MAX_EPISODE_STEPS],
    memory: EpisodicMemory,
    actions: [u8; MAX_EPISODE_STEPS],
    stacks: Vec<u8>,
    h: Vec<f32>,
    c: Vec<f32>,
    episode_id: u64,
    active: bool,
}

/// Rates for the progress line.
#[derive(Default)]
struct Progress {
    episodes: u64,
    steps: u64,
    successes: u64,
    policy_episodes: u64,
    inference_s: f64,
    inferences: u64,
    bonus_s: f64,
    blocked_s: f64,
}

/// One progress line: rates over the time since `since`, the cost of inference (and of NGU's
/// bonus when `ngu`), and the storage's warm-up while it lasts.
fn progress_line(
    progress: &Progress,
    since: Instant,
    weights_version: u64,
    ngu: bool,
    dist: &QueryingDistribution,
) -> String {
    let secs = since.elapsed().as_secs_f64();
    let per_step = |s: f64| 1e3 * s / progress.inferences.max(1) as f64;
    let bonus = if ngu {
        format!(", NGU bonus {:.2} ms/step", per_step(progress.bonus_s))
    } else {
        String::new()
    };
    let warm_up = if dist.warming_up != 0 {
        format!(
            " (warming up: {} of {} goal states)",
            dist.goal_states, dist.warmup_goal_states
        )
    } else {
        String::new()
    };
    format!(
        "{:.1} episodes/s, {:.0} steps/s, training success {:.1}% of {}, weights version \
         {weights_version}, inference {:.2} ms/step{bonus}, waited {:.1} s{warm_up}",
        progress.episodes as f64 / secs,
        progress.steps as f64 / secs,
        100.0 * progress.successes as f64 / progress.policy_episodes.max(1) as f64,
        progress.policy_episodes,
        per_step(progress.inference_s),
        progress.blocked_s,
    )
}

/// NGU's networks and the actor's running statistics of the bonus.
struct NguActing {
    nets: Ngu,
    stats: NoveltyStats,
}

impl NguActing {
    /// The embeddings and RND errors of the current observations of `which` slots.
    fn pass(&self, slots: &[Slot], which: &[usize]) -> Result<(Vec<Vec<f32>>, Vec<f32>)> {
        let stacks = observations(slots, which, &Device::Cpu)?;
        let embeddings = self.nets.embed(&stacks)?.to_vec2::<f32>()?;
        let errors = self.nets.rnd_errors(&stacks)?.to_vec1::<f32>()?;
        Ok((embeddings, errors))
    }
}

/// The current observations of `which` slots as one `[B, 16, 42, 42]` batch.
fn observations(slots: &[Slot], which: &[usize], device: &Device) -> Result<Tensor> {
    let mut stacks = Vec::with_capacity(which.len() * STACK_BYTES);
    for &k in which {
        stacks.extend_from_slice(slots[k].env.observation());
    }
    Ok(Tensor::from_vec(stacks, (which.len(), 16, 42, 42), device)?)
}

type Pub<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
type PubFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// The channels of one actor.
struct Ports {
    rollouts: Pub<Rollout>,
    rollout_service: PubFactory<Rollout>,
    goals: Pub<GoalState>,
    goal_service: PubFactory<GoalState>,
    results: Pub<EpisodeResult>,
    result_service: PubFactory<EpisodeResult>,
    querying: iceoryx2::port::subscriber::Subscriber<ipc::Service, QueryingDistribution, ()>,
    weights:
        iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], proto::weights::WeightsHeader>,
    node: Node<ipc::Service>,
}

fn open_ports(prefix: &str) -> Result<Ports> {
    let names = ServiceNames::new(prefix)?;
    let node = NodeBuilder::new()
        .config(&run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create the actor's iceoryx2 node: {e:?}"))?;
    let rollout_service = proto::rollout::open_service(&node, &names)?;
    let goal_service = proto::goal::open_service(&node, &names)?;
    let result_service = proto::episode::open_service(&node, &names)?;
    let port = |what: &str, e: &dyn std::fmt::Debug| anyhow!("cannot open the {what} port: {e:?}");
    Ok(Ports {
        rollouts: rollout_service
            .publisher_builder()
            .create()
            .map_err(|e| port("rollout", &e))?,
        goals: goal_service
            .publisher_builder()
            .create()
            .map_err(|e| port("goal-state", &e))?,
        results: result_service
            .publisher_builder()
            .create()
            .map_err(|e| port("episode-result", &e))?,
        querying: proto::querying::open_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(|e| port("querying", &e))?,
        weights: proto::weights::open_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(|e| port("weights", &e))?,
        rollout_service,
        goal_service,
        result_service,
        node,
    })
}

/// Why the acting loop ends before a signal asks it to.
#[derive(Debug)]
enum Ended {
    /// SIGINT / SIGTERM: a clean stop.
    Stopped,
    /// A message could not be sent: the process fails, naming it.
    SendFailed(String),
}

/// Waits until `service` has a reader, logging once; `Err(Ended::Stopped)` on a signal.
fn wait_for_reader<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &PubFactory<T>,
    publisher: &Pub<T>,
    who: &str,
    progress: &mut Progress,
) -> Result<(), Ended> {
    if service.dynamic_config().number_of_subscribers() > 0 {
        return Ok(());
    }
    let started = Instant::now();
    info!("no {who} is listening; waiting for it before sending more");
    while service.dynamic_config().number_of_subscribers() == 0 {
        node.wait(Duration::from_millis(20))
            .map_err(|_| Ended::Stopped)?;
    }
    let _ = publisher.update_connections();
    info!(
        "the {who} is back after {:.1} s",
        started.elapsed().as_secs_f64()
    );
    progress.blocked_s += started.elapsed().as_secs_f64();
    Ok(())
}

/// Runs the actor in `worlds` (one per env, each reseeded here for its stream) until SIGINT
/// or SIGTERM; `engine` names them for the log.
pub fn run(options: ActOptions, worlds: Vec<Box<dyn World>>, engine: &str) -> Result<()> {
    assert_eq!(worlds.len(), options.envs, "one world per env");
    let ports = open_ports(&options.prefix)?;
    let n_targets = options.map.targets().len();
    let device = Device::Cpu;
    let config = ModelConfig::paper(n_targets);
    let policy = Policy::new(
        &config,
        SeededInit::inference_builder(options.seed, &device),
    )?;
    let mut ngu = if options.ngu {
        Some(NguActing {
            nets: Ngu::new(options.seed, &device, false)?,
            stats: NoveltyStats::default(),
        })
    } else {
        None
    };
    let n_policy = policy.n_params();
    let n_values = n_policy + ngu.as_ref().map_or(0, |n| n.nets.n_values());
    let mut weights_version = 0u64;
    let life = options.life << 32;
    let mut rng = seeded_rng(options.seed, 1_000_000 + u64::from(options.actor_id) + life);
    let mut slots: Vec<Slot> = worlds
        .into_iter()
        .enumerate()
        .map(|(k, mut env)| {
            let stream = u64::from(options.actor_id) * 1_000 + k as u64 + life;
            env.reseed(options.seed, stream);
            Slot {
                env,
                instruction: 0,
                behaviour_version: 0,
                random: true,
                steps: 0,
                rewards: [0.0; MAX_EPISODE_STEPS],
                intrinsic: [0.0; MAX_EPISODE_STEPS],
                memory: EpisodicMemory::default(),
                actions: [0; MAX_EPISODE_STEPS],
                stacks: vec![0; MAX_EPISODE_STEPS * STACK_BYTES],
                h: vec![0.0; config.lstm],
                c: vec![0.0; config.lstm],
                episode_id: k as u64 + life,
                active: false,
            }
        })
        .collect();
    let mut distribution: Option<QueryingDistribution> = None;
    let mut progress = Progress::default();
    let mut since = Instant::now();
    let mut said_waiting = false;
    info!(
        "actor {} on {} with {} env(s) in {engine}, {} parameters{}",
        options.actor_id,
        options.map,
        options.envs,
        n_policy,
        if ngu.is_some() {
            format!(", NGU's bonus on ({} more values)", n_values - n_policy)
        } else {
            String::new()
        }
    );

    let mut refused_querying = Refusals::new("querying distribution");
    let mut refused_weights = Refusals::new("weights message");
    'acting: loop {
        if ports.node.wait(Duration::ZERO).is_err() {
            break;
        }
        while let Some(sample) = ports
            .querying
            .receive()
            .map_err(|e| anyhow!("cannot read the querying distribution: {e:?}"))?
        {
            match sample.check(options.run_id) {
                Ok(()) => distribution = Some(*sample.payload()),
                Err(e) => {
                    if let Some(line) = refused_querying.protocol(&e) {
                        warn!("{line}");
                    }
                }
            }
        }
        let Some(dist) = distribution else {
            if !said_waiting {
                info!("waiting for the storage daemon's querying distribution");
                said_waiting = true;
            }
            if ports.node.wait(Duration::from_millis(20)).is_err() {
                break;
            }
            continue;
        };

        // New weights are taken at episode boundaries: when a slot is about to start one.
        if slots.iter().any(|s| !s.active)
            && let Some(sample) = ports
                .weights
                .receive()
                .map_err(|e| anyhow!("cannot read the weights: {e:?}"))?
        {
            let header = sample.user_header();
            if let Err(e) = header.check(options.run_id) {
                if let Some(line) = refused_weights.protocol(&e) {
                    warn!("{line}");
                }
            } else {
                let flat = sample.payload();
                if flat.len() != n_values {
                    bail!(
                        "the learner's weights have {} values, this actor's networks {n_values} \
                         (the policy's {n_policy}{}): do the learner and the actors run the same \
                         --method?",
                        flat.len(),
                        if ngu.is_some() { " and NGU's" } else { "" }
                    );
                }
                policy
                    .import_flat(&flat[..n_policy])
                    .context("the learner's weights do not fit this network")?;
                if let Some(ngu) = &ngu {
                    ngu.nets
                        .import_flat(&flat[n_policy..])
                        .context("the learner's NGU weights do not fit its networks")?;
                }
                if weights_version == 0 {
                    info!(
                        "received the learner's weights (version {}, {} updates)",
                        header.weights_version, header.learner_updates
                    );
                }
                weights_version = header.weights_version.max(1);
            }
        }
        // Start episodes where none is running.
        let mut need_weights = false;
        let mut started = Vec::new();
        for (k, slot) in slots.iter_mut().enumerate().filter(|(_, s)| !s.active) {
            let warming = dist.warming_up != 0;
            if !warming && weights_version == 0 {
                need_weights = true;
                continue;
            }
            let instruction = if warming {
                uniform_index(&mut rng, n_targets)
            } else {
                draw(&dist.probabilities[..n_targets], &mut rng)
            };
            slot.env.reset(instruction)?;
            slot.instruction = instruction as u32;
            slot.random = warming;
            slot.behaviour_version = if warming { 0 } else { weights_version };
            slot.steps = 0;
            slot.h.fill(0.0);
            slot.c.fill(0.0);
            slot.intrinsic.fill(0.0);
            slot.active = true;
            if !warming {
                started.push(k);
            }
        }
        // NGU: each new policy episode's memory starts with its first state.
        if let (Some(ngu), false) = (&ngu, started.is_empty()) {
            let t0 = Instant::now();
            let embeddings = ngu.nets.embed(&observations(&slots, &started, &device)?)?;
            for (&k, e) in started.iter().zip(embeddings.to_vec2::<f32>()?) {
                slots[k].memory.start(&e);
            }
            progress.bonus_s += t0.elapsed().as_secs_f64();
        }
        if need_weights && weights_version == 0 {
            if !said_waiting {
                info!("warm-up is over; waiting for the learner's weights");
                said_waiting = true;
            }
            if ports.node.wait(Duration::from_millis(5)).is_err() {
                break;
            }
            continue;
        }

        // One step for every active slot: random ones draw, the others share one forward pass.
        let policy_slots: Vec<usize> = (0..slots.len())
            .filter(|&k| slots[k].active && !slots[k].random)
            .collect();
        let mut actions = vec![0usize; slots.len()];
        if !policy_slots.is_empty() {
            let started = Instant::now();
            let sampled = act(
                &policy,
                &config,
                &mut slots,
                &policy_slots,
                &device,
                &mut rng,
            )?;
            for (&k, a) in policy_slots.iter().zip(sampled) {
                actions[k] = a;
            }
            progress.inference_s += started.elapsed().as_secs_f64();
            progress.inferences += 1;
        }
        let mut ended = Vec::new();
        for k in 0..slots.len() {
            if !slots[k].active {
                continue;
            }
            if slots[k].random {
                actions[k] = uniform_index(&mut rng, NUM_ACTIONS);
            }
            let slot = &mut slots[k];
            let t = slot.steps;
            slot.stacks[t * STACK_BYTES..(t + 1) * STACK_BYTES]
                .copy_from_slice(slot.env.observation());
            let result = slot
                .env
                .step(Action::from_index(actions[k]).expect("action index in range"))?;
            slot.rewards[t] = result.reward;
            slot.actions[t] = actions[k] as u8;
            slot.steps += 1;
            progress.steps += 1;
            if let Some(outcome) = result.outcome {
                ended.push((k, outcome));
            }
        }
        // NGU: the bonus of each policy step is that of the state it led to.
        if let (Some(ngu), false) = (&mut ngu, policy_slots.is_empty()) {
            let t0 = Instant::now();
            let (embeddings, errors) = ngu.pass(&slots, &policy_slots)?;
            for ((&k, e), err) in policy_slots.iter().zip(&embeddings).zip(errors) {
                let slot = &mut slots[k];
                let b = novelty::bonus(
                    &mut slot.memory,
                    e,
                    f64::from(err),
                    &mut ngu.stats,
                    &novelty::NGU,
                );
                slot.intrinsic[slot.steps - 1] = b.intrinsic as f32;
            }
            progress.bonus_s += t0.elapsed().as_secs_f64();
        }
        for (k, outcome) in ended {
            match finish(&ports, &options, &mut slots[k], outcome, &mut progress) {
                Ok(()) => {}
                Err(Ended::Stopped) => break 'acting,
                Err(Ended::SendFailed(why)) => bail!(why),
            }
        }

        if since.elapsed() >= Duration::from_secs(5) {
            info!(
                "{}",
                progress_line(&progress, since, weights_version, ngu.is_some(), &dist)
            );
            progress = Progress::default();
            since = Instant::now();
        }
    }
    // What the last interval did, so that a run shorter than one interval says it too.
    if let (Some(dist), true) = (&distribution, progress.steps > 0) {
        info!(
            "{} (the last {:.1} s)",
            progress_line(&progress, since, weights_version, ngu.is_some(), dist),
            since.elapsed().as_secs_f64()
        );
    }
    info!("actor {} stopped", options.actor_id);
    Ok(())
}

/// Draws an index from a distribution (the last index takes any rounding remainder).
fn draw(probabilities: &[f64], rng: &mut impl Rng) -> usize {
    let u = uniform(rng);
    let mut acc = 0.0;
    for (x, p) in probabilities.iter().enumerate() {
        acc += p;
        if u < acc {
            return x;
        }
    }
    probabilities.len() - 1
}

/// One forward pass for the slots `which`; samples an action for each from the softmax of its
/// logits and keeps its new LSTM state.
fn act(
    policy: &Policy,
    config: &ModelConfig,
    slots: &mut [Slot],
    which: &[usize],
    device: &Device,
    rng: &mut Pcg64Mcg,
) -> Result<Vec<usize>> {
    let b = which.len();
    let mut instructions = Vec::with_capacity(b);
    let mut h = Vec::with_capacity(b * config.lstm);
    let mut c = Vec::with_capacity(b * config.lstm);
    for &k in which {
        instructions.push(slots[k].instruction);
        h.extend_from_slice(&slots[k].h);
        c.extend_from_slice(&slots[k].c);
    }
    let stacks = observations(slots, which, device)?;
    let instructions = Tensor::from_vec(instructions, b, device)?;
    let state = LstmState {
        h: Tensor::from_vec(h, (b, config.lstm), device)?,
        c: Tensor::from_vec(c, (b, config.lstm), device)?,
    };
    let out = policy.step(&stacks, &instructions, &state)?;
    let logits = out.logits.to_vec2::<f32>()?;
    let h = out.state.h.to_vec2::<f32>()?;
    let c = out.state.c.to_vec2::<f32>()?;
    let mut actions = Vec::with_capacity(b);
    for (i, &k) in which.iter().enumerate() {
        slots[k].h.copy_from_slice(&h[i]);
        slots[k].c.copy_from_slice(&c[i]);
        let max = logits[i].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let weights: Vec<f64> = logits[i]
            .iter()
            .map(|&l| f64::from(l - max).exp())
            .collect();
        let sum: f64 = weights.iter().sum();
        let probabilities: Vec<f64> = weights.iter().map(|w| w / sum).collect();
        actions.push(draw(&probabilities, rng));
    }
    Ok(actions)
}

/// Waits for a reader of `service`, loans a `T` from `publisher`, has `fill` write it and sends
/// it; returns the seconds spent loaning and sending (a full queue blocks). `who` names the
/// reader and the message for the logs and errors.
///
/// # Safety
/// `fill` must write every field of the `T` it is given, through raw pointers, before it
/// returns: the sample is then taken as initialised.
unsafe fn send_filled<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &PubFactory<T>,
    publisher: &Pub<T>,
    (who, what): (&str, &str),
    progress: &mut Progress,
    fill: impl FnOnce(*mut T),
) -> Result<f64, Ended> {
    let failed =
        |e: &dyn std::fmt::Debug| Ended::SendFailed(format!("cannot send the {what}: {e:?}"));
    wait_for_reader(node, service, publisher, who, progress)?;
    let started = Instant::now();
    let mut sample = publisher.loan_uninit().map_err(|e| failed(&e))?;
    fill(sample.payload_mut().as_mut_ptr());
    // SAFETY: the caller's `fill` wrote every field.
    let sample = unsafe { sample.assume_init() };
    // A send blocked on a full queue gives up on SIGINT or SIGTERM: that is a stop, not a
    // failure.
    sample.send().map_err(|e| match node.wait(Duration::ZERO) {
        Err(_) => Ended::Stopped,
        Ok(()) => failed(&e),
    })?;
    Ok(started.elapsed().as_secs_f64())
}

/// Sends what an ended episode produced and frees its slot; `Err(Ended::Stopped)` on a signal
/// while waiting for a reader, `Err(Ended::SendFailed)` when iceoryx2 refuses a message.
fn finish(
    ports: &Ports,
    options: &ActOptions,
    slot: &mut Slot,
    outcome: Outcome,
    progress: &mut Progress,
) -> Result<(), Ended> {
    let steps = slot.steps;
    let success = outcome == Outcome::Success;
    if !slot.random {
        let (instruction, used) = (slot.instruction, steps * STACK_BYTES);
        // SAFETY: every field of the `Rollout` is written, the observations in full (the used
        // steps from the episode, zeros after them).
        let blocked = unsafe {
            send_filled(
                &ports.node,
                &ports.rollout_service,
                &ports.rollouts,
                ("learner", "rollout"),
                progress,
                |out| {
                    let header = RolloutHeader {
                        actor_id: options.actor_id,
                        run_id: options.run_id,
                        episode_id: slot.episode_id,
                        behaviour_version: slot.behaviour_version,
                        instruction,
                        steps: steps as u32,
                        rewards: slot.rewards,
                        intrinsic: slot.intrinsic,
                        actions: slot.actions,
                        outcome: outcome as u8,
                    };
                    Rollout::fill(out, &header, &slot.stacks[..used]);
                },
            )?
        };
        // A full queue (the learner behind) blocks in `send`: count it as waiting.
        progress.blocked_s += blocked;
        progress.policy_episodes += 1;
        progress.successes += u64::from(success);
    }
    if success {
        let last = (steps - 1) * STACK_BYTES;
        // SAFETY: every field of the `GoalState` is written.
        unsafe {
            send_filled(
                &ports.node,
                &ports.goal_service,
                &ports.goals,
                ("storage daemon", "goal state"),
                progress,
                |out| {
                    GoalState::fill(
                        out,
                        (options.actor_id, options.run_id, slot.episode_id),
                        slot.instruction,
                        &slot.stacks[last..last + STACK_BYTES],
                    );
                },
            )?;
        }
    }
    wait_for_reader(
        &ports.node,
        &ports.result_service,
        &ports.results,
        "storage daemon",
        progress,
    )?;
    let episode_return = slot.rewards[..steps].iter().sum();
    ports
        .results
        .send_copy(EpisodeResult {
            version: PROTOCOL_VERSION,
            actor_id: options.actor_id,
            run_id: options.run_id,
            episode_id: slot.episode_id,
            behaviour_version: slot.behaviour_version,
            instruction: slot.instruction,
            steps: steps as u32,
            outcome: outcome as u8,
            reserved: [0; 3],
            episode_return,
        })
        .map_err(|e| Ended::SendFailed(format!("cannot send the episode result: {e:?}")))?;
    progress.episodes += 1;
    slot.episode_id += options.envs as u64;
    slot.active = false;
    Ok(())
}

//! The learner host's side (`bridge learner --listen E`): the actor hosts' rollouts, goal
//! states and episode results from zenoh into the local services, on the main thread; the
//! learner's weights and the daemon's distribution to zenoh, and the answers to probes, on a
//! thread of their own.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use proto::MAX_ACTORS;
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::rollout::Rollout;
use tracing::{debug, info};
use zenoh::Wait;
use zenoh::handlers::FifoChannel;
use zenoh::qos::CongestionControl;

use super::link::{
    KEY_GOAL, KEY_QUERYING, KEY_RESULT, KEY_ROLLOUT, KEY_RUN, KEY_WEIGHTS, REFUSAL, REPORT_EVERY,
    ROLLOUTS_IN_FLIGHT, Refused, Traffic, zerr,
};
use super::local::{node, port_error, publish_bytes};
use super::security::{Security, config};
use super::wire::{Announce, Seal, bytes_of, payload_of, seal};

/// What the learner host's side is told.
#[derive(Debug, Clone)]
pub struct LearnerSide {
    /// Where to listen.
    pub listen: String,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run's method and seed, for joining hosts.
    pub method: String,
    /// The run's seed.
    pub seed: u64,
    /// Actors of the learner host itself: actor hosts get the ids after theirs.
    pub local_actors: u32,
    /// How the link is secured.
    pub security: Security,
}

/// Answers an actor host's rollout query: empty once the rollout is in the learner's queue, or
/// the reason it was refused. An actor host that has gone meanwhile is no error.
fn answer_rollout(query: &zenoh::query::Query, outcome: Result<(), String>) {
    let sent = match outcome {
        Ok(()) => query.reply(KEY_ROLLOUT, Vec::<u8>::new()).wait(),
        Err(why) => query.reply_err(why).wait(),
    };
    if let Err(e) = sent {
        debug!("cannot answer a rollout query: {e}");
    }
}

/// The learner host's side, until SIGINT or SIGTERM.
pub fn learner_side(side: &LearnerSide, ours: &Seal) -> Result<()> {
    let (listen, prefix) = (side.listen.as_str(), side.prefix.as_str());
    let session = zenoh::open(config(Some(listen), None, &side.security)?)
        .wait()
        .map_err(|e| anyhow!("cannot listen on {listen}: {e}"))?;
    let (node, names) = node(prefix)?;
    let rollout_service = proto::rollout::open_service(&node, &names)?;
    let goal_service = proto::goal::open_service(&node, &names)?;
    let result_service = proto::episode::open_service(&node, &names)?;
    let rollouts = rollout_service
        .publisher_builder()
        .create()
        .map_err(port_error("rollout"))?;
    let goals = goal_service
        .publisher_builder()
        .create()
        .map_err(port_error("goal-state"))?;
    let results = result_service
        .publisher_builder()
        .create()
        .map_err(port_error("episode-result"))?;
    // Each actor host has at most ROLLOUTS_IN_FLIGHT queries open; this holds a few hosts'.
    let z_rollouts = session
        .declare_queryable(KEY_ROLLOUT)
        .with(FifoChannel::new(4 * ROLLOUTS_IN_FLIGHT))
        .wait()
        .map_err(zerr("rollout queryable"))?;
    let z_goals = session
        .declare_subscriber(KEY_GOAL)
        .with(FifoChannel::new(16))
        .wait()
        .map_err(zerr("goal-state subscriber"))?;
    let z_results = session
        .declare_subscriber(KEY_RESULT)
        .with(FifoChannel::new(64))
        .wait()
        .map_err(zerr("episode-result subscriber"))?;
    info!(
        "listening on {listen} for actor hosts of run {:016x} on {}",
        ours.run_id, ours.map
    );

    let mut remote_actors = BTreeSet::new();
    // Weights, the distribution and probes never wait behind a full rollout queue.
    let latest_thread = {
        let (session, side, ours) = (session.clone(), side.clone(), ours.clone());
        std::thread::Builder::new()
            .name("latest".into())
            .spawn(move || serve_latest(&session, &side, &ours))?
    };
    let mut traffic = Traffic::default();
    let mut refused = Refused::default();
    let mut since = Instant::now();
    loop {
        if node.wait(Duration::ZERO).is_err() || latest_thread.is_finished() {
            break;
        }
        let mut busy = false;
        // `$answer` is called with the message (a sample, or a rollout's query) and whether it
        // went into the local service, or why not.
        macro_rules! forward {
            ($sub:expr, $what:literal, $ty:ty, $service:expr, $publisher:expr,
             $bytes:expr, $answer:expr) => {
                while let Ok(Some(message)) = $sub.try_recv() {
                    busy = true;
                    let bytes = $bytes(&message);
                    match payload_of::<$ty>(&bytes, ours, $what) {
                        Err(why) => {
                            traffic.refused += 1;
                            refused.say($what, &why);
                            $answer(&message, Err(why));
                        }
                        Ok(payload) => {
                            if !publish_bytes::<$ty>(&node, &$service, &$publisher, payload)? {
                                return Ok(());
                            }
                            $answer(&message, Ok(()));
                            traffic.messages += 1;
                            traffic.bytes += bytes.len() as u64;
                            // Every one of these payloads starts with its version and actor id.
                            let id = u32::from_le_bytes(payload[4..8].try_into().expect("4"));
                            traffic.actors.insert(id);
                            if $what == "rollout" {
                                *traffic.rollouts.entry(id).or_default() += 1;
                            }
                            if remote_actors.insert(id) {
                                info!(
                                    "remote actor {id} is sending; {} remote actor(s) so far, \
                                     {} on this host",
                                    remote_actors.len(),
                                    side.local_actors
                                );
                            }
                        }
                    }
                }
            };
        }
        let sample_bytes = |s: &zenoh::sample::Sample| s.payload().to_bytes().into_owned();
        let no_answer = |_: &zenoh::sample::Sample, _: Result<(), String>| {};
        forward!(
            z_rollouts,
            "rollout",
            Rollout,
            rollout_service,
            rollouts,
            |q: &zenoh::query::Query| q
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default(),
            answer_rollout
        );
        forward!(
            z_goals,
            "goal state",
            GoalState,
            goal_service,
            goals,
            sample_bytes,
            no_answer
        );
        forward!(
            z_results,
            "episode result",
            EpisodeResult,
            result_service,
            results,
            sample_bytes,
            no_answer
        );
        if since.elapsed() >= REPORT_EVERY {
            let secs = since.elapsed().as_secs_f64();
            let by_actor: Vec<String> = traffic
                .rollouts
                .iter()
                .map(|(id, n)| format!("{id}: {n}"))
                .collect();
            info!(
                "{} remote actor(s) in the last {secs:.0} s: {:.1} messages/s, {:.2} MB/s from \
                 actor hosts, {} refused; rollouts by actor: {}",
                traffic.actors.len(),
                traffic.messages as f64 / secs,
                traffic.bytes as f64 / secs / 1e6,
                traffic.refused,
                if by_actor.is_empty() {
                    "none".to_string()
                } else {
                    by_actor.join(", ")
                }
            );
            traffic = Traffic::default();
            since = Instant::now();
        }
        if !busy && node.wait(Duration::from_millis(1)).is_err() {
            break;
        }
    }
    match latest_thread.join() {
        Ok(result) => result?,
        Err(_) => bail!("the bridge's weights thread panicked"),
    }
    session.close().wait().map_err(zerr("close"))?;
    info!("bridge stopped");
    Ok(())
}

/// The learner host's latest-value side, on a thread of its own until SIGINT or SIGTERM: the
/// learner's weights and the daemon's distribution to zenoh, the answers to probes, and the
/// newest weights for a host that asks.
fn serve_latest(session: &zenoh::Session, side: &LearnerSide, ours: &Seal) -> Result<()> {
    let (node, names) = node(&side.prefix)?;
    let weights = proto::weights::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(port_error("weights"))?;
    let querying = proto::querying::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(port_error("querying"))?;
    let latest = |key: &'static str, congestion| {
        session
            .declare_publisher(key)
            .congestion_control(congestion)
            .wait()
    };
    let z_weights =
        latest(KEY_WEIGHTS, CongestionControl::Block).map_err(zerr("weights publisher"))?;
    let z_querying =
        latest(KEY_QUERYING, CongestionControl::Drop).map_err(zerr("querying publisher"))?;
    let q_run = session
        .declare_queryable(KEY_RUN)
        .wait()
        .map_err(zerr("run queryable"))?;
    let q_weights = session
        .declare_queryable(KEY_WEIGHTS)
        .wait()
        .map_err(zerr("weights queryable"))?;
    let mut next_actor_id = side.local_actors;
    let mut newest_weights: Option<Vec<u8>> = None;
    // Why actor hosts were turned away, each said here once (their own side says it too).
    let mut turned_away = Refused::default();
    let mut turn_away = |why: &str| {
        turned_away.once(format!(
            "turned an actor host away: {why}; said once per reason"
        ))
    };
    let run = format!("{:016x}", ours.run_id);
    loop {
        if node.wait(Duration::ZERO).is_err() {
            return Ok(());
        }
        let mut busy = false;
        while let Some(sample) = weights
            .receive()
            .map_err(|e| anyhow!("cannot read the weights: {e:?}"))?
        {
            let header = sample.user_header();
            let mut payload = bytes_of(header).to_vec();
            payload.extend(sample.payload().iter().flat_map(|v| v.to_le_bytes()));
            let sealed = seal(ours, &payload);
            z_weights
                .put(sealed.clone())
                .wait()
                .map_err(zerr("weights put"))?;
            if newest_weights.is_none() {
                info!(
                    "the learner's weights (version {}, {} values) go to the actor hosts",
                    header.weights_version, header.n_params
                );
            }
            newest_weights = Some(sealed);
            busy = true;
        }
        while let Some(sample) = querying
            .receive()
            .map_err(|e| anyhow!("cannot read the querying distribution: {e:?}"))?
        {
            z_querying
                .put(seal(ours, bytes_of(sample.payload())))
                .wait()
                .map_err(zerr("querying put"))?;
            busy = true;
        }
        while let Ok(Some(query)) = q_run.try_recv() {
            let params = query.parameters();
            // A host of another map or run is told who this is, and reserves nothing.
            let other = match (params.get("map"), params.get("run")) {
                (map, _) if map != Some(ours.map.as_str()) => Some(format!(
                    "it was started for {}, this run trains {}",
                    map.unwrap_or("no map"),
                    ours.map
                )),
                (_, Some(r)) if r != run && r != format!("{:016x}", 0) => {
                    Some(format!("it asked for run {r}, this is run {run}"))
                }
                _ => None,
            };
            if let Some(why) = &other {
                turn_away(why);
            }
            let asked: u32 = params
                .get("actors")
                .and_then(|n| n.parse().ok())
                .filter(|_| other.is_none())
                .unwrap_or(0);
            if next_actor_id + asked > MAX_ACTORS as u32 {
                let why = format!(
                    "{REFUSAL} {} more actors, not {asked} ({MAX_ACTORS} at most)",
                    MAX_ACTORS as u32 - next_actor_id
                );
                turn_away(&why);
                let _ = query.reply_err(why).wait();
                continue;
            }
            let announce = Announce {
                version: ours.version,
                run_id: run.clone(),
                map: ours.map.clone(),
                method: side.method.clone(),
                seed: side.seed,
                first_actor_id: next_actor_id,
            };
            next_actor_id += asked;
            if asked > 0 {
                info!(
                    "an actor host joins with {asked} actor(s), ids {} to {}",
                    announce.first_actor_id,
                    next_actor_id - 1
                );
            }
            query
                .reply(KEY_RUN, serde_json::to_vec(&announce)?)
                .wait()
                .map_err(zerr("run reply"))?;
        }
        while let Ok(Some(query)) = q_weights.try_recv() {
            if let Some(w) = &newest_weights {
                query
                    .reply(KEY_WEIGHTS, w.clone())
                    .wait()
                    .map_err(zerr("weights reply"))?;
            }
        }
        if !busy && node.wait(Duration::from_millis(1)).is_err() {
            return Ok(());
        }
    }
}

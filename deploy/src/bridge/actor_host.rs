//! An actor host's side (`bridge actors --connect E`): the probe that asks the learner host who
//! it is, then the local actors' rollouts (at most [`ROLLOUTS_IN_FLIGHT`] unanswered), goal
//! states and results to zenoh, and the weights and the distribution into the local services.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::ReceiveError;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::querying::QueryingDistribution;
use proto::weights::WeightsHeader;
use proto::{MapName, PROTOCOL_VERSION, ServiceNames};
use tracing::{info, warn};
use zenoh::Wait;
use zenoh::handlers::{FifoChannelHandler, RingChannel};
use zenoh::qos::CongestionControl;
use zenoh::query::Reply;

use super::link::{
    KEY_GOAL, KEY_QUERYING, KEY_RESULT, KEY_ROLLOUT, KEY_RUN, KEY_WEIGHTS, REFUSAL, REPORT_EVERY,
    ROLLOUTS_IN_FLIGHT, Refused, Traffic, zerr,
};
use super::local::{Factory, Pub, RolloutSample, node, port_error, publish_bytes};
use super::security::{Security, config};
use super::wire::{Announce, Seal, bytes_of, ours_only, payload_of, rollout_bytes, seal};

/// How long an actor host waits for the learner host's answer.
pub const PROBE_TIMEOUT: Duration = Duration::from_secs(10);
/// How long an actor host waits for the answer for a rollout before it counts it lost.
const ROLLOUT_TIMEOUT: Duration = Duration::from_secs(10);

/// The weights that came over zenoh, published into this host's weights service (its
/// publisher made again when the number of values changes).
struct LocalWeights {
    service: Factory<[f32], WeightsHeader>,
    publisher: Option<(usize, Pub<[f32], WeightsHeader>)>,
}

impl LocalWeights {
    fn open(node: &Node<ipc::Service>, names: &ServiceNames) -> Result<LocalWeights> {
        Ok(LocalWeights {
            service: proto::weights::open_service(node, names)?,
            publisher: None,
        })
    }

    /// Publishes a sealed weights message locally: its version, or why it was refused.
    fn publish(&mut self, bytes: &[u8], ours: &Seal) -> Result<Result<u64, String>> {
        let payload = match ours_only(bytes, ours) {
            Ok(payload) => payload,
            Err(why) => return Ok(Err(why)),
        };
        let header_len = size_of::<WeightsHeader>();
        if payload.len() < header_len || !(payload.len() - header_len).is_multiple_of(4) {
            return Ok(Err(format!("{} bytes", payload.len())));
        }
        // SAFETY: `header_len` bytes of a `WeightsHeader`, plain data.
        let header: WeightsHeader = unsafe { std::ptr::read_unaligned(payload.as_ptr().cast()) };
        let values: Vec<f32> = payload[header_len..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
            .collect();
        if self
            .publisher
            .as_ref()
            .is_none_or(|(n, _)| *n != values.len())
        {
            let publisher = self
                .service
                .publisher_builder()
                .initial_max_slice_len(values.len())
                .create()
                .map_err(port_error("weights"))?;
            self.publisher = Some((values.len(), publisher));
        }
        let (_, publisher) = self.publisher.as_ref().expect("just made");
        let mut sample = publisher
            .loan_slice_uninit(values.len())
            .map_err(|e| anyhow!("cannot loan a weights sample: {e:?}"))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(&values)
            .send()
            .map_err(|e| anyhow!("cannot publish the weights: {e:?}"))?;
        Ok(Ok(header.weights_version))
    }

    /// Connects actors that started since, so they get the newest weights from the history.
    fn update_connections(&self) {
        if let Some((_, publisher)) = &self.publisher {
            let _ = publisher.update_connections();
        }
    }
}

/// Asks the learner host at `side.connect` who it is, reserving `actors` actor ids if it trains
/// `map` (and runs `run_id`, unless 0); one line when
/// nobody answers in [`PROBE_TIMEOUT`] (the session may still be connecting: the question is
/// asked again every second until then), or the answer is refused.
fn probe(
    session: &zenoh::Session,
    side: &ActorSide,
    (actors, map, run_id): (u32, MapName, u64),
) -> Result<Announce> {
    let connect = side.connect.as_str();
    let started = Instant::now();
    while started.elapsed() < PROBE_TIMEOUT {
        let asked = Instant::now();
        let replies = session
            .get(format!(
                "{KEY_RUN}?actors={actors};map={map};run={run_id:016x}"
            ))
            .timeout(Duration::from_secs(1))
            .wait()
            .map_err(|e| anyhow!("cannot ask the learner host at {connect}: {e}"))?;
        if let Ok(reply) = replies.recv() {
            match reply.into_result() {
                Ok(sample) => {
                    return serde_json::from_slice(&sample.payload().to_bytes()).with_context(
                        || format!("the learner host at {connect} answered in another format"),
                    );
                }
                Err(e) => {
                    // A refusal is the learner host's own words; anything else (zenoh's
                    // timeout of a busy host) is asked again.
                    let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                    if why.starts_with(REFUSAL) {
                        bail!("the learner host at {connect} refused: {why}");
                    }
                }
            }
        }
        // No route yet answers at once: wait out the second before asking again.
        std::thread::sleep(Duration::from_secs(1).saturating_sub(asked.elapsed()));
    }
    // A refused handshake looks the same from here as nobody listening: name what could be.
    let tls = if connect.starts_with("tls/") {
        ", its certificate signed by --tls-root-ca (or a system root)"
    } else {
        ", its --listen tcp/ as here (not tls/)"
    };
    let user = if side.security.user.is_some() {
        ", and --user with its password in its --users-file"
    } else {
        ", and no --users-file there"
    };
    bail!(
        "no learner host answers at {connect} (within {} s): is its run.sh started with \
         --listen there, the port reachable{tls}{user}?",
        PROBE_TIMEOUT.as_secs()
    )
}

/// What an actor host is told.
#[derive(Debug, Clone)]
pub struct ActorSide {
    /// The learner host's endpoint.
    pub connect: String,
    /// This host's iceoryx2 prefix.
    pub prefix: String,
    /// The map this host's actors play.
    pub map: MapName,
    /// The run to join (0: whichever the learner host runs).
    pub run_id: u64,
    /// Actors on this host (the ids to reserve).
    pub actors: u32,
    /// How the link is secured.
    pub security: Security,
}

/// Opens an actor host's session and checks the learner host's answer against `side`: its
/// protocol, its map and (when given) its run; the session and the answer.
pub fn join(side: &ActorSide) -> Result<(zenoh::Session, Announce)> {
    let session = zenoh::open(config(None, Some(&side.connect), &side.security)?)
        .wait()
        .map_err(|e| anyhow!("cannot open a session to {}: {e}", side.connect))?;
    let announce = probe(&session, side, (side.actors, side.map, side.run_id))?;
    if announce.version != PROTOCOL_VERSION {
        bail!(
            "the learner host at {} speaks protocol version {}, this build {PROTOCOL_VERSION}: \
             run the same build on both",
            side.connect,
            announce.version
        );
    }
    if announce.map != side.map.as_str() {
        bail!(
            "the learner host at {} trains {}, this host was started for {}",
            side.connect,
            announce.map,
            side.map
        );
    }
    if side.run_id != 0 && announce.run_id != format!("{:016x}", side.run_id) {
        bail!(
            "the learner host at {} runs run {}, not {:016x}",
            side.connect,
            announce.run_id,
            side.run_id
        );
    }
    Ok((session, announce))
}

/// An actor host's side, until SIGINT or SIGTERM, on a session [`join`] opened.
pub fn actor_side(side: &ActorSide, session: &zenoh::Session, ours: &Seal) -> Result<()> {
    let (node, names) = node(&side.prefix)?;
    let rollouts = proto::rollout::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(port_error("rollout"))?;
    let goals = proto::goal::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(port_error("goal-state"))?;
    let results = proto::episode::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(port_error("episode-result"))?;
    let querying_service = proto::querying::open_service(&node, &names)?;
    let querying = querying_service
        .publisher_builder()
        .create()
        .map_err(port_error("querying"))?;
    let mut weights = LocalWeights::open(&node, &names)?;
    let data = |key: &'static str| {
        session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .wait()
    };
    let z_goals = data(KEY_GOAL).map_err(zerr("goal-state publisher"))?;
    let z_results = data(KEY_RESULT).map_err(zerr("episode-result publisher"))?;
    let z_weights = session
        .declare_subscriber(KEY_WEIGHTS)
        .with(RingChannel::new(1))
        .wait()
        .map_err(zerr("weights subscriber"))?;
    let z_querying = session
        .declare_subscriber(KEY_QUERYING)
        .with(RingChannel::new(1))
        .wait()
        .map_err(zerr("querying subscriber"))?;
    info!(
        "joined run {:016x} on {} at {}",
        ours.run_id, ours.map, side.connect
    );

    let mut refused = Refused::default();
    let mut traffic = Traffic::default();
    let mut since = Instant::now();
    let mut connected = false;
    // Since the last (re)connection: whether weights came, and when they were last asked for.
    let mut have_weights = false;
    let mut asked: Option<Instant> = None;
    let mut last_connect = Instant::now();
    // The rollouts sent whose answer has not come: when each went, where its answer comes, and
    // the sample (lent by its actor's queue until then).
    let mut in_flight: VecDeque<(Instant, FifoChannelHandler<Reply>, RolloutSample)> =
        VecDeque::new();
    let mut held: VecDeque<RolloutSample> = VecDeque::new();
    loop {
        if node.wait(Duration::ZERO).is_err() {
            break;
        }
        // Nothing is forwarded while the learner host's subscribers are not there: the local
        // actors wait (their queues fill), nothing is put into the void.
        let matching = z_goals
            .matching_status()
            .wait()
            .map_err(zerr("matching status"))?
            .matching();
        if matching != connected {
            connected = matching;
            if connected {
                info!("connected to the learner host at {}", side.connect);
                (have_weights, asked) = (false, None);
            } else {
                warn!(
                    "lost the learner host at {}; holding the actors until it is back",
                    side.connect
                );
            }
        }
        let mut incoming = Vec::new();
        // The current weights at once, not at the learner's next step (which may wait for these
        // very actors): asked for every second until some come.
        if connected && !have_weights && asked.is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
        {
            asked = Some(Instant::now());
            let replies = session
                .get(KEY_WEIGHTS)
                .timeout(Duration::from_secs(2))
                .wait()
                .map_err(zerr("weights query"))?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.into_result() {
                    incoming.push(sample.payload().to_bytes().into_owned());
                }
            }
        }
        while let Ok(Some(sample)) = z_weights.try_recv() {
            incoming.push(sample.payload().to_bytes().into_owned());
        }
        let mut busy = !incoming.is_empty();
        for bytes in incoming {
            match weights.publish(&bytes, ours)? {
                Err(why) => refused.say("weights message", &why),
                Ok(version) => {
                    if !have_weights {
                        info!("the learner's weights (version {version}) reach this host's actors");
                    }
                    have_weights = true;
                }
            }
        }
        if last_connect.elapsed() >= Duration::from_secs(1) {
            // Actors that started since get the newest weights from the history at once.
            weights.update_connections();
            last_connect = Instant::now();
        }
        while let Ok(Some(sample)) = z_querying.try_recv() {
            busy = true;
            let bytes = sample.payload().to_bytes();
            match payload_of::<QueryingDistribution>(&bytes, ours, "querying distribution") {
                Err(why) => refused.say("querying distribution", &why),
                Ok(payload) => {
                    if !publish_bytes(&node, &querying_service, &querying, payload)? {
                        return Ok(());
                    }
                }
            }
        }
        // Answers, in order: a query whose answer came, or whose channel closed (answered,
        // timed out, or its link gone), is done.
        while let Some((sent, replies, _)) = in_flight.front() {
            let done = match replies.try_recv() {
                Ok(Some(reply)) => {
                    if let Err(e) = reply.into_result() {
                        let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                        refused.say("rollout (the learner host's answer)", &why);
                    }
                    true
                }
                Ok(None) => false,
                Err(_) => {
                    if sent.elapsed() >= ROLLOUT_TIMEOUT {
                        refused.say("rollout", "no answer from the learner host in time");
                    }
                    true
                }
            };
            if !done {
                break;
            }
            in_flight.pop_front();
            busy = true;
        }
        if connected {
            // Every rollout the actors' queues hold is taken and sent in the order taken.
            // iceoryx2 hands rollouts over from the first actor that has one, so an actor whose
            // next episode is always ready, taken only as answers freed room, went nine times in
            // ten; but a sample is held until its answer and iceoryx2 lends an actor's queue out
            // at most twice, so an actor's next rollout queues behind the others' and each
            // actor gets its turn.
            loop {
                match rollouts.receive() {
                    Ok(Some(sample)) => {
                        busy = true;
                        held.push_back(sample);
                    }
                    Ok(None) | Err(ReceiveError::ExceedsMaxBorrows) => break,
                    Err(e) => bail!("cannot read a local rollout: {e:?}"),
                }
            }
            // At most ROLLOUTS_IN_FLIGHT unanswered: the rest wait here and in the actors' queues.
            while in_flight.len() < ROLLOUTS_IN_FLIGHT {
                let Some(sample) = held.pop_front() else {
                    break;
                };
                busy = true;
                let sealed = seal(ours, rollout_bytes(sample.payload()));
                traffic.messages += 1;
                traffic.bytes += sealed.len() as u64;
                let replies = session
                    .get(KEY_ROLLOUT)
                    .payload(sealed)
                    .congestion_control(CongestionControl::Block)
                    .timeout(ROLLOUT_TIMEOUT)
                    .wait()
                    .map_err(zerr("rollout query"))?;
                in_flight.push_back((Instant::now(), replies, sample));
            }
            macro_rules! forward {
                ($sub:expr, $publisher:expr, $bytes:expr, $what:literal) => {
                    while let Some(sample) = $sub
                        .receive()
                        .map_err(|e| anyhow!("cannot read a local {}: {e:?}", $what))?
                    {
                        busy = true;
                        let sealed = seal(ours, $bytes(sample.payload()));
                        traffic.messages += 1;
                        traffic.bytes += sealed.len() as u64;
                        $publisher
                            .put(sealed)
                            .wait()
                            .map_err(zerr(concat!($what, " put")))?;
                    }
                };
            }
            forward!(goals, z_goals, bytes_of::<GoalState>, "goal state");
            forward!(
                results,
                z_results,
                bytes_of::<EpisodeResult>,
                "episode result"
            );
        }
        if since.elapsed() >= REPORT_EVERY {
            let secs = since.elapsed().as_secs_f64();
            info!(
                "{:.1} messages/s, {:.2} MB/s to the learner host{}",
                traffic.messages as f64 / secs,
                traffic.bytes as f64 / secs / 1e6,
                if connected { "" } else { " (not connected)" }
            );
            traffic = Traffic::default();
            since = Instant::now();
        }
        if !busy && node.wait(Duration::from_millis(1)).is_err() {
            break;
        }
    }
    session.close().wait().map_err(zerr("close"))?;
    info!("bridge stopped");
    Ok(())
}

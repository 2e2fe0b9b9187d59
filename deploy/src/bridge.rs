//! `bridge`: one run's hosts joined over zenoh, without changing the processes.
//!
//! iceoryx2 is shared memory on one host. A bridge process on each host carries a run's
//! messages between its local iceoryx2 services and a zenoh session (plain zenoh 1.x: the
//! iceoryx2 tunnel crates stop at iceoryx2 0.8 and relay no request-response):
//!
//! - on the **learner host** (`bridge learner --listen E`) it takes the rollouts, goal states and
//!   episode results that actor hosts put on zenoh and publishes them into the local services,
//!   and puts the learner's weights and the daemon's querying distribution on zenoh;
//! - on an **actor host** (`bridge actors --connect E`) it forwards the local actors' rollouts,
//!   goal states and results to zenoh and publishes the weights and the distribution into the
//!   local services for them.
//!
//! The data channels never drop: zenoh's links are reliable (TCP or TLS), its congestion
//! control blocks, queues are bounded, and a
//! full queue blocks the local actors through iceoryx2 as on one host; an actor host forwards
//! nothing until the learner host's subscribers are there. Rollouts go as zenoh queries that
//! the learner host answers once the rollout is in its iceoryx2 service, and an actor host has
//! at most [`ROLLOUTS_IN_FLIGHT`] unanswered: without that bound the links' buffers held some
//! 30 rollouts, which the learner then trained on with weights that many versions old.
//! Weights and the distribution are latest-value (the newest taken from iceoryx2, a ring of
//! one on the actor host); a joining actor host asks for the current weights at once. The SupCon request/response stays on the learner host.
//!
//! Every zenoh message is sealed with the protocol version, the run id and the map
//! ([`seal`]); one of another build, run or map is refused with one line and never reaches
//! iceoryx2. An actor host first asks the learner host who it is ([`probe`], key `lsa/run`):
//! another map or run, or no answer, ends it with one line. The payloads travel as the bytes of
//! their `#[repr(C)]` types (a rollout only up to its last step), so both hosts must run the same
//! build on the same architecture, which the protocol version stands for.
//!
//! Scouting is off: a session talks only to the endpoints it is given.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::ReceiveError;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::querying::QueryingDistribution;
use proto::rollout::Rollout;
use proto::weights::WeightsHeader;
use proto::{MAX_ACTORS, MAX_EPISODE_STEPS, MapName, PROTOCOL_VERSION, STACK_BYTES, ServiceNames};
use serde::{Deserialize, Serialize};
use tracing::{debug, info, warn};
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel};
use zenoh::qos::CongestionControl;
use zenoh::query::Reply;

/// The learner host's answer to a probe.
pub const KEY_RUN: &str = "lsa/run";
const KEY_ROLLOUT: &str = "lsa/rollout";
const KEY_GOAL: &str = "lsa/goal";
const KEY_RESULT: &str = "lsa/result";
const KEY_WEIGHTS: &str = "lsa/weights";
const KEY_QUERYING: &str = "lsa/querying";

/// How long an actor host waits for the learner host's answer.
pub const PROBE_TIMEOUT: Duration = Duration::from_secs(10);
/// Rollouts an actor host sends before the learner host has answered for the first: about what
/// waits on one host (a rollout in each actor's queue).
pub const ROLLOUTS_IN_FLIGHT: usize = 4;
/// How long an actor host waits for the answer for a rollout before it counts it lost.
const ROLLOUT_TIMEOUT: Duration = Duration::from_secs(10);
/// Between two progress lines.
const REPORT_EVERY: Duration = Duration::from_secs(10);
const MAGIC: &[u8; 4] = b"LSAb";
/// How the learner host's refusal of a probe begins.
const REFUSAL: &str = "the run has room for";

/// `E` as a zenoh endpoint: `tcp/HOST:PORT` or `tls/HOST:PORT` as given, a bare port on
/// 127.0.0.1 (`7447` → `tcp/127.0.0.1:7447`); anything else is refused.
pub fn endpoint(text: &str) -> Result<String, String> {
    if text.parse::<u16>().is_ok() {
        return Ok(format!("tcp/127.0.0.1:{text}"));
    }
    let ok = ["tcp/", "tls/"].iter().any(|scheme| {
        text.strip_prefix(scheme)
            .and_then(|rest| rest.rsplit_once(':'))
            .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok())
    });
    if ok {
        Ok(text.to_string())
    } else {
        Err(format!(
            "`{text}` is not an endpoint: give tcp/HOST:PORT, tls/HOST:PORT or a port (on \
             127.0.0.1)"
        ))
    }
}

/// How a session secures its link (all optional; see the README's "Actors on other hosts").
/// Paths are as given: the bridge reads them when it opens its session.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Security {
    /// TLS, actor host: the certificate authority that signed the learner host's certificate
    /// (PEM; without it, the system's roots).
    pub tls_root_ca: Option<String>,
    /// TLS, learner host: its certificate (PEM).
    pub tls_certificate: Option<String>,
    /// TLS, learner host: its private key (PEM).
    pub tls_private_key: Option<String>,
    /// User/password, actor host: its user name.
    pub user: Option<String>,
    /// User/password, actor host: a file holding its password.
    pub password_file: Option<String>,
    /// User/password, learner host: a file of `user:password` lines it accepts.
    pub users_file: Option<String>,
}

impl Security {
    /// The bridge's flags for the settings given, in the order of the fields.
    pub fn flags(&self) -> Vec<String> {
        [
            ("--tls-root-ca", &self.tls_root_ca),
            ("--tls-certificate", &self.tls_certificate),
            ("--tls-private-key", &self.tls_private_key),
            ("--user", &self.user),
            ("--password-file", &self.password_file),
            ("--users-file", &self.users_file),
        ]
        .into_iter()
        .filter_map(|(flag, v)| v.as_ref().map(|v| [flag.to_string(), v.clone()]))
        .flatten()
        .collect()
    }

    /// One line naming what does not fit: a file that cannot be read, a certificate without
    /// its key or a user without a password, or TLS settings beside a `tcp/` `endpoint`
    /// (`listens`: the learner host's) or a `tls/` one without them.
    pub fn check(&self, endpoint: &str, listens: bool) -> Result<(), String> {
        let files = [
            ("--tls-root-ca", &self.tls_root_ca),
            ("--tls-certificate", &self.tls_certificate),
            ("--tls-private-key", &self.tls_private_key),
            ("--password-file", &self.password_file),
            ("--users-file", &self.users_file),
        ];
        for (flag, file) in files {
            if let Some(file) = file {
                std::fs::File::open(file).map_err(|e| format!("{flag} {file}: {e}"))?;
            }
        }
        if self.tls_certificate.is_some() != self.tls_private_key.is_some() {
            return Err("--tls-certificate and --tls-private-key go together".to_string());
        }
        if self.user.is_some() != self.password_file.is_some() {
            return Err("--user and --password-file go together".to_string());
        }
        let tls = endpoint.starts_with("tls/");
        let settings = if listens {
            self.tls_certificate.is_some()
        } else {
            self.tls_root_ca.is_some()
        };
        match (tls, settings, listens) {
            (true, false, true) => Err(format!(
                "--listen {endpoint} needs --tls-certificate and --tls-private-key"
            )),
            (false, true, true) => Err(format!(
                "--tls-certificate is for a tls/ endpoint, not --listen {endpoint}"
            )),
            (false, true, false) => Err(format!(
                "--tls-root-ca is for a tls/ endpoint, not --connect {endpoint}"
            )),
            _ => Ok(()),
        }
    }
}

/// The zenoh configuration of one side: peer mode, no scouting, listening on `listen` (only)
/// and connecting to `connect` (only).
fn config(
    listen: Option<&str>,
    connect: Option<&str>,
    security: &Security,
) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh setting {key} = {value}: {e}"))
    };
    let list = |e: Option<&str>| serde_json::to_string(&e.into_iter().collect::<Vec<_>>());
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("listen/endpoints", list(listen)?)?;
    set("connect/endpoints", list(connect)?)?;
    let quoted = |v: &str| serde_json::to_string(v).expect("a string");
    let password = match &security.password_file {
        Some(file) => Some(
            std::fs::read_to_string(file)
                .with_context(|| format!("cannot read the password file {file}"))?
                .trim()
                .to_string(),
        ),
        None => None,
    };
    for (key, value) in [
        (
            "transport/link/tls/root_ca_certificate",
            &security.tls_root_ca,
        ),
        (
            "transport/link/tls/listen_certificate",
            &security.tls_certificate,
        ),
        (
            "transport/link/tls/listen_private_key",
            &security.tls_private_key,
        ),
        ("transport/auth/usrpwd/user", &security.user),
        ("transport/auth/usrpwd/password", &password),
        (
            "transport/auth/usrpwd/dictionary_file",
            &security.users_file,
        ),
    ] {
        if let Some(v) = value {
            set(key, quoted(v))?;
        }
    }
    Ok(c)
}

/// What travels before every payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seal {
    /// The sender's [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The sender's run.
    pub run_id: u64,
    /// The sender's map.
    pub map: String,
}

/// `payload` sealed: magic, version, run id, the map's name (one length byte), the payload.
pub fn seal(s: &Seal, payload: &[u8]) -> Vec<u8> {
    let map = s.map.as_bytes();
    let mut out = Vec::with_capacity(17 + map.len() + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&s.version.to_le_bytes());
    out.extend_from_slice(&s.run_id.to_le_bytes());
    out.push(map.len() as u8);
    out.extend_from_slice(map);
    out.extend_from_slice(payload);
    out
}

/// The seal and the payload of a message; the reason when it is not one of ours.
pub fn unseal(bytes: &[u8]) -> Result<(Seal, &[u8]), String> {
    if bytes.len() < 17 || &bytes[..4] != MAGIC {
        return Err(format!(
            "a message of {} bytes without the bridge's seal",
            bytes.len()
        ));
    }
    let version = u32::from_le_bytes(bytes[4..8].try_into().expect("4 bytes"));
    let run_id = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let n = usize::from(bytes[16]);
    let map = bytes
        .get(17..17 + n)
        .and_then(|m| std::str::from_utf8(m).ok())
        .ok_or("a seal with a broken map name")?
        .to_string();
    Ok((
        Seal {
            version,
            run_id,
            map,
        },
        &bytes[17 + n..],
    ))
}

impl Seal {
    /// Why a message sealed with `self` does not belong to `ours`, in a few words.
    fn mismatch(&self, ours: &Seal) -> Option<String> {
        if self.version != ours.version {
            Some(format!(
                "protocol version {} (this build speaks {})",
                self.version, ours.version
            ))
        } else if self.map != ours.map {
            Some(format!("map {} (this run's is {})", self.map, ours.map))
        } else if self.run_id != ours.run_id {
            Some(format!(
                "run {:016x} (this one is {:016x})",
                self.run_id, ours.run_id
            ))
        } else {
            None
        }
    }
}

/// The learner host's answer to a probe: who it is, and the first actor id the asking host
/// may use (each probe reserves the ids it asks for).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Announce {
    /// Its protocol version.
    pub version: u32,
    /// Its run id, 16 hex digits.
    pub run_id: String,
    /// Its map.
    pub map: String,
    /// Its method (actors of NGU compute its bonus).
    pub method: String,
    /// Its seed (the actors' simulator streams).
    pub seed: u64,
    /// The first of the actor ids reserved for the asking host.
    pub first_actor_id: u32,
}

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

/// The bytes of a `#[repr(C)]` message.
fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: `T` is one of proto's `#[repr(C)]` payloads: plain data with no padding (proto's
    // layout test), fully written by its sender.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// Bytes of a rollout before its observations.
const ROLLOUT_HEAD: usize = size_of::<Rollout>() - MAX_EPISODE_STEPS * STACK_BYTES;

/// The bytes the bridge carries for a rollout of `steps` steps: its head and their
/// observations.
pub fn rollout_wire_len(steps: usize) -> usize {
    ROLLOUT_HEAD + steps.min(MAX_EPISODE_STEPS) * STACK_BYTES
}

/// A rollout's bytes up to its last step's observation.
fn rollout_bytes(r: &Rollout) -> &[u8] {
    &bytes_of(r)[..rollout_wire_len(r.steps as usize)]
}

/// Checks that `bytes` are a whole `T`, or for a rollout its head and whole steps.
fn check_len<T: 'static>(bytes: &[u8], what: &str) -> Result<(), String> {
    let fits = if std::any::TypeId::of::<T>() == std::any::TypeId::of::<Rollout>() {
        bytes.len() >= ROLLOUT_HEAD
            && (bytes.len() - ROLLOUT_HEAD).is_multiple_of(STACK_BYTES)
            && bytes.len() <= size_of::<T>()
    } else {
        bytes.len() == size_of::<T>()
    };
    if fits {
        Ok(())
    } else {
        Err(format!("a {what} of {} bytes", bytes.len()))
    }
}

/// The payload of a message sealed for this run (`ours`); the reason when it is not.
fn ours_only<'a>(bytes: &'a [u8], ours: &Seal) -> Result<&'a [u8], String> {
    let (seal, payload) = unseal(bytes)?;
    match seal.mismatch(ours) {
        Some(why) => Err(why),
        None => Ok(payload),
    }
}

/// [`ours_only`], the payload checked by [`check_len`] as a `T`.
fn payload_of<'a, T: 'static>(
    bytes: &'a [u8],
    ours: &Seal,
    what: &str,
) -> Result<&'a [u8], String> {
    let payload = ours_only(bytes, ours)?;
    check_len::<T>(payload, what)?;
    Ok(payload)
}

type Pub<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
type Factory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// Publishes `bytes` (checked by [`check_len`]) as a `T` into a local service once it has a
/// reader, the rest of the `T` zeroed; `false` on a signal while waiting.
fn publish_bytes<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &Factory<T>,
    publisher: &Pub<T>,
    bytes: &[u8],
) -> Result<bool> {
    while service.dynamic_config().number_of_subscribers() == 0 {
        if node.wait(Duration::from_millis(20)).is_err() {
            return Ok(false);
        }
        let _ = publisher.update_connections();
    }
    let mut sample = publisher
        .loan_uninit()
        .map_err(|e| anyhow!("cannot loan a sample: {e:?}"))?;
    let out = sample.payload_mut().as_mut_ptr().cast::<u8>();
    // SAFETY: `bytes` is at most one `T` long (check_len); the rest of the sample is zeroed, so
    // every byte of the `T` is written before it is taken as initialised.
    let sample = unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), out, bytes.len());
        std::ptr::write_bytes(out.add(bytes.len()), 0, size_of::<T>() - bytes.len());
        sample.assume_init()
    };
    sample
        .send()
        .map_err(|e| anyhow!("cannot publish locally: {e:?}"))?;
    Ok(true)
}

/// What one side counts between progress lines.
#[derive(Default)]
struct Traffic {
    messages: u64,
    bytes: u64,
    actors: BTreeSet<u32>,
    /// Rollouts by actor (the learner host's side).
    rollouts: BTreeMap<u32, u64>,
    refused: u64,
}

/// Says a refused message (or a turned-away host) once per reason and sender kind.
#[derive(Default)]
struct Refused(BTreeSet<String>);

impl Refused {
    fn say(&mut self, what: &str, why: &str) {
        self.once(format!(
            "refused a {what} of {why}; such messages are dropped, not mixed in"
        ));
    }

    /// Warns with `line` unless it was said before.
    fn once(&mut self, line: String) {
        if !self.0.contains(&line) {
            warn!("{line}");
            self.0.insert(line);
        }
    }
}

/// A zenoh error as one line naming what failed.
fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> anyhow::Error {
    move |e| anyhow!("zenoh {what}: {e}")
}

/// The iceoryx2 node of the run's prefix.
fn node(prefix: &str) -> Result<(Node<ipc::Service>, ServiceNames)> {
    let names = ServiceNames::new(prefix)?;
    let node = NodeBuilder::new()
        .config(&proto::run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create the bridge's iceoryx2 node: {e:?}"))?;
    Ok((node, names))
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

/// A rollout lent by an actor's queue.
type RolloutSample = iceoryx2::sample::Sample<ipc::Service, Rollout, ()>;

/// The learner host's side, until SIGINT or SIGTERM.
pub fn learner_side(side: &LearnerSide, ours: &Seal) -> Result<()> {
    let (listen, prefix) = (side.listen.as_str(), side.prefix.as_str());
    let session = zenoh::open(config(Some(listen), None, &side.security)?)
        .wait()
        .map_err(|e| anyhow!("cannot listen on {listen}: {e}"))?;
    let (node, names) = node(prefix)?;
    let port = |what: &str, e: &dyn std::fmt::Debug| anyhow!("cannot open the {what} port: {e:?}");
    let rollout_service = proto::rollout::open_service(&node, &names)?;
    let goal_service = proto::goal::open_service(&node, &names)?;
    let result_service = proto::episode::open_service(&node, &names)?;
    let rollouts = rollout_service
        .publisher_builder()
        .create()
        .map_err(|e| port("rollout", &e))?;
    let goals = goal_service
        .publisher_builder()
        .create()
        .map_err(|e| port("goal-state", &e))?;
    let results = result_service
        .publisher_builder()
        .create()
        .map_err(|e| port("episode-result", &e))?;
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
    let port = |what: &str, e: &dyn std::fmt::Debug| anyhow!("cannot open the {what} port: {e:?}");
    let weights = proto::weights::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| port("weights", &e))?;
    let querying = proto::querying::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| port("querying", &e))?;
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
    let port = |what: &str, e: &dyn std::fmt::Debug| anyhow!("cannot open the {what} port: {e:?}");
    let rollouts = proto::rollout::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| port("rollout", &e))?;
    let goals = proto::goal::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| port("goal-state", &e))?;
    let results = proto::episode::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| port("episode-result", &e))?;
    let querying_service = proto::querying::open_service(&node, &names)?;
    let querying = querying_service
        .publisher_builder()
        .create()
        .map_err(|e| port("querying", &e))?;
    let weights_service = proto::weights::open_service(&node, &names)?;
    let mut weights: Option<(
        usize,
        iceoryx2::port::publisher::Publisher<_, [f32], WeightsHeader>,
    )> = None;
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
            match ours_only(&bytes, ours) {
                Err(why) => refused.say("weights message", &why),
                Ok(payload) => {
                    let header_len = size_of::<WeightsHeader>();
                    if payload.len() < header_len || !(payload.len() - header_len).is_multiple_of(4)
                    {
                        refused.say("weights message", &format!("{} bytes", payload.len()));
                        continue;
                    }
                    // SAFETY: `header_len` bytes of a `WeightsHeader`, plain data.
                    let header: WeightsHeader =
                        unsafe { std::ptr::read_unaligned(payload.as_ptr().cast()) };
                    let values: Vec<f32> = payload[header_len..]
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
                        .collect();
                    if weights.as_ref().is_none_or(|(n, _)| *n != values.len()) {
                        let publisher = weights_service
                            .publisher_builder()
                            .initial_max_slice_len(values.len())
                            .create()
                            .map_err(|e| port("weights", &e))?;
                        weights = Some((values.len(), publisher));
                    }
                    let (_, publisher) = weights.as_ref().expect("just made");
                    let mut sample = publisher
                        .loan_slice_uninit(values.len())
                        .map_err(|e| anyhow!("cannot loan a weights sample: {e:?}"))?;
                    *sample.user_header_mut() = header;
                    sample
                        .write_from_slice(&values)
                        .send()
                        .map_err(|e| anyhow!("cannot publish the weights: {e:?}"))?;
                    if !have_weights {
                        info!(
                            "the learner's weights (version {}) reach this host's actors",
                            header.weights_version
                        );
                    }
                    have_weights = true;
                }
            }
        }
        if last_connect.elapsed() >= Duration::from_secs(1) {
            // Actors that started since get the newest weights from the history at once.
            if let Some((_, publisher)) = &weights {
                let _ = publisher.update_connections();
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_a_bare_port_is_local() {
        assert_eq!(endpoint("7447").unwrap(), "tcp/127.0.0.1:7447");
        assert_eq!(endpoint("tcp/10.0.0.2:9000").unwrap(), "tcp/10.0.0.2:9000");
        assert_eq!(endpoint("tls/learner:9000").unwrap(), "tls/learner:9000");
        for bad in ["udp/1.2.3.4:5", "tcp/:5", "tcp/host", "host:5", "70000"] {
            let e = endpoint(bad).unwrap_err();
            assert!(e.contains(&format!("`{bad}`")), "{e}");
        }
    }

    /// The security settings become the bridge's flags and the zenoh keys, and each misfit is
    /// one line: TLS settings beside a tcp/ endpoint, a tls/ listener without its certificate,
    /// half a pair, a file that is not there.
    #[test]
    fn security_settings_are_checked_and_reach_zenoh() {
        let dir = std::env::temp_dir().join(format!("lsa-security-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |name: &str, text: &str| {
            let path = dir.join(name);
            std::fs::write(&path, text).unwrap();
            path.to_str().unwrap().to_string()
        };
        let (cert, key, users) = (file("c.pem", "c"), file("k.pem", "k"), file("u", "a:b\n"));
        let learner = Security {
            tls_certificate: Some(cert.clone()),
            tls_private_key: Some(key.clone()),
            users_file: Some(users.clone()),
            ..Security::default()
        };
        assert_eq!(learner.check("tls/0.0.0.0:7447", true), Ok(()));
        assert_eq!(
            learner.flags(),
            [
                "--tls-certificate",
                &cert,
                "--tls-private-key",
                &key,
                "--users-file",
                &users
            ]
        );
        let e = learner.check("tcp/0.0.0.0:7447", true).unwrap_err();
        assert!(e.contains("not --listen tcp/0.0.0.0:7447"), "{e}");
        let e = Security::default()
            .check("tls/0.0.0.0:7447", true)
            .unwrap_err();
        assert!(
            e.contains("needs --tls-certificate and --tls-private-key"),
            "{e}"
        );
        let half = Security {
            tls_private_key: None,
            ..learner.clone()
        };
        assert!(
            half.check("tls/h:1", true)
                .unwrap_err()
                .contains("go together")
        );
        let gone = Security {
            users_file: Some(dir.join("none").to_str().unwrap().to_string()),
            ..learner.clone()
        };
        let e = gone.check("tls/h:1", true).unwrap_err();
        assert!(e.starts_with("--users-file ") && e.contains("none"), "{e}");

        let password = file("p", "  s3cret\n");
        let actor = Security {
            tls_root_ca: Some(cert.clone()),
            user: Some("host-b".into()),
            password_file: Some(password.clone()),
            ..Security::default()
        };
        assert_eq!(actor.check("tls/h:1", false), Ok(()));
        let e = actor.check("tcp/h:1", false).unwrap_err();
        assert!(e.contains("--tls-root-ca is for a tls/ endpoint"), "{e}");
        // Without a root CA the system's roots are used: a tls/ endpoint is fine.
        assert_eq!(Security::default().check("tls/h:1", false), Ok(()));
        let c = config(None, Some("tls/h:1"), &actor).unwrap();
        let get = |key: &str| c.get_json(key).unwrap();
        assert_eq!(get("transport/auth/usrpwd/user"), "\"host-b\"");
        // The password file's surrounding whitespace is not part of the password.
        assert_eq!(get("transport/auth/usrpwd/password"), "\"s3cret\"");
        assert_eq!(
            get("transport/link/tls/root_ca_certificate"),
            serde_json::to_string(&cert).unwrap()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A seal round-trips, and each mismatch is named: protocol first, then map, then run.
    #[test]
    fn a_seal_round_trips_and_names_what_differs() {
        let ours = Seal {
            version: PROTOCOL_VERSION,
            run_id: 0xab,
            map: "studio-2n2h".into(),
        };
        let sealed = seal(&ours, b"payload");
        let (got, payload) = unseal(&sealed).unwrap();
        assert_eq!((&got, payload), (&ours, &b"payload"[..]));
        assert_eq!(got.mismatch(&ours), None);
        let other_run = Seal {
            run_id: 0xcd,
            ..ours.clone()
        };
        assert_eq!(
            other_run.mismatch(&ours).unwrap(),
            "run 00000000000000cd (this one is 00000000000000ab)"
        );
        let other_map = Seal {
            map: "maze-2n2h".into(),
            ..other_run.clone()
        };
        assert!(
            other_map
                .mismatch(&ours)
                .unwrap()
                .starts_with("map maze-2n2h")
        );
        let other_build = Seal {
            version: PROTOCOL_VERSION + 1,
            ..other_map
        };
        assert!(
            other_build
                .mismatch(&ours)
                .unwrap()
                .starts_with("protocol version")
        );
        assert!(unseal(b"LSAx0000000000000").is_err());
        assert!(unseal(&sealed[..10]).is_err());
    }

    /// A rollout travels up to its last step: its head and 3 stacks for a 3-step episode.
    #[test]
    fn a_rollout_travels_up_to_its_last_step() {
        let mut r: Box<Rollout> = Box::new(unsafe { std::mem::zeroed() });
        r.steps = 3;
        let bytes = rollout_bytes(&r);
        assert_eq!(bytes.len(), ROLLOUT_HEAD + 3 * STACK_BYTES);
        assert_eq!(ROLLOUT_HEAD, 312);
        assert_eq!(rollout_wire_len(99), size_of::<Rollout>());
        assert!(check_len::<Rollout>(bytes, "rollout").is_ok());
        assert!(check_len::<Rollout>(&bytes[..bytes.len() - 1], "rollout").is_err());
        assert!(check_len::<EpisodeResult>(&[0; 3], "episode result").is_err());
    }
}

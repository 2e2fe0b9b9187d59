//! `actor bench-ipc`: what crossing the process boundary costs, measured between real
//! processes (this one and children it starts with `--role`).
//!
//! - Rollouts (one whole episode, 850 KB) from a child to this process for `--seconds`, the
//!   receiver copying each out as the learner does: over iceoryx2 shared memory (the run's
//!   rollout service) and, side by side in the same run, over a Unix socket with bincode.
//! - The weights broadcast: one publish of the policy's 815,592 floats, and the time until each
//!   of `--subscribers` child processes holds them, from a timestamp in the sample's header.

use std::io::{BufReader, BufWriter, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory;
use proto::rollout::{Rollout, RolloutHeader};
use proto::{MAX_EPISODE_STEPS, PROTOCOL_VERSION, STACK_BYTES, ServiceNames, run_config};
use serde::{Deserialize, Serialize};

/// Floats in the paper's network (what a weights broadcast carries).
pub const POLICY_PARAMS: usize = 815_592;

/// The rollout as the socket baseline sends it: the same content, serialised by bincode.
#[derive(Serialize, Deserialize)]
struct WireRollout {
    version: u32,
    actor_id: u32,
    episode_id: u64,
    behaviour_version: u64,
    instruction: u32,
    steps: u32,
    rewards: Vec<f32>,
    actions: Vec<u8>,
    outcome: u8,
    observations: Vec<u8>,
}

/// The header of a benchmark weights sample: when it was sent.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("lsa::BenchSentAt")]
#[repr(C)]
pub struct SentAt {
    /// CLOCK_MONOTONIC at the publish, in ns (one clock for every process of the machine).
    pub nanos: u64,
    /// Which broadcast this is.
    pub round: u64,
}

fn monotonic_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// What the benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct IpcReport {
    /// Bytes of one rollout payload.
    pub rollout_bytes: usize,
    /// Rollouts per second over iceoryx2.
    pub shm_rollouts_per_s: f64,
    /// The same over a Unix socket with bincode.
    pub socket_rollouts_per_s: f64,
    /// Subscriber processes of the weights broadcast.
    pub subscribers: usize,
    /// Broadcasts that reached every subscriber (the ones timed).
    pub rounds: usize,
    /// Median over broadcasts of the time until the last subscriber held the weights, ms.
    pub broadcast_all_p50_ms: f64,
    /// The slowest broadcast, ms.
    pub broadcast_all_max_ms: f64,
}

fn node(prefix: &str) -> Result<Node<ipc::Service>> {
    NodeBuilder::new()
        .config(&run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create an iceoryx2 node: {e:?}"))
}

type WeightsFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], SentAt>;

fn weights_service(node: &Node<ipc::Service>, prefix: &str) -> Result<WeightsFactory> {
    let name = format!("lsa/{prefix}/bench-weights");
    node.service_builder(&ServiceName::new(&name).map_err(|e| anyhow!("{e:?}"))?)
        .publish_subscribe::<[f32]>()
        .user_header::<SentAt>()
        .max_nodes(proto::services::MAX_NODES)
        .max_publishers(1)
        .max_subscribers(proto::MAX_ACTORS)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open {name}: {e:?}"))
}

fn spawn(role: &str, prefix: &str, extra: &[&str]) -> Result<Child> {
    Command::new(std::env::current_exe()?)
        .args(["bench-ipc", "--role", role, "--prefix", prefix])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("cannot start the {role}"))
}

/// A child role: what the processes this benchmark starts do.
pub fn child(role: &str, prefix: &str, socket: Option<&str>, rounds: usize) -> Result<()> {
    match role {
        "shm-sender" => {
            let node = node(prefix)?;
            let service = proto::rollout::open_service(&node, &ServiceNames::new(prefix)?)?;
            let publisher = service
                .publisher_builder()
                .create()
                .map_err(|e| anyhow!("{e:?}"))?;
            let stack = vec![7u8; MAX_EPISODE_STEPS * STACK_BYTES];
            // Sends until SIGTERM: the parent counts what arrives in its window.
            for episode in 0u64.. {
                if node.wait(Duration::ZERO).is_err() {
                    break;
                }
                let mut sample = publisher.loan_uninit().map_err(|e| anyhow!("{e:?}"))?;
                let out = sample.payload_mut().as_mut_ptr();
                let header = RolloutHeader {
                    actor_id: 0,
                    run_id: 0,
                    episode_id: episode,
                    behaviour_version: 1,
                    instruction: 0,
                    steps: MAX_EPISODE_STEPS as u32,
                    rewards: [-0.01; MAX_EPISODE_STEPS],
                    intrinsic: [0.0; MAX_EPISODE_STEPS],
                    actions: [0; MAX_EPISODE_STEPS],
                    outcome: 0,
                };
                // SAFETY: `fill` writes every field of the loaned rollout.
                let sample = unsafe {
                    Rollout::fill(out, &header, &stack);
                    sample.assume_init()
                };
                sample.send().map_err(|e| anyhow!("{e:?}"))?;
            }
            Ok(())
        }
        "socket-sender" => {
            let path = socket.context("the socket sender needs --socket")?;
            let stream =
                UnixStream::connect(path).with_context(|| format!("cannot connect to {path}"))?;
            let mut out = BufWriter::with_capacity(1 << 20, stream);
            let config = bincode::config::standard();
            let mut r = WireRollout {
                version: PROTOCOL_VERSION,
                actor_id: 0,
                episode_id: 0,
                behaviour_version: 1,
                instruction: 0,
                steps: MAX_EPISODE_STEPS as u32,
                rewards: vec![-0.01; MAX_EPISODE_STEPS],
                actions: vec![0; MAX_EPISODE_STEPS],
                outcome: 0,
                observations: vec![7u8; MAX_EPISODE_STEPS * STACK_BYTES],
            };
            for episode in 0u64.. {
                r.episode_id = episode;
                if bincode::serde::encode_into_std_write(&r, &mut out, config).is_err() {
                    break; // the parent closed the socket: its window is over
                }
            }
            Ok(())
        }
        "weights-subscriber" => {
            let node = node(prefix)?;
            let subscriber = weights_service(&node, prefix)?
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow!("{e:?}"))?;
            let mut stdout = std::io::stdout().lock();
            let mut sum = 0.0f32;
            let mut last = Instant::now();
            // Until the last round arrives, or nothing has for 10 s.
            while last.elapsed() < Duration::from_secs(10) {
                match subscriber.receive().map_err(|e| anyhow!("{e:?}"))? {
                    Some(sample) => {
                        let latency = monotonic_ns() - sample.user_header().nanos;
                        // Touch the weights as an actor's import would.
                        sum += sample.payload()[sample.payload().len() - 1];
                        let round = sample.user_header().round;
                        writeln!(stdout, "{round} {latency}")?;
                        if round + 1 == rounds as u64 {
                            break;
                        }
                        last = Instant::now();
                    }
                    None => std::thread::sleep(Duration::from_micros(50)),
                }
            }
            std::hint::black_box(sum);
            Ok(())
        }
        other => bail!("unknown role `{other}`"),
    }
}

/// SIGTERM, so a sender leaves iceoryx2 cleanly (a killed one would leave a dead node to be
/// cleaned up); SIGKILL if it has not gone after 5 s.
fn stop(mut child: Child) {
    // SAFETY: kill(2) on our own unreaped child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Runs the benchmark.
pub fn run(seconds: f64, subscribers: usize, rounds: usize) -> Result<IpcReport> {
    let prefix = format!("ipc-{}", std::process::id());
    let result = measure(&prefix, seconds, subscribers, rounds);
    let _ = proto::services::remove_stale_files(&prefix);
    result
}

fn measure(prefix: &str, seconds: f64, subscribers: usize, rounds: usize) -> Result<IpcReport> {
    let window = Duration::from_secs_f64(seconds);
    let node = node(prefix)?;

    // Rollouts over shared memory, copied out by the receiver as the learner does.
    let subscriber = proto::rollout::open_service(&node, &ServiceNames::new(prefix)?)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let sender = spawn("shm-sender", prefix, &[])?;
    let mut copy = vec![0u8; MAX_EPISODE_STEPS * STACK_BYTES];
    let mut received = 0u64;
    let mut started = None;
    while started.is_none_or(|t: Instant| t.elapsed() < window) {
        match subscriber.receive().map_err(|e| anyhow!("{e:?}"))? {
            Some(sample) => {
                let r: &Rollout = sample.payload();
                copy.copy_from_slice(&r.observations);
                if started.is_none() {
                    started = Some(Instant::now());
                } else {
                    received += 1;
                }
            }
            None => std::hint::spin_loop(),
        }
    }
    let shm = received as f64 / started.expect("started").elapsed().as_secs_f64();
    drop(subscriber); // a sender waiting for room sees no reader and stops waiting
    stop(sender);

    // The same stream over a Unix socket with bincode.
    let path = std::env::temp_dir().join(format!("lsa-ipc-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path)?;
    let sender = spawn(
        "socket-sender",
        prefix,
        &["--socket", path.to_str().context("socket path")?],
    )?;
    let (stream, _) = listener.accept()?;
    let mut input = BufReader::with_capacity(1 << 20, stream);
    let config = bincode::config::standard();
    let mut received = 0u64;
    let mut started = None;
    while started.is_none_or(|t: Instant| t.elapsed() < window) {
        let r: WireRollout = bincode::serde::decode_from_std_read(&mut input, config)?;
        copy.copy_from_slice(&r.observations);
        if started.is_none() {
            started = Some(Instant::now());
        } else {
            received += 1;
        }
    }
    let socket = received as f64 / started.expect("started").elapsed().as_secs_f64();
    drop(input);
    stop(sender);
    let _ = std::fs::remove_file(&path);

    // The weights broadcast to `subscribers` processes.
    let service = weights_service(&node, prefix)?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(POLICY_PARAMS)
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let rounds_arg = rounds.to_string();
    let children: Vec<Child> = (0..subscribers)
        .map(|_| spawn("weights-subscriber", prefix, &["--rounds", &rounds_arg]))
        .collect::<Result<_>>()?;
    let deadline = Instant::now() + Duration::from_secs(60);
    while service.dynamic_config().number_of_subscribers() < subscribers {
        if Instant::now() > deadline {
            bail!("the weights subscribers did not all connect");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    publisher
        .update_connections()
        .map_err(|e| anyhow!("cannot connect to the subscribers: {e:?}"))?;
    let weights = vec![0.5f32; POLICY_PARAMS];
    for round in 0..rounds {
        let mut sample = publisher
            .loan_slice_uninit(POLICY_PARAMS)
            .map_err(|e| anyhow!("{e:?}"))?;
        *sample.user_header_mut() = SentAt {
            nanos: monotonic_ns(),
            round: round as u64,
        };
        sample
            .write_from_slice(&weights)
            .send()
            .map_err(|e| anyhow!("{e:?}"))?;
        std::thread::sleep(Duration::from_millis(60));
    }
    let mut slowest = vec![0u64; rounds];
    let mut holders = vec![0usize; rounds];
    for child in children {
        let out = child.wait_with_output()?;
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let mut parts = line.split_whitespace();
            let (Some(r), Some(ns)) = (parts.next(), parts.next()) else {
                continue;
            };
            let (r, ns): (usize, u64) = (r.parse()?, ns.parse()?);
            slowest[r] = slowest[r].max(ns);
            holders[r] += 1;
        }
    }
    // Only broadcasts every subscriber received say when all held them.
    let mut slowest: Vec<u64> = slowest
        .into_iter()
        .zip(&holders)
        .filter(|(_, h)| **h == subscribers)
        .map(|(ns, _)| ns)
        .collect();
    if slowest.is_empty() {
        bail!("no broadcast reached all {subscribers} subscribers");
    }
    slowest.sort_unstable();
    let rounds = slowest.len();
    Ok(IpcReport {
        rollout_bytes: std::mem::size_of::<Rollout>(),
        shm_rollouts_per_s: shm,
        socket_rollouts_per_s: socket,
        subscribers,
        rounds,
        broadcast_all_p50_ms: slowest[rounds / 2] as f64 / 1e6,
        broadcast_all_max_ms: slowest[rounds - 1] as f64 / 1e6,
    })
}

impl IpcReport {
    /// A table for people.
    pub fn to_table(&self) -> String {
        let mb = self.rollout_bytes as f64 / 1e6;
        format!(
            "rollouts of {:.2} MB, receiver copying each out:\n\
             {:<34} {:>10.0} rollouts/s {:>8.1} GB/s\n\
             {:<34} {:>10.0} rollouts/s {:>8.1} GB/s\n\
             {:<34} {:>10.1}x\n\
             weights ({POLICY_PARAMS} floats) to {} processes, until the last holds them \
             ({} broadcasts): p50 {:.2} ms, max {:.2} ms\n",
            mb,
            "iceoryx2 shared memory",
            self.shm_rollouts_per_s,
            self.shm_rollouts_per_s * mb / 1e3,
            "Unix socket + bincode",
            self.socket_rollouts_per_s,
            self.socket_rollouts_per_s * mb / 1e3,
            "shared memory / socket",
            self.shm_rollouts_per_s / self.socket_rollouts_per_s,
            self.subscribers,
            self.rounds,
            self.broadcast_all_p50_ms,
            self.broadcast_all_max_ms,
        )
    }
}

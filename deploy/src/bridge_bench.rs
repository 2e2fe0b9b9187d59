//! `bridge bench`: what the bridge costs against iceoryx2 on one host, side by side in one run.
//!
//! Two bridges (this binary, as `bridge learner` and `bridge actors`) join two iceoryx2
//! prefixes over zenoh on loopback, as two hosts would. Then, for each episode length:
//!
//! - **Rollouts**: a sender process publishes rollouts as fast as it may (it blocks when the
//!   receiver is behind, as an actor does) and this process receives them and copies their
//!   observations out, as the learner does, for `--seconds`: once on one prefix (iceoryx2
//!   alone), once from the actor host's prefix to the learner host's (through both bridges).
//!   MB/s counts the bytes the bridge carries: a rollout's head and its steps' observations.
//! - **Weights**: one publish of the policy's values on the learner host's prefix and the time
//!   until a subscriber on the actor host's prefix holds that version, over `--rounds` rounds a
//!   quarter of a second apart; and the same between two ports of one prefix.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::rollout::{Rollout, RolloutHeader};
use proto::weights::WeightsHeader;
use proto::{MAX_EPISODE_STEPS, PROTOCOL_VERSION, STACK_BYTES, ServiceNames};
use serde::Serialize;

/// The run id the benchmark's bridges and messages carry.
const RUN_ID: u64 = 0xbe_7c4;

/// One rollout leg's result.
#[derive(Debug, Clone, Serialize)]
pub struct RolloutLeg {
    /// `iceoryx2` or `bridge`.
    pub path: &'static str,
    /// Steps per rollout.
    pub steps: usize,
    /// Rollouts received per second.
    pub per_s: f64,
    /// Megabytes (10^6) per second of what the bridge carries for them.
    pub mb_per_s: f64,
}

/// One weights leg's result.
#[derive(Debug, Clone, Serialize)]
pub struct WeightsLeg {
    /// `iceoryx2` or `bridge`.
    pub path: &'static str,
    /// Values per publish.
    pub floats: usize,
    /// Rounds timed.
    pub rounds: usize,
    /// Median latency, ms.
    pub p50_ms: f64,
    /// Slowest round, ms.
    pub max_ms: f64,
}

/// What `bridge bench` measured.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeReport {
    /// The rollout legs, iceoryx2 then bridge for each length.
    pub rollouts: Vec<RolloutLeg>,
    /// The weights legs.
    pub weights: Vec<WeightsLeg>,
}

fn node(prefix: &str) -> Result<Node<ipc::Service>> {
    NodeBuilder::new()
        .config(&proto::run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create an iceoryx2 node: {e:?}"))
}

/// The sender role: rollouts of `steps` steps on `prefix` until SIGTERM.
pub fn sender(prefix: &str, steps: usize) -> Result<()> {
    let node = node(prefix)?;
    let publisher = proto::rollout::open_service(&node, &ServiceNames::new(prefix)?)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let stack = vec![7u8; MAX_EPISODE_STEPS * STACK_BYTES];
    for episode in 0u64.. {
        if node.wait(Duration::ZERO).is_err() {
            break;
        }
        let _ = publisher.update_connections();
        let mut sample = publisher.loan_uninit().map_err(|e| anyhow!("{e:?}"))?;
        let header = RolloutHeader {
            actor_id: 0,
            run_id: RUN_ID,
            episode_id: episode,
            behaviour_version: 1,
            instruction: 0,
            steps: steps as u32,
            rewards: [-0.01; MAX_EPISODE_STEPS],
            intrinsic: [0.0; MAX_EPISODE_STEPS],
            actions: [0; MAX_EPISODE_STEPS],
            outcome: 0,
        };
        // SAFETY: `fill` writes every field of the loaned rollout.
        let sample = unsafe {
            Rollout::fill(sample.payload_mut().as_mut_ptr(), &header, &stack);
            sample.assume_init()
        };
        sample.send().map_err(|e| anyhow!("{e:?}"))?;
    }
    Ok(())
}

/// Stops a child: SIGTERM, then SIGKILL if it has not gone after 5 s (a sender blocked on a
/// full queue).
fn stop(mut child: Child) {
    crate::children::terminate(&mut child, Duration::from_secs(5));
}

/// This binary with `args`, its output dropped but for stdout when `piped`.
fn spawn(args: &[&str], piped: bool) -> Result<Child> {
    Command::new(std::env::current_exe()?)
        .args(args)
        .stdout(if piped { Stdio::piped() } else { Stdio::null() })
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start bridge {}", args[0]))
}

/// Rollouts from `from` received on `to` for `window` (after the first).
fn rollouts(from: &str, to: &str, steps: usize, window: Duration) -> Result<f64> {
    let node = node(to)?;
    let subscriber = proto::rollout::open_service(&node, &ServiceNames::new(to)?)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let sender = spawn(
        &[
            "bench-sender",
            "--prefix",
            from,
            "--steps",
            &steps.to_string(),
        ],
        false,
    )?;
    let mut copy = vec![0u8; steps * STACK_BYTES];
    let (mut received, mut started) = (0u64, None);
    let deadline = Instant::now() + Duration::from_secs(30);
    while started.is_none_or(|t: Instant| t.elapsed() < window) {
        match subscriber.receive().map_err(|e| anyhow!("{e:?}"))? {
            Some(sample) => {
                let r: &Rollout = sample.payload();
                copy.copy_from_slice(&r.observations[..steps * STACK_BYTES]);
                if started.is_none() {
                    started = Some(Instant::now());
                } else {
                    received += 1;
                }
            }
            None if started.is_none() && Instant::now() > deadline => {
                stop(sender);
                bail!("no rollout from {from} reached {to} in 30 s");
            }
            None => std::thread::sleep(Duration::from_micros(20)),
        }
    }
    drop(subscriber);
    stop(sender);
    Ok(received as f64 / started.expect("started").elapsed().as_secs_f64())
}

/// The weights' latency from a publisher on `from` to a subscriber on `to`, ms per round.
fn weights(from: &str, to: &str, floats: usize, rounds: usize) -> Result<Vec<f64>> {
    let (out, into) = (node(from)?, node(to)?);
    let publisher = proto::weights::open_service(&out, &ServiceNames::new(from)?)?
        .publisher_builder()
        .initial_max_slice_len(floats)
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let subscriber = proto::weights::open_service(&into, &ServiceNames::new(to)?)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("{e:?}"))?;
    let values = vec![0.5f32; floats];
    let mut latencies = Vec::new();
    // Round 0 warms the path up (the bridge makes its publisher on the first weights).
    for version in 0..=rounds as u64 {
        let _ = publisher.update_connections();
        let mut sample = publisher
            .loan_slice_uninit(floats)
            .map_err(|e| anyhow!("{e:?}"))?;
        *sample.user_header_mut() = WeightsHeader {
            version: PROTOCOL_VERSION,
            reserved: 0,
            run_id: RUN_ID,
            weights_version: version + 1,
            learner_updates: version,
            n_params: floats as u64,
        };
        let sent = Instant::now();
        sample
            .write_from_slice(&values)
            .send()
            .map_err(|e| anyhow!("{e:?}"))?;
        loop {
            let _ = subscriber.update_connections();
            match subscriber.receive().map_err(|e| anyhow!("{e:?}"))? {
                Some(s) if s.user_header().weights_version == version + 1 => break,
                Some(_) => {}
                None if sent.elapsed() > Duration::from_secs(30) => {
                    bail!("weights version {} did not reach {to} in 30 s", version + 1)
                }
                None => std::thread::sleep(Duration::from_micros(20)),
            }
        }
        if version > 0 {
            latencies.push(1e3 * sent.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    Ok(latencies)
}

fn weights_leg(path: &'static str, floats: usize, mut ms: Vec<f64>) -> WeightsLeg {
    ms.sort_by(f64::total_cmp);
    WeightsLeg {
        path,
        floats,
        rounds: ms.len(),
        p50_ms: ms[ms.len() / 2],
        max_ms: ms[ms.len() - 1],
    }
}

/// Runs the benchmark: `seconds` per rollout leg, episodes of each of `steps`, `rounds`
/// weights publishes of `floats` values.
pub fn run(seconds: f64, steps: &[usize], rounds: usize, floats: usize) -> Result<BridgeReport> {
    let pid = std::process::id();
    let (here, there, one) = (
        format!("bb{pid}-l"),
        format!("bb{pid}-a"),
        format!("bb{pid}-x"),
    );
    let result = measure((&here, &there, &one), seconds, steps, rounds, floats);
    for prefix in [&here, &there, &one] {
        let _ = proto::services::remove_stale_files(prefix);
    }
    result
}

fn measure(
    (here, there, one): (&str, &str, &str),
    seconds: f64,
    steps: &[usize],
    rounds: usize,
    floats: usize,
) -> Result<BridgeReport> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let run_id = format!("{RUN_ID:016x}");
    let learner = spawn(
        &[
            "learner",
            "--listen",
            &endpoint,
            "--prefix",
            here,
            "--run-id",
            &run_id,
            "--map",
            "studio-2n2h",
        ],
        false,
    )?;
    let mut actors = spawn(
        &[
            "actors",
            "--connect",
            &endpoint,
            "--prefix",
            there,
            "--map",
            "studio-2n2h",
            "--run-id",
            &run_id,
            "--actors",
            "0",
        ],
        true,
    )?;
    // The actor host's bridge prints the learner host's answer once it has joined.
    let mut line = String::new();
    BufReader::new(actors.stdout.take().expect("piped")).read_line(&mut line)?;
    let result = if line.starts_with('{') {
        legs((here, there, one), seconds, steps, rounds, floats)
    } else {
        Err(anyhow!("the actor host's bridge did not join ({line:?})"))
    };
    stop(actors);
    stop(learner);
    result
}

fn legs(
    (here, there, one): (&str, &str, &str),
    seconds: f64,
    steps: &[usize],
    rounds: usize,
    floats: usize,
) -> Result<BridgeReport> {
    let window = Duration::from_secs_f64(seconds);
    let mut report = BridgeReport {
        rollouts: Vec::new(),
        weights: Vec::new(),
    };
    for &s in steps {
        for (path, from, to) in [("iceoryx2", one, one), ("bridge", there, here)] {
            let per_s = rollouts(from, to, s, window)?;
            report.rollouts.push(RolloutLeg {
                path,
                steps: s,
                per_s,
                mb_per_s: per_s * crate::bridge::rollout_wire_len(s) as f64 / 1e6,
            });
        }
    }
    report.weights.push(weights_leg(
        "iceoryx2",
        floats,
        weights(one, one, floats, rounds)?,
    ));
    report.weights.push(weights_leg(
        "bridge",
        floats,
        weights(here, there, floats, rounds)?,
    ));
    Ok(report)
}

/// A leg's path in words.
fn label(path: &str) -> &'static str {
    match path {
        "bridge" => "bridge (zenoh, loopback)",
        _ => "iceoryx2 (one host)",
    }
}

/// The report as a table.
pub fn table(r: &BridgeReport) -> String {
    let mut out = format!(
        "{:<28} {:>6} {:>12} {:>9}\n",
        "rollouts", "steps", "rollouts/s", "MB/s"
    );
    for leg in &r.rollouts {
        out += &format!(
            "{:<28} {:>6} {:>12.1} {:>9.1}\n",
            label(leg.path),
            leg.steps,
            leg.per_s,
            leg.mb_per_s
        );
    }
    out += &format!(
        "\n{:<28} {:>9} {:>7} {:>8} {:>8}\n",
        "weights to an actor", "floats", "rounds", "p50 ms", "max ms"
    );
    for leg in &r.weights {
        out += &format!(
            "{:<28} {:>9} {:>7} {:>8.2} {:>8.2}\n",
            label(leg.path),
            leg.floats,
            leg.rounds,
            leg.p50_ms,
            leg.max_ms
        );
    }
    out
}

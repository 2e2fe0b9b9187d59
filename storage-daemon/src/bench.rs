//! `storage-daemon bench`: the daemon as a child process, fed and asked from this one.
//!
//! It measures what the learner and the actors feel: the rate at which goal states are taken
//! in, the round trip of a SupCon batch request with the storage full, the daemon's resident
//! memory, and how long SIGTERM takes with its final snapshot. The goal states are those of
//! random play on Studio-2N2H (`played`), cycled up to the capacity, so that they pack as a
//! run's do; a first table times zstd's levels on them in this process.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use iceoryx2::prelude::*;
use proto::goal::GoalState;
use proto::packed::{Packer, Unpacker};
use proto::sampling_client::DaemonClient;
use proto::{MapName, STACK_BYTES, ServiceNames, run_config};
use serde_json::json;

use crate::played;

/// Options of the benchmark.
#[derive(Args)]
pub struct BenchArgs {
    /// Goal states to store (the storage's capacity, so it ends full).
    #[arg(long, default_value_t = 100_000)]
    capacity: usize,
    /// SupCon batch requests to time.
    #[arg(long, default_value_t = 500)]
    requests: usize,
    /// Stacks per batch.
    #[arg(long, default_value_t = 80)]
    batch: usize,
    /// Distinct goal states of random play, cycled up to the capacity.
    #[arg(long, default_value_t = 1_000)]
    distinct: usize,
    /// The zstd level the daemon under test packs at.
    #[arg(long, default_value_t = proto::packed::DEFAULT_LEVEL)]
    compression_level: i32,
    /// The levels of the codec table (none: no table).
    #[arg(long, value_delimiter = ',', default_value = "1,3,5,9,19")]
    levels: Vec<i32>,
    /// Seconds of requests against a daemon writing snapshots in the background.
    #[arg(long, default_value_t = 20.0)]
    busy_secs: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Stops and reaps the daemon if the benchmark fails half way.
struct Daemon(Option<Child>);

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(child) = &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn resident_mb(pid: u32) -> Result<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .context("no VmRSS in /proc status")?;
    Ok(kb / 1024.0)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Runs the benchmark and prints its table.
pub fn run(args: BenchArgs) -> Result<()> {
    if args.capacity < 80 || args.requests == 0 || args.distinct == 0 {
        bail!(
            "the benchmark needs a capacity of at least 80, at least one request and at least \
             one distinct goal state"
        );
    }
    for &level in args.levels.iter().chain([&args.compression_level]) {
        proto::packed::check_level(level).map_err(anyhow::Error::msg)?;
    }
    let prefix = format!("bench-{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("lsa-daemon-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let result = measure(&args, &prefix, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = proto::services::remove_stale_files(&prefix);
    result
}

/// Per level: mean packed bytes per stack, µs to pack one, µs to unpack one, over `goals`.
fn codec_table(goals: &[(u32, Vec<u8>)], levels: &[i32]) -> Result<Vec<(i32, f64, f64, f64)>> {
    let mut rows = Vec::new();
    let mut unpacker = Unpacker::new();
    let mut out = vec![0u8; STACK_BYTES];
    for &level in levels {
        let mut packer = Packer::new(level).map_err(anyhow::Error::msg)?;
        let started = Instant::now();
        let packed: Vec<Box<[u8]>> = goals.iter().map(|(_, s)| packer.pack(s)).collect();
        let pack_us = started.elapsed().as_secs_f64() * 1e6 / goals.len() as f64;
        let started = Instant::now();
        for p in &packed {
            unpacker.unpack(p, &mut out).map_err(anyhow::Error::msg)?;
        }
        let unpack_us = started.elapsed().as_secs_f64() * 1e6 / goals.len() as f64;
        let bytes = packed.iter().map(|p| p.len()).sum::<usize>() as f64 / goals.len() as f64;
        rows.push((level, bytes, pack_us, unpack_us));
    }
    Ok(rows)
}

fn measure(args: &BenchArgs, prefix: &str, dir: &std::path::Path) -> Result<()> {
    let goals = played::random_goal_states(MapName::Studio2N2H, args.distinct, 1);
    // The codec table's sample: level 19 takes tens of milliseconds a stack.
    let codec = codec_table(&goals[..goals.len().min(200)], &args.levels)?;
    let mut packer = Packer::new(args.compression_level).map_err(anyhow::Error::msg)?;
    let packed_once: Vec<usize> = goals.iter().map(|(_, s)| packer.pack(s).len()).collect();
    let packed_mb = (0..args.capacity)
        .map(|i| packed_once[i % goals.len()] as f64)
        .sum::<f64>()
        / 1e6;
    let log = std::fs::File::create(dir.join("daemon.log"))?;
    let child = Command::new(std::env::current_exe()?)
        .args(["run", "--prefix", prefix, "--run-dir"])
        .arg(dir.join("run"))
        .args(["--capacity", &args.capacity.to_string()])
        .args(["--warmup", &args.capacity.min(1_000).to_string()])
        .args(["--compression-level", &args.compression_level.to_string()])
        .args(["--snapshot-secs", "1e9", "--report-secs", "1e9"])
        .stdout(Stdio::from(log))
        .spawn()
        .context("cannot start the daemon")?;
    let pid = child.id();
    let mut daemon = Daemon(Some(child));

    let names = ServiceNames::new(prefix)?;
    let node = NodeBuilder::new()
        .config(&run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let querying = proto::querying::open_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("querying subscriber: {e:?}"))?;
    // Waits until the daemon holds at least `n` goal states (0: until it publishes); fails
    // when that count has not grown for `secs`.
    let held = |n: u64, secs: u64| -> Result<()> {
        let mut deadline = Instant::now() + Duration::from_secs(secs);
        let mut last = None;
        loop {
            while let Some(s) = querying.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
                if last.is_none_or(|held| s.goal_states > held) {
                    deadline = Instant::now() + Duration::from_secs(secs);
                }
                last = Some(s.goal_states);
            }
            match last {
                Some(held) if held >= n => return Ok(()),
                _ if Instant::now() > deadline => bail!(
                    "the daemon {} for {secs} s (see {})",
                    match last {
                        None => "published nothing".to_string(),
                        Some(held) => format!("held {held} of {n} goal states"),
                    },
                    dir.join("daemon.log").display()
                ),
                _ => std::thread::sleep(Duration::from_millis(2)),
            }
        }
    };
    held(0, 30)?;

    // Ingest: goal states as actors send them, into shared memory, as fast as they go. Until
    // the daemon's subscriber has connected to this new publisher, iceoryx2 drops what does not
    // fit its 16-slot buffer instead of waiting (`NoConnectedReceiverAndBufferIsFull`), so the
    // first goal state goes alone and the clock starts once the daemon holds it.
    let publisher = proto::goal::open_service(&node, &names)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("goal publisher: {e:?}"))?;
    let send = |i: usize| -> Result<()> {
        let (label, stack) = &goals[i % goals.len()];
        let mut sample = publisher
            .loan_uninit()
            .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        // SAFETY: `fill` writes every field of the loaned `GoalState`. The daemon under test
        // runs outside a supervised run: run id 0.
        let sample = unsafe {
            GoalState::fill(
                sample.payload_mut().as_mut_ptr(),
                (0, 0, i as u64),
                *label,
                stack,
            );
            sample.assume_init()
        };
        sample.send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        Ok(())
    };
    send(0)?;
    held(1, 30)?;
    let started = Instant::now();
    for i in 1..args.capacity {
        send(i)?;
    }
    held(args.capacity as u64, 30)?;
    // The first goal state went before the clock started.
    let ingest_per_s = (args.capacity - 1) as f64 / started.elapsed().as_secs_f64();
    let ingest_mb_per_s = ingest_per_s * STACK_BYTES as f64 / 1e6;

    // Round trips with the storage full.
    let mut client = DaemonClient::open(prefix, 0).map_err(anyhow::Error::msg)?;
    let mut times = Vec::with_capacity(args.requests);
    for i in 0..args.requests {
        let t = Instant::now();
        let batch = client
            .request(args.batch, i as u64, Duration::from_secs(10))
            .map_err(anyhow::Error::msg)?
            .context("the daemon did not answer")?;
        if batch.count as usize != args.batch {
            bail!("asked for {} stacks, got {}", args.batch, batch.count);
        }
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let rss = resident_mb(pid)?;

    // SIGTERM → exit, including the final snapshot.
    let started = Instant::now();
    // SAFETY: kill(2) on the child this function started and has not reaped.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let mut child = daemon.0.take().expect("the daemon is ours");
    let status = child.wait()?;
    let stop = started.elapsed().as_secs_f64();
    if !status.success() {
        bail!("the daemon exited with {status} on SIGTERM");
    }
    let snapshot_mb =
        std::fs::metadata(PathBuf::from(dir).join("run/storage.snapshot"))?.len() as f64 / 1e6;

    // A second daemon restored from that snapshot, writing a new one in the background every
    // second, while batches are requested for `--busy-secs`.
    let log_path = dir.join("daemon2.log");
    // What the first daemon published last is no news of the second.
    while querying
        .receive()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?
        .is_some()
    {}
    let started = Instant::now();
    let child = Command::new(std::env::current_exe()?)
        .args(["run", "--prefix", prefix, "--run-dir"])
        .arg(dir.join("run"))
        .args(["--capacity", &args.capacity.to_string()])
        .args(["--warmup", &args.capacity.min(1_000).to_string()])
        .args(["--compression-level", &args.compression_level.to_string()])
        .args(["--snapshot-secs", "1", "--report-secs", "1e9"])
        .stdout(Stdio::from(std::fs::File::create(&log_path)?))
        .spawn()
        .context("cannot restart the daemon")?;
    let pid = child.id();
    let mut daemon = Daemon(Some(child));
    held(args.capacity as u64, 120)?;
    let restart = started.elapsed().as_secs_f64();
    let mut busy = Vec::new();
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < args.busy_secs {
        let t = Instant::now();
        client
            .request(args.batch, 0, Duration::from_secs(10))
            .map_err(anyhow::Error::msg)?
            .context("the restored daemon did not answer")?;
        busy.push(t.elapsed().as_secs_f64() * 1e3);
    }
    busy.sort_by(f64::total_cmp);
    // SAFETY: as above, our unreaped child.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    daemon.0.take().expect("ours").wait()?;
    let log = std::fs::read_to_string(&log_path)?;
    let background: Vec<f64> = log
        .lines()
        .filter(|l| l.contains("background snapshot: "))
        .filter_map(|l| l.rsplit(" in ").next()?.trim_end_matches(" s").parse().ok())
        .collect();

    let stack_mb = (args.capacity * STACK_BYTES) as f64 / 1e6;
    let rows = json!({
        "capacity": args.capacity,
        "ingest_goal_states_per_s": ingest_per_s,
        "ingest_mb_per_s": ingest_mb_per_s,
        "batch": args.batch,
        "round_trip_ms": {"p50": percentile(&times, 0.5), "p99": percentile(&times, 0.99),
                          "max": percentile(&times, 1.0), "mean": mean},
        "daemon_resident_mb": rss,
        "stacks_mb": stack_mb,
        "compression_level": args.compression_level,
        "stacks_packed_mb": packed_mb,
        "codec": codec.iter().map(|&(level, bytes, pack_us, unpack_us)| json!({
            "level": level, "bytes_per_stack": bytes, "ratio": STACK_BYTES as f64 / bytes,
            "pack_us": pack_us, "unpack_us": unpack_us,
        })).collect::<Vec<_>>(),
        "sigterm_to_exit_s": stop,
        "snapshot_mb": snapshot_mb,
        "restart_to_serving_s": restart,
        "during_background_snapshots": {
            "requests": busy.len(), "snapshots": background.len(),
            "p50_ms": percentile(&busy, 0.5), "p99_ms": percentile(&busy, 0.99),
            "max_ms": percentile(&busy, 1.0),
        },
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "zstd on {} goal states of random play (Studio-2N2H), one stack a frame",
        goals.len().min(200)
    );
    println!(
        "{:>5} {:>14} {:>7} {:>12} {:>14}",
        "level", "bytes/stack", "ratio", "pack (µs)", "unpack (µs)"
    );
    for &(level, bytes, pack_us, unpack_us) in &codec {
        println!(
            "{level:>5} {bytes:>14.0} {:>6.1}× {pack_us:>12.1} {unpack_us:>14.1}",
            STACK_BYTES as f64 / bytes
        );
    }
    println!();
    println!(
        "storage-daemon bench: capacity {}, {} requests of {} stacks, level {}, {} distinct \
         goal states",
        args.capacity,
        args.requests,
        args.batch,
        args.compression_level,
        goals.len()
    );
    println!("{:<44} {:>12}", "measure", "value");
    println!(
        "{:<44} {:>12.0}",
        "goal-state ingest (goal states/s)", ingest_per_s
    );
    println!(
        "{:<44} {:>12.0}",
        "goal-state ingest (MB/s)", ingest_mb_per_s
    );
    for (name, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        println!(
            "{:<44} {:>12.3}",
            format!("batch round trip, storage full, {name} (ms)"),
            percentile(&times, p)
        );
    }
    println!("{:<44} {:>12.3}", "batch round trip, mean (ms)", mean);
    println!("{:<44} {:>12.0}", "daemon resident memory (MB)", rss);
    println!("{:<44} {:>12.0}", "stacks, raw (MB)", stack_mb);
    println!("{:<44} {:>12.0}", "stacks, packed (MB)", packed_mb);
    println!(
        "{:<44} {:>12.2}",
        "SIGTERM to exit, final snapshot (s)", stop
    );
    println!("{:<44} {:>12.0}", "snapshot size (MB)", snapshot_mb);
    println!(
        "{:<44} {:>12.2}",
        "restart from the snapshot to serving (s)", restart
    );
    println!(
        "{:<44} {:>12}",
        "requests during background snapshots",
        format!("{} / {} snaps", busy.len(), background.len())
    );
    for (name, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        println!(
            "{:<44} {:>12.3}",
            format!("  round trip meanwhile, {name} (ms)"),
            percentile(&busy, p)
        );
    }
    Ok(())
}

//! The daemon process: the state of [`crate::state`] behind the run's iceoryx2 channels.
//!
//! One thread, one loop: take every waiting request for a SupCon batch first (the learner waits
//! for them), then the goal states and episode results the actors sent (a bounded number per
//! pass, so a burst cannot delay a request by more than a few milliseconds), then, when due,
//! publish the querying distribution (every 20 ms), a report (`storage.csv` and a log line) and
//! a snapshot (by a forked child, see [`SnapshotWriter`]). SIGINT or SIGTERM ends the loop;
//! the final snapshot is written in place before exit. The run's figures are not the daemon's:
//! the supervisor draws them (crate `report`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use iceoryx2::identifiers::UniqueClientId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::querying::QueryingDistribution;
use proto::rollout::Outcome;
use proto::rows::{StorageRow, header, rounded};
use proto::run_files::{CsvFile, DAEMON_JSON, STORAGE_CSV};
use proto::sampling::{MAX_SUPCON_BATCH, SamplingRequest, SamplingResponse};
use proto::usage::Refusals;
use proto::{MAX_TARGETS, PROTOCOL_VERSION, STACK_BYTES, ServiceNames, Versioned, run_config};
use tracing::{info, warn};

use crate::config::DaemonConfig;
use crate::snapshot;
use crate::state::State;
use crate::storage::Entry;

const PUBLISH_EVERY: Duration = Duration::from_millis(20);
const CYCLE: Duration = Duration::from_micros(200);
/// Goal states and results taken per pass before requests are looked at again.
const INGEST_PER_PASS: usize = 64;

/// What makes two sampling requests the same one: the client port, the request's id, the
/// learner's updates and the batch size.
type DrawKey = (UniqueClientId, u64, u64, u32);

/// Where and how the daemon runs.
pub struct Options {
    /// The run directory (created if missing).
    pub run_dir: PathBuf,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The checked configuration.
    pub config: DaemonConfig,
    /// The run's id: messages of another run are refused.
    pub run_id: u64,
}

/// The daemon's iceoryx2 ports, opened together (the node last, so it outlives them).
struct Ports {
    goals: Subscriber<ipc::Service, GoalState, ()>,
    results: Subscriber<ipc::Service, EpisodeResult, ()>,
    querying: Publisher<ipc::Service, QueryingDistribution, ()>,
    server: Server<ipc::Service, SamplingRequest, (), SamplingResponse, ()>,
    node: Node<ipc::Service>,
}

impl Ports {
    /// Creates the run `prefix`'s node and opens every port of the daemon on it.
    fn open(prefix: &str) -> Result<Ports> {
        let names = ServiceNames::new(prefix)?;
        let node = NodeBuilder::new()
            .config(&run_config(prefix)?)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("cannot create the daemon's iceoryx2 node: {e:?}"))?;
        let goals = proto::goal::open_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to goal states: {e:?}"))?;
        let results = proto::episode::open_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to episode results: {e:?}"))?;
        let querying = proto::querying::open_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot publish the querying distribution: {e:?}"))?;
        let server = proto::sampling::open_service(&node, &names)?
            .server_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("cannot serve SupCon batches: {e:?}"))?;
        Ok(Ports {
            goals,
            results,
            querying,
            server,
            node,
        })
    }
}

/// Logs a line when one is due.
fn say(line: Option<String>) {
    if let Some(line) = line {
        warn!("{line}");
    }
}

/// Logs a refusal for content when a line is due.
fn say_content(refusals: &mut Refusals, why: &str) {
    say(refusals.content(why));
}

/// Restores the state from the run directory's snapshot, or starts empty when there is none.
pub fn open_state(run_dir: &Path, config: &DaemonConfig) -> Result<State> {
    if snapshot::exists(run_dir) {
        let started = Instant::now();
        let state = snapshot::read(run_dir, config)?;
        info!(
            "restored {} goal states, {} learner updates from {} in {:.1} s",
            state.storage().len(),
            state.learner_updates(),
            run_dir.join(proto::run_files::SNAPSHOT_FILE).display(),
            started.elapsed().as_secs_f64()
        );
        Ok(state)
    } else {
        Ok(State::new(config.clone()))
    }
}

/// Runs the daemon until SIGINT or SIGTERM.
pub fn run(options: Options) -> Result<()> {
    let Options {
        run_dir,
        prefix,
        config,
        run_id,
    } = options;
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create the run directory {}", run_dir.display()))?;
    let removed = snapshot::remove_stale_temporaries(&run_dir)?;
    if removed > 0 {
        info!("removed {removed} half-written snapshot file(s) of an earlier daemon");
    }
    let mut state = open_state(&run_dir, &config)?;
    let json = serde_json::to_string_pretty(&config)?;
    std::fs::write(run_dir.join(DAEMON_JSON), json + "\n")?;
    let mut csv = open_csv(&run_dir.join(STORAGE_CSV))?;

    // The node is bound first, so it is dropped after the ports made from it.
    let Ports {
        node,
        goals,
        results,
        querying,
        server,
    } = Ports::open(&prefix)?;
    info!(
        "serving run {prefix}: map {}, method {} (sampling {}, querying {}), capacity {}, \
         warm-up {} goal states, {}",
        config.map,
        config.method,
        config.sampling,
        config.querying,
        config.capacity,
        config.warmup,
        run_dir.display()
    );

    let mut refused_goals = Refusals::new("goal state");
    let mut refused_results = Refusals::new("episode result");
    let mut refused_requests = Refusals::new("sampling request");
    let mut revision = 0u64;
    let mut last_publish: Option<Instant> = None;
    let mut last_report = Instant::now();
    let mut last_snapshot = Instant::now();
    let mut changed = false;
    let mut writer = SnapshotWriter::default();
    let mut was_warming = state.warming_up();
    let mut served = 0u64;
    let mut served_since = 0u64;
    // A learner sends a request again when it cannot tell that a daemon holds it (one has
    // just restarted beside the dead one's port), so the same request can arrive twice. The
    // repeat (the same client port, id, updates and size) is answered with the slots drawn the
    // first time, read as the storage holds them then, milliseconds later: each batch the
    // learner trains on is drawn, and counted as sampled, once. (It is still a batch served.)
    // A restarted learner has a new port, so its requests draw anew whatever their ids.
    let mut last_draw: Option<(DrawKey, Vec<u32>)> = None;

    let stop = loop {
        if let Err(signal) = node.wait(CYCLE) {
            break signal;
        }
        // Requests first: the learner is waiting for them.
        while let Some(request) = server
            .receive()
            .map_err(|e| anyhow::anyhow!("cannot receive a sampling request: {e:?}"))?
        {
            let ask = *request.payload();
            if let Err(e) = ask.check(run_id) {
                say(refused_requests.protocol(&e));
                continue;
            }
            if ask.batch_size as usize > MAX_SUPCON_BATCH {
                say_content(
                    &mut refused_requests,
                    &format!(
                        "a batch of {} stacks (at most {MAX_SUPCON_BATCH})",
                        ask.batch_size
                    ),
                );
                continue;
            }
            if let Some(ahead) = state.observe_updates(ask.learner_updates) {
                let behind = ask.learner_updates;
                let path = run_dir.join(STORAGE_CSV);
                let dropped = proto::run_files::drop_rows_after(&path, "learner_updates", behind)?;
                csv = open_csv(&path)?;
                info!(
                    "the learner resumed at {behind} updates, {} before this daemon's snapshot \
                     ({ahead}): counting from the learner's updates, keeping the {} goal states \
                     held; {dropped} storage.csv rows past update {behind} dropped",
                    ahead - behind,
                    state.storage().len()
                );
            }
            let focus = state.focus().map_or(-1, |f| f as i32);
            let key = (
                request.origin(),
                ask.request_id,
                ask.learner_updates,
                ask.batch_size,
            );
            if last_draw
                .as_ref()
                .is_none_or(|(drawn_for, _)| *drawn_for != key)
            {
                last_draw = Some((key, state.draw_batch(ask.batch_size as usize).to_vec()));
            }
            let slots = &last_draw.as_ref().expect("drawn above").1;
            let labels: Vec<u32> = slots
                .iter()
                .map(|&slot| state.storage().entry(slot as usize).label)
                .collect();
            let mut response = request
                .loan_uninit()
                .map_err(|e| anyhow::anyhow!("cannot loan a SupCon response: {e:?}"))?;
            let out = response.payload_mut().as_mut_ptr();
            // SAFETY: `out` points to one `SamplingResponse` of loaned shared memory, which
            // `fill` writes in full, the stacks unpacked straight into it.
            let response = unsafe {
                SamplingResponse::fill(out, (run_id, ask.request_id, focus), &labels, |i, room| {
                    state.storage.unpack(slots[i] as usize, room)
                })
                .map_err(|why| anyhow::anyhow!("cannot serve a SupCon batch: {why}"))?;
                response.assume_init()
            };
            response
                .send()
                .map_err(|e| anyhow::anyhow!("cannot send a SupCon batch: {e:?}"))?;
            served += 1;
            served_since += 1;
            changed = true;
        }

        for _ in 0..INGEST_PER_PASS {
            let Some(sample) = goals
                .receive()
                .map_err(|e| anyhow::anyhow!("cannot receive a goal state: {e:?}"))?
            else {
                break;
            };
            let goal: &GoalState = sample.payload();
            if let Err(e) = goal.check(run_id) {
                say(refused_goals.protocol(&e));
                continue;
            }
            let entry = Entry {
                label: goal.label,
                actor_id: goal.actor_id,
                episode_id: goal.episode_id,
                arrival_update: 0,
            };
            match state.add_goal(entry, &goal.observation) {
                Ok(()) => changed = true,
                Err(why) => say_content(&mut refused_goals, &why),
            }
        }
        for _ in 0..INGEST_PER_PASS {
            let Some(sample) = results
                .receive()
                .map_err(|e| anyhow::anyhow!("cannot receive an episode result: {e:?}"))?
            else {
                break;
            };
            let result = *sample.payload();
            if let Err(e) = result.check(run_id) {
                say(refused_results.protocol(&e));
                continue;
            }
            let success = Outcome::from_code(result.outcome) == Some(Outcome::Success);
            match state.record_episode(result.instruction, success, result.behaviour_version) {
                Ok(()) => changed = true,
                Err(why) => say_content(&mut refused_results, &why),
            }
        }

        if was_warming && !state.warming_up() {
            info!(
                "warm-up done: {} goal states stored, learning can start",
                state.storage().len()
            );
            was_warming = false;
        }
        if last_publish.is_none_or(|t| t.elapsed() >= PUBLISH_EVERY) {
            revision += 1;
            querying
                .send_copy(distribution(&state, revision, run_id))
                .map_err(|e| anyhow::anyhow!("cannot publish the querying distribution: {e:?}"))?;
            last_publish = Some(Instant::now());
        }
        if last_report.elapsed().as_secs_f64() >= config.report_secs {
            let seconds = last_report.elapsed().as_secs_f64();
            report(&state, &mut csv, served_since as f64 / seconds)?;
            served_since = 0;
            last_report = Instant::now();
        }
        writer.poll(&run_dir);
        if changed
            && !writer.busy()
            && last_snapshot.elapsed().as_secs_f64() >= config.snapshot_secs
        {
            writer.start(&state, &run_dir)?;
            changed = false;
            last_snapshot = Instant::now();
        }
    };

    info!("{signal:?}: writing the final snapshot", signal = stop);
    report(&state, &mut csv, 0.0)?;
    writer.abandon(&run_dir);
    write_snapshot(&state, &run_dir, "final snapshot")?;
    info!("stopped after serving {served} SupCon batches");
    Ok(())
}

/// Writes periodic snapshots from a forked child, so the daemon keeps serving while a full
/// storage (0.3 GB packed) goes to disk: the child sees the state as it was at the fork (the
/// kernel copies a page only when the daemon changes it), writes it and exits. Forking is only
/// sound while the process has one thread, which the daemon checks each time; with more it
/// writes in place instead.
#[derive(Default)]
struct SnapshotWriter {
    running: Option<(i32, Instant)>,
}

impl SnapshotWriter {
    fn busy(&self) -> bool {
        self.running.is_some()
    }

    fn start(&mut self, state: &State, run_dir: &Path) -> Result<()> {
        if !single_threaded() {
            return write_snapshot(state, run_dir, "snapshot");
        }
        // SAFETY: the process has one thread (checked above), so the child may run any code;
        // it only writes the snapshot and leaves by `_exit`, running no destructor of the
        // parent's state (iceoryx2 ports, files).
        let pid = unsafe { libc::fork() };
        match pid {
            -1 => {
                warn!(
                    "cannot fork a snapshot writer ({}); writing in place",
                    std::io::Error::last_os_error()
                );
                write_snapshot(state, run_dir, "snapshot")
            }
            0 => {
                // SAFETY: prctl and _exit in the single-threaded child.
                unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
                let code = match write_snapshot(state, run_dir, "background snapshot") {
                    Ok(()) => 0,
                    Err(e) => {
                        eprintln!("storage-daemon: background snapshot failed: {e:#}");
                        1
                    }
                };
                unsafe { libc::_exit(code) }
            }
            child => {
                self.running = Some((child, Instant::now()));
                Ok(())
            }
        }
    }

    /// Reaps a finished writer.
    fn poll(&mut self, run_dir: &Path) {
        let Some((pid, started)) = self.running else {
            return;
        };
        let mut status = 0;
        // SAFETY: waitpid on our own child, without blocking.
        let done = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        if done == 0 {
            return;
        }
        self.running = None;
        if !(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0) {
            warn!(
                "the snapshot writer {pid} failed after {:.1} s (status {status}); the previous \
                 snapshot stays",
                started.elapsed().as_secs_f64()
            );
            let _ = std::fs::remove_file(snapshot::temporary_in(run_dir, pid as u32));
        }
    }

    /// Stops a writer that is still running (at shutdown the daemon writes in place).
    fn abandon(&mut self, run_dir: &Path) {
        if let Some((pid, _)) = self.running.take() {
            // SAFETY: kill and a blocking waitpid on our own unreaped child.
            unsafe {
                libc::kill(pid, libc::SIGKILL);
                libc::waitpid(pid, std::ptr::null_mut(), 0);
            }
            let _ = std::fs::remove_file(snapshot::temporary_in(run_dir, pid as u32));
        }
    }
}

fn single_threaded() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Threads:"))
                .map(|n| n.trim() == "1")
        })
        .unwrap_or(false)
}

/// Writes a snapshot and logs it as the `kind` of snapshot it is.
fn write_snapshot(state: &State, run_dir: &Path, kind: &str) -> Result<()> {
    let started = Instant::now();
    let bytes = snapshot::write(state, run_dir)?;
    info!(
        "{kind}: {} goal states, {:.1} MB in {:.2} s",
        state.storage().len(),
        bytes as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The querying distribution as published.
fn distribution(state: &State, revision: u64, run_id: u64) -> QueryingDistribution {
    let mut probabilities = [0.0; MAX_TARGETS];
    for (p, a) in probabilities.iter_mut().zip(state.querying()) {
        *p = a;
    }
    QueryingDistribution {
        version: PROTOCOL_VERSION,
        n_targets: state.config().targets() as u32,
        run_id,
        goal_states: state.storage().len() as u64,
        warmup_goal_states: state.config().warmup as u64,
        learner_updates: state.learner_updates(),
        revision,
        probabilities,
        warming_up: u8::from(state.warming_up()),
        reserved: [0; 7],
    }
}

fn open_csv(path: &Path) -> Result<CsvFile> {
    let (csv, upgraded) = proto::run_files::continue_csv(path, &header::<StorageRow>())?;
    if upgraded {
        info!("{}: added the columns of this version", path.display());
    }
    Ok(csv)
}

fn report(state: &State, csv: &mut CsvFile, batches_per_second: f64) -> Result<()> {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    let targets = state.config().map.targets();
    let focus = state.focus().map_or("none", |f| targets[f].class.name());
    let rows = state.report();
    // One report's rows go to the file together, or none of them.
    let lines: Vec<StorageRow> = rows
        .iter()
        .map(|row| StorageRow {
            unix_time: rounded(now, 3),
            learner_updates: state.learner_updates(),
            goal_states: state.storage().len() as u64,
            target: row.target,
            name: targets[row.target].class.name().to_string(),
            stored: row.stored,
            storage_share: rounded(row.storage_share, 6),
            sampling_ratio: rounded(row.sampling_ratio, 6),
            querying_ratio: rounded(row.querying_ratio, 6),
            richness: rounded(row.richness, 4),
            success_rate: rounded(row.success_rate, 4),
            focused: focus.to_string(),
            collected: Some(row.collected),
        })
        .collect();
    csv.append_rows(&lines)?;
    let per_target = rows
        .iter()
        .map(|r| {
            format!(
                "{} {:.0}%/{:.0}%",
                targets[r.target].class.name(),
                100.0 * r.storage_share,
                100.0 * r.success_rate
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let storage = state.storage();
    let packed = match storage.packed_bytes() {
        0 => String::new(),
        bytes => format!(
            " ({:.1} MB packed, {:.1}× smaller)",
            bytes as f64 / 1e6,
            (storage.len() * STACK_BYTES) as f64 / bytes as f64
        ),
    };
    info!(
        "{} goal states{packed}{} · updates {} · focus {focus} · {batches_per_second:.1} \
         batches/s · share/success {per_target}",
        storage.len(),
        if state.warming_up() {
            " (warming up)"
        } else {
            ""
        },
        state.learner_updates(),
    );
    Ok(())
}

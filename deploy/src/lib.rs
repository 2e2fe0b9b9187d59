//! The supervisor behind `deploy/run.sh`: one training run from its checked configuration to
//! its figures. It starts the storage daemon, the learner, the actors and the evaluator on a
//! fresh iceoryx2 prefix, restarts a dead actor or daemon (the daemon from its snapshot) and
//! resumes a dead learner from its last checkpoint; at the update budget, the wall clock or
//! SIGINT/SIGTERM it stops them in order, scores the checkpoints not yet evaluated, draws the
//! figures (also every 30 s during the run) and removes the prefix's shared-memory files.
//!
//! A run reached its budget when the learner exited 0; `finished` is written then and only
//! then, so an interrupted run is continued by `--resume` (and by `experiment.sh`).

pub mod bridge;
pub mod bridge_bench;
pub mod children;
pub mod clock;
pub mod config;
pub mod dashboard;
pub mod lock;
pub mod output;
pub mod remote;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use proto::manifest::{FINISHED_FILE, RunManifest, RunPart, this_machine};
use proto::run_files::{EXIT_DISK_FULL, EXIT_INTERRUPTED, list_checkpoints};
use report::tensorboard::EventLog;

use crate::children::{Child, describe};
use crate::clock::utc_now;
use crate::config::RunConfig;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The update budget: `finished` was written.
    Budget,
    /// The wall-clock budget of this part.
    WallClock,
    /// SIGINT or SIGTERM (to the supervisor or to the learner).
    Interrupted,
    /// A process kept dying.
    Failed,
    /// A process could not write a file because the disk is full (not restarted).
    DiskFull,
}

impl Ending {
    /// The supervisor's exit status for it.
    pub fn exit_code(self) -> u8 {
        match self {
            Ending::Budget | Ending::WallClock => 0,
            Ending::Interrupted => EXIT_INTERRUPTED,
            Ending::Failed | Ending::DiskFull => 1,
        }
    }

    /// It in words, for the run log.
    pub fn describe(self) -> &'static str {
        match self {
            Ending::Budget => "the update budget reached",
            Ending::WallClock => "the wall-clock budget reached",
            Ending::Interrupted => "interrupted",
            Ending::Failed => "failed: a process kept dying",
            Ending::DiskFull => "the disk is full",
        }
    }
}

/// How often the figures in `plots/` are redrawn during a run.
const FIGURES_EVERY: Duration = Duration::from_secs(30);
/// How often the TensorBoard event file takes the CSV files' new rows.
const EVENTS_EVERY: Duration = Duration::from_secs(10);

/// Deaths in a row of the learner or the daemon, each soon after its start, after which the
/// run is given up: a crash loop (a bad checkpoint, a full memory), not bad luck.
const MAX_RESTARTS: u32 = 5;
/// A process that lived this long before it died was running well: its count starts again, so
/// a long run survives any number of isolated deaths (the chaos soak kills one every 30 s).
const HEALTHY_AFTER: Duration = Duration::from_secs(60);

/// The deaths in a row of one restarted process.
struct Restarts {
    in_a_row: u32,
    started: Instant,
}

impl Restarts {
    fn new(now: Instant) -> Restarts {
        Restarts {
            in_a_row: 0,
            started: now,
        }
    }

    /// Counts a death at `now` and the restart that follows it; returns the deaths in a row
    /// (1 when the process had lived [`HEALTHY_AFTER`] or more).
    fn died(&mut self, now: Instant) -> u32 {
        if now.duration_since(self.started) >= HEALTHY_AFTER {
            self.in_a_row = 0;
        }
        self.in_a_row += 1;
        self.started = now;
        self.in_a_row
    }
}

pub(crate) fn say(line: &str) {
    output::line(&format!("[run] {line}"));
}

/// The commit of the git tree holding `dir`, and whether its tracked files have changes;
/// `unknown` outside a checkout.
pub fn provenance(dir: &Path) -> (String, bool) {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(commit) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            (commit, dirty)
        }
        None => ("unknown".to_string(), false),
    }
}

/// A fresh run id: 16 hex digits from the time and this process.
pub fn new_run_id() -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos() as u64;
    let mixed = (nanos ^ (u64::from(std::process::id()) << 40)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    format!("{mixed:016x}")
}

/// The manifest of this part of the run: its settings, and the parts before it.
pub fn manifest(config: &RunConfig, before: Option<&RunManifest>, cores: usize) -> RunManifest {
    let machine = this_machine();
    let started = utc_now();
    let (commit, dirty) = provenance(&config.bin_dir);
    let mut parts = before.map(|m| m.parts.clone()).unwrap_or_default();
    parts.push(RunPart {
        started: started.clone(),
        commit,
        dirty,
        machine: machine.clone(),
        actors: config.actors,
        learner_threads: config.learner_threads,
        gradient_workers: Some(config.gradient_workers),
        device: config.device.clone(),
        updates: config.updates,
    });
    RunManifest {
        run_id: Some(config.run_id.clone()),
        map: config.map.as_str().to_string(),
        method: config.method.clone(),
        seed: config.seed,
        actors: config.actors,
        envs_per_actor: config.envs,
        updates: config.updates,
        wall_clock: config
            .wall_clock
            .as_ref()
            .map_or("none".to_string(), |w| w.0.clone()),
        learner_threads: config.learner_threads,
        gradient_workers: Some(config.gradient_workers),
        max_grad_norm: config.max_grad_norm.clone(),
        gradients: config.gradients.to_string(),
        adam_eps: config.adam_eps,
        device: config.device.clone(),
        env: config.env().to_string(),
        checkpoint_every: Some(config.checkpoint_every),
        capacity: Some(config.capacity),
        warmup: Some(config.warmup),
        snapshot_secs: Some(config.snapshot_secs),
        eval_episodes: Some(config.eval_episodes),
        prefix: config.prefix.clone(),
        resumed: config.resume,
        started,
        cores,
        machine,
        parts,
    }
}

/// Runs `program args` to its end and returns its one-line complaint if it failed.
fn check_with(program: &Path, args: &[String]) -> Result<()> {
    let out = std::process::Command::new(program)
        .args(args)
        .arg("--check")
        .output()
        .with_context(|| format!("cannot start {}", program.display()))?;
    if !out.status.success() {
        bail!("{}", String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(())
}

/// Live iceoryx2 nodes under `prefix` (another run's processes, or a test's).
fn live_nodes(prefix: &str) -> Result<usize> {
    use iceoryx2::prelude::*;
    let config = proto::run_config(prefix)?;
    let mut alive = 0;
    Node::<ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("cannot list the iceoryx2 nodes of prefix {prefix}: {e:?}"))?;
    Ok(alive)
}

/// The files of `prefix` in /dev/shm (iceoryx2's shared memory), with their owners' uids.
fn shm_files(prefix: &str) -> Vec<(std::path::PathBuf, u32)> {
    use std::os::unix::fs::MetadataExt;
    let stem = proto::services::file_stem(prefix);
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
                .filter_map(|e| Some((e.path(), e.metadata().ok()?.uid())))
                .collect()
        })
        .unwrap_or_default()
}

/// Makes the prefix's shared memory this user's alone. iceoryx2 0.10 creates its node-counter
/// segment (`…node.<version>.global_mgmt`) with mode 0666 on purpose (global access is
/// hard-coded in `GlobalManagementSegment::open_or_create`, with no setting to turn it off); a
/// local user who writes into it breaks every later start under the prefix. So the supervisor
/// creates that segment itself, through a node it drops at once, and narrows it to 0600
/// before any process of the run opens it. A segment of the prefix that belongs to another
/// user (made in advance to catch the run) is refused.
pub fn claim_shared_memory(prefix: &str) -> Result<()> {
    use iceoryx2::prelude::*;
    use std::os::unix::fs::PermissionsExt;
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if let Some((path, owner)) = shm_files(prefix).into_iter().find(|(_, uid)| *uid != me) {
        bail!(
            "{} belongs to user {owner}, not to this one: another user's file under the prefix \
             {prefix}; choose another --prefix",
            path.display()
        );
    }
    let node = NodeBuilder::new()
        .config(&proto::run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create an iceoryx2 node for {prefix}: {e:?}"))?;
    drop(node);
    for (path, _) in shm_files(prefix) {
        if path.to_string_lossy().ends_with("global_mgmt") {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                .with_context(|| format!("cannot make {} private", path.display()))?;
        }
    }
    Ok(())
}

/// Everything a run needs checked before its first process starts: the binaries, the
/// daemon's and the learner's own checks, the prefix. Returns nothing started.
pub fn preflight(config: &RunConfig) -> Result<()> {
    for b in ["actor", "storage-daemon"] {
        let p = config.bin_dir.join(b);
        if !p.is_file() {
            bail!("no {b} binary in {}", config.bin_dir.display());
        }
    }
    if !config.learner_bin.is_file() {
        if config.device == "cuda" {
            bail!(
                "--device cuda needs the GPU learner at {}: run deploy/cuda.sh build",
                config.learner_bin.display()
            );
        }
        bail!("no learner binary at {}", config.learner_bin.display());
    }
    check_with(
        &config.bin_dir.join("storage-daemon"),
        &config.daemon_args(),
    )?;
    check_with(&config.learner_bin, &config.learner_args(config.resume))?;
    let alive = live_nodes(&config.prefix)?;
    if alive > 0 {
        bail!(
            "the prefix {} is in use by a live run ({alive} process(es)); choose another \
             --prefix",
            config.prefix
        );
    }
    Ok(())
}

/// The run's processes.
struct Run<'a> {
    config: &'a RunConfig,
    daemon: Child,
    learner: Child,
    actors: Vec<Child>,
    evaluator: Child,
    /// With `--listen`: the bridge to actor hosts.
    bridge: Option<Child>,
    /// Each actor's restarts in this part, which number its lives.
    actor_starts: Vec<u64>,
}

impl Run<'_> {
    fn start_daemon(config: &RunConfig) -> Result<Child> {
        Ok(Child::start(
            "daemon",
            &config.bin_dir.join("storage-daemon"),
            &config.daemon_args(),
            &[],
        )?)
    }

    fn start_learner(config: &RunConfig, resume: bool) -> Result<Child> {
        Ok(Child::start(
            "learner",
            &config.learner_bin,
            &config.learner_args(resume),
            &[("RAYON_NUM_THREADS", config.learner_threads.to_string())],
        )?)
    }

    /// Actor `i`'s `start`-th start in this part of the run (0 the first).
    fn start_actor(config: &RunConfig, i: u32, start: u64) -> Result<Child> {
        Ok(Child::start(
            &format!("actor {i}"),
            &config.bin_dir.join("actor"),
            &config.actor_args(i, start),
            &[("RAYON_NUM_THREADS", "1".to_string())],
        )?)
    }

    /// Scores each new checkpoint as it appears (eval.csv, the learning curve); one thread.
    fn start_evaluator(config: &RunConfig) -> Result<Child> {
        Ok(Child::start(
            "eval",
            &config.bin_dir.join("actor"),
            &config.eval_args(true),
            &[("RAYON_NUM_THREADS", "1".to_string())],
        )?)
    }

    /// The bridge to actor hosts, with `--listen`.
    fn start_bridge(config: &RunConfig) -> Result<Option<Child>> {
        let Some(args) = config.bridge_args() else {
            return Ok(None);
        };
        Ok(Some(Child::start(
            "bridge",
            &config.bin_dir.join("bridge"),
            &args,
            &[],
        )?))
    }

    fn start(config: &RunConfig) -> Result<Run<'_>> {
        Ok(Run {
            config,
            bridge: Run::start_bridge(config)?,
            daemon: Run::start_daemon(config)?,
            learner: Run::start_learner(config, config.resume)?,
            actors: (0..config.actors)
                .map(|i| Run::start_actor(config, i, 0))
                .collect::<Result<_>>()?,
            actor_starts: vec![0; config.actors as usize],
            evaluator: Run::start_evaluator(config)?,
        })
    }

    /// Watches the processes until the run ends; restarts what died.
    fn supervise(&mut self, stop: &AtomicBool, events: &mut Option<EventLog>) -> Result<Ending> {
        let started = Instant::now();
        let mut learner_deaths = Restarts::new(started);
        let mut daemon_deaths = Restarts::new(started);
        let config = self.config;
        let mut figures_drawn = Instant::now();
        let mut events_synced = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(200));
            if events_synced.elapsed() >= EVENTS_EVERY {
                sync_events(events);
                events_synced = Instant::now();
            }
            if figures_drawn.elapsed() >= FIGURES_EVERY {
                // The CSV files may be mid-row: a failure here is said and retried next time.
                if let Err(e) = report::figures::draw_all(&config.run_dir) {
                    say(&format!("cannot draw the figures yet: {e:#}"));
                }
                figures_drawn = Instant::now();
            }
            if stop.load(Ordering::Relaxed) {
                say("stopping: interrupted");
                return Ok(Ending::Interrupted);
            }
            if let Some((text, limit)) = &config.wall_clock
                && started.elapsed() >= *limit
            {
                say(&format!("stopping: wall-clock budget of {text} reached"));
                return Ok(Ending::WallClock);
            }
            for child in self.children() {
                if let Some(status) = child.exited()
                    && status.code() == Some(i32::from(EXIT_DISK_FULL))
                {
                    say(&format!(
                        "stopping: the {} found the disk full (its last line names the file); \
                         a full disk is not restarted: free space, then --resume",
                        child.tag()
                    ));
                    return Ok(Ending::DiskFull);
                }
            }
            if let Some(status) = self.learner.exited() {
                match status.code() {
                    Some(0) => {
                        say("stopping: update budget reached");
                        return Ok(Ending::Budget);
                    }
                    Some(c) if c == i32::from(EXIT_INTERRUPTED) => {
                        say("stopping: the learner was stopped by a signal (interrupted)");
                        return Ok(Ending::Interrupted);
                    }
                    _ => {}
                }
                let in_a_row = learner_deaths.died(Instant::now());
                if in_a_row > MAX_RESTARTS {
                    say(&format!(
                        "stopping: the learner died {in_a_row} times in a row, each within {} s \
                         of its start (last exit {})",
                        HEALTHY_AFTER.as_secs(),
                        describe(status)
                    ));
                    return Ok(Ending::Failed);
                }
                let resume = !list_checkpoints(&config.run_dir)?.is_empty();
                say(&if resume {
                    format!(
                        "the learner exited with {}; resuming it from its last checkpoint",
                        describe(status)
                    )
                } else {
                    format!(
                        "the learner exited with {} before its first checkpoint; restarting it",
                        describe(status)
                    )
                });
                self.learner = Run::start_learner(config, resume)?;
            }
            if let Some(status) = self.daemon.exited() {
                let in_a_row = daemon_deaths.died(Instant::now());
                if in_a_row > MAX_RESTARTS {
                    say(&format!(
                        "stopping: the storage daemon died {in_a_row} times in a row, each \
                         within {} s of its start (last exit {})",
                        HEALTHY_AFTER.as_secs(),
                        describe(status)
                    ));
                    return Ok(Ending::Failed);
                }
                say(&format!(
                    "the storage daemon exited with {}; restarting it from its snapshot",
                    describe(status)
                ));
                self.daemon = Run::start_daemon(config)?;
            }
            if let Some(status) = self.evaluator.exited() {
                say(&format!(
                    "the evaluator exited with {}; restarting it",
                    describe(status)
                ));
                self.evaluator = Run::start_evaluator(config)?;
            }
            if let Some(status) = self.bridge.as_mut().and_then(Child::exited) {
                say(&format!(
                    "the bridge to actor hosts exited with {}; restarting it",
                    describe(status)
                ));
                self.bridge = Run::start_bridge(config)?;
            }
            for (i, actor) in self.actors.iter_mut().enumerate() {
                if let Some(status) = actor.exited() {
                    say(&format!(
                        "{} exited with {}; restarting it",
                        actor.tag(),
                        describe(status)
                    ));
                    self.actor_starts[i] += 1;
                    *actor = Run::start_actor(config, i as u32, self.actor_starts[i])?;
                }
            }
        }
    }

    /// The processes that write the run's files.
    fn children(&mut self) -> [&mut Child; 3] {
        [&mut self.learner, &mut self.daemon, &mut self.evaluator]
    }

    /// Stops every process, actors first (no more rollouts), then the learner (its last
    /// checkpoint), the daemon (its last snapshot) and the evaluator.
    fn stop(mut self) {
        for actor in &mut self.actors {
            actor.signal(libc::SIGTERM);
        }
        for actor in &mut self.actors {
            actor.stop(Duration::from_secs(20));
        }
        if let Some(bridge) = &mut self.bridge {
            bridge.stop(Duration::from_secs(20));
        }
        self.learner.stop(Duration::from_secs(120));
        self.daemon.stop(Duration::from_secs(120));
        self.evaluator.stop(Duration::from_secs(20));
    }
}

/// SIGINT and SIGTERM as a flag.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))
            .context("cannot install the signal handlers")?;
    }
    Ok(flag)
}

/// Runs `config` (already checked by [`preflight`], its directory locked) to its end.
pub fn run(config: &RunConfig, stop: &AtomicBool, cores: usize) -> Result<Ending> {
    let finished = config.run_dir.join(FINISHED_FILE);
    // Written again when this run reaches its budget.
    match std::fs::remove_file(&finished) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(e).with_context(|| format!("cannot remove {}", finished.display()));
        }
        _ => {}
    }
    say(&format!(
        "{} on {}: {} actor(s) × {} env(s){} on {cores} cores, budget {} updates{}; prefix {}; {}",
        config.method,
        config.map.as_str(),
        config.actors,
        config.envs,
        if config.vizdoom_venv.is_some() {
            " in ViZDoom"
        } else {
            ""
        },
        config.updates,
        config
            .wall_clock
            .as_ref()
            .map_or(String::new(), |w| format!(", wall clock {}", w.0)),
        config.prefix,
        config.run_dir.display()
    ));
    for change in &config.changes {
        say(&format!("resumed with a change: {change}"));
    }
    let mut dashboard = config
        .dashboard
        .and_then(|port| start_dashboard(config, port));
    let mut events = match EventLog::open(&config.run_dir) {
        Ok(log) => Some(log),
        Err(e) => {
            say(&format!("no TensorBoard events this run: {e}"));
            None
        }
    };
    let mut run = Run::start(config)?;
    let ending = run.supervise(stop, &mut events);
    run.stop();
    let ending = ending?;
    if ending == Ending::Budget {
        std::fs::write(&finished, "update budget reached\n")
            .with_context(|| format!("cannot write {}", finished.display()))?;
    }
    // A second Ctrl-C from here on skips the evaluation still to do.
    stop.store(false, Ordering::Relaxed);
    if ending == Ending::DiskFull {
        say("no evaluation and no figures: the disk is full");
    } else if !list_checkpoints(&config.run_dir)?.is_empty() {
        say("evaluating the checkpoints not yet in eval.csv, the last one included");
        let mut eval = Child::start(
            "eval",
            &config.bin_dir.join("actor"),
            &config.eval_args(false),
            &[],
        )?;
        match eval.wait_unless(|| stop.load(Ordering::Relaxed)) {
            Some(s) if s.success() => {}
            _ if stop.load(Ordering::Relaxed) => say("the evaluation was skipped (interrupted)"),
            _ => say("the evaluation failed"),
        }
    }
    if ending != Ending::DiskFull {
        if let Err(e) = report::figures::draw_all(&config.run_dir) {
            say(&format!("drawing the figures failed: {e:#}"));
        }
        sync_events(&mut events);
    }
    if let Some(page) = dashboard.as_mut() {
        page.stop(Duration::from_secs(2));
    }
    if let Err(e) = proto::services::remove_stale_files(&config.prefix) {
        say(&format!(
            "cannot remove the prefix's shared-memory files: {e}"
        ));
    }
    say(&format!(
        "done: {} (figures in {}/plots, TensorBoard events in {}/tb)",
        config.run_dir.display(),
        config.run_dir.display(),
        config.run_dir.display()
    ));
    Ok(ending)
}

/// Starts the live page of the run on the first free port from `port`; it prints its URL
/// (`[dashboard] dashboard: http://127.0.0.1:P/`). A page that cannot start is said and the
/// run goes on without it.
fn start_dashboard(config: &RunConfig, port: u16) -> Option<Child> {
    let program = config.bin_dir.join("dashboard");
    let args = [
        config.run_dir.display().to_string(),
        "--port".to_string(),
        port.to_string(),
        "--next-free".to_string(),
    ];
    Child::start("dashboard", &program, &args, &[])
        .map_err(|e| say(&format!("no live page this run: {e}")))
        .ok()
}

/// The CSV files' new rows into the event file; a failure (a file mid-row) is said, the log
/// kept, and the rows taken next time.
fn sync_events(events: &mut Option<EventLog>) {
    if let Some(log) = events
        && let Err(e) = log.sync()
    {
        say(&format!("cannot write the TensorBoard events yet: {e}"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deaths 61 s apart (a process that ran well each time) never add up, however many; six
    /// deaths 5 s apart are a crash loop, given up at the sixth, the first beyond the limit.
    #[test]
    fn only_deaths_in_a_row_soon_after_the_start_give_a_run_up() {
        let t0 = Instant::now();
        let mut isolated = Restarts::new(t0);
        for i in 1..=20u64 {
            assert_eq!(isolated.died(t0 + Duration::from_secs(61 * i)), 1);
        }
        let mut looping = Restarts::new(t0);
        let counts: Vec<u32> = (1..=6u64)
            .map(|i| looping.died(t0 + Duration::from_secs(5 * i)))
            .collect();
        assert_eq!(counts, [1, 2, 3, 4, 5, 6]);
        assert!(counts[5] > MAX_RESTARTS && counts[4] <= MAX_RESTARTS);
        // A run of quick deaths that ends in a healthy stretch starts again from one.
        assert_eq!(looping.died(t0 + Duration::from_secs(30 + 61)), 1);
    }
}

//! `deploy/run.sh` end to end: the real daemon, learner, actors and evaluator on a fresh prefix.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use proto::rows::LearnerRow;
use tests::{
    Process, Scratch, assert_one_line_error, bin_dir, binary, csv_rows, run_script,
    run_script_path, unique_prefix, wait_for,
};

const LONG: Duration = Duration::from_secs(300);

/// A small run: 3 actors, a storage of 2,000 with a warm-up of 100, checkpoints every 50
/// updates, 20 evaluation episodes each, a snapshot every 2 s.
fn small_run<'a>(bin: &'a str, dir: &'a str, prefix: &'a str, updates: &'a str) -> Vec<&'a str> {
    vec![
        "--bin-dir",
        bin,
        "--run-dir",
        dir,
        "--prefix",
        prefix,
        "--updates",
        updates,
        "--actors",
        "3",
        "--warmup",
        "100",
        "--capacity",
        "2000",
        "--checkpoint-every",
        "50",
        "--eval-episodes",
        "20",
        "--snapshot-secs",
        "2",
    ]
}

fn shm_files(prefix: &str) -> usize {
    let stem = format!("lsa_{prefix}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
                .count()
        })
        .unwrap_or(0)
}

#[test]
fn a_short_run_learns_fills_the_storage_evaluates_and_stops_at_its_budget() {
    let scratch = Scratch::new("run-short");
    let prefix = unique_prefix("run-short");
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let out = run_script(&small_run(&bin, dir.to_str().unwrap(), &prefix, "150"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for tag in [
        "[daemon]",
        "[learner]",
        "[actor 0]",
        "[actor 2]",
        "[eval]",
        "[run]",
    ] {
        assert!(stdout.contains(tag), "no {tag} lines");
    }
    // The live page's address is among the first lines; the TensorBoard events were written.
    let early: Vec<&str> = stdout.lines().take(40).collect();
    assert!(
        early
            .iter()
            .any(|l| l.starts_with("[dashboard] dashboard: http://127.0.0.1:")),
        "{early:#?}"
    );
    let events: Vec<_> = std::fs::read_dir(dir.join("tb"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(events.len(), 1, "one event file");
    assert!(
        events[0].metadata().unwrap().len() > 1000,
        "with the run's rows"
    );
    assert!(stdout.contains("update budget reached"), "{stdout}");

    // The learner reached its budget, the actors acted with ever newer weights (the lag stays
    // far below the version), the storage passed its warm-up.
    let learner: Vec<LearnerRow> = proto::rows::read(&dir.join("learner.csv")).unwrap();
    let last = learner.last().expect("learner.csv rows");
    let (updates, version, lag_max) = (last.updates, last.weights_version, last.policy_lag_max);
    assert!(updates >= 150, "{last:?}");
    assert!(lag_max < version / 2, "lag {lag_max} at version {version}");
    // Per step, the entropy of a policy over 3 actions is at most ln 3 (a young policy is
    // near it).
    let entropy = last.entropy_per_step.expect("entropy per step");
    assert!(
        entropy > 0.5 && entropy <= 3f64.ln() + 1e-6,
        "entropy {entropy}"
    );
    let inspect = Command::new(binary("storage-daemon"))
        .args(["inspect", dir.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let j: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    assert!(j["goal_states"].as_u64().unwrap() >= 100, "{j}");
    assert_eq!(j["warming_up"], false);
    assert!(j["learner_updates"].as_u64().unwrap() >= 100, "{j}");

    // Every checkpoint was evaluated once, the last one included.
    let evaluated: Vec<u64> = csv_rows(&dir.join("eval.csv"))
        .iter()
        .map(|r| r[0].parse().unwrap())
        .collect();
    assert_eq!(evaluated, [50, 100, 150], "{evaluated:?}");
    // Each evaluation also values the newest goal states of the targets the storage holds (a
    // snapshot is written every 2 s, so the last one has some): 5 columns, 4 rates, 4 values.
    let rows = csv_rows(&dir.join("eval.csv"));
    assert!(rows.iter().all(|r| r.len() == 13), "{rows:?}");
    let valued = rows[2][9..]
        .iter()
        .filter(|v| v.parse::<f64>().is_ok())
        .count();
    assert!(valued >= 1, "no goal-state value in {:?}", rows[2]);
    for f in [
        "run.json",
        "storage-daemon.json",
        "learner.json",
        "storage.snapshot",
        "plots/success_rate.png",
        "plots/eval_success.png",
        "plots/goal_state_values.png",
        "plots/learner_losses.png",
        "plots/policy_entropy.png",
    ] {
        assert!(dir.join(f).exists(), "no {f}");
    }
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    assert_eq!(
        (run_json["actors"].as_u64(), run_json["method"].as_str()),
        (Some(3), Some("lsa"))
    );
    assert!(
        run_json["machine"]
            .as_str()
            .is_some_and(|m| m.contains(" cores")),
        "{run_json}"
    );
    assert_eq!(shm_files(&prefix), 0, "shared memory left behind");
}

/// `--method ngu` end to end: the actors compute the bonus (their progress lines give its
/// cost), the learner trains on it without SupCon and logs the intrinsic reward and NGU's two
/// losses, and the evaluator scores every checkpoint greedily on the policy alone.
#[test]
fn an_ngu_run_trains_on_the_intrinsic_reward_and_logs_it() {
    let scratch = Scratch::new("run-ngu");
    let prefix = unique_prefix("run-ngu");
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let mut args = small_run(&bin, dir.to_str().unwrap(), &prefix, "100");
    args.extend(["--map", "tiny-2n", "--method", "ngu", "--no-dashboard"]);
    let out = run_script(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("SupCon off, NGU on"), "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("[actor 0]") && l.contains("NGU bonus")),
        "no bonus cost in the actors' progress lines: {stdout}"
    );
    let learner: Vec<LearnerRow> = proto::rows::read(&dir.join("learner.csv")).unwrap();
    assert!(learner.last().unwrap().updates >= 100);
    for row in &learner {
        assert!(row.loss_supcon.is_none(), "{row:?}");
        let intrinsic = row.intrinsic_reward.expect("an intrinsic_reward column");
        // Every step of a policy episode but a revisit of the same state earns a bonus.
        assert!(intrinsic > 0.0 && intrinsic.is_finite(), "{row:?}");
        let inverse = row.loss_inverse.expect("an inverse-dynamics loss");
        assert!(inverse > 0.0 && inverse < 3.0, "{row:?}");
        assert!(row.loss_rnd.is_some_and(|l| l > 0.0), "{row:?}");
    }
    let evaluated: Vec<u64> = csv_rows(&dir.join("eval.csv"))
        .iter()
        .map(|r| r[0].parse().unwrap())
        .collect();
    assert_eq!(evaluated, [50, 100], "{evaluated:?}");
    for f in ["plots/ngu_intrinsic_reward.png", "plots/ngu_losses.png"] {
        assert!(dir.join(f).exists(), "no {f}");
    }
    assert_eq!(shm_files(&prefix), 0, "shared memory left behind");
}

#[test]
fn a_bad_flag_is_one_line_and_starts_nothing() {
    let scratch = Scratch::new("run-bad");
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let base = [
        "--bin-dir",
        bin.as_str(),
        "--run-dir",
        dir.to_str().unwrap(),
    ];
    for (extra, expect) in [
        (&["--map", "nowhere"][..], "unknown map `nowhere`"),
        (&["--method", "best"][..], "unknown method `best`"),
        (&["--actors", "0"][..], "--actors must be between 1 and 64"),
        (
            &["--updates", "ten"][..],
            "invalid value 'ten' for '--updates",
        ),
        (&["--wall-clock", "2d"][..], "--wall-clock takes a time"),
        (&["--bogus"][..], "unexpected argument '--bogus'"),
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        assert_one_line_error(&run_script(&args), 2, expect, &format!("{extra:?}"));
        assert!(!dir.exists(), "{extra:?} created the run directory");
    }
}

/// A process's command line, word by word.
fn cmdline(pid: i32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .unwrap_or_default()
        .split(|&b| b == 0)
        .map(|w| String::from_utf8_lossy(w).into_owned())
        .collect()
}

/// Its parent's process id.
fn parent_of(pid: i32) -> Option<i32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) state ppid …: the name may hold spaces, so split after its closing paren.
    stat.rsplit_once(')')?
        .1
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// The ids of the processes alive now.
fn all_pids() -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| entry.file_name().to_string_lossy().parse::<i32>().ok())
        .collect()
}

/// The processes whose parent is `pid`.
fn children_of(pid: i32) -> Vec<i32> {
    all_pids()
        .into_iter()
        .filter(|&p| parent_of(p) == Some(pid))
        .collect()
}

/// The processes of the run `prefix` whose binary is `name` (found by `--prefix P` on their
/// command lines), leaving out children of a process of the same binary: the daemon's forked
/// snapshot writer has the daemon's command line.
fn pids_of(name: &str, prefix: &str) -> Vec<i32> {
    let is = |words: &[String]| {
        words
            .first()
            .is_some_and(|w| w.ends_with(&format!("/{name}")))
            && words.iter().any(|w| w == prefix)
    };
    all_pids()
        .into_iter()
        .filter(|&pid| is(&cmdline(pid)) && !parent_of(pid).is_some_and(|p| is(&cmdline(p))))
        .collect()
}

/// The newest of [`pids_of`].
fn pid_of(name: &str, prefix: &str) -> Option<i32> {
    pids_of(name, prefix).into_iter().max()
}

/// The word after `flag` on `pid`'s command line.
fn flag_of(pid: i32, flag: &str) -> Option<String> {
    let words = cmdline(pid);
    words
        .windows(2)
        .find(|w| w[0] == flag)
        .map(|w| w[1].clone())
}

fn kill_9(pid: i32) {
    // SAFETY: kill(2) on a process of this test's own run, found by its unique prefix.
    unsafe { libc::kill(pid, libc::SIGKILL) };
}

/// A run of `updates` started through run.sh in the background, with what the tests look at.
struct Background {
    process: Process,
    dir: PathBuf,
    prefix: String,
    _scratch: Scratch,
}

impl Background {
    fn start(tag: &str, updates: &str, extra: &[&str]) -> Background {
        Background::start_with(tag, updates, extra, Process::start_program)
    }

    /// As a shell starts it: the leader of its own process group.
    fn start_as_group(tag: &str, updates: &str, extra: &[&str]) -> Background {
        Background::start_with(tag, updates, extra, Process::start_group_leader)
    }

    fn start_with(
        tag: &str,
        updates: &str,
        extra: &[&str],
        start: fn(&Path, &[&str], &Path) -> Process,
    ) -> Background {
        let scratch = Scratch::new(tag);
        let prefix = unique_prefix(tag);
        let dir = scratch.path().join("run");
        let bin = bin_dir();
        let script_path = run_script_path();
        let mut all = vec![script_path.to_str().unwrap()];
        all.extend(small_run(&bin, dir.to_str().unwrap(), &prefix, updates));
        all.extend(extra);
        let process = start(Path::new("bash"), &all, &scratch.path().join("log"));
        Background {
            process,
            dir,
            prefix,
            _scratch: scratch,
        }
    }

    fn log(&self) -> String {
        self.process.log()
    }

    fn updates(&self) -> u64 {
        proto::rows::read::<LearnerRow>(&self.dir.join("learner.csv"))
            .ok()
            .and_then(|rows| rows.last().map(|r| r.updates))
            .unwrap_or(0)
    }

    fn wait_for_log(&self, what: &str) {
        wait_for(what, LONG, || self.log().contains(what).then_some(()));
    }

    /// Waits for the run to end at its budget and checks it left nothing behind.
    fn finishes(&mut self, updates: u64) -> String {
        let status = self
            .process
            .wait_timeout(LONG)
            .expect("the run ends at its budget");
        let text = self.log();
        assert!(status.success(), "{text}");
        assert!(text.contains("update budget reached"), "{text}");
        assert!(self.updates() >= updates);
        assert_eq!(shm_files(&self.prefix), 0, "shared memory left behind");
        text
    }

    fn inspect(&self) -> serde_json::Value {
        let out = Command::new(binary("storage-daemon"))
            .args(["inspect", self.dir.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
    }
}

fn total_collected(j: &serde_json::Value) -> u64 {
    j["targets"]
        .as_array()
        .map(|t| t.iter().map(|t| t["collected"].as_u64().unwrap_or(0)).sum())
        .unwrap_or(0)
}

/// kill -9 of an actor: run.sh restarts it (and says so) as its next life, and the run ends at
/// its budget. The restarted actor plays new episodes: before lives, it replayed its first
/// life's (the same layouts, draws and episode ids), and the storage held those goal states
/// twice.
#[test]
fn a_killed_actor_is_restarted_and_the_run_goes_on() {
    let mut run = Background::start("kill-actor", "250", &[]);
    wait_for("training to start", LONG, || {
        (run.updates() > 0).then_some(())
    });
    let actor = wait_for("an actor", LONG, || pid_of("actor", &run.prefix));
    let id = flag_of(actor, "--actor-id");
    kill_9(actor);
    run.wait_for_log("exited with signal 9; restarting it");
    // The same actor id in a new process: with two actors, the other one is no restart.
    let restarted = wait_for("the restarted actor", LONG, || {
        pids_of("actor", &run.prefix)
            .into_iter()
            .find(|&p| p != actor && flag_of(p, "--actor-id") == id)
    });
    let words = cmdline(restarted);
    assert!(words.windows(2).any(|w| w == ["--life", "1"]), "{words:?}");
    // What the daemon had counted after the kill is still counted at the end.
    let before = total_collected(&run.inspect());
    run.finishes(250);
    let after = run.inspect();
    assert!(total_collected(&after) >= before);
    assert_eq!(after["duplicates"], 0, "{after}");
}

/// `--env vizdoom`, where the venv exists (`deploy/vizdoom.sh setup`): the actors play in
/// ViZDoom and the evaluator scores there. kill -9 of an actor's env process ends that actor
/// with the env process's error (not a wait on the pipe the engine could hold), takes the
/// orphaned engine with it, and the supervisor restarts the actor; the run reaches its budget.
#[test]
fn a_run_in_vizdoom_restarts_an_actor_whose_env_process_died() {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.vizdoom/venv");
    if !venv.join("bin/python").is_file() {
        eprintln!(
            "skipped: no ViZDoom venv at {} (deploy/vizdoom.sh setup)",
            venv.display()
        );
        return;
    }
    let v = venv.to_str().unwrap();
    let vizdoom = ["--env", "vizdoom", "--vizdoom-venv", v];
    let mut args = vec!["--map", "tiny-2n", "--method", "a3c"];
    args.extend(vizdoom);
    // 400 updates: time enough for the restart to come before the budget does.
    let mut run = Background::start("vizdoom-run", "400", &args);
    wait_for("training to start", LONG, || {
        (run.updates() > 0).then_some(())
    });
    assert!(run.log().contains("3 actor(s) × 1 env(s) in ViZDoom"));
    let actor = wait_for("an actor", LONG, || pid_of("actor", &run.prefix));
    let id = flag_of(actor, "--actor-id").unwrap();
    let script = run.dir.join(format!("vizdoom/actor-{id}/lsa_env.py"));
    let script = script.to_str().unwrap();
    let env = wait_for("its env process", LONG, || {
        children_of(actor)
            .into_iter()
            .find(|&p| cmdline(p).iter().any(|w| w == script))
    });
    let engine = wait_for("its engine", LONG, || children_of(env).into_iter().next());
    kill_9(env);
    run.wait_for_log("the ViZDoom env process");
    let restarted = wait_for("the restarted actor", LONG, || {
        pids_of("actor", &run.prefix)
            .into_iter()
            .find(|&p| p != actor && flag_of(p, "--actor-id").as_ref() == Some(&id))
    });
    assert!(cmdline(restarted).windows(2).any(|w| w == ["--life", "1"]));
    wait_for("the orphaned engine to end", LONG, || {
        (!Path::new(&format!("/proc/{engine}")).exists()).then_some(())
    });
    run.finishes(400);
    // Its checkpoints were scored in ViZDoom: the evaluator's games ran in the run's folder.
    let evaluated: Vec<String> = csv_rows(&run.dir.join("eval.csv"))
        .into_iter()
        .map(|row| row[0].clone())
        .collect();
    let every_50: Vec<String> = (1..=8).map(|k| (50 * k).to_string()).collect();
    assert_eq!(evaluated, every_50);
    assert!(run.dir.join("vizdoom/eval/eval-0.stderr").is_file());
}

/// kill -9 of the daemon: restarted from its snapshot, with at least the snapshot's counts.
#[test]
fn a_killed_daemon_comes_back_from_its_snapshot() {
    let mut run = Background::start("kill-daemon", "500", &[]);
    let snapshot = wait_for("a snapshot past warm-up", LONG, || {
        let j = run.inspect();
        (j["warming_up"] == false).then_some(j)
    });
    let daemon = wait_for("the daemon", LONG, || pid_of("storage-daemon", &run.prefix));
    kill_9(daemon);
    run.wait_for_log("restarting it from its snapshot");
    run.wait_for_log("restored");
    run.finishes(500);
    let (end, start) = (total_collected(&run.inspect()), total_collected(&snapshot));
    assert!(end >= start, "counts went back: {end} < {start}");
}

/// kill -9 of the learner: resumed from its last checkpoint; the update count continues from it.
#[test]
fn a_killed_learner_resumes_from_its_checkpoint() {
    let mut run = Background::start("kill-learner", "300", &[]);
    wait_for("a checkpoint", LONG, || {
        (proto::run_files::list_checkpoints(&run.dir).ok()?.len() >= 2).then_some(())
    });
    let learner = wait_for("the learner", LONG, || pid_of("learner", &run.prefix));
    kill_9(learner);
    run.wait_for_log("resuming it from its last checkpoint");
    run.wait_for_log("resumed from");
    let text = run.finishes(300);
    assert!(text.contains("resumed from"), "{text}");
}

/// Two runs on different maps and prefixes at once: both finish, and neither refuses a message
/// of the other (a crossed channel would show as refused rollouts or labels).
#[test]
fn two_runs_side_by_side_do_not_see_each_other() {
    let mut a = Background::start("side-a", "100", &["--map", "studio"]);
    let mut b = Background::start("side-b", "100", &["--map", "studio-8n", "--method", "gdan"]);
    let (ta, tb) = (a.finishes(100), b.finishes(100));
    for text in [ta, tb] {
        assert!(!text.contains("refused"), "{text}");
    }
}

/// The processes whose command line names `word` (a run's prefix or its directory).
fn processes_naming(word: &str) -> Vec<i32> {
    all_pids()
        .into_iter()
        .filter(|&pid| cmdline(pid).iter().any(|w| w == word))
        .collect()
}

/// Ctrl-C in the terminal (SIGINT to run.sh's whole process group) stops the run as
/// interrupted: exit status 130, no `finished`; meanwhile a second launcher on the directory,
/// or another run on the same prefix, is refused; `--resume` continues past the last checkpoint.
#[test]
fn ctrl_c_leaves_the_run_unfinished_and_resume_continues_it() {
    let mut run = Background::start_as_group("ctrl-c", "100000", &[]);
    wait_for("two checkpoints", LONG, || {
        (proto::run_files::list_checkpoints(&run.dir).ok()?.len() >= 2).then_some(())
    });
    let bin = bin_dir();
    let dir = run.dir.to_str().unwrap().to_string();
    let second = run_script(&["--bin-dir", &bin, "--run-dir", &dir, "--resume"]);
    assert_one_line_error(
        &second,
        2,
        "is in use by another launcher",
        "a second launcher",
    );
    let other = run._scratch.path().join("other");
    let same_prefix = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        other.to_str().unwrap(),
        "--prefix",
        &run.prefix,
    ]);
    assert_one_line_error(
        &same_prefix,
        2,
        "is in use by a live run",
        "a prefix in use",
    );

    private_to_this_user(&run.prefix, &run.dir);

    // SAFETY: kill(2) on the process group this test started.
    unsafe { libc::kill(-(run.process.pid() as i32), libc::SIGINT) };
    let status = run.process.wait_timeout(LONG).expect("the run stops");
    let text = run.log();
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(text.contains("stopping: interrupted"), "{text}");
    assert!(!text.contains("budget reached"), "{text}");
    assert!(
        !run.dir.join("finished").exists(),
        "an interrupted run is not finished"
    );
    assert_eq!(shm_files(&run.prefix), 0, "shared memory left behind");

    let (last, _) = proto::run_files::latest_checkpoint(&run.dir)
        .unwrap()
        .unwrap();
    let budget = (last + 60).to_string();
    let resumed = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        &dir,
        "--resume",
        "--updates",
        &budget,
        "--prefix",
        &unique_prefix("ctrl-c-2"),
        "--no-dashboard",
    ]);
    let text = String::from_utf8_lossy(&resumed.stdout);
    assert!(resumed.status.success(), "{text}");
    assert!(
        !text.contains("[dashboard]"),
        "--no-dashboard starts no page: {text}"
    );
    assert!(text.contains(&format!("({last} updates")), "{text}");
    assert!(run.updates() >= last + 60);
    assert!(run.dir.join("finished").exists());
    // run.log holds both parts, each between its start and stop lines.
    let log = std::fs::read_to_string(run.dir.join("run.log")).unwrap();
    let marks: Vec<&str> = log
        .lines()
        .filter_map(|l| l.strip_prefix("[run] ==== "))
        .map(|l| l.split(' ').next().unwrap())
        .collect();
    assert_eq!(marks, ["started", "stopped", "started", "stopped"], "{log}");
    assert!(
        log.contains("a fresh run") && log.contains("resumed"),
        "{log}"
    );
    assert!(
        log.contains("· interrupted") && log.ends_with("the update budget reached\n"),
        "{log}"
    );
}

/// `deploy/run.sh | head -n 5` (a log reader that goes away, as `tee` does at a Ctrl-C), then
/// SIGINT to the whole process group, as the terminal sends it: the supervisor writes on into
/// the closed pipe and still stops cleanly, with the learner's stop checkpoint, the daemon's
/// snapshot, the evaluation of the last checkpoint and the figures, and every line (those after
/// the pipe closed too) in `run.log`.
#[test]
fn ctrl_c_through_a_pipe_that_closed_still_stops_cleanly() {
    let scratch = Scratch::new("pipe");
    let prefix = unique_prefix("pipe");
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let script = run_script_path();
    let mut words = vec!["bash", script.to_str().unwrap()];
    words.extend(small_run(&bin, dir.to_str().unwrap(), &prefix, "100000"));
    let pipeline = format!("{} | head -n 5", words.join(" "));
    let mut run = Process::start_group_leader(
        Path::new("bash"),
        &["-c", &pipeline],
        &scratch.path().join("log"),
    );
    let run_log = || std::fs::read_to_string(dir.join("run.log")).unwrap_or_default();
    wait_for("two checkpoints after the reader left", LONG, || {
        let lines = run.log().lines().count();
        let checkpoints = proto::run_files::list_checkpoints(&dir).ok()?.len();
        (lines == 5 && checkpoints >= 2).then_some(())
    });
    // SAFETY: kill(2) on the process group this test started.
    unsafe { libc::kill(-(run.pid() as i32), libc::SIGINT) };
    run.wait_timeout(LONG).expect("the run stops");
    wait_for("the run's processes to end", LONG, || {
        processes_naming(&prefix).is_empty().then_some(())
    });
    let text = run_log();
    for said in [
        "==== started",
        "stopping: interrupted",
        "stopped by a signal",
        "writing the final snapshot",
        "evaluating the checkpoints not yet in eval.csv",
        "[run] done:",
        "==== stopped",
    ] {
        assert!(text.contains(said), "run.log lacks `{said}`:\n{text}");
    }
    assert!(text.trim_end().ends_with("interrupted"), "{text}");
    let (last, _) = proto::run_files::latest_checkpoint(&dir).unwrap().unwrap();
    let rows: Vec<LearnerRow> = proto::rows::read(&dir.join("learner.csv")).unwrap();
    let trained = rows.last().unwrap().updates;
    assert!(
        last >= trained,
        "the stop checkpoint ({last}) is behind the learner ({trained})"
    );
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    assert!(
        eval.lines().any(|l| l.starts_with(&format!("{last},"))),
        "{eval}"
    );
    assert!(
        dir.join("plots").read_dir().unwrap().count() > 0,
        "no figures"
    );
    assert_eq!(shm_files(&prefix), 0, "shared memory left behind");
}

/// The run's shared memory and files are its user's alone: no file of the prefix in /dev/shm
/// and none of the run directory has a bit for group or others (iceoryx2 itself makes its
/// node-counter segment 0666); where this test runs as root, a second user (`nobody`, through
/// setpriv) cannot write into the segment every process of the run opens.
fn private_to_this_user(prefix: &str, dir: &Path) {
    use std::os::unix::fs::PermissionsExt;
    let stem = format!("lsa_{prefix}_");
    let shm: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
        .map(|e| e.path())
        .collect();
    let files = shm
        .iter()
        .cloned()
        .chain(["run.json", "learner.csv", "storage.csv", "checkpoints", "."].map(|f| dir.join(f)));
    for f in files {
        let mode = std::fs::metadata(&f).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}", f.display());
    }
    let counter = shm
        .iter()
        .find(|p| p.to_string_lossy().ends_with("global_mgmt"))
        .expect("the node-counter segment");
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("not root: the write as a second user is not tried");
        return;
    }
    let Ok(as_nobody) = Command::new("setpriv")
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "sh",
            "-c",
        ])
        .arg(format!("printf 'xxxxxxxx' >> '{}'", counter.display()))
        .output()
    else {
        println!("no setpriv here: the write as a second user is not tried");
        return;
    };
    assert!(
        !as_nobody.status.success(),
        "a second user wrote into {}",
        counter.display()
    );
    assert!(String::from_utf8_lossy(&as_nobody.stderr).contains("Permission denied"));
}

/// kill -9 of the launcher: every process of the run dies with it within seconds.
#[test]
fn kill_9_of_the_launcher_leaves_no_process_of_the_run() {
    let mut run = Background::start("kill-launcher", "100000", &[]);
    wait_for("training to start", LONG, || {
        (run.updates() > 0).then_some(())
    });
    let dir = run.dir.to_str().unwrap().to_string();
    assert!(
        processes_naming(&run.prefix).len() >= 5,
        "daemon, learner and 3 actors"
    );
    assert!(
        processes_naming(&dir).len() >= 4,
        "the launcher, daemon, learner and evaluator"
    );
    kill_9(run.process.pid() as i32);
    let status = run
        .process
        .wait_timeout(LONG)
        .expect("the launcher is gone");
    assert!(!status.success());
    wait_for("no process of the run", Duration::from_secs(30), || {
        (processes_naming(&run.prefix).is_empty() && processes_naming(&dir).is_empty())
            .then_some(())
    });
}

/// A resumed run keeps its map, method and seed without being told them, records each part
/// (with its commit) in run.json, and refuses a flag that would make it another run.
#[test]
fn a_resumed_run_keeps_its_own_settings() {
    let mut run = Background::start(
        "keeps",
        "60",
        &["--map", "studio", "--method", "gdan", "--seed", "2"],
    );
    run.finishes(60);
    let bin = bin_dir();
    let dir = run.dir.to_str().unwrap().to_string();
    let refused = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        &dir,
        "--resume",
        "--method",
        "lsa",
    ]);
    assert_one_line_error(
        &refused,
        2,
        "--method lsa contradicts",
        "a contradicting method",
    );
    let again = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        &dir,
        "--resume",
        "--updates",
        "120",
        "--prefix",
        &unique_prefix("keeps-2"),
    ]);
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{text}");
    assert!(text.contains("gdan on studio: 3 actor(s)"), "{text}");
    assert!(
        text.contains("resumed with a change: updates 60 -> 120"),
        "{text}"
    );
    let m = proto::manifest::RunManifest::read(&run.dir).unwrap();
    assert_eq!(
        (m.map.as_str(), m.method.as_str(), m.seed),
        ("studio", "gdan", 2)
    );
    assert_eq!((m.updates, m.resumed, m.parts.len()), (120, true, 2));
    let commit = m.commit().unwrap();
    assert!(
        commit.len() == 40 && commit.bytes().all(|b| b.is_ascii_hexdigit()),
        "{commit}"
    );
    let learner: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.dir.join("learner.json")).unwrap())
            .unwrap();
    assert_eq!(learner["seed"], 2, "{learner}");
    assert!(run.updates() >= 120);
}

/// A file under the run's prefix in /dev/shm that another user made in advance (to catch the
/// run's shared memory) is refused in one line, and nothing starts. Needs root to make it.
#[test]
fn another_users_file_under_the_prefix_is_refused() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("skipped: making another user's file needs root");
        return;
    }
    let scratch = Scratch::new("foreign-shm");
    let prefix = unique_prefix("foreign-shm");
    let planted = PathBuf::from(format!("/dev/shm/lsa_{prefix}_planted"));
    std::fs::write(&planted, b"").unwrap();
    let nobody = std::ffi::CString::new(planted.to_str().unwrap()).unwrap();
    // SAFETY: chown(2) on a file this test just made, with a valid C string.
    assert_eq!(unsafe { libc::chown(nobody.as_ptr(), 65534, 65534) }, 0);
    let dir = scratch.path().join("run");
    let bin = bin_dir();
    let out = run_script(&[
        "--bin-dir",
        &bin,
        "--run-dir",
        dir.to_str().unwrap(),
        "--prefix",
        &prefix,
    ]);
    std::fs::remove_file(&planted).unwrap();
    assert_one_line_error(&out, 2, "belongs to user 65534", "a planted file");
    assert!(!dir.join("run.json").exists(), "the run started");
}

/// A mount that is undone when dropped.
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A full disk (the run directory on a 4 MiB tmpfs, where this test may mount one; the first
/// checkpoint needs 13 MB) stops the run with one line naming the file: no restart loop, no
/// half-written checkpoint holding the space, and the CSV files end on whole rows.
#[test]
fn a_full_disk_stops_the_run_with_one_line_and_no_restart() {
    let scratch = Scratch::new("disk-full");
    let small = scratch.path().join("small");
    std::fs::create_dir_all(&small).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"])
        .arg(&small)
        .output();
    if !mounted.is_ok_and(|o| o.status.success()) {
        println!("skipped: a tmpfs cannot be mounted here");
        return;
    }
    let _mount = Mounted(small.clone());
    let dir = small.join("run");
    let prefix = unique_prefix("disk-full");
    let bin = bin_dir();
    let mut args = small_run(&bin, dir.to_str().unwrap(), &prefix, "1000");
    args.extend(["--map", "tiny-2n", "--method", "a3c"]);
    let out = run_script(&args);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        text.contains("stopping: the learner found the disk full"),
        "{text}"
    );
    assert!(
        text.contains("checkpoint-0000000050.safetensors") && text.contains("No space left"),
        "the learner's line names the file: {text}"
    );
    assert!(!text.contains("resuming it"), "a restart: {text}");
    let left: Vec<String> = std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    for csv in ["learner.csv", "storage.csv"] {
        let bytes = std::fs::read(dir.join(csv)).unwrap_or_default();
        assert!(
            bytes.is_empty() || bytes.ends_with(b"\n"),
            "{csv} ends mid-row"
        );
    }
    assert_eq!(shm_files(&prefix), 0, "shared memory left behind");
}

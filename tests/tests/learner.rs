//! The learner as a real process: rollouts published from this test over iceoryx2 (as actors
//! would), its weights read back (as actors would) and compared with its checkpoints.

use std::ops::Range;
use std::path::Path;
use std::time::Duration;

use candle_core::Device;
use iceoryx2::prelude::*;
use model::{ModelConfig, Policy, SeededInit};
use proto::rollout::{Rollout, RolloutHeader};
use proto::rows::LearnerRow;
use proto::run_files::{checkpoint_path, list_checkpoints};
use proto::weights::WeightsHeader;
use proto::{PROTOCOL_VERSION, STACK_BYTES, ServiceNames, run_config};
use tests::{Process, Scratch, assert_one_line_error, run, unique_prefix, wait_for};

const LONG: Duration = Duration::from_secs(60);

struct Actor {
    rollouts: iceoryx2::port::publisher::Publisher<ipc::Service, Rollout, ()>,
    weights: iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], WeightsHeader>,
    _node: Node<ipc::Service>,
}

impl Actor {
    fn open(prefix: &str) -> Actor {
        let names = ServiceNames::new(prefix).unwrap();
        let node = NodeBuilder::new()
            .config(&run_config(prefix).unwrap())
            .create::<ipc::Service>()
            .unwrap();
        let weights = proto::weights::open_service(&node, &names)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let rollouts = proto::rollout::open_service(&node, &names)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Actor {
            rollouts,
            weights,
            _node: node,
        }
    }

    /// A 5-step episode of instruction `episode % 4` that ends in success, its stacks filled
    /// with a pattern of `episode`.
    fn send(&self, version: u32, episode: u64) {
        self.send_of(0, version, episode);
    }

    /// As [`Actor::send`], from a process of the run `run_id` (the learner here runs as 0).
    fn send_of(&self, run_id: u64, version: u32, episode: u64) {
        let mut sample = self.rollouts.loan_uninit().unwrap();
        let out = sample.payload_mut().as_mut_ptr();
        let mut rewards = [0.0f32; 30];
        rewards[..5].copy_from_slice(&[-0.01, -0.01, -0.01, -0.01, 9.99]);
        let mut actions = [0u8; 30];
        actions[..5].copy_from_slice(&[2, 0, 2, 1, 2]);
        let header = RolloutHeader {
            actor_id: 0,
            run_id,
            episode_id: episode,
            behaviour_version: 1,
            instruction: (episode % 4) as u32,
            steps: 5,
            rewards,
            intrinsic: [0.0; 30],
            actions,
            outcome: 1,
        };
        let stacks: Vec<u8> = (0..30 * STACK_BYTES as u64)
            .map(|i| ((i * 7 + episode * 13) % 251) as u8)
            .collect();
        // SAFETY: `fill` writes every field of the loaned rollout; the version is then
        // overwritten with the one this test sends.
        let sample = unsafe {
            Rollout::fill(out, &header, &stacks);
            std::ptr::addr_of_mut!((*out).version).write(version);
            sample.assume_init()
        };
        sample.send().unwrap();
    }

    /// Sends episodes `episodes` while the learner's weights are at `version`, one update each.
    /// The first goes alone and is waited for: until the learner's subscriber has connected to
    /// this publisher, iceoryx2 drops what does not fit its one-slot buffer instead of waiting.
    fn send_episodes(&self, episodes: Range<u64>, version: u64) {
        self.send(PROTOCOL_VERSION, episodes.start);
        self.weights_at_least(version + 1);
        for episode in episodes.start + 1..episodes.end {
            self.send(PROTOCOL_VERSION, episode);
        }
    }

    /// The newest weights once their version is at least `version`.
    fn weights_at_least(&self, version: u64) -> (WeightsHeader, Vec<f32>) {
        let mut last: Option<(WeightsHeader, Vec<f32>)> = None;
        wait_for(&format!("weights version {version}"), LONG, || {
            while let Some(s) = self.weights.receive().unwrap() {
                last = Some((*s.user_header(), s.payload().to_vec()));
            }
            last.clone().filter(|(h, _)| h.weights_version >= version)
        })
    }
}

fn checkpoint_weights(path: &Path) -> (Vec<f32>, learner::checkpoint::Counters) {
    let policy = Policy::new(
        &ModelConfig::paper(4),
        SeededInit::inference_builder(9, &Device::Cpu),
    )
    .unwrap();
    let counters = model::checkpoint::load_weights(path, &policy, "studio-2n2h").unwrap();
    (policy.export_flat().unwrap(), counters)
}

fn learner_args<'a>(dir: &'a str, prefix: &'a str, updates: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--run-dir",
        dir,
        "--prefix",
        prefix,
        "--method",
        "a3c",
        "--updates",
        updates,
        "--checkpoint-every",
        "3",
    ]
}

#[test]
fn the_learner_trains_on_rollouts_publishes_what_it_holds_and_resumes() {
    let scratch = Scratch::new("learner-train");
    let prefix = unique_prefix("learner-train");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let log = scratch.path().join("learner.log");
    let learner = Process::start("learner", &learner_args(dir_s, &prefix, "0"), &log);
    let actor = Actor::open(&prefix);

    // The initial weights reach a late subscriber from the history.
    let (first, initial) = actor.weights_at_least(1);
    assert_eq!((first.weights_version, first.learner_updates), (1, 0));
    assert_eq!(first.n_params as usize, initial.len());

    // A rollout of another protocol version is refused and logged; the learner goes on.
    actor.send(PROTOCOL_VERSION + 1, 99);
    wait_for("the refusal in the log", LONG, || {
        learner
            .log()
            .contains("protocol version mismatch")
            .then_some(())
    });
    // So is one of another run given the same prefix.
    actor.send_of(0xbad, PROTOCOL_VERSION, 98);
    wait_for("the other run's refusal in the log", LONG, || {
        learner
            .log()
            .contains("from run 0000000000000bad arrived in run 0000000000000000")
            .then_some(())
    });
    actor.send_episodes(0..6, 1);
    // One optimizer step per episode: version 1 + 6. The weights are read while the learner
    // runs (a publisher that has exited takes its shared memory with it).
    let (last, weights) = actor.weights_at_least(7);
    assert_eq!((last.weights_version, last.learner_updates), (7, 6));
    wait_for("the checkpoint of update 6", LONG, || {
        (list_checkpoints(&dir).unwrap().len() == 2).then_some(())
    });
    // Stopped before its budget: the learner says so in its exit status.
    let interrupted = Some(i32::from(proto::run_files::EXIT_INTERRUPTED));
    assert_eq!(learner.signal_and_wait(libc::SIGTERM).code(), interrupted);

    // The last weights published are the checkpoint's, bit for bit, and differ from the
    // initial ones.
    let (saved, counters) = checkpoint_weights(&checkpoint_path(&dir, 6));
    assert_eq!(saved, weights, "published weights are not the checkpoint's");
    assert_eq!((counters.updates, counters.weights_version), (6, 7));
    assert_ne!(weights, initial);
    let listed: Vec<u64> = list_checkpoints(&dir)
        .unwrap()
        .iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(listed, [3, 6]);
    let csv = std::fs::read_to_string(dir.join("learner.csv")).unwrap();
    let last_row: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    assert_eq!((last_row[1], last_row[3]), ("6", "7"), "{csv}");

    // Reusing the directory without --resume is refused with one line.
    let out = run("learner", &learner_args(dir_s, &prefix, "9"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--resume"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");

    // A learner.csv of the version before `entropy_per_step` (and NGU's columns) gains the
    // columns, empty in its rows, when the run is resumed.
    let old_header = proto::rows::header::<LearnerRow>()
        .replace("entropy_per_step,", "")
        .replace(
            ",intrinsic_reward,loss_inverse,loss_rnd,gradient_staleness_mean,\
             gradient_staleness_max",
            "",
        );
    let old_row = "1.0,6,6,7,1.0,20.0,1.0,1.0,1.0,3.0,,10.0,0.5,1,0.0,0.0,50.0";
    std::fs::write(
        dir.join("learner.csv"),
        format!("{old_header}\n{old_row}\n"),
    )
    .unwrap();

    // --resume continues from update 6 with the checkpoint's weights.
    let mut args = learner_args(dir_s, &prefix, "9");
    args.push("--resume");
    let mut resumed = Process::start("learner", &args, &scratch.path().join("resumed.log"));
    let (header, again) = actor.weights_at_least(7);
    assert_eq!((header.weights_version, header.learner_updates), (7, 6));
    assert_eq!(again, saved);
    actor.send_episodes(6..9, 7);
    assert!(resumed.wait_timeout(LONG).expect("stops at 9").success());
    assert_eq!(checkpoint_weights(&checkpoint_path(&dir, 9)).1.updates, 9);
    let csv = std::fs::read_to_string(dir.join("learner.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], proto::rows::header::<LearnerRow>());
    assert_eq!(
        lines[1],
        "1.0,6,6,7,1.0,20.0,1.0,1.0,1.0,3.0,,,10.0,0.5,1,0.0,0.0,50.0,,,,,"
    );

    drop(actor);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// With two gradient workers every episode is still one step (version 1 + episodes), each
/// gradient at most one version old, and what is published, checkpointed and resumed is the
/// applier's: the last weights published are the checkpoint's, bit for bit.
#[test]
fn two_gradient_workers_step_once_per_episode_and_resume() {
    let scratch = Scratch::new("learner-workers");
    let prefix = unique_prefix("learner-workers");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let mut args = learner_args(dir_s, &prefix, "8");
    args.extend(["--gradient-workers", "2"]);
    let mut learner = Process::start("learner", &args, &scratch.path().join("learner.log"));
    let actor = Actor::open(&prefix);
    actor.weights_at_least(1);
    actor.send_episodes(0..8, 1);
    let (last, weights) = actor.weights_at_least(9);
    assert_eq!((last.weights_version, last.learner_updates), (9, 8));
    assert!(learner.wait_timeout(LONG).expect("stops at 8").success());
    assert!(
        learner.log().contains("2 gradient worker(s)"),
        "{}",
        learner.log()
    );
    let (saved, counters) = checkpoint_weights(&checkpoint_path(&dir, 8));
    assert_eq!(saved, weights, "published weights are not the checkpoint's");
    assert_eq!((counters.updates, counters.weights_version), (8, 9));
    let rows: Vec<LearnerRow> = proto::rows::read(&dir.join("learner.csv")).unwrap();
    let row = rows.last().expect("a learner.csv row");
    assert_eq!(row.updates, 8);
    let stale = row.gradient_staleness_max.expect("the staleness column");
    assert!(stale <= 1, "{row:?}");
    let json = std::fs::read_to_string(dir.join("learner.json")).unwrap();
    assert!(json.contains("\"gradient_workers\": 2"), "{json}");

    // Resumed with two workers, it continues from the checkpoint's weights.
    let mut args = learner_args(dir_s, &prefix, "11");
    args.extend(["--gradient-workers", "2", "--resume"]);
    let mut resumed = Process::start("learner", &args, &scratch.path().join("resumed.log"));
    let (header, again) = actor.weights_at_least(9);
    assert_eq!((header.weights_version, again), (9, saved));
    actor.send_episodes(8..11, 9);
    assert!(resumed.wait_timeout(LONG).expect("stops at 11").success());
    assert_eq!(checkpoint_weights(&checkpoint_path(&dir, 11)).1.updates, 11);
    drop(actor);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// `--gradients authors --adam-eps 1e-3`, with two gradient workers: the learner says its
/// settings, records them in learner.json, keeps the 20 running sums in its checkpoint and
/// resumes with them; a resume that would change either setting is refused in one line, and
/// nothing in the run directory is touched by the refusal.
#[test]
fn the_authors_gradients_are_recorded_checkpointed_and_kept_on_resume() {
    let scratch = Scratch::new("learner-authors");
    let prefix = unique_prefix("learner-authors");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let settings = [
        "--gradients",
        "authors",
        "--adam-eps",
        "1e-3",
        "--gradient-workers",
        "2",
    ];
    let mut args = learner_args(dir_s, &prefix, "4");
    args.extend(settings);
    let mut learner = Process::start("learner", &args, &scratch.path().join("learner.log"));
    let actor = Actor::open(&prefix);
    actor.weights_at_least(1);
    actor.send_episodes(0..4, 1);
    actor.weights_at_least(5);
    assert!(learner.wait_timeout(LONG).expect("stops at 4").success());
    let log = learner.log();
    assert!(
        log.contains("authors gradients, clip 10, Adam's epsilon 1e-3"),
        "{log}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("learner.json")).unwrap()).unwrap();
    assert_eq!(
        (
            &json["gradients"],
            &json["max_grad_norm"],
            &json["adam_eps"]
        ),
        (
            &serde_json::json!("authors"),
            &serde_json::json!(10.0),
            &serde_json::json!(0.001)
        )
    );
    let path = checkpoint_path(&dir, 3);
    let bytes = std::fs::read(&path).unwrap();
    let file = model::checkpoint::Checkpoint::parse(&path, &bytes, "studio-2n2h").unwrap();
    assert_eq!(
        (
            file.field("authors_workers").unwrap(),
            file.field("eps").unwrap()
        ),
        ("20", "0.001")
    );

    let listed = || list_checkpoints(&dir).unwrap();
    let before = listed();
    for (change, expect) in [
        (["--gradients", "plain"], "trained with --gradients authors"),
        (["--adam-eps", "1e-8"], "trained with --adam-eps 1e-3"),
    ] {
        let mut args = learner_args(dir_s, &prefix, "6");
        let mut changed = settings;
        let at = changed.iter().position(|a| *a == change[0]).unwrap();
        changed[at + 1] = change[1];
        args.extend(changed);
        args.extend(["--resume", "--check"]);
        assert_one_line_error(&run("learner", &args), 1, expect, &format!("{change:?}"));
    }
    assert_eq!(listed(), before);

    let mut args = learner_args(dir_s, &prefix, "6");
    args.extend(settings);
    args.push("--resume");
    let mut resumed = Process::start("learner", &args, &scratch.path().join("resumed.log"));
    actor.weights_at_least(5);
    actor.send_episodes(4..6, 5);
    assert!(resumed.wait_timeout(LONG).expect("stops at 6").success());
    assert_eq!(checkpoint_weights(&checkpoint_path(&dir, 6)).1.updates, 6);
    drop(actor);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// kill -9 loses at most what came after the last checkpoint: the resumed learner starts from
/// it.
#[test]
fn after_kill_9_the_learner_resumes_from_its_last_checkpoint() {
    let scratch = Scratch::new("learner-kill");
    let prefix = unique_prefix("learner-kill");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let learner = Process::start(
        "learner",
        &learner_args(dir_s, &prefix, "0"),
        &scratch.path().join("a.log"),
    );
    let actor = Actor::open(&prefix);
    actor.weights_at_least(1);
    actor.send_episodes(0..4, 1);
    actor.weights_at_least(5);
    assert!(!learner.signal_and_wait(libc::SIGKILL).success());
    // Checkpoints every 3 updates: the one of update 3 survives, update 4 is lost.
    let listed: Vec<u64> = list_checkpoints(&dir)
        .unwrap()
        .iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(listed, [3]);
    let mut args = learner_args(dir_s, &prefix, "0");
    args.push("--resume");
    let resumed = Process::start("learner", &args, &scratch.path().join("b.log"));
    wait_for("the resumed learner's weights", LONG, || {
        resumed.log().contains("resumed from").then_some(())
    });
    let (header, _) = actor.weights_at_least(4);
    assert_eq!(header.learner_updates, 3);
    assert_eq!(
        resumed.signal_and_wait(libc::SIGTERM).code(),
        Some(i32::from(proto::run_files::EXIT_INTERRUPTED))
    );
    drop(actor);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// A flipped byte in the newest checkpoint's tensors: `actor eval` refuses it in one line
/// naming it, `--check` leaves it in place, and `--resume` moves it aside, says so and goes on
/// from the checkpoint before it.
#[test]
fn a_damaged_newest_checkpoint_is_refused_and_resume_falls_back() {
    let scratch = Scratch::new("learner-damaged");
    let prefix = unique_prefix("learner-damaged");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let mut learner = Process::start(
        "learner",
        &learner_args(dir_s, &prefix, "6"),
        &scratch.path().join("a.log"),
    );
    let actor = Actor::open(&prefix);
    actor.weights_at_least(1);
    actor.send_episodes(0..6, 1);
    // Read the last weights, so the next ones come from the resumed learner.
    assert_eq!(actor.weights_at_least(7).0.learner_updates, 6);
    assert!(learner.wait_timeout(LONG).expect("stops at 6").success());
    let newest = checkpoint_path(&dir, 6);
    let mut bytes = std::fs::read(&newest).unwrap();
    let at = bytes.len() - 5;
    bytes[at] ^= 0x01;
    std::fs::write(&newest, &bytes).unwrap();

    let newest_s = newest.to_str().unwrap();
    let eval = run(
        "actor",
        &[
            "eval",
            "--run-dir",
            dir_s,
            "--checkpoint",
            newest_s,
            "--episodes",
            "1",
        ],
    );
    assert_one_line_error(&eval, 1, "checksum", "actor eval of a damaged checkpoint");
    assert!(
        String::from_utf8_lossy(&eval.stderr).contains("checkpoint-0000000006"),
        "the error names the file"
    );

    let mut args = learner_args(dir_s, &prefix, "0");
    args.push("--resume");
    let mut check = args.clone();
    check.push("--check");
    assert!(run("learner", &check).status.success());
    assert!(newest.exists(), "--check moved the damaged checkpoint");

    let resumed = Process::start("learner", &args, &scratch.path().join("b.log"));
    wait_for("the resumed learner", LONG, || {
        resumed.log().contains("resumed from").then_some(())
    });
    let log = resumed.log();
    assert!(
        log.contains("checksum") && log.contains("checkpoint-0000000006.safetensors.damaged"),
        "{log}"
    );
    assert!(
        log.contains("resumed from") && log.contains("checkpoint-0000000003"),
        "{log}"
    );
    assert!(!newest.exists());
    let (header, _) = actor.weights_at_least(4);
    assert_eq!(header.learner_updates, 3);
    assert_eq!(
        resumed.signal_and_wait(libc::SIGTERM).code(),
        Some(i32::from(proto::run_files::EXIT_INTERRUPTED))
    );
    drop(actor);
    proto::services::remove_stale_files(&prefix).unwrap();
}

#[test]
fn bad_options_and_a_missing_checkpoint_are_one_line() {
    let scratch = Scratch::new("learner-bad");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    for (args, expect, code) in [
        (vec!["--map", "nowhere"], "unknown map `nowhere`", 2),
        (vec!["--method", "best"], "unknown method `best`", 2),
        (vec!["--checkpoint-every", "0"], "checkpoint-every", 2),
        (vec!["--resume"], "holds no checkpoint", 1),
        (
            vec!["--gradient-workers", "2", "--device", "cuda"],
            "the learner keeps one worker",
            2,
        ),
        (vec!["--gradient-workers", "0"], "gradient-workers", 2),
        (
            vec!["--gradients", "mine"],
            "--gradients takes `plain` or `authors`",
            2,
        ),
        (
            vec!["--adam-eps", "1"],
            "--adam-eps takes a positive number below 1",
            2,
        ),
        (
            vec!["--max-grad-norm", "0"],
            "--max-grad-norm takes a positive number",
            2,
        ),
    ] {
        let mut all = vec!["run", "--run-dir", dir_s, "--prefix", "bad"];
        all.extend(args.iter().copied());
        assert_one_line_error(&run("learner", &all), code, expect, &format!("{args:?}"));
    }
    // A truncated checkpoint is named.
    std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
    std::fs::write(checkpoint_path(&dir, 5), b"half a file").unwrap();
    let out = run(
        "learner",
        &[
            "run",
            "--run-dir",
            dir_s,
            "--prefix",
            "bad",
            "--resume",
            "--check",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("checkpoint-0000000005.safetensors"),
        "{err}"
    );
}

/// `learner bench --gradient-workers 1,2` runs each count in its own child over the same
/// combined updates. With one rep each worker makes 4 updates: one worker 4, all on fresh
/// weights; two workers 8, the first on the weights it was handed with the second and every
/// later one a version behind, so the mean staleness is 7/8, worked by hand.
#[test]
fn bench_measures_each_gradient_worker_count_against_one() {
    let out = run(
        "learner",
        &[
            "bench",
            "--json",
            "--reps",
            "1",
            "--rounds",
            "1",
            "--gradient-workers",
            "1,2",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = report["gradient_workers"].as_array().unwrap();
    let workers: Vec<u64> = rows
        .iter()
        .map(|r| r["workers"].as_u64().unwrap())
        .collect();
    assert_eq!(workers, [1, 2]);
    let staleness: Vec<f64> = rows
        .iter()
        .map(|r| r["staleness_mean"].as_f64().unwrap())
        .collect();
    assert_eq!(staleness, [0.0, 0.875]);
    assert_eq!(rows[0]["of_one_worker"], 1.0);
    for r in rows {
        let rate = r["per_s"].as_f64().unwrap();
        assert!(rate > 0.0 && rate.is_finite(), "{r}");
    }
    let out = run(
        "learner",
        &["bench", "--gradient-workers", "2", "--device", "cuda"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("a GPU keeps one worker"),
        "{stderr}"
    );
}

/// `learner bench --json` measures every part on each thread count, each in its own child, and
/// counts FLOPs from the shapes. The combined update's count, worked by hand: one stack through
/// the extractor is 8,285,184 (convs) + 294,912 (fc) FLOPs forward; backward adds every kernel
/// gradient and all but the first layer's input gradient, which is
/// 4,064,256 + 2·(2,230,272 + 1,327,104 + 663,552) = 12,506,112, and the fc's two gradients,
/// 589,824: 21,676,032 per stack. A3C on 20 steps is
/// 20·21,676,032 + 3·(gate 12,800 + 20·(LSTM 1,048,576 + heads 132,096)) = 504,399,360;
/// SupCon on 80 is 80·21,676,032 + 3·2·80·80·256 = 1,743,912,960; together 2,248,312,320.
#[test]
fn bench_reports_each_measurement_on_each_thread_count() {
    let out = run(
        "learner",
        &["bench", "--json", "--reps", "1", "--threads", "1,2"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["parameters"], 816_616);
    let runs = report["runs"].as_array().unwrap();
    let threads: Vec<u64> = runs
        .iter()
        .map(|r| r["threads"].as_u64().unwrap())
        .collect();
    assert_eq!(threads, [1, 2]);
    for r in runs {
        assert!(r["matmul_gflops"].as_f64().unwrap() > 1.0, "{r}");
        let measurements = r["measurements"].as_array().unwrap();
        let names: Vec<&str> = measurements
            .iter()
            .map(|m| m["name"].as_str().unwrap())
            .collect();
        assert_eq!(
            names,
            [
                "combined update",
                "A3C update (T=20)",
                "SupCon update (80)",
                "A3C + NGU update (T=20)",
                "optimizer step",
                "optimizer step, authors' sums",
                "inference step, batch 1",
                "inference step, batch 20",
                "NGU bonus pass, batch 1",
                "NGU bonus pass, batch 20"
            ]
        );
        for m in measurements {
            let ms = m["ms"].as_f64().unwrap();
            assert!(ms > 0.0 && ms.is_finite(), "{m}");
        }
        let flop = |i: usize| (measurements[i]["gflop"].as_f64().unwrap() * 1e9).round();
        assert_eq!(flop(0), 2_248_312_320.0);
        assert_eq!(flop(1), 504_399_360.0);
        assert_eq!(flop(2), 1_743_912_960.0);
    }

    let out = run("learner", &["bench", "--reps", "0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("--reps"),
        "{stderr}"
    );
}

/// A learner and an actor of different methods on one run (`--method ngu` against `lsa`):
/// the weights message holds NGU's networks too, so the actor stops with one line naming both
/// sizes and the likely cause, instead of acting with a misread network.
#[test]
fn an_actor_of_another_method_stops_with_one_line() {
    let scratch = Scratch::new("learner-method");
    let prefix = unique_prefix("learner-method");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let daemon = Process::start(
        "storage-daemon",
        &[
            "run",
            "--run-dir",
            dir_s,
            "--prefix",
            &prefix,
            "--method",
            "ngu",
            "--warmup",
            "2",
            "--capacity",
            "100",
        ],
        &scratch.path().join("daemon.log"),
    );
    let mut args = learner_args(dir_s, &prefix, "0");
    args[6] = "ngu";
    let learner = Process::start("learner", &args, &scratch.path().join("learner.log"));
    let mut actor = Process::start(
        "actor",
        &["run", "--prefix", &prefix, "--method", "lsa"],
        &scratch.path().join("actor.log"),
    );
    // Its warm-up (two random successes) comes first.
    let status = actor.wait_timeout(3 * LONG).expect("the actor stops");
    let log = actor.log();
    assert_eq!(status.code(), Some(1), "{log}");
    let error: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("do the learner and the actors run the same --method?"))
        .collect();
    assert_eq!(error.len(), 1, "{log}");
    assert!(
        error[0]
            .contains("the learner's weights have 1125899 values, this actor's networks 816616"),
        "{log}"
    );
    learner.signal_and_wait(libc::SIGTERM);
    daemon.signal_and_wait(libc::SIGTERM);
}

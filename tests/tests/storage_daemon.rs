//! The storage daemon as a real process: fed goal states and episode results over iceoryx2 from
//! this test (as actors would), asked for SupCon batches (as the learner would), killed with
//! SIGKILL after a snapshot and restarted.

use std::time::Duration;

use iceoryx2::prelude::*;
use proto::episode::EpisodeResult;
use proto::goal::GoalState;
use proto::querying::QueryingDistribution;
use proto::rows::StorageRow;
use proto::sampling::SamplingRequest;
use proto::sampling_client::DaemonClient;
use proto::{PROTOCOL_VERSION, STACK_BYTES, ServiceNames, run_config};
use tests::{Process, Scratch, assert_one_line_error, run, unique_prefix, wait_for};

const LONG: Duration = Duration::from_secs(30);

/// The stack of goal state `episode`: every byte is `episode + 1`, so a stack in a batch says
/// which goal state it is.
fn stack_of(episode: u64) -> [u8; STACK_BYTES] {
    [(episode + 1) as u8; STACK_BYTES]
}

struct Actor {
    goals: iceoryx2::port::publisher::Publisher<ipc::Service, GoalState, ()>,
    results: iceoryx2::port::publisher::Publisher<ipc::Service, EpisodeResult, ()>,
    querying: iceoryx2::port::subscriber::Subscriber<ipc::Service, QueryingDistribution, ()>,
    _node: Node<ipc::Service>,
}

impl Actor {
    fn open(prefix: &str) -> Actor {
        let names = ServiceNames::new(prefix).unwrap();
        let node = NodeBuilder::new()
            .config(&run_config(prefix).unwrap())
            .create::<ipc::Service>()
            .unwrap();
        let querying = proto::querying::open_service(&node, &names)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let goals = proto::goal::open_service(&node, &names)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let results = proto::episode::open_service(&node, &names)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Actor {
            goals,
            results,
            querying,
            _node: node,
        }
    }

    fn send_goal(&self, version: u32, label: u32, episode: u64) {
        self.send_goal_of(RUN, version, label, episode);
    }

    fn send_goal_of(&self, run_id: u64, version: u32, label: u32, episode: u64) {
        let sample = self.goals.loan_uninit().unwrap();
        sample
            .write_payload(GoalState {
                version,
                actor_id: 7,
                run_id,
                episode_id: episode,
                label,
                reserved: 0,
                observation: stack_of(episode),
            })
            .send()
            .unwrap();
    }

    /// Sends goal states `0..n` of this run, label `episode / 20`, as fast as they go. The
    /// first goes alone and is waited for: until the daemon's subscriber has connected to this
    /// publisher, iceoryx2 drops what does not fit its 16-slot buffer instead of waiting.
    fn send_goals(&self, n: u64) {
        let before = self.distribution(|_| true).goal_states;
        self.send_goal(PROTOCOL_VERSION, 0, 0);
        self.distribution(|d| d.goal_states > before);
        for episode in 1..n {
            self.send_goal(PROTOCOL_VERSION, (episode / 20) as u32, episode);
        }
    }

    fn send_result(&self, instruction: u32, outcome: u8) {
        self.results
            .send_copy(EpisodeResult {
                version: PROTOCOL_VERSION,
                actor_id: 7,
                run_id: RUN,
                episode_id: 0,
                behaviour_version: 1,
                instruction,
                steps: 10,
                outcome,
                reserved: [0; 3],
                episode_return: 0.0,
            })
            .unwrap();
    }

    /// The newest distribution the daemon published, once it satisfies `ready`.
    fn distribution(&self, ready: impl Fn(&QueryingDistribution) -> bool) -> QueryingDistribution {
        let mut last = None;
        wait_for("the querying distribution", LONG, || {
            while let Some(s) = self.querying.receive().unwrap() {
                last = Some(*s.payload());
            }
            last.filter(|d| ready(d))
        })
    }
}

/// Label counts of a batch, after checking every stack is a goal state of its label byte for
/// byte: label 0 was sent as episodes 0..20, label 1 as 20..40.
fn label_counts(batch: &proto::sampling_client::Batch) -> [usize; 4] {
    let mut counts = [0; 4];
    for i in 0..batch.count as usize {
        let label = batch.labels[i];
        let stack = &batch.observations[i * STACK_BYTES..(i + 1) * STACK_BYTES];
        let episode = stack[0] as u64 - 1;
        assert_eq!(
            stack,
            &stack_of(episode)[..],
            "stack {i} is not one that was sent"
        );
        assert_eq!(
            label as u64,
            episode / 20,
            "stack {i} has another label than sent"
        );
        counts[label as usize] += 1;
    }
    counts
}

/// The run id these tests give the daemon (and write into what the fake actor sends).
const RUN: u64 = 0x5eed_0000_0000_00aa;
const RUN_HEX: &str = "5eed0000000000aa";

fn daemon_args<'a>(dir: &'a str, prefix: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--run-dir",
        dir,
        "--prefix",
        prefix,
        "--run-id",
        RUN_HEX,
        "--map",
        "studio-2n2h",
        "--method",
        "lsa",
        "--capacity",
        "1000",
        "--warmup",
        "40",
        "--window",
        "10",
        "--snapshot-secs",
        "0.3",
        "--report-secs",
        "0.2",
    ]
}

#[test]
fn the_daemon_serves_its_rules_over_iceoryx2_and_comes_back_after_kill_9() {
    let scratch = Scratch::new("daemon-rules");
    let prefix = unique_prefix("daemon-rules");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let log = scratch.path().join("daemon.log");
    let daemon = Process::start("storage-daemon", &daemon_args(dir_s, &prefix), &log);
    let actor = Actor::open(&prefix);

    // Warming up: uniform instructions, actors act at random.
    let d = actor.distribution(|_| true);
    assert_eq!(
        (d.warming_up, d.n_targets, d.warmup_goal_states),
        (1, 4, 40)
    );
    assert_eq!(&d.probabilities[..4], &[0.25; 4]);

    actor.send_goals(40);
    // Warm-up done with (20, 20, 0, 0) stored of capacity 1,000: logits 1/(0.5·60) = 0.033
    // for the stored two and 1/(0.001·60) = 16.7 for the empty two, so A ≈ (0, 0, ½, ½).
    let d = actor.distribution(|d| d.goal_states == 40);
    assert_eq!(d.warming_up, 0);
    assert!(
        d.probabilities[0] < 1e-6 && d.probabilities[1] < 1e-6,
        "{d:?}"
    );
    assert!((d.probabilities[2] - 0.5).abs() < 1e-6, "{d:?}");

    // No focus yet (all rates zero): uniform over the stored targets, 40 / 40.
    let mut learner = DaemonClient::open(&prefix, RUN).unwrap();
    let batch = learner.request(80, 10, LONG).unwrap().expect("a batch");
    assert_eq!((batch.count, batch.focused_target), (80, -1));
    assert_eq!(label_counts(&batch), [40, 40, 0, 0]);
    drop(batch);

    // Target 1 succeeds 3 times in 3; at learner update 50 the focus is decided: from all
    // zeros, target 1 (0 → 0.3). B = 0.075 + 0.7 = 0.775 for it and 0.075 for target 0; the
    // empty 2 and 3 give theirs away: 80 · 0.075 / 0.85 = 7.06 → 7 and 80 · 0.775 / 0.85 =
    // 72.94 → 73.
    for _ in 0..3 {
        actor.send_result(1, 1);
    }
    actor.send_result(0, 0);
    let inspect_json = || {
        let out = run("storage-daemon", &["inspect", dir_s, "--json"]);
        out.status
            .success()
            .then(|| serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap())
    };
    let episodes = |j: &serde_json::Value| {
        let t = j["targets"].as_array().unwrap();
        t.iter()
            .map(|t| t["training_episodes"].as_u64().unwrap())
            .collect::<Vec<_>>()
    };
    wait_for("a snapshot with the four results", LONG, || {
        inspect_json().filter(|j| episodes(j) == [1, 3, 0, 0])
    });
    let batch = learner.request(80, 50, LONG).unwrap().expect("a batch");
    assert_eq!(batch.focused_target, 1);
    assert_eq!(label_counts(&batch), [7, 73, 0, 0]);
    drop(batch);

    // A goal state of another protocol version is refused, logged, and not stored.
    actor.send_goal(PROTOCOL_VERSION + 1, 0, 3);
    wait_for("the refusal in the log", LONG, || {
        daemon
            .log()
            .contains("protocol version mismatch")
            .then_some(())
    });
    assert_eq!(actor.distribution(|_| true).goal_states, 40);
    // So are those of another run on the same prefix, with one line for many.
    for episode in 0..5 {
        actor.send_goal_of(RUN + 1, PROTOCOL_VERSION, 0, episode);
    }
    wait_for("the other run's refusal in the log", LONG, || {
        daemon
            .log()
            .contains("another run uses this prefix")
            .then_some(())
    });
    assert_eq!(actor.distribution(|_| true).goal_states, 40);
    assert!(
        actor.distribution(|_| true).run_id == RUN,
        "the daemon says its run"
    );
    assert_eq!(
        daemon.log().matches("another run uses this prefix").count(),
        1,
        "refusals are rate-limited"
    );

    // Once a snapshot holds the focus decision, kill -9 and restart.
    wait_for("a snapshot with update 50", LONG, || {
        inspect_json().filter(|j| j["learner_updates"] == 50)
    });
    let status = daemon.signal_and_wait(libc::SIGKILL);
    assert!(!status.success());
    let daemon = Process::start("storage-daemon", &daemon_args(dir_s, &prefix), &log);
    let d = actor.distribution(|d| d.learner_updates == 50);
    assert_eq!((d.goal_states, d.warming_up), (40, 0));
    // Update 60 decides nothing new: the focus is still target 1, restored from the snapshot.
    let batch = learner.request(80, 60, LONG).unwrap().expect("a batch");
    assert_eq!(batch.focused_target, 1);
    assert_eq!(label_counts(&batch), [7, 73, 0, 0]);
    drop(batch);
    assert!(
        daemon.log().contains("restored 40 goal states"),
        "{}",
        daemon.log()
    );

    // SIGTERM writes a final snapshot; inspect shows the counts behind every ratio.
    assert!(daemon.signal_and_wait(libc::SIGTERM).success());
    let j = inspect_json().expect("inspect after SIGTERM");

    // A reader that has already gone (`inspect --json | head` once head has exited) is not an
    // error: no panic, exit status 0.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let closed = std::process::Command::new(tests::binary("storage-daemon"))
        .args(["inspect", dir_s, "--json"])
        .stdout(writer)
        .output()
        .unwrap();
    assert!(
        closed.status.success() && closed.stderr.is_empty(),
        "{:?}: {}",
        closed.status,
        String::from_utf8_lossy(&closed.stderr)
    );
    let targets = j["targets"].as_array().unwrap();
    let col = |key: &str| {
        targets
            .iter()
            .map(|t| t[key].as_u64().unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(col("stored"), [20, 20, 0, 0]);
    assert_eq!(col("collected"), [20, 20, 0, 0]);
    assert_eq!(col("sampled"), [40 + 7 + 7, 40 + 73 + 73, 0, 0]);
    assert_eq!(episodes(&j), [1, 3, 0, 0]);
    assert_eq!(j["learner_updates"], 60);
    assert_eq!(j["focused_target"], "Armor");
    // richness of target 0: 20 collected / 54 sampled.
    let richness = targets[0]["richness"].as_f64().unwrap();
    assert!((richness - 20.0 / 54.0).abs() < 1e-12);

    // storage.csv: four rows per report, the last showing the focus.
    let rows: Vec<StorageRow> = proto::rows::read(&dir.join("storage.csv")).unwrap();
    assert!(
        rows.len() >= 8 && rows.len().is_multiple_of(4),
        "{} rows",
        rows.len()
    );
    let last = &rows[rows.len() - 3];
    assert_eq!(
        (last.target, last.focused.as_str()),
        (1, "Armor"),
        "{last:?}"
    );
    assert_eq!(last.success_rate, 1.0, "target 1's success rate: {last:?}");
    assert_eq!(
        last.collected,
        Some(20),
        "target 1's goal states collected: {last:?}"
    );

    drop(actor);
    drop(learner);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// A fresh run directory of `tag` and an actor of this test on its prefix.
struct Warm {
    scratch: Scratch,
    prefix: String,
    dir: std::path::PathBuf,
    actor: Actor,
}

impl Warm {
    /// A daemon past its warm-up: fed goal states 0..40 (labels 0 and 1) by the actor.
    fn start(tag: &str) -> (Warm, Process) {
        let scratch = Scratch::new(tag);
        let prefix = unique_prefix(tag);
        let dir = scratch.path().join("run");
        let actor = Actor::open(&prefix);
        let warm = Warm {
            scratch,
            prefix,
            dir,
            actor,
        };
        let daemon = warm.daemon();
        warm.actor.send_goals(40);
        warm.actor.distribution(|d| d.goal_states == 40);
        (warm, daemon)
    }

    /// Starts a daemon on the run directory (again, once the last one has ended).
    fn daemon(&self) -> Process {
        let log = self.scratch.path().join("daemon.log");
        Process::start(
            "storage-daemon",
            &daemon_args(self.dir.to_str().unwrap(), &self.prefix),
            &log,
        )
    }
}

/// After an unclean stop the learner resumes from a checkpoint older than the daemon's
/// snapshot: the restored daemon takes the learner's count (5,000, not the snapshot's 7,561),
/// says how far apart they were, keeps its goal states, and drops the storage.csv rows written
/// past update 5,000, so the curves do not run backwards.
#[test]
fn a_restored_daemon_follows_a_learner_that_resumed_behind_its_snapshot() {
    let (warm, daemon) = Warm::start("daemon-clock");
    let (prefix, dir, actor) = (&warm.prefix, &warm.dir, &warm.actor);
    let mut learner = DaemonClient::open(prefix, RUN).unwrap();
    drop(learner.request(80, 7_561, LONG).unwrap().expect("a batch"));
    let rows =
        || -> Vec<StorageRow> { proto::rows::read(&dir.join("storage.csv")).unwrap_or_default() };
    wait_for("a storage.csv row at update 7,561", LONG, || {
        rows()
            .iter()
            .any(|r| r.learner_updates == 7_561)
            .then_some(())
    });
    assert!(daemon.signal_and_wait(libc::SIGTERM).success());

    let daemon = warm.daemon();
    actor.distribution(|d| d.learner_updates == 7_561);
    drop(learner.request(80, 5_000, LONG).unwrap().expect("a batch"));
    wait_for("the daemon's line", LONG, || {
        daemon
            .log()
            .contains("the learner resumed at 5000 updates")
            .then_some(())
    });
    let text = daemon.log();
    assert!(
        text.contains("2561 before this daemon's snapshot (7561)"),
        "{text}"
    );
    assert!(text.contains("keeping the 40 goal states held"), "{text}");
    let d = actor.distribution(|d| d.learner_updates == 5_000);
    assert_eq!(d.goal_states, 40);
    drop(learner.request(80, 5_010, LONG).unwrap().expect("a batch"));
    wait_for("a storage.csv row at update 5,010", LONG, || {
        rows()
            .iter()
            .any(|r| r.learner_updates == 5_010)
            .then_some(())
    });
    let counts: Vec<u64> = rows().iter().map(|r| r.learner_updates).collect();
    assert!(counts.iter().all(|&u| u <= 5_010), "{counts:?}");
    assert!(
        counts.is_sorted(),
        "the updates column runs backwards: {counts:?}"
    );
    assert!(daemon.signal_and_wait(libc::SIGTERM).success());
    drop(learner);
    let prefix = prefix.clone();
    drop(warm);
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// A learner's client sends a request again when it cannot tell that a daemon holds it (after
/// a restart, beside the dead daemon's port), so one request can reach the daemon twice. Both
/// get the same stacks, and the storage counts them as sampled once; another client's request
/// with the same id is another request.
#[test]
fn a_request_sent_twice_is_drawn_and_counted_once() {
    let (warm, daemon) = Warm::start("daemon-twice");
    let (prefix, dir_s) = (warm.prefix.clone(), warm.dir.to_str().unwrap());

    let names = ServiceNames::new(&prefix).unwrap();
    let node = NodeBuilder::new()
        .config(&run_config(&prefix).unwrap())
        .create::<ipc::Service>()
        .unwrap();
    let service = proto::sampling::open_service(&node, &names).unwrap();
    let client = service.client_builder().create().unwrap();
    let request = SamplingRequest {
        version: PROTOCOL_VERSION,
        batch_size: 30,
        run_id: RUN,
        request_id: 9,
        learner_updates: 10,
    };
    // A request sent while the client sees no server reaches none; the first one sent with a
    // server connected is the one answered.
    type SamplingClient = iceoryx2::port::client::Client<
        ipc::Service,
        SamplingRequest,
        (),
        proto::sampling::SamplingResponse,
        (),
    >;
    let answer = |client: &SamplingClient, request: SamplingRequest| {
        let pending = wait_for("a sampling server", LONG, || {
            let pending = client.send_copy(request).unwrap();
            (pending.number_of_server_connections() > 0).then_some(pending)
        });
        let response = wait_for("the daemon's answer", LONG, || pending.receive().unwrap());
        let n = response.count as usize;
        (
            response.labels[..n].to_vec(),
            response.observations[..n * STACK_BYTES].to_vec(),
        )
    };
    let first = answer(&client, request);
    let again = answer(&client, request);
    assert_eq!(first.0.len(), 30);
    // (Compared whole, not printed: 30 stacks are 847 KB.)
    assert!(
        again == first,
        "the repeat got other stacks than the first time"
    );
    // A new request draws anew, and so does the same request from another client (a learner
    // restarted, whose ids begin again).
    let next = answer(
        &client,
        SamplingRequest {
            request_id: 10,
            ..request
        },
    );
    assert_eq!(next.0.len(), 30);
    let other = service.client_builder().create().unwrap();
    assert_eq!(answer(&other, request).0.len(), 30);

    assert!(daemon.signal_and_wait(libc::SIGTERM).success());
    let out = run("storage-daemon", &["inspect", dir_s, "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sampled: u64 = j["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["sampled"].as_u64().unwrap())
        .sum();
    assert_eq!(sampled, 90, "three batches of 30 drawn");
    drop(other);
    drop(client);
    drop(node);
    drop(warm);
    proto::services::remove_stale_files(&prefix).unwrap();
}

#[test]
fn bad_configuration_is_one_line_and_starts_nothing() {
    let scratch = Scratch::new("daemon-bad");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let base = ["run", "--run-dir", dir_s, "--prefix", "bad"];
    for (extra, expect) in [
        (&["--method", "lsaa"][..], "unknown method `lsaa`"),
        (&["--capacity", "0"][..], "capacity"),
        (&["--m", "1.5"][..], "m (focus share)"),
        (&["--tau-a", "0"][..], "τa"),
        (&["--map", "nowhere"][..], "unknown map `nowhere`"),
        (&["--sampling", "best"][..], "unknown sampling rule `best`"),
        (&["--capacity", "ten"][..], "invalid value 'ten'"),
        (
            &["--compression-level", "40"][..],
            "compression level 40 is outside zstd's",
        ),
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let out = run("storage-daemon", &args);
        assert_one_line_error(&out, 2, expect, &format!("{extra:?}"));
        assert!(!dir.exists(), "{extra:?} created the run directory");
    }
    let out = run("storage-daemon", &["inspect", dir_s]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("no run directory"),
        "{err}"
    );
}

#[test]
fn a_foreign_snapshot_stops_the_daemon_and_is_left_alone() {
    let scratch = Scratch::new("daemon-foreign");
    let prefix = unique_prefix("daemon-foreign");
    let dir = scratch.path().join("run");
    std::fs::create_dir_all(&dir).unwrap();
    let foreign = b"these are not the goal states you are looking for";
    std::fs::write(dir.join("storage.snapshot"), foreign).unwrap();
    let log = scratch.path().join("daemon.log");
    let mut daemon = Process::start(
        "storage-daemon",
        &daemon_args(dir.to_str().unwrap(), &prefix),
        &log,
    );
    let status = daemon.wait_timeout(LONG).expect("the daemon stops");
    assert!(!status.success());
    let text = daemon.log();
    assert!(
        text.contains("storage.snapshot") && text.contains("not a goal-storage snapshot"),
        "{text}"
    );
    assert_eq!(
        std::fs::read(dir.join("storage.snapshot")).unwrap(),
        foreign
    );
    proto::services::remove_stale_files(&prefix).unwrap();
}

/// `storage-daemon bench` as a user runs it, small: two daemons (one restored from the first's
/// snapshot) hold 200 goal states of random play packed; what they hold and write is under a
/// fifth of the raw stacks, and every batch came back whole.
#[test]
fn the_daemon_bench_stores_real_goal_states_packed() {
    let args = "bench --capacity 200 --distinct 50 --requests 20 --busy-secs 1 --levels 1,3 --json";
    let out = run("storage-daemon", &args.split(' ').collect::<Vec<_>>());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    let raw = j["stacks_mb"].as_f64().unwrap();
    assert!((raw - 200.0 * STACK_BYTES as f64 / 1e6).abs() < 1e-9, "{j}");
    for key in ["stacks_packed_mb", "snapshot_mb"] {
        let mb = j[key].as_f64().unwrap();
        assert!(mb > 0.0 && mb * 5.0 < raw, "{key} {mb} of {raw}: {j}");
    }
    let levels: Vec<i64> = j["codec"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row["level"].as_i64().unwrap())
        .collect();
    assert_eq!(levels, [1, 3]);
    assert!(j["round_trip_ms"]["p50"].as_f64().unwrap() > 0.0, "{j}");
}

//! Two "hosts" on one machine, joined only by zenoh over loopback: the learner host's daemon,
//! learner and bridge on one iceoryx2 prefix, the actor host's bridge and actors on another
//! (two prefixes share no memory). The learner reaches its budget on the remote rollouts alone;
//! the actor host's bridge, killed with SIGKILL mid-run and started again, rejoins and the run
//! goes on; a wrong map, a wrong run and an unreachable endpoint each end a joining bridge with
//! one line.

use std::net::TcpListener;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use proto::rows::LearnerRow;
use tests::{Process, Scratch, run, unique_prefix, wait_for};

const LONG: Duration = Duration::from_secs(240);
const RUN_ID: &str = "00000000000b71d6";

/// A port nothing listens on now.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn learner_rows(dir: &Path) -> Vec<LearnerRow> {
    proto::rows::read(&dir.join("learner.csv")).unwrap_or_default()
}

/// The actor host's bridge with `extra` flags; its log at `log`.
fn actor_bridge(port: u16, prefix: &str, extra: &[&str], log: &Path) -> Process {
    let connect = format!("tcp/127.0.0.1:{port}");
    let mut args = vec![
        "actors",
        "--connect",
        &connect,
        "--prefix",
        prefix,
        "--map",
        "tiny-2n",
        "--actors",
        "2",
    ];
    args.extend(extra);
    Process::start("bridge", &args, log)
}

#[test]
fn actors_on_another_host_train_the_learner_through_zenoh() {
    let scratch = Scratch::new("bridge");
    let dir = scratch.path().join("run");
    let dir_s = dir.to_str().unwrap();
    let (here, there) = (unique_prefix("bridge-l"), unique_prefix("bridge-a"));
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let log = |name: &str| scratch.path().join(format!("{name}.log"));
    let common = [
        "run",
        "--run-dir",
        dir_s,
        "--prefix",
        &here,
        "--run-id",
        RUN_ID,
        "--map",
        "tiny-2n",
        "--method",
        "gdan",
    ];
    let mut daemon_args = common.to_vec();
    daemon_args.extend(["--warmup", "20", "--capacity", "500"]);
    let _daemon = Process::start("storage-daemon", &daemon_args, &log("daemon"));
    let mut learner_args = common.to_vec();
    learner_args.extend(["--updates", "200", "--checkpoint-every", "1000"]);
    let mut learner = Process::start("learner", &learner_args, &log("learner"));
    let learner_bridge = Process::start(
        "bridge",
        &[
            "learner", "--listen", &listen, "--prefix", &here, "--run-id", RUN_ID, "--map",
            "tiny-2n",
        ],
        &log("bridge-learner"),
    );

    // A wrong map, a wrong run and an endpoint nobody listens on: one line each, nothing joins.
    for (map, run_id, port, expect) in [
        (
            "studio",
            "0",
            port,
            "trains tiny-2n, this host was started for studio",
        ),
        (
            "tiny-2n",
            "00000000000000aa",
            port,
            "runs run 00000000000b71d6, not 00000000000000aa",
        ),
        (
            "tiny-2n",
            "0",
            free_port(),
            "no learner host answers at tcp/127.0.0.1:",
        ),
    ] {
        let connect = format!("tcp/127.0.0.1:{port}");
        let args = [
            "actors",
            "--connect",
            &connect,
            "--prefix",
            &there,
            "--map",
            map,
            "--run-id",
            run_id,
        ];
        let out = run("bridge", &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{expect}: {err}");
        assert!(
            err.contains(expect) && err.trim().lines().count() == 1,
            "expected one line with `{expect}`: {err}"
        );
    }
    // The learner host says whom it turned away, too.
    for expect in [
        "turned an actor host away: it was started for studio, this run trains tiny-2n",
        "turned an actor host away: it asked for run 00000000000000aa, this is run 00000000000b71d6",
    ] {
        wait_for(expect, LONG, || {
            learner_bridge.log().contains(expect).then_some(())
        });
    }

    let bridge = actor_bridge(port, &there, &[], &log("bridge-actors"));
    let announce: serde_json::Value = wait_for("the learner host's answer", LONG, || {
        bridge
            .log()
            .lines()
            .find(|l| l.starts_with('{'))
            .map(|l| serde_json::from_str(l).unwrap())
    });
    assert_eq!(announce["run_id"], RUN_ID);
    assert_eq!(announce["map"], "tiny-2n");
    let first = announce["first_actor_id"].as_u64().unwrap();
    let actors: Vec<Process> = (0..2)
        .map(|i| {
            let id = (first + i).to_string();
            Process::start(
                "actor",
                &[
                    "run",
                    "--prefix",
                    &there,
                    "--run-id",
                    RUN_ID,
                    "--map",
                    "tiny-2n",
                    "--actor-id",
                    &id,
                    "--method",
                    "gdan",
                ],
                &log(&format!("actor{i}")),
            )
        })
        .collect();

    // Training on remote rollouts: then the actor host's bridge is killed and started again.
    wait_for("50 updates", LONG, || {
        learner_rows(&dir)
            .last()
            .filter(|r| r.updates >= 50)
            .map(drop)
    });
    let mut bridge = bridge;
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(bridge.pid() as i32, libc::SIGKILL) };
    bridge
        .wait_timeout(LONG)
        .expect("the killed bridge is reaped");
    let before = learner_rows(&dir).last().unwrap().updates;
    let again = actor_bridge(port, &there, &["--run-id", RUN_ID], &log("bridge-again"));
    let status = learner.wait_timeout(LONG).unwrap_or_else(|| {
        let logs: Vec<String> = ["bridge-learner", "bridge-actors", "bridge-again", "actor0"]
            .iter()
            .map(|n| std::fs::read_to_string(log(n)).unwrap_or_default())
            .collect();
        panic!(
            "the learner did not reach its budget:\n{}",
            logs.join("\n----\n")
        )
    });
    assert!(status.success(), "{}", learner.log());
    let rows = learner_rows(&dir);
    let last = rows.last().unwrap();
    assert!(last.updates >= 200 && last.updates > before, "{last:?}");
    assert!(last.training_success >= 0.0);
    assert!(
        again
            .log()
            .contains("joined run 00000000000b71d6 on tiny-2n"),
        "{}",
        again.log()
    );
    let daemon_log = std::fs::read_to_string(log("daemon")).unwrap();
    assert!(daemon_log.contains("warm-up done"), "{daemon_log}");
    drop(actors);
}

/// The same through `deploy/run.sh`, as a user runs it: the learner host with `--actors 0
/// --listen`, the actor host with `--actors 2 --connect`. The learner host's run reaches its
/// budget on remote rollouts only (the actor host's bridge killed with SIGKILL on the way and
/// restarted by its supervisor) and its bridge counts the remote actors; the actor host stops
/// cleanly on SIGTERM. An actor host of another map, or given a learner host's flag, is
/// one line and starts nothing.
#[test]
fn two_run_sh_as_two_hosts() {
    let scratch = Scratch::new("bridge-run-sh");
    let dir = scratch.path().join("run");
    let bin = tests::bin_dir();
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let (here, there) = (unique_prefix("hosts-l"), unique_prefix("hosts-a"));
    let learner_host = learner_host(
        &["bash"],
        (&dir, &here, &listen, "400"),
        &[],
        &scratch.path().join("learner-host.log"),
    );
    wait_for("the learner host to listen", LONG, || {
        learner_host
            .log()
            .contains("[bridge]")
            .then_some(())
            .filter(|()| learner_host.log().contains("listening on tcp/127.0.0.1"))
    });
    for (extra, expect) in [
        (
            &["--map", "studio"][..],
            "trains tiny-2n, this host was started for studio",
        ),
        (
            &["--map", "tiny-2n", "--updates", "5"][..],
            "--updates belongs to the learner host",
        ),
    ] {
        let mut args = vec!["--bin-dir", &bin, "--connect", &listen, "--prefix", &there];
        args.extend(extra);
        let out = tests::run_script(&args);
        tests::assert_one_line_error(&out, 2, expect, expect);
    }
    let mut actor_host = start_script(
        &["bash"],
        &actor_host_args(&bin, &listen, &there, &[]),
        &scratch.path().join("actor-host.log"),
    );
    // Once the remote actors train the learner, the actor host's bridge is killed with SIGKILL:
    // its supervisor starts it again and the run goes on to its budget.
    wait_for("remote updates", LONG, || {
        learner_rows(&dir)
            .last()
            .filter(|r| r.updates >= 100)
            .map(drop)
    });
    let pattern = format!("bridge actors --connect {listen} --prefix {there}");
    let killed = Command::new("pkill")
        .args(["-KILL", "-f", &pattern])
        .status()
        .unwrap();
    assert!(killed.success(), "no bridge of the actor host to kill");
    wait_for("the bridge's restart", LONG, || {
        actor_host
            .log()
            .contains("[run] the bridge exited with")
            .then_some(())
    });
    let mut learner_host = learner_host;
    let status = learner_host
        .wait_timeout(LONG)
        .expect("the learner host finishes");
    let log = learner_host.log();
    assert!(status.success(), "{log}\n{}", actor_host.log());
    assert!(log.contains("update budget reached"), "{log}");
    assert!(
        log.lines()
            .any(|l| l.starts_with("[bridge]")
                && l.contains("2 remote actor(s) so far, 0 on this host")),
        "{log}"
    );
    assert!(
        log.lines().any(|l| l.starts_with("[learner]")
            && l.contains("updates/s")
            && l.ends_with("0 local + 2 remote actors")),
        "{log}"
    );
    // The two remote actors take turns: in a 10 s interval neither sent three times as many
    // rollouts as the other (one actor's went nine times in ten before the bridge sent them
    // in turn).
    let fair = log
        .lines()
        .filter_map(|l| {
            l.split_once("rollouts by actor: ")
                .map(|(_, counts)| counts)
        })
        .filter_map(|counts| {
            let n: Vec<u64> = counts
                .split(", ")
                .filter_map(|c| c.split_once(": ")?.1.parse().ok())
                .collect();
            (n.len() == 2).then(|| (n[0].min(n[1]), n[0].max(n[1])))
        })
        .any(|(fewer, more)| more >= 20 && 3 * fewer >= more);
    assert!(fair, "{log}");
    let rows = learner_rows(&dir);
    assert!(rows.last().unwrap().updates >= 400, "{rows:?}");
    let hosts = actor_host.log();
    assert!(
        hosts.contains("[run] actor host of run") && hosts.contains("(gdan on tiny-2n)"),
        "{hosts}"
    );
    assert!(
        hosts.contains("[actor 0]") && hosts.contains("[actor 1]"),
        "{hosts}"
    );
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(actor_host.pid() as i32, libc::SIGTERM) };
    let stopped = actor_host.wait_timeout(LONG).expect("the actor host stops");
    assert_eq!(stopped.code(), Some(130), "{}", actor_host.log());
}

/// `deploy/run.sh` with `args`, run by `program` (bash, or `ip netns exec NS bash`).
fn start_script(program: &[&str], args: &[&str], log: &Path) -> Process {
    let script = tests::run_script_path();
    let mut all = program[1..].to_vec();
    all.push(script.to_str().unwrap());
    all.extend(args);
    Process::start_program(Path::new(program[0]), &all, log)
}

/// A learner host's `run.sh` (gdan on tiny-2n, no local actors, listening at `listen`, up to
/// `updates`) with `extra` flags, run by `program`.
fn learner_host(
    program: &[&str],
    (dir, prefix, listen, updates): (&Path, &str, &str, &str),
    extra: &[&str],
    log: &Path,
) -> Process {
    let bin = tests::bin_dir();
    let mut args = vec![
        "--bin-dir",
        &bin,
        "--run-dir",
        dir.to_str().unwrap(),
        "--prefix",
        prefix,
        "--map",
        "tiny-2n",
        "--method",
        "gdan",
        "--actors",
        "0",
        "--listen",
        listen,
        "--updates",
        updates,
        "--warmup",
        "20",
        "--capacity",
        "500",
        "--checkpoint-every",
        "1000",
        "--eval-episodes",
        "10",
        "--no-dashboard",
    ];
    args.extend(extra);
    start_script(program, &args, log)
}

/// An actor host's `run.sh` args: 2 actors on tiny-2n joined to `connect`, with `extra`.
fn actor_host_args<'a>(
    bin: &'a str,
    connect: &'a str,
    prefix: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "--bin-dir",
        bin,
        "--map",
        "tiny-2n",
        "--actors",
        "2",
        "--connect",
        connect,
        "--prefix",
        prefix,
    ];
    args.extend(extra);
    args
}

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/tls")
        .join(name)
        .to_str()
        .unwrap()
        .to_string()
}

/// Both hosts' run.sh over TLS with user/password authentication (the test certificates of
/// tests/fixtures/tls): the learner host reaches its budget on the remote rollouts. An actor
/// host with a wrong password, or without the authority that signed the learner host's
/// certificate, is refused with one line; so is a learner host with TLS flags but a tcp/
/// endpoint, or a certificate file that is not there.
#[test]
fn hosts_join_over_tls_with_a_password() {
    let scratch = Scratch::new("bridge-tls");
    let dir = scratch.path().join("run");
    let bin = tests::bin_dir();
    let port = free_port();
    let listen = format!("tls/127.0.0.1:{port}");
    let (here, there) = (unique_prefix("tls-l"), unique_prefix("tls-a"));
    let file = |name: &str, text: &str| {
        let path = scratch.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_string()
    };
    let users = file("users", "host-b:a long secret\nhost-c:another\n");
    let (good, bad) = (file("good", "a long secret\n"), file("bad", "a guess\n"));
    let (cert, key, ca) = (
        fixture("learner.pem"),
        fixture("learner-key.pem"),
        fixture("ca.pem"),
    );
    let secure = [
        "--tls-certificate",
        &cert,
        "--tls-private-key",
        &key,
        "--users-file",
        &users,
    ];

    // A learner host whose flags do not fit starts nothing.
    let tcp = format!("tcp/127.0.0.1:{port}");
    let missing = scratch.path().join("nothing.pem");
    for (listen, extra, expect) in [
        (
            &tcp,
            &secure[..],
            "--tls-certificate is for a tls/ endpoint, not --listen tcp/",
        ),
        (
            &listen,
            &secure[4..],
            "needs --tls-certificate and --tls-private-key",
        ),
        (
            &listen,
            &[
                "--tls-certificate",
                missing.to_str().unwrap(),
                "--tls-private-key",
                &key,
            ][..],
            "nothing.pem: No such file",
        ),
        (
            &listen,
            &["--user", "x"][..],
            "--user belongs to an actor host",
        ),
    ] {
        let mut args = vec![
            "--bin-dir",
            &bin,
            "--map",
            "tiny-2n",
            "--actors",
            "0",
            "--listen",
            listen,
        ];
        args.extend(extra);
        tests::assert_one_line_error(&tests::run_script(&args), 2, expect, expect);
    }

    let mut learner = learner_host(
        &["bash"],
        (&dir, &here, &listen, "150"),
        &secure,
        &scratch.path().join("learner-host.log"),
    );
    wait_for("the learner host to listen", LONG, || {
        learner
            .log()
            .contains("listening on tls/127.0.0.1")
            .then_some(())
    });
    for (extra, expect) in [
        (
            &[
                "--tls-root-ca",
                &ca,
                "--user",
                "host-b",
                "--password-file",
                &bad,
            ][..],
            "and --user with its password in its --users-file?",
        ),
        (
            &["--user", "host-b", "--password-file", &good][..],
            "its certificate signed by --tls-root-ca",
        ),
        (&["--tls-root-ca", &ca][..], "and no --users-file there?"),
    ] {
        let out = tests::run_script(&actor_host_args(&bin, &listen, &there, extra));
        tests::assert_one_line_error(&out, 2, expect, expect);
    }
    let args = actor_host_args(
        &bin,
        &listen,
        &there,
        &[
            "--tls-root-ca",
            &ca,
            "--user",
            "host-b",
            "--password-file",
            &good,
        ],
    );
    let mut actors = start_script(&["bash"], &args, &scratch.path().join("actor-host.log"));
    let status = learner
        .wait_timeout(LONG)
        .expect("the learner host finishes");
    let log = learner.log();
    assert!(status.success(), "{log}\n{}", actors.log());
    assert!(log.contains("update budget reached"), "{log}");
    assert!(learner_rows(&dir).last().unwrap().updates >= 150);
    assert!(actors.log().contains("joined run"), "{}", actors.log());
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(actors.pid() as i32, libc::SIGTERM) };
    let stopped = actors.wait_timeout(LONG).expect("the actor host stops");
    assert_eq!(stopped.code(), Some(130), "{}", actors.log());
}

/// Two network namespaces joined by a veth pair: the learner host at 10.77.0.1, the actor host
/// at 10.77.0.2. Deleted (with the pair) when dropped.
struct Namespaces {
    learner: String,
    actors: String,
}

fn ip(args: &[&str]) -> Result<String, String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Namespaces {
    /// Makes them, or says why it cannot (not root, no `ip`, a kernel without namespaces).
    fn new() -> Result<Namespaces, String> {
        let tag = std::process::id();
        let ns = Namespaces {
            learner: format!("lsa-{tag}-l"),
            actors: format!("lsa-{tag}-a"),
        };
        ip(&["netns", "add", &ns.learner])?;
        ip(&["netns", "add", &ns.actors])?;
        let (l, a) = (format!("lsa{tag}l"), format!("lsa{tag}a"));
        ip(&[
            "link",
            "add",
            &l,
            "netns",
            &ns.learner,
            "type",
            "veth",
            "peer",
            "name",
            &a,
            "netns",
            &ns.actors,
        ])?;
        for (name, dev, addr) in [
            (&ns.learner, &l, "10.77.0.1/24"),
            (&ns.actors, &a, "10.77.0.2/24"),
        ] {
            ip(&["-n", name, "addr", "add", addr, "dev", dev])?;
            ip(&["-n", name, "link", "set", dev, "up"])?;
            ip(&["-n", name, "link", "set", "lo", "up"])?;
        }
        Ok(ns)
    }

    /// Bytes the actor host's end of the pair has received.
    fn received(&self) -> u64 {
        let dev = format!("lsa{}a", std::process::id());
        let json = ip(&["-n", &self.actors, "-j", "-s", "link", "show", &dev]).unwrap();
        let links: serde_json::Value = serde_json::from_str(&json).unwrap();
        links[0]["stats64"]["rx"]["bytes"].as_u64().unwrap()
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        for name in [&self.learner, &self.actors] {
            let _ = ip(&["netns", "del", name]);
        }
    }
}

/// The two hosts' run.sh in two network namespaces, so their traffic crosses a real network
/// stack (a veth pair) and not loopback: the learner host reaches its budget on the remote
/// rollouts, and the weights (3 MB a version) are seen crossing the pair. Where namespaces
/// cannot be made (it takes root), the test says so and checks nothing.
#[test]
fn hosts_in_two_network_namespaces() {
    let ns = match Namespaces::new() {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("skipped: no network namespaces here ({why})");
            return;
        }
    };
    let scratch = Scratch::new("bridge-netns");
    let dir = scratch.path().join("run");
    let bin = tests::bin_dir();
    let listen = "tcp/10.77.0.1:7447";
    let (here, there) = (unique_prefix("ns-l"), unique_prefix("ns-a"));
    let mut learner = learner_host(
        &["ip", "netns", "exec", &ns.learner, "bash"],
        (&dir, &here, listen, "150"),
        &[],
        &scratch.path().join("learner-host.log"),
    );
    wait_for("the learner host to listen", LONG, || {
        learner
            .log()
            .contains("listening on tcp/10.77.0.1")
            .then_some(())
    });
    let before = ns.received();
    let mut actors = start_script(
        &["ip", "netns", "exec", &ns.actors, "bash"],
        &actor_host_args(&bin, listen, &there, &[]),
        &scratch.path().join("actor-host.log"),
    );
    let status = learner
        .wait_timeout(LONG)
        .expect("the learner host finishes");
    let log = learner.log();
    assert!(status.success(), "{log}\n{}", actors.log());
    assert!(log.contains("update budget reached"), "{log}");
    assert!(learner_rows(&dir).last().unwrap().updates >= 150);
    let received = ns.received() - before;
    assert!(received > 3_000_000, "{received} bytes crossed the pair");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(actors.pid() as i32, libc::SIGTERM) };
    let stopped = actors.wait_timeout(LONG).expect("the actor host stops");
    assert_eq!(stopped.code(), Some(130), "{}", actors.log());
}

/// `bridge bench` measures both paths (no speed is asserted: only that each leg ran and that
/// MB/s is rollouts/s times a rollout's size on the wire, its 312-byte head and 4 stacks of
/// 16 × 42 × 42 bytes).
#[test]
fn the_bridge_bench_measures_both_paths() {
    let out = run(
        "bridge",
        &[
            "bench",
            "--seconds",
            "0.5",
            "--steps",
            "4",
            "--rounds",
            "2",
            "--json",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rollouts = report["rollouts"].as_array().unwrap();
    let paths: Vec<&str> = rollouts
        .iter()
        .map(|l| l["path"].as_str().unwrap())
        .collect();
    assert_eq!(paths, ["iceoryx2", "bridge"]);
    for leg in rollouts {
        assert_eq!(leg["steps"], 4);
        let per_s = leg["per_s"].as_f64().unwrap();
        assert!(per_s > 0.0, "{leg}");
        let wire = (312 + 4 * 16 * 42 * 42) as f64;
        let mb = leg["mb_per_s"].as_f64().unwrap();
        assert!(
            (mb - per_s * wire / 1e6).abs() < 1e-6 * mb.max(1.0),
            "{leg}"
        );
    }
    let weights = report["weights"].as_array().unwrap();
    assert_eq!(weights.len(), 2);
    for leg in weights {
        assert_eq!(leg["rounds"], 2);
        assert_eq!(leg["floats"], 816_616);
        let (p50, max) = (
            leg["p50_ms"].as_f64().unwrap(),
            leg["max_ms"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p50 <= max, "{leg}");
    }
}

//! The live page (`deploy/dashboard.sh`, the `dashboard` binary) over HTTP, on a made-up run
//! directory: its routes, and its event stream, which carries the rows there are and then
//! the rows appended while a client listens.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use tests::{Process, Scratch, assert_one_line_error, run, wait_for};

const LONG: Duration = Duration::from_secs(60);

/// A run directory with one row in each CSV file and a run.json.
fn made_up_run(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("run.json"),
        "{\"map\": \"studio-2n2h\", \"method\": \"gdan\", \"seed\": 3}\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("learner.csv"),
        "unix_time,updates,episodes_per_s,loss_value\n1.0,100,12.5,0.75\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("storage.csv"),
        "unix_time,learner_updates,goal_states,target,name,stored,storage_share,\
         sampling_ratio,querying_ratio,richness,success_rate,focused\n\
         1.0,100,3,0,Card,3,1.0,1.0,1.0,1.0,0.5,none\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("eval.csv"),
        "updates,episodes,success_rate,ci_low,ci_high,sr_Card,v_Card\n100,500,0.2,0.17,0.24,0.2,\n",
    )
    .unwrap();
}

/// The page's URL, from the first line it prints.
fn url_of(page: &Process) -> String {
    wait_for("the dashboard's URL", LONG, || {
        let log = page.log();
        let line = log.lines().find(|l| l.starts_with("dashboard: http://"))?;
        Some(
            line["dashboard: http://".len()..]
                .trim_end_matches('/')
                .to_string(),
        )
    })
}

/// `GET path` on `addr`: the status line and the body.
fn get(addr: &str, path: &str) -> (String, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    stream.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (
        head.lines().next().unwrap_or_default().to_string(),
        body.to_string(),
    )
}

/// Reads the event stream until `needle` has come, or fails after `LONG`.
fn read_until(stream: &mut TcpStream, seen: &mut String, needle: &str) {
    let start = Instant::now();
    let mut buffer = [0u8; 4096];
    while !seen.contains(needle) {
        assert!(
            start.elapsed() < LONG,
            "no `{needle}` in the stream: {seen}"
        );
        match stream.read(&mut buffer) {
            Ok(0) => panic!("the stream ended: {seen}"),
            Ok(n) => seen.push_str(&String::from_utf8_lossy(&buffer[..n])),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("{e}"),
        }
    }
}

#[test]
fn the_page_serves_its_routes_and_streams_rows_as_they_are_appended() {
    let scratch = Scratch::new("dashboard");
    let dir = scratch.path().join("gdan-seed3");
    made_up_run(&dir);
    // A second run beside it, with its evaluation only (as a copied-in run may be).
    let other = scratch.path().join("lsa-seed3");
    made_up_run(&other);
    std::fs::remove_file(other.join("learner.csv")).unwrap();
    std::fs::remove_file(other.join("storage.csv")).unwrap();
    let page = Process::start(
        "dashboard",
        &[
            dir.to_str().unwrap(),
            other.to_str().unwrap(),
            "--port",
            "0",
        ],
        &scratch.path().join("dashboard.log"),
    );
    let addr = url_of(&page);
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");

    let (status, body) = get(&addr, "/");
    assert!(status.contains("200"), "{status}");
    assert!(
        body.contains("<canvas") || body.contains("EventSource"),
        "{body}"
    );
    assert!(
        !body.contains("http://") && !body.contains("https://"),
        "no network at view time"
    );
    let (status, body) = get(&addr, "/runs");
    assert!(status.contains("200"), "{status}");
    let runs: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(runs[0]["name"], "gdan-seed3");
    assert_eq!(runs[0]["label"], "studio-2n2h · gdan · seed 3");
    assert_eq!(runs[1]["name"], "lsa-seed3");
    let (status, _) = get(&addr, "/nothing-here");
    assert!(status.contains("404"), "{status}");

    let mut stream = TcpStream::connect(&addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    write!(
        stream,
        "GET /events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
    )
    .unwrap();
    let mut seen = String::new();
    // What the files hold already: every file, from its start.
    read_until(&mut stream, &mut seen, "{\"run\":1,\"file\":\"eval.csv\"");
    assert!(seen.contains("text/event-stream"), "{seen}");
    assert!(seen.contains("event: rows"), "{seen}");
    assert!(
        seen.contains("[\"1.0\",\"100\",\"12.5\",\"0.75\"]"),
        "{seen}"
    );
    assert!(seen.contains("\"reset\":true"), "{seen}");
    // A row appended while the client listens arrives, alone and not as a reset.
    let before = seen.len();
    let mut csv = std::fs::OpenOptions::new()
        .append(true)
        .open(dir.join("learner.csv"))
        .unwrap();
    csv.write_all(b"6.0,200,13.5,0.5\n").unwrap();
    read_until(&mut stream, &mut seen, "[\"6.0\",\"200\",\"13.5\",\"0.5\"]");
    let new = &seen[before..];
    assert!(new.contains("\"reset\":false"), "{new}");
    assert!(
        !new.contains("\"100\""),
        "old rows are not sent again: {new}"
    );
}

#[test]
fn a_bad_run_directory_or_a_busy_port_is_one_line() {
    let scratch = Scratch::new("dashboard-bad");
    let empty = scratch.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = run("dashboard", &[empty.to_str().unwrap(), "--port", "0"]);
    assert_one_line_error(&out, 2, "is not a run directory", "an empty folder");
    let out = run("dashboard", &["/nonexistent/run", "--port", "0"]);
    assert_one_line_error(&out, 2, "is not a directory", "a missing folder");

    let dir = scratch.path().join("run");
    made_up_run(&dir);
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = run("dashboard", &[dir.to_str().unwrap(), "--port", &port]);
    assert_one_line_error(&out, 2, "choose another with --port", "a busy port");
}

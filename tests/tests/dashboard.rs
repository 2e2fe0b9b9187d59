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

/// Debian's Chromium, where this machine has it. CI installs it and sets
/// `LSA_BROWSER_TESTS=required`, so there a missing browser fails the test; elsewhere the test
/// says it was skipped.
fn chromium() -> Option<&'static str> {
    let found = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).exists());
    if found.is_none() {
        let required = std::env::var("LSA_BROWSER_TESTS").is_ok_and(|v| v == "required");
        assert!(
            !required,
            "LSA_BROWSER_TESTS=required, but no chromium is installed"
        );
        eprintln!("skipped: no chromium here (apt-get install chromium runs this test)");
    }
    found
}

/// `chromium --headless` on `url` after `budget_ms` of the page's time: the DOM it ends with,
/// and a screenshot at `png`.
fn headless(browser: &str, url: &str, png: &Path, budget_ms: u32) -> String {
    let profile = png.with_extension("profile");
    let common = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ];
    let budget = format!("--virtual-time-budget={budget_ms}");
    let with_profile = |extra: &[&str]| {
        // A hung browser fails the test instead of holding it.
        let out = std::process::Command::new("timeout")
            .args(["120", browser])
            .args(common)
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg(&budget)
            .args(extra)
            .arg(url)
            .output()
            .expect("start chromium");
        assert!(
            out.status.success(),
            "chromium: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let shot = format!("--screenshot={}", png.display());
    with_profile(&["--window-size=1700,2300", &shot]);
    with_profile(&["--dump-dom"])
}

/// The rows of the fixture's `file` (a real run's first rows): the header, then `n` rows made
/// from them, the update column (`column`) stepped by `step` past the fixture's last row so
/// that a long run's rows keep growing; storage.csv rows come as one report of all targets.
fn rows_of(file: &str, column: &str, n: usize, step: u64) -> String {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/short-run")
        .join(file);
    let text = std::fs::read_to_string(fixture).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let at = header.split(',').position(|c| c == column).unwrap();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    // storage.csv: every row of one report shares its update count.
    let per_report = rows.iter().filter(|r| r[at] == rows[0][at]).count();
    let mut out = format!("{header}\n");
    for i in 0..n {
        let mut row = rows[(i * per_report) % rows.len()..][..per_report].to_vec();
        for r in &mut row {
            let base: u64 = r[at].parse().unwrap();
            r[at] = (base + step * (i / (rows.len() / per_report)) as u64).to_string();
            out.push_str(&r.join(","));
            out.push('\n');
        }
    }
    out
}

/// Every chart draws with 0, 1, 2 and many rows: the live page of four made-up runs of those
/// sizes (from the first rows of a real run), in headless Chromium. Each canvas says what it
/// drew (`data-drawn`: `empty` or its point count; `error: …` if its drawing threw); none may
/// have thrown, each run shows its "N updates" line, and a single evaluation's x axis is not
/// 5000 … 5001.
#[test]
fn every_chart_draws_with_no_one_two_and_many_rows() {
    let Some(browser) = chromium() else {
        return;
    };
    let scratch = Scratch::new("dashboard-sizes");
    let sizes = [("none", 0), ("one", 1), ("two", 2), ("many", 400)];
    let mut dirs = Vec::new();
    for (name, n) in sizes {
        let dir = scratch.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/short-run");
        std::fs::copy(fixture.join("run.json"), dir.join("run.json")).unwrap();
        let files = [
            ("learner.csv", "updates", n, 200),
            ("storage.csv", "learner_updates", n, 200),
            ("eval.csv", "updates", n.min(40), 5_000),
        ];
        for (file, column, rows, step) in files {
            std::fs::write(dir.join(file), rows_of(file, column, rows, step)).unwrap();
        }
        dirs.push(dir.to_str().unwrap().to_string());
    }
    let mut args: Vec<&str> = dirs.iter().map(String::as_str).collect();
    args.extend(["--port", "0"]);
    let page = Process::start("dashboard", &args, &scratch.path().join("dashboard.log"));
    let url = format!("http://{}/?once", url_of(&page));
    let dom = headless(browser, &url, &scratch.path().join("page.png"), 8_000);

    let drawn: Vec<&str> = dom
        .split("data-drawn=\"")
        .skip(1)
        .map(|rest| &rest[..rest.find('"').unwrap()])
        .collect();
    assert!(
        dom.contains("data-loaded=\"yes\""),
        "the rows never came:\n{dom}"
    );
    let charts = drawn.len() / sizes.len();
    assert!(
        charts >= 8 && drawn.len() == charts * sizes.len(),
        "{drawn:?}\n{dom}"
    );
    assert!(!drawn.iter().any(|d| d.starts_with("error")), "{drawn:?}");
    let (none, rest) = drawn.split_at(charts);
    assert!(none.iter().all(|d| *d == "empty"), "no rows: {none:?}");
    for (run, got) in rest.chunks(charts).enumerate() {
        let empty: Vec<_> = got.iter().filter(|d| **d == "empty").collect();
        // Sample richness is NaN until a target is sampled; every other chart has points.
        assert!(empty.len() <= 1, "run {}: {got:?}", run + 1);
    }
    for status in ["0 updates", "72 updates", "256 updates"] {
        assert!(
            dom.contains(&format!(">{status}<")),
            "no `{status}` line:\n{dom}"
        );
    }
    assert!(
        dom.contains("data-xrange=\"4500,5500\""),
        "one evaluation's axis:\n{dom}"
    );
}

//! `deploy/dashboard.sh RUN_DIR... [--port P]`: a live page of one or more runs on 127.0.0.1.
//!
//! The page ([`PAGE`], one HTML file compiled into the binary: no CDN, no network at view time)
//! draws its own charts on canvases: per run, the training success rate per target, the L-SA
//! diagnostics (storage share, sampling and querying ratios, richness), the learner's speed
//! and losses, each checkpoint's greedy success and the latest evaluation's table. It gets the
//! data from `/events`, a server-sent-events stream that tails the runs' CSV files: on connect
//! every row so far, then each complete row as it is appended (a file that shrinks, as when
//! an older file gains columns, is sent again whole). So it works for running, finished and
//! copied-in runs alike; nothing but the files is read.
//!
//! Routes: `/` the page, `/runs` the runs as JSON, `/events` the stream.

use std::convert::Infallible;
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::PathBuf;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::http::Uri;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Json};
use axum::routing::get;
use proto::manifest::manifest_path;
use proto::run_files::{EVAL_CSV, LEARNER_CSV, STORAGE_CSV};
use report::tail::{Chunk, Tail};
use serde::Serialize;
use tokio_stream::wrappers::ReceiverStream;

/// The page.
pub const PAGE: &str = include_str!("dashboard.html");
/// The files tailed, in the order the page is told about them.
pub const FILES: [&str; 3] = [STORAGE_CSV, LEARNER_CSV, EVAL_CSV];
/// How often the files are looked at for new rows.
const TAIL_EVERY: Duration = Duration::from_millis(1000);
/// Ports tried after a busy one when the next free one is wanted.
const PORTS_TRIED: u16 = 50;

/// A run the page shows.
#[derive(Debug, Clone, Serialize)]
pub struct Watched {
    /// Its name on the page: the run directory's last component.
    pub name: String,
    /// The run directory.
    pub dir: PathBuf,
    /// Its map, method and seed from `run.json`, when it has one.
    pub label: String,
}

/// The runs `dirs`, each checked to be a run directory: a folder with `run.json` or one of
/// the CSV files. The error is one line naming the first that is not.
pub fn watch(dirs: &[PathBuf]) -> Result<Vec<Watched>, String> {
    if dirs.is_empty() {
        return Err("name at least one run directory".to_string());
    }
    dirs.iter()
        .map(|dir| {
            let has = |f: &str| dir.join(f).is_file();
            if !dir.is_dir() {
                return Err(format!("{} is not a directory", dir.display()));
            }
            if !manifest_path(dir).is_file() && !FILES.iter().any(|f| has(f)) {
                return Err(format!(
                    "{} is not a run directory (no run.json, {}, {} or {})",
                    dir.display(),
                    FILES[0],
                    FILES[1],
                    FILES[2]
                ));
            }
            // Read loosely, so runs of any version (and copied-in ones) are labelled.
            let manifest: serde_json::Value = std::fs::read_to_string(manifest_path(dir))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_default();
            let label = match (&manifest["map"], &manifest["method"], &manifest["seed"]) {
                (serde_json::Value::String(map), serde_json::Value::String(method), seed) => {
                    format!("{map} · {method} · seed {seed}")
                }
                _ => String::new(),
            };
            let name = dir
                .canonicalize()
                .ok()
                .and_then(|d| d.file_name().map(|n| n.to_string_lossy().to_string()))
                .unwrap_or_else(|| dir.display().to_string());
            Ok(Watched {
                name,
                dir: dir.clone(),
                label,
            })
        })
        .collect()
}

/// A listener on 127.0.0.1:`port`; when it is busy, with `next_free` the first free one of the
/// following ports, and otherwise a one-line error.
pub fn bind(port: u16, next_free: bool) -> Result<TcpListener, String> {
    let tries = if next_free { PORTS_TRIED } else { 1 };
    let mut last = None;
    for p in (0..tries).filter_map(|k| port.checked_add(k)) {
        match TcpListener::bind(SocketAddr::from((Ipv4Addr::LOCALHOST, p))) {
            Ok(listener) => return Ok(listener),
            Err(e) => last = Some((p, e)),
        }
    }
    Err(match last {
        Some((p, e)) if tries == 1 => {
            format!("cannot listen on 127.0.0.1:{p}: {e} (choose another with --port)")
        }
        Some((p, e)) => format!("no free port from {port} to {p}: {e}"),
        None => format!("no port from {port}"),
    })
}

/// New rows of one CSV file, as the page gets them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rows {
    /// Index of the run in `/runs`.
    pub run: usize,
    /// The file's name.
    pub file: &'static str,
    /// Whether these rows replace what was sent of the file before (from its start).
    pub reset: bool,
    /// Its header.
    pub header: Vec<String>,
    /// The new complete rows.
    pub rows: Vec<Vec<String>>,
}

/// Sends every run's rows so far, then a `loaded` event, and then (unless `once`, which ends the
/// stream there) every second the new rows, until the page goes.
async fn tail(
    runs: Vec<Watched>,
    tx: tokio::sync::mpsc::Sender<Result<Event, Infallible>>,
    once: bool,
) {
    let mut tails: Vec<Vec<Tail>> = runs
        .iter()
        .map(|_| FILES.iter().map(|_| Tail::default()).collect())
        .collect();
    let mut loaded = false;
    loop {
        for (run, watched) in runs.iter().enumerate() {
            for (k, file) in FILES.iter().enumerate() {
                let path = watched.dir.join(file);
                let Some(Chunk {
                    reset,
                    header,
                    rows,
                }) = tails[run][k].read(&path)
                else {
                    continue;
                };
                let rows = Rows {
                    run,
                    file,
                    reset,
                    header,
                    rows,
                };
                let data = serde_json::to_string(&rows).expect("strings serialise");
                if tx
                    .send(Ok(Event::default().event("rows").data(data)))
                    .await
                    .is_err()
                {
                    return;
                }
            }
        }
        if !std::mem::replace(&mut loaded, true) {
            let sent = tx.send(Ok(Event::default().event("loaded").data(""))).await;
            if once || sent.is_err() {
                return;
            }
        }
        tokio::time::sleep(TAIL_EVERY).await;
    }
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn list(State(runs): State<Vec<Watched>>) -> Json<Vec<Watched>> {
    Json(runs)
}

/// The event stream; `/events?once` ends after the rows there are (what a headless browser
/// reads the page with: an open stream never lets its page go quiet).
async fn events(State(runs): State<Vec<Watched>>, uri: Uri) -> impl IntoResponse {
    let once = uri
        .query()
        .is_some_and(|q| q.split('&').any(|p| p == "once"));
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tokio::spawn(tail(runs, tx, once));
    Sse::new(ReceiverStream::new(rx)).keep_alive(KeepAlive::default())
}

/// The routes over `runs`.
pub fn app(runs: Vec<Watched>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/runs", get(list))
        .route("/events", get(events))
        .with_state(runs)
}

/// Serves the page of `runs` on `listener` until the process is stopped.
pub fn serve(listener: TcpListener, runs: Vec<Watched>) -> std::io::Result<()> {
    listener.set_nonblocking(true)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        axum::serve(listener, app(runs)).await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A busy port is one line without `next_free`, and the next port with it.
    #[test]
    fn a_busy_port_is_refused_or_skipped() {
        let taken = bind(0, false).unwrap();
        let port = taken.local_addr().unwrap().port();
        let err = bind(port, false).unwrap_err();
        assert!(
            err.contains(&format!("127.0.0.1:{port}")) && !err.contains('\n'),
            "{err}"
        );
        let next = bind(port, true).unwrap();
        assert_ne!(next.local_addr().unwrap().port(), port);
    }
}

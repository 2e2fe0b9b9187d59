//! Where the supervisor's lines go: stdout and, once a run directory is known, that run's
//! `run.log` (appended across resumes, each start and stop marked with the time).
//!
//! Nothing here may stop the run. People keep a log with `deploy/run.sh | tee run.log`; a
//! Ctrl-C in that terminal kills `tee` at once with the rest of the foreground group, and every
//! later write to stdout fails with EPIPE (Rust ignores SIGPIPE, so no signal comes). `println!`
//! panics on that error, which would end the supervisor in the middle of its clean stop. So
//! every line goes through [`line`], which drops stdout after its first failed write and keeps
//! writing `run.log`, and the clean stop (checkpoint, snapshot, evaluation, figures) goes on.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::clock::utc_now;

/// The run's log file, once [`open_run_log`] has opened it.
static RUN_LOG: Mutex<Option<File>> = Mutex::new(None);
/// Set at stdout's first failed write: a closed pipe stays closed.
static STDOUT_GONE: AtomicBool = AtomicBool::new(false);

/// The run log's name in the run directory.
pub const RUN_LOG_FILE: &str = "run.log";

/// Writes `text` and a newline to stdout (while it takes writes) and to the run log (once
/// open), as one write each so that lines of several threads do not interleave.
pub fn line(text: &str) {
    let bytes = with_newline(text);
    if !STDOUT_GONE.load(Ordering::Relaxed) {
        let mut out = std::io::stdout().lock();
        if out.write_all(&bytes).and_then(|()| out.flush()).is_err() {
            STDOUT_GONE.store(true, Ordering::Relaxed);
        }
    }
    to_run_log(&bytes);
}

fn with_newline(text: &str) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(text.len() + 1);
    bytes.extend_from_slice(text.as_bytes());
    bytes.push(b'\n');
    bytes
}

/// Appends `bytes` to the run log, once it is open, in one write.
fn to_run_log(bytes: &[u8]) {
    if let Some(file) = RUN_LOG.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
        // A full disk must not stop the run either; the run itself reports it.
        let _ = file.write_all(bytes);
    }
}

/// Opens `dir/run.log` for appending (made if missing) and writes the start line, `started`
/// followed by `what`.
pub fn open_run_log(dir: &Path, what: &str) -> std::io::Result<()> {
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(RUN_LOG_FILE))?;
    *RUN_LOG.lock().unwrap_or_else(|e| e.into_inner()) = Some(file);
    line(&format!("[run] ==== started {} · {what}", utc_now()));
    Ok(())
}

/// Writes the stop line (`how` the run ended) to both and closes the run log.
pub fn close_run_log(how: &str) {
    line(&format!("[run] ==== stopped {} · {how}", utc_now()));
    RUN_LOG.lock().unwrap_or_else(|e| e.into_inner()).take();
}

/// Writes `text` to stderr (ignoring a closed one, as [`line`] does stdout) and to the run log.
pub fn error(text: &str) {
    let bytes = with_newline(text);
    let _ = std::io::stderr().lock().write_all(&bytes);
    to_run_log(&bytes);
}

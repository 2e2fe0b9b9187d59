//! Helpers for the end-to-end tests in `tests/`: finding (and, once per test binary, building)
//! the project's binaries, and scratch directories that clean up after themselves.
//!
//! Cargo gives an integration test the path of its own package's binaries only, so the
//! binaries of the packages in `PACKAGES` are built here with the same profile
//! the tests run under, then taken from the workspace's target directory.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn target_dir() -> PathBuf {
    // tests/<profile>/deps/<test binary>: the binaries sit in <profile>.
    let exe = std::env::current_exe().expect("test binary path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

/// The packages whose binaries the tests start.
const PACKAGES: [&str; 4] = ["actor", "storage-daemon", "learner", "deploy"];

fn build_once() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
        let release = target_dir().file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(cargo);
        // The set and the way of deploy/build.sh, so the scripts reuse this build. Without the
        // variables cargo sets for a test: `ring`'s build script tracks CARGO_MANIFEST_DIR, and
        // this test's value (tests/) would make the next build compile it and the TLS crates
        // after it again.
        for (key, _) in std::env::vars_os() {
            let key = key.to_string_lossy();
            let set_for_tests = ["CARGO_PKG_", "CARGO_BIN_EXE_", "CARGO_MANIFEST_"]
                .iter()
                .any(|p| key.starts_with(p))
                || [
                    "CARGO_CRATE_NAME",
                    "CARGO_PRIMARY_PACKAGE",
                    "CARGO_TARGET_TMPDIR",
                ]
                .contains(&key.as_ref());
            if set_for_tests {
                cmd.env_remove(key.as_ref());
            }
        }
        cmd.args(["build", "--quiet"]);
        for package in PACKAGES {
            cmd.args(["-p", package]);
        }
        if release {
            cmd.arg("--release");
        }
        let status = cmd
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo build");
        assert!(status.success(), "building the binaries failed");
    });
}

/// The path of the project binary `name`, built first if needed.
pub fn binary(name: &str) -> PathBuf {
    build_once();
    let path = target_dir().join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// Runs the binary `name` with `args` and returns what it did.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(binary(name))
        .args(args)
        .output()
        .expect("start the binary")
}

/// Asserts that `out` failed with exit status `code` and one line on stderr containing
/// `expect`; `what` names the case in the failure message.
pub fn assert_one_line_error(out: &Output, code: i32, expect: &str, what: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{what}: {err}");
    assert!(
        err.contains(expect) && err.trim().lines().count() == 1,
        "{what}: expected one line containing `{expect}`, got: {err}"
    );
}

/// A process started by a test, its stdout and stderr going to `log`; stopped and reaped when
/// dropped, so a failing test leaves no process behind.
pub struct Process {
    child: Option<Child>,
    log: PathBuf,
}

impl Process {
    /// Starts the project binary `name` with `args`, logging to `log`.
    pub fn start(name: &str, args: &[&str], log: &Path) -> Process {
        Process::start_program(&binary(name), args, log)
    }

    /// Starts `program` with `args`, logging to `log`.
    pub fn start_program(program: &Path, args: &[&str], log: &Path) -> Process {
        Process::spawn(program, args, log, false)
    }

    /// Starts `program` with `args` as the leader of a new process group (as a shell starts a
    /// command), so a signal to that group reaches it as a terminal's Ctrl-C would.
    pub fn start_group_leader(program: &Path, args: &[&str], log: &Path) -> Process {
        Process::spawn(program, args, log, true)
    }

    fn spawn(program: &Path, args: &[&str], log: &Path, own_group: bool) -> Process {
        use std::os::unix::process::CommandExt;
        let out = std::fs::File::create(log).expect("create the log");
        let err = out.try_clone().expect("clone the log");
        let mut cmd = Command::new(program);
        cmd.args(args)
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err));
        if own_group {
            cmd.process_group(0);
        }
        let child = cmd.spawn().expect("start the binary");
        Process {
            child: Some(child),
            log: log.to_path_buf(),
        }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("running").id()
    }

    /// What it has logged so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Sends `signal` and waits for the exit; returns the exit status.
    pub fn signal_and_wait(mut self, signal: i32) -> ExitStatus {
        let mut child = self.child.take().expect("running");
        // SAFETY: kill(2) on a child this process started and has not reaped yet.
        unsafe { libc::kill(child.id() as i32, signal) };
        child.wait().expect("wait for the child")
    }

    /// Waits up to `timeout` for it to exit by itself.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        let child = self.child.as_mut().expect("running");
        while Instant::now() < deadline {
            if let Some(status) = child.try_wait().expect("poll the child") {
                self.child = None;
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Process {
    /// SIGTERM first (run.sh then stops the processes it started), SIGKILL after 20 s.
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            // SAFETY: kill(2) on our unreaped child.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(20);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Polls `check` every 5 ms until it gives a value or `timeout` passes; panics with `what`.
pub fn wait_for<T>(what: &str, timeout: Duration, mut check: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = check() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A run prefix unique to this test process and `tag`.
pub fn unique_prefix(tag: &str) -> String {
    format!("t{}-{tag}", std::process::id())
}

/// A scratch directory, removed when dropped.
pub struct Scratch(PathBuf);

impl Scratch {
    /// A fresh, empty directory named after `tag` and this process.
    pub fn new(tag: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("lsa-e2e-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Scratch(dir)
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `deploy/run.sh`.
pub fn run_script_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/run.sh")
}

/// The directory holding the built `actor`, `learner` and `storage-daemon`, for `--bin-dir`.
pub fn bin_dir() -> String {
    let actor = binary("actor");
    binary("learner");
    binary("storage-daemon");
    actor.parent().unwrap().to_str().unwrap().to_string()
}

/// Runs `deploy/run.sh` with `args` to its end.
pub fn run_script(args: &[&str]) -> Output {
    Command::new("bash")
        .arg(run_script_path())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("start run.sh")
}

/// The rows of the CSV file `path` after its header, as strings (none if it is missing).
pub fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let Ok(mut reader) = csv::ReaderBuilder::new().flexible(true).from_path(path) else {
        return Vec::new();
    };
    reader
        .records()
        .map(|r| r.expect("a CSV row").iter().map(str::to_string).collect())
        .collect()
}

/// The index of column `name` in the CSV file `path`.
pub fn csv_column(path: &Path, name: &str) -> usize {
    let mut reader = csv::Reader::from_path(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let header = reader.headers().expect("a CSV header").clone();
    header
        .iter()
        .position(|c| c == name)
        .unwrap_or_else(|| panic!("no column {name} in {}: {header:?}", path.display()))
}

//! The run's processes as children that cannot outlive the supervisor: each in a process group
//! of its own (a Ctrl-C in the terminal reaches only the supervisor, which stops them in order)
//! and with `PR_SET_PDEATHSIG`, so they get SIGTERM when the supervisor dies, even by kill -9.
//! Their stdout and stderr are copied to the supervisor's output (stdout and the run log) line
//! by line, each line tagged with the process's name.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child as StdChild, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A running process of the run.
pub struct Child {
    tag: String,
    process: StdChild,
    copiers: Vec<JoinHandle<()>>,
}

/// Copies `from` line by line to the supervisor's output ([`crate::output::line`]), each
/// line after `[tag] `.
fn copy_tagged(tag: String, from: impl Read + Send + 'static) -> JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(from).split(b'\n').map_while(Result::ok) {
            crate::output::line(&format!("[{tag}] {}", String::from_utf8_lossy(&line)));
        }
    })
}

impl Child {
    /// Starts `program` with `args` (and the environment `env` added), tagged `tag`. Must be
    /// called from the supervisor's main thread: the death signal follows the thread that
    /// forked the child.
    pub fn start(
        tag: &str,
        program: &Path,
        args: &[String],
        env: &[(&str, String)],
    ) -> std::io::Result<Child> {
        let parent = std::process::id() as libc::pid_t;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        // SAFETY: prctl, getppid and _exit are async-signal-safe and touch no memory of the
        // parent; this runs in the child between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The supervisor died before prctl took effect: do not start at all.
                if libc::getppid() != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let mut process = cmd.spawn().map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot start {}: {e}", program.display()))
        })?;
        let copiers = vec![
            copy_tagged(tag.to_string(), process.stdout.take().expect("piped")),
            copy_tagged(tag.to_string(), process.stderr.take().expect("piped")),
        ];
        Ok(Child {
            tag: tag.to_string(),
            process,
            copiers,
        })
    }

    /// Its name in the log.
    pub fn tag(&self) -> &str {
        &self.tag
    }

    /// Its exit status, if it has exited (then every line it wrote has been copied).
    pub fn exited(&mut self) -> Option<ExitStatus> {
        let status = self.process.try_wait().ok().flatten()?;
        for copier in self.copiers.drain(..) {
            let _ = copier.join();
        }
        Some(status)
    }

    /// SIGTERM, then a wait of up to `grace`; SIGKILL after that. Returns the exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.exited() {
            return Some(s);
        }
        let status = terminate(&mut self.process, grace);
        for copier in self.copiers.drain(..) {
            let _ = copier.join();
        }
        status
    }

    /// Sends `signal` to it (not yet reaped, so the pid is still its own).
    pub fn signal(&mut self, signal: libc::c_int) {
        // SAFETY: kill(2) on a child of this process that has not been reaped.
        unsafe { libc::kill(self.process.id() as libc::pid_t, signal) };
    }

    /// Waits for it to exit by itself, or for `give_up()` to say stop waiting (then it is
    /// stopped as [`Child::stop`] does).
    pub fn wait_unless(&mut self, give_up: impl Fn() -> bool) -> Option<ExitStatus> {
        loop {
            if let Some(s) = self.exited() {
                return Some(s);
            }
            if give_up() {
                return self.stop(Duration::from_secs(5));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// SIGTERM to `process`, then a wait of up to `grace`; SIGKILL after that. Returns the exit
/// status.
pub fn terminate(process: &mut StdChild, grace: Duration) -> Option<ExitStatus> {
    // SAFETY: kill(2) on a child of this process that has not been reaped.
    unsafe { libc::kill(process.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if let Ok(Some(s)) = process.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = process.kill();
    process.wait().ok()
}

/// An exit status in words: `status 3` or `signal 9`.
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("status {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "an unknown status".to_string(),
    }
}

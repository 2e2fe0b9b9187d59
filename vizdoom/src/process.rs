//! The env process: one ViZDoom game in a Python process of its own (`python/lsa_env.py`,
//! compiled into this crate and written out beside the scenario), spoken to over its stdin and
//! stdout. The script's opening comment is the protocol; [`PROTOCOL_VERSION`] is its version,
//! checked in the hello the process sends once its game is up.
//!
//! One request, one reply: a reset (start an episode, run the layout's console commands in one
//! tic) or a tic (one tic holding one button), answered by the player's position and that tic's
//! 160×120 RGB and depth frame; or a blind tic, answered by the position alone. A tic is
//! ViZDoom's smallest step, so an agent step is four requests and the actor sees every frame it
//! stacks, and decides touches itself. Blind tics are for players that do not look (the random
//! agent, the engines' comparison): they spare the frame's 76.8 KB through the pipe and its
//! resize.

use std::io::{BufReader, BufWriter, Read, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use proto::Action;
use thiserror::Error;

/// The script, as compiled in.
pub const SCRIPT: &str = include_str!("../python/lsa_env.py");
/// The file name it is written out under.
pub const SCRIPT_NAME: &str = "lsa_env.py";
/// The protocol's version; the script's `VERSION`.
pub const PROTOCOL_VERSION: u16 = 2;
/// The requests, by their first byte.
const OP_RESET: u8 = 1;
const OP_TIC: u8 = 2;
const OP_BLIND_TIC: u8 = 3;
/// Frame size the scenarios render.
pub const WIDTH: usize = 160;
/// Frame height.
pub const HEIGHT: usize = 120;

/// What went wrong with the env process.
#[derive(Debug, Error)]
pub enum ProcessError {
    /// It could not be started.
    #[error("cannot start the ViZDoom env process `{python}`: {source}")]
    Spawn {
        /// The interpreter.
        python: String,
        /// Why.
        source: std::io::Error,
    },
    /// It ended or broke the protocol; `stderr` is the last it wrote there.
    #[error("the ViZDoom env process {what}{}", stderr_tail(.stderr))]
    Died {
        /// What was seen.
        what: String,
        /// The end of its stderr.
        stderr: String,
    },
}

fn stderr_tail(stderr: &str) -> String {
    let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
    last.map(|l| format!(": {}", l.trim())).unwrap_or_default()
}

/// One tic's result.
#[derive(Debug, Clone)]
pub struct Frame {
    /// `false` if the engine itself ended the episode (no picture then). After a blind tic the
    /// pose is that tic's and the picture the last looking tic's.
    pub live: bool,
    /// The player's x.
    pub x: f64,
    /// The player's y.
    pub y: f64,
    /// The player's heading, degrees.
    pub angle: f64,
    /// The episode's tic count, as the engine gives it.
    pub tic: u32,
    /// `HEIGHT × WIDTH × 3` bytes, row by row.
    pub rgb: Vec<u8>,
    /// `HEIGHT × WIDTH` bytes.
    pub depth: Vec<u8>,
}

impl Default for Frame {
    fn default() -> Frame {
        Frame {
            live: false,
            x: 0.0,
            y: 0.0,
            angle: 0.0,
            tic: 0,
            rgb: vec![0; WIDTH * HEIGHT * 3],
            depth: vec![0; WIDTH * HEIGHT],
        }
    }
}

/// A running env process.
pub struct EnvProcess {
    child: Child,
    input: BufWriter<ChildStdin>,
    output: BufReader<ChildStdout>,
    stderr: PathBuf,
}

impl EnvProcess {
    /// Starts `python script cfg`, its stderr going to the file `stderr`, and waits for its
    /// hello. Any program that speaks the protocol will do for `python` and `script` (the tests
    /// give a fake one).
    pub fn spawn(
        python: &Path,
        script: &Path,
        cfg: &Path,
        stderr: &Path,
    ) -> Result<EnvProcess, ProcessError> {
        let spawn_err = |source| ProcessError::Spawn {
            python: python.display().to_string(),
            source,
        };
        let log = std::fs::File::create(stderr).map_err(spawn_err)?;
        // It runs in the scenario's directory, where ViZDoom writes its `_vizdoom.ini`; the
        // paths are made absolute first (not canonical: a venv's interpreter is a symlink that
        // must stay one).
        let absolute = |p: &Path| std::path::absolute(p).map_err(spawn_err);
        let (program, script, cfg) = (absolute(python)?, absolute(script)?, absolute(cfg)?);
        // A process group of its own, which the engine it starts joins, so that dropping it
        // ends the engine too when the env process died without closing its game.
        let mut child = Command::new(&program)
            .arg(&script)
            .arg(&cfg)
            .process_group(0)
            .current_dir(cfg.parent().expect("a file's directory"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .map_err(spawn_err)?;
        let mut process = EnvProcess {
            input: BufWriter::new(child.stdin.take().expect("piped")),
            output: BufReader::new(child.stdout.take().expect("piped")),
            child,
            stderr: stderr.to_path_buf(),
        };
        let mut hello = [0u8; 10];
        process.read(&mut hello, "ended before its hello")?;
        let word = |i: usize| u16::from_le_bytes([hello[i], hello[i + 1]]);
        if &hello[..4] != b"LSAV" {
            return Err(process.died(format!("sent {:?}, not a hello", &hello[..4])));
        }
        if word(4) != PROTOCOL_VERSION {
            return Err(process.died(format!(
                "speaks protocol version {}, this actor {PROTOCOL_VERSION}",
                word(4)
            )));
        }
        if (word(6) as usize, word(8) as usize) != (WIDTH, HEIGHT) {
            return Err(process.died(format!(
                "renders {}×{}, not {WIDTH}×{HEIGHT}",
                word(6),
                word(8)
            )));
        }
        Ok(process)
    }

    /// Starts an episode and runs `commands` in its first tic; the frame after it.
    pub fn reset(&mut self, commands: &[String], frame: &mut Frame) -> Result<(), ProcessError> {
        let text = commands.join("\n");
        let mut request = vec![OP_RESET];
        request.extend_from_slice(&(text.len() as u32).to_le_bytes());
        request.extend_from_slice(text.as_bytes());
        self.request(&request, frame)
    }

    /// One tic holding `action`'s button; the frame after it.
    pub fn tic(&mut self, action: Action, frame: &mut Frame) -> Result<(), ProcessError> {
        self.request(&[OP_TIC, action as u8], frame)
    }

    /// One tic holding `action`'s button; the pose after it, `frame`'s picture left as it was.
    pub fn blind_tic(&mut self, action: Action, frame: &mut Frame) -> Result<(), ProcessError> {
        self.request(&[OP_BLIND_TIC, action as u8], frame)
    }

    fn request(&mut self, request: &[u8], frame: &mut Frame) -> Result<(), ProcessError> {
        if self
            .input
            .write_all(request)
            .and_then(|()| self.input.flush())
            .is_err()
        {
            return Err(self.died("stopped reading requests".into()));
        }
        let mut head = [0u8; 29];
        self.read(&mut head, "ended instead of replying")?;
        let f64_at = |i: usize| f64::from_le_bytes(head[i..i + 8].try_into().unwrap());
        frame.live = match head[0] {
            0 => true,
            1 => false,
            other => return Err(self.died(format!("replied with status {other}"))),
        };
        frame.x = f64_at(1);
        frame.y = f64_at(9);
        frame.angle = f64_at(17);
        frame.tic = u32::from_le_bytes(head[25..29].try_into().unwrap());
        if request[0] == OP_BLIND_TIC {
            return Ok(());
        }
        let (mut rgb, mut depth) = (
            std::mem::take(&mut frame.rgb),
            std::mem::take(&mut frame.depth),
        );
        let read = self
            .read(&mut rgb, "ended in the middle of a frame")
            .and_then(|()| self.read(&mut depth, "ended in the middle of a frame"));
        frame.rgb = rgb;
        frame.depth = depth;
        read
    }

    fn read(&mut self, buf: &mut [u8], what: &str) -> Result<(), ProcessError> {
        self.output
            .read_exact(buf)
            .map_err(|_| self.died(what.to_string()))
    }

    fn died(&mut self, what: String) -> ProcessError {
        // Give a dying process a moment to finish its last line.
        let _ = self.input.flush();
        for _ in 0..50 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        ProcessError::Died {
            what,
            stderr: std::fs::read_to_string(&self.stderr).unwrap_or_default(),
        }
    }
}

impl Drop for EnvProcess {
    fn drop(&mut self) {
        // Ask it to end, then make sure it has, and that nothing of its group is left (an env
        // process killed from outside leaves its engine behind).
        let _ = self.input.write_all(&[0]).and_then(|()| self.input.flush());
        let mut ended = false;
        for _ in 0..100 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                ended = true;
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        // SAFETY: kill(2) on the process group this process started, whose id is the child's
        // pid: the kernel gives that id to no new process while a member of the group (an
        // orphaned engine) lives; with none left the call finds nothing.
        unsafe { libc::kill(-(self.child.id() as i32), libc::SIGKILL) };
        if !ended {
            let _ = self.child.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_speaks_this_protocol_version() {
        assert!(
            SCRIPT.contains(&format!("\nVERSION = {PROTOCOL_VERSION}\n")),
            "lsa_env.py's VERSION is not {PROTOCOL_VERSION}"
        );
    }
}

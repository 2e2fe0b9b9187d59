//! The run directory's lock: a live supervisor holds `run.lock` with flock(2), so a second
//! launcher on the same directory is refused instead of overwriting its checkpoints. The kernel
//! drops the lock when the holder dies, however it dies; the file itself stays (removing it
//! would race with the next launcher).

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::Path;

use proto::manifest::LOCK_FILE;

/// A held lock; released when dropped or when the process ends.
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Takes the lock of `run_dir`, or says which process holds it.
    pub fn take(run_dir: &Path) -> Result<RunLock, String> {
        let path = run_dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
        // SAFETY: flock on a descriptor this function owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            return Err(format!(
                "{} is in use by another launcher (pid {}); stop it first",
                run_dir.display(),
                holder.trim()
            ));
        }
        let pid = std::process::id().to_string();
        let written = file
            .set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(pid.as_bytes()));
        written.map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(RunLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_a_run_directory_is_refused_naming_the_holder() {
        let dir = std::env::temp_dir().join(format!("lsa-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let held = RunLock::take(&dir).unwrap();
        let e = RunLock::take(&dir).err().unwrap();
        assert!(
            e.contains("is in use by another launcher")
                && e.contains(&std::process::id().to_string()),
            "{e}"
        );
        drop(held);
        assert!(RunLock::take(&dir).is_ok(), "the lock is free again");
        std::fs::remove_dir_all(dir).unwrap();
    }
}

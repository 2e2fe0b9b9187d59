//! Where the learner's files live in a run directory, so the evaluator and `run.sh` find them
//! (a contract between processes like the channels are):
//! `learner.json`, `learner.csv` and `checkpoints/checkpoint-<updates>.safetensors` (the update
//! count zero-padded to ten digits, so names sort as counts do); and how a run's CSV file
//! written by an older version gains the columns of this one ([`upgrade_csv_columns`]).

use std::path::{Path, PathBuf};

/// The learner's exit status when SIGINT or SIGTERM stopped it before its budget (after its
/// last checkpoint, so the run can be resumed); it exits 0 only at the budget. The supervisor
/// tells a finished run from an interrupted one by it.
pub const EXIT_INTERRUPTED: u8 = 130;

/// The learner's settings (written by the learner at each start).
pub const LEARNER_JSON: &str = "learner.json";
/// The learner's metrics, a row every few seconds.
pub const LEARNER_CSV: &str = "learner.csv";
/// The storage daemon's resolved configuration.
pub const DAEMON_JSON: &str = "storage-daemon.json";
/// The storage daemon's metrics, a row per target per report.
pub const STORAGE_CSV: &str = "storage.csv";
/// The evaluations of the run's checkpoints (written by `actor eval`).
pub const EVAL_CSV: &str = "eval.csv";
/// The goal storage on disk (written by the daemon).
pub const SNAPSHOT_FILE: &str = "storage.snapshot";
/// The folder of the run's figures.
pub const PLOTS_DIR: &str = "plots";

/// The exit status of a process that stopped because the disk is full: not a transient fault,
/// so the supervisor stops the run instead of restarting the process (its last line names the
/// file it could not write).
pub const EXIT_DISK_FULL: u8 = 74;

/// Whether `error` (or what caused it) is a full disk.
pub fn is_disk_full(error: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause = Some(error);
    while let Some(e) = cause {
        if e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::StorageFull)
        {
            return true;
        }
        cause = e.source();
    }
    false
}

/// A CSV file of a run that rows are appended to whole or not at all: each append is one write
/// of complete lines, and a write that fails part way (a full disk) is cut back off the file.
#[derive(Debug)]
pub struct CsvFile {
    file: std::fs::File,
    path: PathBuf,
}

impl CsvFile {
    /// Opens `path` for appending (creating it), writing `header` first if it is new or empty.
    pub fn open(path: &Path, header: &str) -> std::io::Result<CsvFile> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| named("open", path, e))?;
        let mut csv = CsvFile {
            file,
            path: path.to_path_buf(),
        };
        if csv
            .file
            .metadata()
            .map_err(|e| named("read", path, e))?
            .len()
            == 0
        {
            csv.append(format!("{header}\n").as_bytes())?;
        }
        Ok(csv)
    }

    /// Appends `rows` (serialised by [`crate::rows::lines`]), all of them or none.
    pub fn append_rows<R: serde::Serialize>(&mut self, rows: &[R]) -> std::io::Result<()> {
        let bytes = crate::rows::lines(rows).map_err(|e| {
            let message = format!("cannot write a row of {}: {e}", self.path.display());
            std::io::Error::new(std::io::ErrorKind::InvalidData, message)
        })?;
        self.append(&bytes)
    }

    /// Appends complete lines, all of them or none.
    fn append(&mut self, lines: &[u8]) -> std::io::Result<()> {
        use std::io::Write;
        debug_assert!(lines.ends_with(b"\n"), "whole lines only");
        let before = self
            .file
            .metadata()
            .map_err(|e| named("read", &self.path, e))?
            .len();
        if let Err(e) = self.file.write_all(lines) {
            // What reached the file of these rows is cut off again.
            let _ = self.file.set_len(before);
            return Err(named("write", &self.path, e));
        }
        Ok(())
    }
}

/// `error` with what was done to which file, keeping its kind.
fn named(what: &str, path: &Path, error: std::io::Error) -> std::io::Error {
    std::io::Error::new(
        error.kind(),
        format!("cannot {what} {}: {error}", path.display()),
    )
}

/// The folder of the checkpoints.
pub fn checkpoints_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

/// The checkpoint written after `updates` updates.
pub fn checkpoint_path(run_dir: &Path, updates: u64) -> PathBuf {
    checkpoints_dir(run_dir).join(format!("checkpoint-{updates:010}.safetensors"))
}

/// The update count in a checkpoint's file name.
pub fn updates_of(path: &Path) -> Option<u64> {
    let name = path.file_name()?.to_str()?;
    name.strip_prefix("checkpoint-")?
        .strip_suffix(".safetensors")?
        .parse()
        .ok()
}

/// The run's checkpoints with their update counts, oldest first.
pub fn list_checkpoints(run_dir: &Path) -> std::io::Result<Vec<(u64, PathBuf)>> {
    let dir = checkpoints_dir(run_dir);
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)?
        .flatten()
        .map(|e| e.path())
        .filter_map(|p| updates_of(&p).map(|u| (u, p)))
        .collect();
    found.sort();
    Ok(found)
}

/// The newest checkpoint, if any.
pub fn latest_checkpoint(run_dir: &Path) -> std::io::Result<Option<(u64, PathBuf)>> {
    Ok(list_checkpoints(run_dir)?.pop())
}

/// Drops the rows of the CSV file `path` whose whole-number `column` is above `limit` (rows
/// written past a point the run went back to), replacing the file atomically; returns how many
/// went. A file without the column is left alone.
pub fn drop_rows_after(path: &Path, column: &str, limit: u64) -> std::io::Result<usize> {
    let csv_io = |e: csv::Error| std::io::Error::other(format!("{}: {e}", path.display()));
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(csv_io)?;
    let headers = reader.headers().map_err(csv_io)?.clone();
    let Some(at) = headers.iter().position(|c| c == column) else {
        return Ok(0);
    };
    let mut kept = Vec::new();
    let mut dropped = 0;
    for record in reader.records() {
        let record = record.map_err(csv_io)?;
        match record.get(at).and_then(|v| v.parse::<u64>().ok()) {
            Some(v) if v > limit => dropped += 1,
            _ => kept.push(record),
        }
    }
    if dropped == 0 {
        return Ok(0);
    }
    replace_csv(path, "csv.cut", |writer| {
        writer.write_record(&headers)?;
        kept.iter()
            .try_for_each(|record| writer.write_record(record))
    })
    .map_err(|e| named("rewrite", path, e))?;
    Ok(dropped)
}

/// Replaces the CSV file `path` with what `write` writes: to `path` with `extension` first,
/// renamed over it once whole; the temporary file goes again on any failure.
fn replace_csv(
    path: &Path,
    extension: &str,
    write: impl FnOnce(&mut csv::Writer<std::fs::File>) -> csv::Result<()>,
) -> std::io::Result<()> {
    let temporary = path.with_extension(extension);
    let written = csv::Writer::from_path(&temporary)
        .and_then(|mut writer| {
            write(&mut writer)?;
            Ok(writer.flush()?)
        })
        .map_err(std::io::Error::other)
        .and_then(|()| std::fs::rename(&temporary, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows past update 100 go, the header and the rest stay in order; a second cut drops
    /// nothing and leaves the file as it was.
    #[test]
    fn rows_past_a_point_are_dropped_and_the_rest_kept() {
        let path = std::env::temp_dir().join(format!("lsa-cut-{}.csv", std::process::id()));
        std::fs::write(
            &path,
            "t,learner_updates,x\n1,50,a\n2,100,b\n3,150,c\n4,,d\n5,200,e\n",
        )
        .unwrap();
        assert_eq!(drop_rows_after(&path, "learner_updates", 100).unwrap(), 2);
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "t,learner_updates,x\n1,50,a\n2,100,b\n4,,d\n");
        assert_eq!(drop_rows_after(&path, "learner_updates", 100).unwrap(), 0);
        assert_eq!(drop_rows_after(&path, "nothing", 0).unwrap(), 0);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
        std::fs::remove_file(path).unwrap();
    }

    #[test]
    fn a_full_disk_is_told_from_other_errors_through_its_causes() {
        let full = std::io::Error::from(std::io::ErrorKind::StorageFull);
        assert!(is_disk_full(&full));
        #[derive(Debug)]
        struct Wrapped(std::io::Error);
        impl std::fmt::Display for Wrapped {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("checkpoint")
            }
        }
        impl std::error::Error for Wrapped {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        assert!(is_disk_full(&Wrapped(full)));
        assert!(!is_disk_full(&std::io::Error::from(
            std::io::ErrorKind::PermissionDenied
        )));
    }

    /// On /dev/full every write fails with ENOSPC: the append is refused naming the file,
    /// as a full disk's is.
    #[test]
    fn an_append_that_fails_names_the_file_and_says_the_disk_is_full() {
        let mut csv = CsvFile {
            file: std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/full")
                .unwrap(),
            path: PathBuf::from("/dev/full"),
        };
        let e = csv.append_rows(&[(1, 2)]).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::StorageFull);
        assert!(e.to_string().starts_with("cannot write /dev/full: "), "{e}");
    }

    /// A file that cannot be opened for appending keeps the OS's error as its cause, so a
    /// full disk is still told (here a directory stands where the file should be).
    #[test]
    fn continuing_a_file_that_cannot_be_opened_keeps_the_cause() {
        let dir = std::env::temp_dir().join(format!("lsa-continue-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("x.csv")).unwrap();
        let e = continue_csv(&dir.join("x.csv"), "a,b").unwrap_err();
        let cause = std::error::Error::source(&e).expect("a cause");
        assert!(cause.to_string().contains("x.csv"), "{cause}");
        assert!(cause.downcast_ref::<std::io::Error>().is_some());
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn rows_are_appended_after_one_header() {
        let dir = std::env::temp_dir().join(format!("lsa-csvfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.csv");
        let mut csv = CsvFile::open(&path, "a,b").unwrap();
        csv.append_rows(&[(1, 2), (3, 4)]).unwrap();
        drop(csv);
        CsvFile::open(&path, "a,b")
            .unwrap()
            .append_rows(&[(5, 6)])
            .unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "a,b\n1,2\n3,4\n5,6\n"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn names_carry_the_update_count_and_sort_by_it() {
        let run = Path::new("/runs/a");
        let p = checkpoint_path(run, 5_000);
        assert_eq!(
            p,
            Path::new("/runs/a/checkpoints/checkpoint-0000005000.safetensors")
        );
        assert_eq!(updates_of(&p), Some(5_000));
        assert_eq!(updates_of(Path::new("checkpoint-12.tmp")), None);
        assert!(checkpoint_path(run, 999) < checkpoint_path(run, 1_000));
    }

    #[test]
    fn the_latest_is_the_one_with_most_updates() {
        let dir = std::env::temp_dir().join(format!("lsa-run-files-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(checkpoints_dir(&dir)).unwrap();
        for u in [10_000, 5_000, 15_000] {
            std::fs::write(checkpoint_path(&dir, u), b"x").unwrap();
        }
        std::fs::write(checkpoints_dir(&dir).join("notes.txt"), b"x").unwrap();
        let all = list_checkpoints(&dir).unwrap();
        assert_eq!(
            all.iter().map(|c| c.0).collect::<Vec<_>>(),
            [5_000, 10_000, 15_000]
        );
        assert_eq!(latest_checkpoint(&dir).unwrap().unwrap().0, 15_000);
        std::fs::remove_dir_all(dir).unwrap();
    }
}

/// Why a CSV file of a run could not be brought to this version's columns, or opened.
#[derive(Debug, thiserror::Error)]
pub enum CsvUpgradeError {
    /// The file could not be opened for appending; the cause names it and, as its source,
    /// keeps its kind (a full disk is told by it).
    #[error("cannot append to it")]
    Open(#[source] std::io::Error),
    /// The file could not be read or rewritten.
    #[error("cannot rewrite {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file has a column this version does not write: it is not ours to change.
    #[error(
        "{} has a column `{column}` that this version does not write; move it aside to start a new one",
        path.display()
    )]
    Foreign {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
    },
}

/// Opens the run's CSV file `path` to append rows under `header`: a new or empty file gets the
/// header, one written by an older version first gains this version's columns (see
/// [`upgrade_csv_columns`]). Returns the file and whether its columns were added.
pub fn continue_csv(path: &Path, header: &str) -> Result<(CsvFile, bool), CsvUpgradeError> {
    let written = std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.len() > 0);
    let upgraded = written && upgrade_csv_columns(path, header)?;
    let csv = CsvFile::open(path, header).map_err(CsvUpgradeError::Open)?;
    Ok((csv, upgraded))
}

/// Rewrites the CSV file `path` written with fewer columns (by an older version) under
/// `header`, leaving the cells it lacks empty; the file is replaced atomically. Returns
/// whether it changed anything. A file with a column `header` does not have is refused.
pub fn upgrade_csv_columns(path: &Path, header: &str) -> Result<bool, CsvUpgradeError> {
    let io = |source| CsvUpgradeError::Io {
        path: path.to_path_buf(),
        source,
    };
    let csv_io = |e: csv::Error| io(std::io::Error::other(e));
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .map_err(csv_io)?;
    let old: Vec<String> = reader
        .headers()
        .map_err(csv_io)?
        .iter()
        .map(str::to_string)
        .collect();
    let new: Vec<&str> = header.split(',').collect();
    if old == new {
        return Ok(false);
    }
    if let Some(foreign) = old.iter().find(|c| !new.contains(&c.as_str())) {
        return Err(CsvUpgradeError::Foreign {
            path: path.to_path_buf(),
            column: foreign.clone(),
        });
    }
    replace_csv(path, "csv.upgrade", |writer| {
        writer.write_record(&new)?;
        for record in reader.records() {
            let record = record?;
            let row = new.iter().map(|c| {
                old.iter()
                    .position(|o| o == c)
                    .and_then(|i| record.get(i))
                    .unwrap_or("")
            });
            writer.write_record(row)?;
        }
        Ok(())
    })
    .map_err(io)?;
    Ok(true)
}

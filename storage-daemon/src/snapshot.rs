//! The daemon's state on disk: `storage.snapshot` in the run directory.
//!
//! Layout (little endian): the magic `LSAGOALS`, the format number, the map's name, capacity,
//! window, targets, FIFO position, learner updates, the update of the last focus decision and
//! the focus (−1 for none); per target the totals `M_x`, `k_x`, the training episodes, the
//! previous rates and the success window's outcomes; the entries of the occupied slots in slot
//! order; their stacks back to back; last, a checksum of everything before it.
//!
//! It is written to a temporary file in the same directory, fsynced, renamed over the old one
//! and the directory fsynced, so a crash leaves either the old snapshot or the new one. A file
//! that is truncated, foreign, corrupt, of another format, or of another map, capacity or window
//! is an error naming the file and what is wrong; the file is never overwritten by a restart
//! that refused it (the daemon stops instead).

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use proto::STACK_BYTES;

use crate::config::DaemonConfig;
use crate::rules::SuccessWindows;
use crate::state::State;
use crate::storage::{Entry, GoalStorage, Totals};

const MAGIC: &[u8; 8] = b"LSAGOALS";
/// Bump when the layout changes.
pub const FORMAT: u32 = 1;
/// The snapshot's file name in a run directory.
pub const FILE_NAME: &str = "storage.snapshot";

/// Why a snapshot could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// The operating system refused.
    #[error("snapshot {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// It does not start with the magic.
    #[error("snapshot {path}: not a goal-storage snapshot (wrong magic bytes)")]
    Foreign {
        /// The file.
        path: PathBuf,
    },
    /// It was written by another layout.
    #[error("snapshot {path}: format {found}, this daemon reads format {FORMAT}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The format in the file.
        found: u32,
    },
    /// It ends early.
    #[error("snapshot {path}: truncated (the file ends before its {part})")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What was being read.
        part: &'static str,
    },
    /// Its content does not match its checksum, or it is inconsistent.
    #[error("snapshot {path}: corrupt ({why})")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// It belongs to a run with other settings.
    #[error("snapshot {path}: made with {what} {found}, this run has {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The setting.
        what: &'static str,
        /// The value in the file.
        found: String,
        /// The value configured.
        expected: String,
    },
}

/// The word-wise checksum of the file: each 8-byte little-endian word is mixed in with a
/// multiply, the tail bytes as one zero-padded word, the length last.
#[derive(Clone)]
struct Checksum {
    hash: u64,
    tail: Vec<u8>,
    length: u64,
}

impl Checksum {
    fn new() -> Checksum {
        Checksum {
            hash: 0x9e37_79b9_7f4a_7c15,
            tail: Vec::with_capacity(8),
            length: 0,
        }
    }

    fn mix(&mut self, word: u64) {
        self.hash = (self.hash ^ word).wrapping_mul(0x0000_0100_0000_01b3) ^ (self.hash >> 29);
    }

    fn update(&mut self, mut bytes: &[u8]) {
        self.length += bytes.len() as u64;
        if !self.tail.is_empty() {
            let take = (8 - self.tail.len()).min(bytes.len());
            self.tail.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.tail.len() == 8 {
                let word = u64::from_le_bytes(self.tail[..].try_into().unwrap());
                self.mix(word);
                self.tail.clear();
            }
        }
        let mut words = bytes.chunks_exact(8);
        for w in &mut words {
            self.mix(u64::from_le_bytes(w.try_into().unwrap()));
        }
        self.tail.extend_from_slice(words.remainder());
    }

    fn finish(mut self) -> u64 {
        if !self.tail.is_empty() {
            let mut last = [0u8; 8];
            last[..self.tail.len()].copy_from_slice(&self.tail);
            self.mix(u64::from_le_bytes(last));
        }
        let length = self.length;
        self.mix(length);
        self.hash
    }
}

/// A writer that checksums what passes through it.
struct Summing<W> {
    inner: W,
    sum: Checksum,
}

impl<W: Write> Summing<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.sum.update(bytes);
        self.inner.write_all(bytes)
    }
    fn u32(&mut self, v: u32) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }
}

/// The temporary file a writer in process `pid` uses beside `dir`'s snapshot.
pub fn temporary_in(dir: &Path, pid: u32) -> PathBuf {
    dir.join(format!("{FILE_NAME}.tmp.{pid}"))
}

/// Removes temporary files a killed writer left in `dir`.
pub fn remove_stale_temporaries(dir: &Path) -> io::Result<usize> {
    let stem = format!("{FILE_NAME}.tmp.");
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)?.flatten() {
        if entry.file_name().to_string_lossy().starts_with(&stem) {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Writes `state` to `dir/storage.snapshot` atomically; returns the bytes written.
pub fn write(state: &State, dir: &Path) -> Result<u64, SnapshotError> {
    let path = dir.join(FILE_NAME);
    let temporary = temporary_in(dir, std::process::id());
    let io = |source| SnapshotError::Io {
        path: temporary.clone(),
        source,
    };
    let file = File::create(&temporary).map_err(io)?;
    let mut out = Summing {
        inner: BufWriter::with_capacity(1 << 20, file),
        sum: Checksum::new(),
    };
    write_body(state, &mut out).map_err(io)?;
    let sum = out.sum.clone().finish();
    out.inner.write_all(&sum.to_le_bytes()).map_err(io)?;
    let length = out.sum.length + 8;
    let file = out.inner.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    drop(file);
    std::fs::rename(&temporary, &path).map_err(|source| SnapshotError::Io {
        path: path.clone(),
        source,
    })?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| SnapshotError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    Ok(length)
}

fn write_body<W: Write>(state: &State, out: &mut Summing<W>) -> io::Result<()> {
    let config = state.config();
    let storage = state.storage();
    let n = config.targets();
    out.put(MAGIC)?;
    out.u32(FORMAT)?;
    let map = config.map.as_str().as_bytes();
    out.u32(map.len() as u32)?;
    out.put(map)?;
    out.u64(config.capacity as u64)?;
    out.u64(config.window as u64)?;
    out.u32(n as u32)?;
    out.u64(storage.inserted())?;
    out.u64(state.learner_updates)?;
    out.u64(state.decided_at)?;
    out.u64(state.focus.map_or(u64::MAX, |f| f as u64))?;
    let totals = storage.totals();
    for x in 0..n {
        out.u64(totals.collected[x])?;
        out.u64(totals.sampled[x])?;
        out.u64(state.queried[x])?;
        out.put(&state.previous_rates[x].to_le_bytes())?;
        let history: Vec<u8> = state.windows.history(x).map(u8::from).collect();
        out.u32(history.len() as u32)?;
        out.put(&history)?;
    }
    out.u64(storage.len() as u64)?;
    for e in storage.entries() {
        out.u32(e.label)?;
        out.u32(e.actor_id)?;
        out.u64(e.episode_id)?;
        out.u64(e.arrival_update)?;
    }
    out.put(storage.occupied_stacks())
}

/// A reader that checksums what it reads and names the part a short read was in.
struct Reading<'p, R> {
    inner: R,
    sum: Checksum,
    path: &'p Path,
}

impl<R: Read> Reading<'_, R> {
    fn fill(&mut self, buf: &mut [u8], part: &'static str) -> Result<(), SnapshotError> {
        self.inner.read_exact(buf).map_err(|source| {
            if source.kind() == io::ErrorKind::UnexpectedEof {
                SnapshotError::Truncated {
                    path: self.path.to_path_buf(),
                    part,
                }
            } else {
                SnapshotError::Io {
                    path: self.path.to_path_buf(),
                    source,
                }
            }
        })?;
        self.sum.update(buf);
        Ok(())
    }
    fn u32(&mut self, part: &'static str) -> Result<u32, SnapshotError> {
        let mut b = [0u8; 4];
        self.fill(&mut b, part)?;
        Ok(u32::from_le_bytes(b))
    }
    fn u64(&mut self, part: &'static str) -> Result<u64, SnapshotError> {
        let mut b = [0u8; 8];
        self.fill(&mut b, part)?;
        Ok(u64::from_le_bytes(b))
    }
}

/// Whether `dir` holds a snapshot.
pub fn exists(dir: &Path) -> bool {
    dir.join(FILE_NAME).exists()
}

/// Everything of a snapshot before its stacks, checked for consistency with itself only.
struct Front {
    map: String,
    capacity: u64,
    targets: usize,
    inserted: u64,
    learner_updates: u64,
    decided_at: u64,
    focus: Option<usize>,
    totals: Totals,
    queried: Vec<u64>,
    previous_rates: Vec<f64>,
    histories: Vec<Vec<u8>>,
    entries: Vec<Entry>,
}

fn corrupt(path: &Path, why: String) -> SnapshotError {
    SnapshotError::Corrupt {
        path: path.to_path_buf(),
        why,
    }
}

/// Opens `path` for reading through a checksumming reader; returns it and the file's length.
fn open(path: &Path) -> Result<(Reading<'_, BufReader<File>>, u64), SnapshotError> {
    let io = |source| SnapshotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = File::open(path).map_err(io)?;
    let length = file.metadata().map_err(io)?.len();
    Ok((
        Reading {
            inner: BufReader::with_capacity(1 << 20, file),
            sum: Checksum::new(),
            path,
        },
        length,
    ))
}

/// Refuses a snapshot of another map, capacity, window or target count than `config`'s.
fn check_matches(
    path: &Path,
    config: &DaemonConfig,
    (map, capacity, window, targets): (&str, u64, u64, usize),
) -> Result<(), SnapshotError> {
    let mismatch = |what, found: String, expected: String| SnapshotError::Mismatch {
        path: path.to_path_buf(),
        what,
        found,
        expected,
    };
    if map != config.map.as_str() {
        return Err(mismatch("map", map.to_string(), config.map.to_string()));
    }
    if capacity != config.capacity as u64 {
        return Err(mismatch(
            "capacity",
            capacity.to_string(),
            config.capacity.to_string(),
        ));
    }
    if window != config.window as u64 {
        return Err(mismatch(
            "success window",
            window.to_string(),
            config.window.to_string(),
        ));
    }
    if targets != config.targets() {
        return Err(corrupt(path, format!("{targets} targets for {map}")));
    }
    Ok(())
}

/// Reads the front of a snapshot of `file_len` bytes: magic, format, header, per-target totals
/// and windows, and the entries; with `expect`, a header of other settings is refused before
/// anything else is read. Every count is checked against the file's length before it sizes an
/// allocation, so a corrupt count is an error, not an attempt to allocate gigabytes.
fn read_front<R: Read>(
    r: &mut Reading<'_, R>,
    file_len: u64,
    expect: Option<&DaemonConfig>,
) -> Result<Front, SnapshotError> {
    let path = r.path.to_path_buf();
    let mut magic = [0u8; 8];
    r.fill(&mut magic, "magic bytes")?;
    if &magic != MAGIC {
        return Err(SnapshotError::Foreign { path });
    }
    let format = r.u32("format")?;
    if format != FORMAT {
        return Err(SnapshotError::Format {
            path,
            found: format,
        });
    }
    let map_len = r.u32("header")? as usize;
    if map_len > 64 {
        return Err(corrupt(&path, format!("a map name of {map_len} bytes")));
    }
    let mut map = vec![0u8; map_len];
    r.fill(&mut map, "header")?;
    let map = String::from_utf8_lossy(&map).into_owned();
    let capacity = r.u64("header")?;
    let window = r.u64("header")?;
    let n = r.u32("header")? as usize;
    if n > 64 {
        return Err(corrupt(&path, format!("{n} targets")));
    }
    if let Some(config) = expect {
        check_matches(&path, config, (&map, capacity, window, n))?;
    }
    let inserted = r.u64("header")?;
    let learner_updates = r.u64("header")?;
    let decided_at = r.u64("header")?;
    let focus = match r.u64("header")? {
        u64::MAX => None,
        f if (f as usize) < n => Some(f as usize),
        f => return Err(corrupt(&path, format!("focused target {f} of {n}"))),
    };

    let mut totals = Totals {
        collected: vec![0; n],
        sampled: vec![0; n],
    };
    let mut queried = vec![0; n];
    let mut previous_rates = vec![0.0; n];
    let mut histories = Vec::with_capacity(n);
    for x in 0..n {
        totals.collected[x] = r.u64("per-target totals")?;
        totals.sampled[x] = r.u64("per-target totals")?;
        queried[x] = r.u64("per-target totals")?;
        previous_rates[x] = f64::from_bits(r.u64("per-target totals")?);
        let len = r.u32("success windows")? as usize;
        if len as u64 > window || len as u64 > file_len {
            return Err(corrupt(&path, format!("a window of {len} episodes")));
        }
        let mut history = vec![0u8; len];
        r.fill(&mut history, "success windows")?;
        histories.push(history);
    }

    let held = r.u64("entries")? as usize;
    if (held as u64).saturating_mul(24 + STACK_BYTES as u64) > file_len {
        return Err(SnapshotError::Truncated {
            path,
            part: "entries",
        });
    }
    if held as u64 > capacity || ((held as u64) < capacity && inserted != held as u64) {
        return Err(corrupt(
            &path,
            format!("{held} entries after {inserted} inserts into {capacity}"),
        ));
    }
    let mut entries = Vec::with_capacity(held);
    let mut raw = [0u8; 24];
    for _ in 0..held {
        r.fill(&mut raw, "entries")?;
        let label = u32::from_le_bytes(raw[0..4].try_into().unwrap());
        if label as usize >= n {
            return Err(corrupt(&path, format!("label {label} of {n} targets")));
        }
        entries.push(Entry {
            label,
            actor_id: u32::from_le_bytes(raw[4..8].try_into().unwrap()),
            episode_id: u64::from_le_bytes(raw[8..16].try_into().unwrap()),
            arrival_update: u64::from_le_bytes(raw[16..24].try_into().unwrap()),
        });
    }
    Ok(Front {
        map,
        capacity,
        targets: n,
        inserted,
        learner_updates,
        decided_at,
        focus,
        totals,
        queried,
        previous_rates,
        histories,
        entries,
    })
}

/// Reads `dir/storage.snapshot` into a state for `config`; a file made with another map,
/// capacity or window is refused.
pub fn read(dir: &Path, config: &DaemonConfig) -> Result<State, SnapshotError> {
    let path = dir.join(FILE_NAME);
    let (mut r, file_len) = open(&path)?;
    let front = read_front(&mut r, file_len, Some(config))?;
    let mut windows = SuccessWindows::new(front.targets, config.window);
    for (x, history) in front.histories.iter().enumerate() {
        for &outcome in history {
            windows.record(x, outcome != 0);
        }
    }
    let held = front.entries.len();
    let (inserted, totals, entries) = (front.inserted, front.totals, front.entries);
    let mut storage = GoalStorage::restore(config.capacity, entries, inserted, totals);
    r.fill(storage.occupied_stacks_mut(), "stacks")?;
    debug_assert_eq!(storage.occupied_stacks().len(), held * STACK_BYTES);

    let expected = r.sum.clone().finish();
    let mut stored = [0u8; 8];
    r.inner
        .read_exact(&mut stored)
        .map_err(|_| SnapshotError::Truncated {
            path: path.clone(),
            part: "checksum",
        })?;
    if u64::from_le_bytes(stored) != expected {
        return Err(corrupt(
            &path,
            "the checksum does not match the content".into(),
        ));
    }
    let mut rest = [0u8; 1];
    if r.inner
        .read(&mut rest)
        .map_err(|source| SnapshotError::Io {
            path: path.clone(),
            source,
        })?
        != 0
    {
        return Err(corrupt(&path, "bytes after the checksum".into()));
    }

    let mut state = State::new(config.clone());
    state.storage = storage;
    state.windows = windows;
    state.previous_rates = front.previous_rates;
    state.focus = front.focus;
    state.queried = front.queried;
    state.learner_updates = front.learner_updates;
    state.decided_at = front.decided_at;
    Ok(state)
}

/// The newest goal states of each target in a snapshot, as an evaluation reads them.
#[derive(Debug, Clone, PartialEq)]
pub struct NewestGoalStates {
    /// The map of the run.
    pub map: String,
    /// Learner updates the daemon had seen when it wrote the snapshot.
    pub learner_updates: u64,
    /// Per target, its newest stacks, newest first.
    pub stacks: Vec<Vec<Vec<u8>>>,
}

/// Reads the newest `per_target` goal states of each target from `dir/storage.snapshot`,
/// seeking to their stacks rather than reading the whole file (a full storage is 2.8 GB), so
/// the checksum is not verified. The file is opened once: a snapshot renamed over it meanwhile
/// does not change what is read.
pub fn newest_goal_states(
    dir: &Path,
    per_target: usize,
) -> Result<NewestGoalStates, SnapshotError> {
    use std::io::{Seek, SeekFrom};
    let path = dir.join(FILE_NAME);
    let (mut r, file_len) = open(&path)?;
    let front = read_front(&mut r, file_len, None)?;
    let stacks_at = r.sum.length;
    let mut file = r.inner.into_inner();
    let io = |source| SnapshotError::Io {
        path: path.clone(),
        source,
    };
    let held = front.entries.len() as u64;
    let mut stacks = vec![Vec::new(); front.targets];
    // Slot `inserted mod capacity` is written next, so the newest is the one before it; `age`
    // never exceeds `inserted - 1`.
    for age in 0..held {
        let slot = (front.inserted - 1 - age) % front.capacity;
        let label = front.entries[slot as usize].label as usize;
        if stacks[label].len() >= per_target {
            if stacks.iter().all(|s| s.len() >= per_target) {
                break;
            }
            continue;
        }
        let mut stack = vec![0u8; STACK_BYTES];
        file.seek(SeekFrom::Start(stacks_at + slot * STACK_BYTES as u64))
            .map_err(io)?;
        file.read_exact(&mut stack).map_err(|source| {
            if source.kind() == io::ErrorKind::UnexpectedEof {
                SnapshotError::Truncated {
                    path: path.clone(),
                    part: "stacks",
                }
            } else {
                io(source)
            }
        })?;
        stacks[label].push(stack);
    }
    Ok(NewestGoalStates {
        map: front.map,
        learner_updates: front.learner_updates,
        stacks,
    })
}

#[cfg(test)]
mod tests {
    use proto::MapName;

    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("lsa-snap-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn config() -> DaemonConfig {
        let mut c = DaemonConfig::new(MapName::Studio2N2H, "lsa").unwrap();
        c.capacity = 8;
        c.warmup = 2;
        c.window = 5;
        c
    }

    /// A state with the FIFO wrapped (11 inserts into 8), a focus, windows and samples.
    fn busy_state() -> State {
        let mut s = State::new(config());
        for i in 0..11u32 {
            let stack = vec![i as u8 * 7; STACK_BYTES];
            let entry = Entry {
                label: i % 3,
                actor_id: i,
                episode_id: 100 + i as u64,
                arrival_update: 0,
            };
            s.add_goal(entry, &stack).unwrap();
            s.record_episode(i % 4, i % 2 == 0, 1).unwrap();
        }
        s.observe_updates(120);
        s.draw_batch(6);
        s
    }

    #[test]
    fn a_snapshot_round_trips_everything_including_the_fifo_position() {
        let dir = scratch("round-trip");
        let mut s = busy_state();
        let bytes = write(&s, &dir).unwrap();
        assert_eq!(bytes, std::fs::metadata(dir.join(FILE_NAME)).unwrap().len());
        let mut r = read(&dir, &config()).unwrap();
        assert_eq!(r.storage().entries(), s.storage().entries());
        assert_eq!(r.storage().occupied_stacks(), s.storage().occupied_stacks());
        assert_eq!(r.storage().totals(), s.storage().totals());
        assert_eq!(r.storage().inserted(), 11);
        assert_eq!(r.success_rates(), s.success_rates());
        assert_eq!(r.previous_rates, s.previous_rates);
        assert_eq!((r.focus(), r.learner_updates()), (s.focus(), 120));
        assert_eq!((r.decided_at, r.queried()), (s.decided_at, s.queried()));
        // The next insert goes to the same slot (slot 11 mod 8 = 3) in both.
        let stack = vec![9u8; STACK_BYTES];
        let e = *s.storage().entry(0);
        s.add_goal(e, &stack).unwrap();
        r.add_goal(e, &stack).unwrap();
        assert_eq!(r.storage().entries(), s.storage().entries());
        assert!(
            std::fs::read_dir(&dir).unwrap().count() == 1,
            "no temporary left"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn bad_files_are_named_errors_and_left_in_place() {
        let dir = scratch("bad");
        write(&busy_state(), &dir).unwrap();
        let path = dir.join(FILE_NAME);
        let good = std::fs::read(&path).unwrap();
        let check = |bytes: &[u8], config: &DaemonConfig, expect: &str| {
            std::fs::write(&path, bytes).unwrap();
            let err = read(&dir, config).err().expect("refused").to_string();
            assert!(
                err.contains(expect) && err.contains("storage.snapshot") && !err.contains('\n'),
                "{err}"
            );
            assert_eq!(
                std::fs::read(&path).unwrap(),
                bytes,
                "the file is untouched"
            );
        };
        check(&good[..good.len() / 2], &config(), "truncated");
        check(
            &good[..good.len() - 3],
            &config(),
            "truncated (the file ends before its checksum)",
        );
        check(
            b"PK\x03\x04 a zip file, not ours",
            &config(),
            "not a goal-storage snapshot",
        );
        let mut flipped = good.clone();
        flipped[good.len() - 100] ^= 1;
        check(&flipped, &config(), "checksum");
        let mut newer = good.clone();
        newer[8] = FORMAT as u8 + 1;
        check(&newer, &config(), "format 2");
        let mut longer = good.clone();
        longer.push(0);
        check(&longer, &config(), "bytes after the checksum");
        // The entry count sits before 8 entries of 24 bytes, 8 stacks and the checksum; a
        // corrupt count far beyond the file is refused before anything is allocated for it.
        let mut huge = good.clone();
        let at = good.len() - 8 - 8 * STACK_BYTES - 8 * 24 - 8;
        assert_eq!(u64::from_le_bytes(good[at..at + 8].try_into().unwrap()), 8);
        huge[at..at + 8].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let mut roomy = config();
        roomy.capacity = 1 << 41;
        huge[12 + 4 + 11..12 + 4 + 11 + 8].copy_from_slice(&(1u64 << 41).to_le_bytes());
        check(
            &huge,
            &roomy,
            "truncated (the file ends before its entries)",
        );
        let mut other = config();
        other.capacity = 16;
        check(&good, &other, "capacity 8, this run has 16");
        let mut maze = config();
        maze.map = MapName::Maze2N2H;
        check(&good, &maze, "map studio-2n2h, this run has maze-2n2h");
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// Of busy_state's 11 inserts into 8 slots (label i mod 3, stack bytes 7i), slots hold
    /// i = 3..=10: label 0 has 3, 6, 9; label 1 has 4, 7, 10; label 2 has 5, 8; label 3 none.
    /// The newest two of each, newest first, are bytes (63, 42), (70, 49), (56, 35); asking
    /// for five gives what there is.
    #[test]
    fn the_newest_goal_states_of_each_target_are_read_by_seeking() {
        let dir = scratch("newest");
        write(&busy_state(), &dir).unwrap();
        let firsts = |n| -> Vec<Vec<u8>> {
            let newest = newest_goal_states(&dir, n).unwrap();
            assert_eq!(
                (newest.map.as_str(), newest.learner_updates),
                ("studio-2n2h", 120)
            );
            assert!(
                newest
                    .stacks
                    .iter()
                    .flatten()
                    .all(|s| s.len() == STACK_BYTES)
            );
            newest
                .stacks
                .iter()
                .map(|t| t.iter().map(|s| s[0]).collect())
                .collect()
        };
        assert_eq!(
            firsts(2),
            [vec![63, 42], vec![70, 49], vec![56, 35], vec![]]
        );
        assert_eq!(firsts(5)[0], [63, 42, 21]);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn the_checksum_does_not_depend_on_how_the_bytes_are_split() {
        let data: Vec<u8> = (0..1_000u32).map(|i| (i * 31 % 251) as u8).collect();
        let mut whole = Checksum::new();
        whole.update(&data);
        let mut pieces = Checksum::new();
        for chunk in data.chunks(13) {
            pieces.update(chunk);
        }
        assert_eq!(whole.finish(), pieces.finish());
        let mut other = Checksum::new();
        other.update(&data[..999]);
        let mut again = Checksum::new();
        again.update(&data);
        assert_ne!(other.finish(), again.finish());
    }

    #[test]
    fn stale_temporaries_are_removed() {
        let dir = scratch("stale");
        std::fs::write(temporary_in(&dir, 4242), b"half a snapshot").unwrap();
        std::fs::write(dir.join("keep.csv"), b"x").unwrap();
        assert_eq!(remove_stale_temporaries(&dir).unwrap(), 1);
        assert!(dir.join("keep.csv").exists());
        std::fs::remove_dir_all(dir).unwrap();
    }
}

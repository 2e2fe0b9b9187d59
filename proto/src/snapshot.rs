//! The goal storage on disk: `storage.snapshot`, the daemon's state between runs of it. This
//! is the format, shared by its writer (the storage daemon) and its readers (the daemon when it
//! restarts, the evaluator for the newest goal states).
//!
//! Layout (little endian): the magic `LSAGOALS`, the format number, the map's name, capacity,
//! window, targets, FIFO position, learner updates, the update of the last focus decision and
//! the focus (−1 for none); per target the totals `M_x`, `k_x`, the training episodes, the
//! previous rates and the success window's outcomes; the entries of the occupied slots in slot
//! order; their stacks; last, a checksum of everything before it.
//!
//! Format 2 holds each stack packed (`crate::packed`): a table of the packed lengths, one u32
//! per entry, then the packed stacks back to back. Format 1, written before the storage was
//! packed, holds the raw stacks back to back (28,224 bytes each) and is still read: the daemon
//! packs its stacks as it loads them and writes format 2 from then on.
//!
//! A file that is truncated, foreign, corrupt, of another format, or of another map, capacity
//! or window is an error naming the file and what is wrong.

use std::fs::File;
use std::io::{self, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use crate::STACK_BYTES;
use crate::run_files::SNAPSHOT_FILE;

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"LSAGOALS";
/// The format written; bump when the layout changes.
pub const FORMAT: u32 = 2;
/// The format of the raw stacks, still read.
pub const RAW_FORMAT: u32 = 1;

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
    #[error("snapshot {path}: format {found}, this daemon reads formats {RAW_FORMAT} and {FORMAT}")]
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

impl Default for Checksum {
    fn default() -> Self {
        Checksum::new()
    }
}

/// The word-wise checksum of the file: each 8-byte little-endian word is mixed in with a
/// multiply, the tail bytes as one zero-padded word, the length last.
#[derive(Clone)]
pub struct Checksum {
    hash: u64,
    tail: Vec<u8>,
    length: u64,
}

impl Checksum {
    /// A checksum of nothing yet.
    pub fn new() -> Checksum {
        Checksum {
            hash: 0x9e37_79b9_7f4a_7c15,
            tail: Vec::with_capacity(8),
            length: 0,
        }
    }

    fn mix(&mut self, word: u64) {
        self.hash = (self.hash ^ word).wrapping_mul(0x0000_0100_0000_01b3) ^ (self.hash >> 29);
    }

    /// Mixes in `bytes`.
    pub fn update(&mut self, mut bytes: &[u8]) {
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

    /// Bytes mixed in so far.
    pub fn length(&self) -> u64 {
        self.length
    }

    /// The checksum of everything mixed in.
    pub fn finish(mut self) -> u64 {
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
pub struct Summing<W> {
    /// Where the bytes go.
    pub inner: W,
    /// The checksum so far.
    pub sum: Checksum,
}

impl<W: Write> Summing<W> {
    /// Writes `bytes`.
    pub fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.sum.update(bytes);
        self.inner.write_all(bytes)
    }
    /// Writes `v`.
    pub fn u32(&mut self, v: u32) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }
    /// Writes `v`.
    pub fn u64(&mut self, v: u64) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }
}

/// The temporary file a writer in process `pid` uses beside `dir`'s snapshot.
pub fn temporary_in(dir: &Path, pid: u32) -> PathBuf {
    dir.join(format!("{SNAPSHOT_FILE}.tmp.{pid}"))
}

/// Removes temporary files a killed writer left in `dir`.
pub fn remove_stale_temporaries(dir: &Path) -> io::Result<usize> {
    let stem = format!("{SNAPSHOT_FILE}.tmp.");
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)?.flatten() {
        if entry.file_name().to_string_lossy().starts_with(&stem) {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// A reader that checksums what it reads and names the part a short read was in.
pub struct Reading<'p, R> {
    /// Where the bytes come from.
    pub inner: R,
    /// The checksum so far.
    pub sum: Checksum,
    /// The file, for errors.
    pub path: &'p Path,
}

impl<R: Read> Reading<'_, R> {
    /// Fills `buf`; a short read names `part`.
    pub fn fill(&mut self, buf: &mut [u8], part: &'static str) -> Result<(), SnapshotError> {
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
    /// Reads a u32 of `part`.
    pub fn u32(&mut self, part: &'static str) -> Result<u32, SnapshotError> {
        let mut b = [0u8; 4];
        self.fill(&mut b, part)?;
        Ok(u32::from_le_bytes(b))
    }
    /// Reads a u64 of `part`.
    pub fn u64(&mut self, part: &'static str) -> Result<u64, SnapshotError> {
        let mut b = [0u8; 8];
        self.fill(&mut b, part)?;
        Ok(u64::from_le_bytes(b))
    }
}

/// Whether `dir` holds a snapshot.
pub fn exists(dir: &Path) -> bool {
    dir.join(SNAPSHOT_FILE).exists()
}

/// One stored goal state's record (its stack is stored apart, in slot order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EntryRecord {
    /// The target.
    pub label: u32,
    /// The actor that collected it.
    pub actor_id: u32,
    /// That actor's episode.
    pub episode_id: u64,
    /// The learner update at which it arrived.
    pub arrival_update: u64,
}

/// Everything of a snapshot before its stacks, checked for consistency with itself only.
pub struct Front {
    /// The layout: [`FORMAT`], or [`RAW_FORMAT`] for a snapshot of raw stacks.
    pub format: u32,
    /// The map.
    pub map: String,
    /// The storage's capacity.
    pub capacity: u64,
    /// Targets on the map.
    pub targets: usize,
    /// Goal states inserted ever (the FIFO position).
    pub inserted: u64,
    /// Learner updates the daemon had seen.
    pub learner_updates: u64,
    /// The update of the last focus decision.
    pub decided_at: u64,
    /// The focused target.
    pub focus: Option<usize>,
    /// Per target, goal states collected (`M_x`).
    pub collected: Vec<u64>,
    /// Per target, goal states sampled (`k_x`).
    pub sampled: Vec<u64>,
    /// Per target, training episodes.
    pub queried: Vec<u64>,
    /// Per target, the previous success rate.
    pub previous_rates: Vec<f64>,
    /// Per target, the success window's outcomes (1 for a success), oldest first.
    pub histories: Vec<Vec<u8>>,
    /// The occupied slots' records, in slot order.
    pub entries: Vec<EntryRecord>,
    /// Format 2: each entry's packed length, in slot order (empty in format 1).
    pub packed_lengths: Vec<u32>,
}

/// The settings a snapshot must have been made with to be read back.
#[derive(Debug, Clone, Copy)]
pub struct Expected<'a> {
    /// The map.
    pub map: &'a str,
    /// The storage's capacity.
    pub capacity: u64,
    /// The success window.
    pub window: u64,
    /// Targets on the map.
    pub targets: usize,
}

/// The error for a file that is inconsistent in `why`.
pub fn corrupt(path: &Path, why: String) -> SnapshotError {
    SnapshotError::Corrupt {
        path: path.to_path_buf(),
        why,
    }
}

/// Opens `path` for reading through a checksumming reader; returns it and the file's length.
pub fn open(path: &Path) -> Result<(Reading<'_, BufReader<File>>, u64), SnapshotError> {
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
    config: &Expected<'_>,
    (map, capacity, window, targets): (&str, u64, u64, usize),
) -> Result<(), SnapshotError> {
    let mismatch = |what, found: String, expected: String| SnapshotError::Mismatch {
        path: path.to_path_buf(),
        what,
        found,
        expected,
    };
    if map != config.map {
        return Err(mismatch("map", map.to_string(), config.map.to_string()));
    }
    if capacity != config.capacity {
        return Err(mismatch(
            "capacity",
            capacity.to_string(),
            config.capacity.to_string(),
        ));
    }
    if window != config.window {
        return Err(mismatch(
            "success window",
            window.to_string(),
            config.window.to_string(),
        ));
    }
    if targets != config.targets {
        return Err(corrupt(path, format!("{targets} targets for {map}")));
    }
    Ok(())
}

/// Reads the front of a snapshot of `file_len` bytes: magic, format, header, per-target totals
/// and windows, and the entries; with `expect`, a header of other settings is refused before
/// anything else is read. Every count is checked against the file's length before it sizes an
/// allocation, so a corrupt count is an error, not an attempt to allocate gigabytes.
pub fn read_front<R: Read>(
    r: &mut Reading<'_, R>,
    file_len: u64,
    expect: Option<&Expected<'_>>,
) -> Result<Front, SnapshotError> {
    let path = r.path.to_path_buf();
    let mut magic = [0u8; 8];
    r.fill(&mut magic, "magic bytes")?;
    if &magic != MAGIC {
        return Err(SnapshotError::Foreign { path });
    }
    let format = r.u32("format")?;
    if format != FORMAT && format != RAW_FORMAT {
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

    let (mut collected, mut sampled) = (vec![0; n], vec![0; n]);
    let mut queried = vec![0; n];
    let mut previous_rates = vec![0.0; n];
    let mut histories = Vec::with_capacity(n);
    for x in 0..n {
        collected[x] = r.u64("per-target totals")?;
        sampled[x] = r.u64("per-target totals")?;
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
    // The least each entry costs: its record and a raw stack, or its record and a length.
    let least = if format == RAW_FORMAT {
        24 + STACK_BYTES as u64
    } else {
        24 + 4
    };
    if (held as u64).saturating_mul(least) > file_len {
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
        entries.push(EntryRecord {
            label,
            actor_id: u32::from_le_bytes(raw[4..8].try_into().unwrap()),
            episode_id: u64::from_le_bytes(raw[8..16].try_into().unwrap()),
            arrival_update: u64::from_le_bytes(raw[16..24].try_into().unwrap()),
        });
    }
    let mut packed_lengths = Vec::new();
    if format == FORMAT {
        packed_lengths.reserve(held);
        let most = crate::packed::max_packed_bytes() as u32;
        let mut total = 0u64;
        for slot in 0..held {
            let len = r.u32("packed lengths")?;
            if len == 0 || len > most {
                return Err(corrupt(
                    &path,
                    format!("slot {slot}'s stack packed into {len} bytes (at most {most})"),
                ));
            }
            total += u64::from(len);
            packed_lengths.push(len);
        }
        if total > file_len {
            return Err(SnapshotError::Truncated {
                path,
                part: "stacks",
            });
        }
    }
    Ok(Front {
        format,
        map,
        capacity,
        targets: n,
        inserted,
        learner_updates,
        decided_at,
        focus,
        collected,
        sampled,
        queried,
        previous_rates,
        histories,
        entries,
        packed_lengths,
    })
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
/// seeking to their stacks rather than reading the whole file (a full storage is 0.3 GB packed,
/// 2.8 GB in format 1), so the checksum is not verified; a packed stack that does not unpack
/// is a corrupt file. The file is opened once: a snapshot renamed over it meanwhile
/// does not change what is read.
pub fn newest_goal_states(
    dir: &Path,
    per_target: usize,
) -> Result<NewestGoalStates, SnapshotError> {
    use std::io::{Seek, SeekFrom};
    let path = dir.join(SNAPSHOT_FILE);
    let (mut r, file_len) = open(&path)?;
    let front = read_front(&mut r, file_len, None)?;
    let stacks_at = r.sum.length;
    let mut file = r.inner.into_inner();
    let io = |source| SnapshotError::Io {
        path: path.clone(),
        source,
    };
    let held = front.entries.len() as u64;
    // How long each slot's stack is in the file, and where it starts from the stacks' first
    // byte.
    let lengths: Vec<u64> = if front.format == RAW_FORMAT {
        vec![STACK_BYTES as u64; held as usize]
    } else {
        front.packed_lengths.iter().map(|&l| u64::from(l)).collect()
    };
    let starts: Vec<u64> = lengths
        .iter()
        .scan(0, |at, &len| {
            *at += len;
            Some(*at - len)
        })
        .collect();
    let mut unpacker = crate::packed::Unpacker::new();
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
        let mut stored = vec![0u8; lengths[slot as usize] as usize];
        file.seek(SeekFrom::Start(stacks_at + starts[slot as usize]))
            .map_err(io)?;
        file.read_exact(&mut stored).map_err(|source| {
            if source.kind() == io::ErrorKind::UnexpectedEof {
                SnapshotError::Truncated {
                    path: path.clone(),
                    part: "stacks",
                }
            } else {
                io(source)
            }
        })?;
        let stack = if front.format == RAW_FORMAT {
            stored
        } else {
            let mut stack = vec![0u8; STACK_BYTES];
            unpacker
                .unpack(&stored, &mut stack)
                .map_err(|why| corrupt(&path, format!("slot {slot}: {why}")))?;
            stack
        };
        stacks[label].push(stack);
    }
    Ok(NewestGoalStates {
        map: front.map,
        learner_updates: front.learner_updates,
        stacks,
    })
}

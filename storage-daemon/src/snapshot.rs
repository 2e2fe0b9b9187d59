//! The daemon's state on disk: `storage.snapshot` in the run directory, in the format of
//! `proto::snapshot`.
//!
//! It is written to a temporary file in the same directory, fsynced, renamed over the old one
//! and the directory fsynced, so a crash leaves either the old snapshot or the new one. A file
//! the daemon refuses is never overwritten by a restart (the daemon stops instead).

use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::Path;

use proto::STACK_BYTES;
use proto::run_files::SNAPSHOT_FILE;
use proto::snapshot::{Checksum, Expected, FORMAT, MAGIC, Summing, corrupt, open, read_front};
pub use proto::snapshot::{SnapshotError, exists, remove_stale_temporaries, temporary_in};

use crate::config::DaemonConfig;
use crate::rules::SuccessWindows;
use crate::state::State;
use crate::storage::{Entry, GoalStorage, Totals};

/// Writes `state` to `dir/storage.snapshot` atomically; returns the bytes written.
pub fn write(state: &State, dir: &Path) -> Result<u64, SnapshotError> {
    let path = dir.join(SNAPSHOT_FILE);
    let temporary = temporary_in(dir, std::process::id());
    let written = (|| -> io::Result<u64> {
        let file = File::create(&temporary)?;
        let mut out = Summing {
            inner: BufWriter::with_capacity(1 << 20, file),
            sum: Checksum::new(),
        };
        write_body(state, &mut out)?;
        let sum = out.sum.clone().finish();
        out.inner.write_all(&sum.to_le_bytes())?;
        let length = out.sum.length() + 8;
        let file = out.inner.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        Ok(length)
    })();
    let length = written.map_err(|source| {
        // A full disk leaves no half-written snapshot holding the space.
        let _ = std::fs::remove_file(&temporary);
        SnapshotError::Io {
            path: temporary.clone(),
            source,
        }
    })?;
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

/// Reads `dir/storage.snapshot` into a state for `config`; a file made with another map,
/// capacity or window is refused.
pub fn read(dir: &Path, config: &DaemonConfig) -> Result<State, SnapshotError> {
    let path = dir.join(SNAPSHOT_FILE);
    let (mut r, file_len) = open(&path)?;
    let expected = Expected {
        map: config.map.as_str(),
        capacity: config.capacity as u64,
        window: config.window as u64,
        targets: config.targets(),
    };
    let front = read_front(&mut r, file_len, Some(&expected))?;
    let mut windows = SuccessWindows::new(front.targets, config.window);
    for (x, history) in front.histories.iter().enumerate() {
        for &outcome in history {
            windows.record(x, outcome != 0);
        }
    }
    let held = front.entries.len();
    let totals = Totals {
        collected: front.collected,
        sampled: front.sampled,
    };
    let entries = front
        .entries
        .iter()
        .map(|e| Entry {
            label: e.label,
            actor_id: e.actor_id,
            episode_id: e.episode_id,
            arrival_update: e.arrival_update,
        })
        .collect();
    let inserted = front.inserted;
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
    state.restored = true;
    Ok(state)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use proto::MapName;
    use proto::snapshot::newest_goal_states;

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
        assert_eq!(
            bytes,
            std::fs::metadata(dir.join(SNAPSHOT_FILE)).unwrap().len()
        );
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
        let path = dir.join(SNAPSHOT_FILE);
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

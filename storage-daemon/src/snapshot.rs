//! The daemon's state on disk: `storage.snapshot` in the run directory, in the format of
//! `proto::snapshot`. The packed stacks go to disk as the storage holds them; a snapshot of
//! format 1 (raw stacks) is packed as it is read.
//!
//! It is written to a temporary file in the same directory, fsynced, renamed over the old one
//! and the directory fsynced, so a crash leaves either the old snapshot or the new one. A file
//! the daemon refuses is never overwritten by a restart (the daemon stops instead).

use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::Path;

use proto::STACK_BYTES;
use proto::packed::{Packer, Unpacker};
use proto::run_files::SNAPSHOT_FILE;
use proto::snapshot::{
    Checksum, Expected, FORMAT, MAGIC, RAW_FORMAT, Summing, corrupt, open, read_front,
};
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
    for packed in storage.packed_stacks() {
        out.u32(packed.len() as u32)?;
    }
    for packed in storage.packed_stacks() {
        out.put(packed)?;
    }
    Ok(())
}

/// Reads `dir/storage.snapshot` into a state for `config`; a file made with another map,
/// capacity or window is refused, and so is a packed stack that does not unpack (every stack of
/// format 2 is tried, so a bad one is found now rather than when a batch is served; those of
/// format 1 are packed here).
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
    let mut packer = Packer::new(config.compression_level).expect("a validated compression level");
    let mut packed = Vec::with_capacity(held);
    let mut stack = vec![0u8; STACK_BYTES];
    if front.format == RAW_FORMAT {
        for _ in 0..held {
            r.fill(&mut stack, "stacks")?;
            packed.push(packer.pack(&stack));
        }
    } else {
        for &len in &front.packed_lengths {
            let mut bytes = vec![0u8; len as usize].into_boxed_slice();
            r.fill(&mut bytes, "stacks")?;
            packed.push(bytes);
        }
    }
    let storage = GoalStorage::restore(
        (config.capacity, packer),
        (entries, packed),
        front.inserted,
        totals,
    );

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
    if front.format != RAW_FORMAT {
        let mut unpacker = Unpacker::new();
        for (slot, bytes) in storage.packed_stacks().iter().enumerate() {
            unpacker
                .unpack(bytes, &mut stack)
                .map_err(|why| corrupt(&path, format!("slot {slot}: {why}")))?;
        }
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
        assert_eq!(r.storage().packed_stacks(), s.storage().packed_stacks());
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
        check(
            &newer,
            &config(),
            "format 3, this daemon reads formats 1 and 2",
        );
        let mut longer = good.clone();
        longer.push(0);
        check(&longer, &config(), "bytes after the checksum");
        // The entry count sits before 8 entries of 24 bytes, 8 packed lengths, the packed
        // stacks and the checksum; a corrupt count far beyond the file is refused before
        // anything is allocated for it.
        let packed = busy_state().storage().packed_bytes() as usize;
        let mut huge = good.clone();
        let at = good.len() - 8 - packed - 8 * 4 - 8 * 24 - 8;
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
        // A packed length beyond zstd's bound, and a stack whose bytes are not zstd's, with
        // the checksum made right so that only the content is wrong.
        let lengths = good.len() - 8 - packed - 8 * 4;
        let resum = |bytes: &mut Vec<u8>| {
            let n = bytes.len() - 8;
            let mut sum = Checksum::new();
            sum.update(&bytes[..n]);
            let sum = sum.finish().to_le_bytes();
            bytes[n..].copy_from_slice(&sum);
        };
        let mut long = good.clone();
        long[lengths..lengths + 4].copy_from_slice(&100_000u32.to_le_bytes());
        resum(&mut long);
        check(&long, &config(), "slot 0's stack packed into 100000 bytes");
        let mut garbled = good.clone();
        garbled[lengths + 8 * 4] ^= 0xff;
        resum(&mut garbled);
        check(&garbled, &config(), "corrupt (slot 0: a packed stack of");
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

    /// `tests/fixtures/snapshot-format-1` was written by the daemon before the storage was
    /// packed (its bench: capacity 80, goal state `i` of label `i mod 4`, every byte of its
    /// stack `i mod 251`). It loads, its stacks are the same once unpacked, the evaluator reads
    /// its newest goal states, and what the daemon writes next is format 2, a fraction of it.
    #[test]
    fn a_snapshot_of_raw_stacks_still_loads_and_is_written_back_packed() {
        let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/snapshot-format-1")
            .join(SNAPSHOT_FILE);
        let dir = scratch("format-1");
        std::fs::copy(&fixture, dir.join(SNAPSHOT_FILE)).unwrap();
        let raw = std::fs::metadata(&fixture).unwrap().len();
        let mut c = DaemonConfig::new(MapName::Studio2N2H, "lsa").unwrap();
        c.capacity = 80;
        c.warmup = 80;
        let newest = newest_goal_states(&dir, 2).unwrap();
        let firsts: Vec<Vec<u8>> = newest
            .stacks
            .iter()
            .map(|t| t.iter().map(|s| s[0]).collect())
            .collect();
        assert_eq!(
            firsts,
            [vec![76, 72], vec![77, 73], vec![78, 74], vec![79, 75]]
        );

        let mut state = read(&dir, &c).unwrap();
        assert_eq!(state.storage().len(), 80);
        assert_eq!(state.storage().inserted(), 80);
        let mut stack = vec![0u8; STACK_BYTES];
        for slot in 0..80 {
            let e = *state.storage().entry(slot);
            assert_eq!((e.label, e.episode_id), ((slot % 4) as u32, slot as u64));
            state.storage.unpack(slot, &mut stack).unwrap();
            assert!(
                stack.iter().all(|&b| b as usize == slot % 251),
                "slot {slot}"
            );
        }
        let packed = write(&state, &dir).unwrap();
        assert!(packed * 50 < raw, "{packed} bytes packed of {raw}");
        let again = read(&dir, &c).unwrap();
        assert_eq!(again.storage().entries(), state.storage().entries());
        assert_eq!(
            again.storage().packed_stacks(),
            state.storage().packed_stacks()
        );
        assert_eq!(newest_goal_states(&dir, 2).unwrap(), newest);
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// Goal states of real play (random episodes on Studio-2N2H that reached their target)
    /// are held in under a fifth of their raw bytes, in memory and in the snapshot, and come
    /// back byte for byte. Before the storage was packed both were the raw bytes and more.
    #[test]
    fn goal_states_of_real_play_are_held_and_written_in_a_fifth_of_their_bytes() {
        let goals = crate::played::random_goal_states(MapName::Studio2N2H, 200, 5);
        let mut c = DaemonConfig::new(MapName::Studio2N2H, "gdan").unwrap();
        c.capacity = 200;
        c.warmup = 10;
        let mut state = State::new(c.clone());
        for (i, (label, stack)) in goals.iter().enumerate() {
            let entry = Entry {
                label: *label,
                actor_id: 0,
                episode_id: i as u64,
                arrival_update: 0,
            };
            state.add_goal(entry, stack).unwrap();
        }
        let raw = (goals.len() * STACK_BYTES) as u64;
        let held = state.storage().packed_bytes();
        assert!(held * 5 < raw, "{held} bytes held for {raw} raw");
        let dir = scratch("real-play");
        let written = write(&state, &dir).unwrap();
        assert!(written * 5 < raw, "{written} bytes written for {raw} raw");
        let mut back = read(&dir, &c).unwrap();
        let mut stack = vec![0u8; STACK_BYTES];
        for (slot, (label, original)) in goals.iter().enumerate() {
            assert_eq!(back.storage().entry(slot).label, *label);
            back.storage.unpack(slot, &mut stack).unwrap();
            assert!(&stack == original, "slot {slot} differs");
        }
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

//! The goal storage: a fixed number of goal states, each held packed (`proto::packed`),
//! replaced oldest first.
//!
//! Slot `i` holds the packed stack of the goal state stored there, in a buffer of exactly its
//! packed length (about a tenth of the 28,224 raw bytes), so a full storage of 100,000 holds
//! about 0.3 GB rather than 2.8. Slots are filled in arrival order and, once all are taken,
//! the `n`-th arrival replaces slot `n mod capacity`: one global FIFO, as in the authors' GDAN
//! code. Each label keeps the list of its slots, with each slot's position in that list, so an
//! eviction is O(1) and drawing `k` stacks of a label is O(k).

use proto::STACK_BYTES;
use proto::packed::{Packer, Unpacker};
use rand_core::Rng;

/// What is known of a stored goal state besides its stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry {
    /// The instruction the stack fulfilled.
    pub label: u32,
    /// The actor that sent it.
    pub actor_id: u32,
    /// That actor's episode counter.
    pub episode_id: u64,
    /// Learner updates the daemon had seen when it arrived.
    pub arrival_update: u64,
}

/// Per-target totals that outlive evictions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Totals {
    /// Goal states ever collected, `M_x`.
    pub collected: Vec<u64>,
    /// Goal states ever drawn into a SupCon batch, `k_x`.
    pub sampled: Vec<u64>,
}

/// The goal storage of one run.
pub struct GoalStorage {
    capacity: usize,
    packed: Vec<Box<[u8]>>,
    packed_bytes: u64,
    packer: Packer,
    unpacker: Unpacker,
    entries: Vec<Entry>,
    inserted: u64,
    by_label: Vec<Vec<u32>>,
    position: Vec<u32>,
    totals: Totals,
}

impl GoalStorage {
    /// An empty storage of `capacity` stacks for `targets` labels, packing with `packer`.
    pub fn new(targets: usize, capacity: usize, packer: Packer) -> GoalStorage {
        assert!(capacity > 0, "a goal storage holds at least one stack");
        assert!(
            capacity <= u32::MAX as usize,
            "capacity {capacity} above u32"
        );
        GoalStorage {
            capacity,
            packed: Vec::new(),
            packed_bytes: 0,
            packer,
            unpacker: Unpacker::new(),
            entries: Vec::new(),
            inserted: 0,
            by_label: vec![Vec::new(); targets],
            position: Vec::new(),
            totals: Totals {
                collected: vec![0; targets],
                sampled: vec![0; targets],
            },
        }
    }

    /// Stacks the storage can hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Labels it knows.
    pub fn targets(&self) -> usize {
        self.by_label.len()
    }

    /// Stacks held now.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it holds nothing.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Goal states ever inserted (the FIFO's position).
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Stacks held now, per label.
    pub fn stored(&self) -> Vec<u64> {
        self.by_label.iter().map(|s| s.len() as u64).collect()
    }

    /// `M_x` and `k_x`.
    pub fn totals(&self) -> &Totals {
        &self.totals
    }

    /// Entry `slot` (`slot < len()`).
    pub fn entry(&self, slot: usize) -> &Entry {
        &self.entries[slot]
    }

    /// The packed stack in `slot`.
    pub fn packed(&self, slot: usize) -> &[u8] {
        &self.packed[slot]
    }

    /// Unpacks the stack in `slot` into `out` (one stack's room).
    pub fn unpack(&mut self, slot: usize, out: &mut [u8]) -> Result<(), String> {
        self.unpacker
            .unpack(&self.packed[slot], out)
            .map_err(|why| format!("goal state in slot {slot}: {why}"))
    }

    /// Bytes of all packed stacks held (what the stacks cost in memory and in a snapshot).
    pub fn packed_bytes(&self) -> u64 {
        self.packed_bytes
    }

    /// The level new goal states are packed at.
    pub fn level(&self) -> i32 {
        self.packer.level()
    }

    /// Stores a goal state, replacing the oldest when full; returns its slot.
    pub fn insert(&mut self, entry: Entry, stack: &[u8]) -> usize {
        assert_eq!(stack.len(), STACK_BYTES, "a goal state is one stack");
        let label = entry.label as usize;
        assert!(label < self.targets(), "label {label} out of range");
        let slot = (self.inserted % self.capacity as u64) as usize;
        let packed = self.packer.pack(stack);
        self.packed_bytes += packed.len() as u64;
        if slot < self.entries.len() {
            self.unlink(slot);
            self.entries[slot] = entry;
            self.position[slot] = self.by_label[label].len() as u32;
            self.packed_bytes -= self.packed[slot].len() as u64;
            self.packed[slot] = packed;
        } else {
            self.entries.push(entry);
            self.position.push(self.by_label[label].len() as u32);
            self.packed.push(packed);
        }
        self.by_label[label].push(slot as u32);
        self.inserted += 1;
        self.totals.collected[label] += 1;
        slot
    }

    /// Removes `slot` from its label's list by moving that list's last slot into its place.
    fn unlink(&mut self, slot: usize) {
        let label = self.entries[slot].label as usize;
        let at = self.position[slot] as usize;
        let list = &mut self.by_label[label];
        let last = list.pop().expect("an occupied slot is in its label's list");
        if last as usize != slot {
            list[at] = last;
            self.position[last as usize] = at as u32;
        }
    }

    /// Draws `counts[x]` slots of each label `x` into `out` (label by label), without
    /// replacement inside a label when it holds enough, with replacement when it holds fewer,
    /// and counts them in `k_x`. A label that holds nothing is skipped (the batch rule never
    /// asks for one: see `rules::batch_counts`).
    pub fn sample(&mut self, counts: &[usize], rng: &mut impl Rng, out: &mut Vec<u32>) {
        assert_eq!(counts.len(), self.targets(), "one count per label");
        out.clear();
        for (label, &k) in counts.iter().enumerate() {
            let slots = &self.by_label[label];
            let n = slots.len();
            if k == 0 || n == 0 {
                continue;
            }
            let start = out.len();
            if k <= n {
                // Floyd's algorithm: k distinct positions of n in k draws.
                for j in n - k..n {
                    let t = below(rng, j as u64 + 1) as usize;
                    let pick = if out[start..].contains(&slots[t]) {
                        slots[j]
                    } else {
                        slots[t]
                    };
                    out.push(pick);
                }
            } else {
                for _ in 0..k {
                    out.push(slots[below(rng, n as u64) as usize]);
                }
            }
            self.totals.sampled[label] += (out.len() - start) as u64;
        }
    }

    /// Rebuilds a storage from a snapshot's parts (see `snapshot`): the entries of slots
    /// `0..entries.len()` in slot order with their packed stacks, the FIFO position and the
    /// totals.
    pub fn restore(
        (capacity, packer): (usize, Packer),
        (entries, packed): (Vec<Entry>, Vec<Box<[u8]>>),
        inserted: u64,
        totals: Totals,
    ) -> GoalStorage {
        let targets = totals.collected.len();
        let mut storage = GoalStorage::new(targets, capacity, packer);
        assert!(entries.len() <= capacity, "more entries than slots");
        assert_eq!(entries.len(), packed.len(), "one packed stack per entry");
        for (slot, entry) in entries.iter().enumerate() {
            let label = entry.label as usize;
            storage.position.push(storage.by_label[label].len() as u32);
            storage.by_label[label].push(slot as u32);
        }
        storage.entries = entries;
        storage.packed_bytes = packed.iter().map(|p| p.len() as u64).sum();
        storage.packed = packed;
        storage.inserted = inserted;
        storage.totals = totals;
        storage
    }

    /// The packed stacks of slots `0..len()`, in slot order (what a snapshot writes).
    pub fn packed_stacks(&self) -> &[Box<[u8]>] {
        &self.packed
    }

    /// All entries in slot order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }
}

/// A uniform integer in `0..n` (`n > 0`), by Lemire's multiply-and-reject.
fn below(rng: &mut impl Rng, n: u64) -> u64 {
    loop {
        let m = (rng.next_u64() as u128) * (n as u128);
        let low = m as u64;
        if low >= n.wrapping_neg() % n {
            return (m >> 64) as u64;
        }
    }
}

#[cfg(test)]
mod tests {
    use rand_pcg::Pcg64Mcg;

    use super::*;

    fn stack_of(byte: u8) -> Vec<u8> {
        vec![byte; STACK_BYTES]
    }

    fn storage(targets: usize, capacity: usize) -> GoalStorage {
        GoalStorage::new(targets, capacity, Packer::new(3).unwrap())
    }

    fn unpacked(s: &mut GoalStorage, slot: usize) -> Vec<u8> {
        let mut out = vec![0u8; STACK_BYTES];
        s.unpack(slot, &mut out).unwrap();
        out
    }

    fn entry(label: u32, episode_id: u64) -> Entry {
        Entry {
            label,
            actor_id: 0,
            episode_id,
            arrival_update: 0,
        }
    }

    /// Capacity 3, labels 0,1,0,1,1: the fourth arrival replaces slot 0 (label 0, episode 0),
    /// the fifth slot 1 (label 1, episode 1). Held: slot 0 = ep 3 (label 1), slot 1 = ep 4
    /// (label 1), slot 2 = ep 2 (label 0) → per label (1, 2); collected (2, 3).
    #[test]
    fn the_oldest_entry_is_replaced_first() {
        let mut s = storage(2, 3);
        for (ep, label) in [0u32, 1, 0, 1, 1].into_iter().enumerate() {
            s.insert(entry(label, ep as u64), &stack_of(ep as u8));
        }
        assert_eq!(s.len(), 3);
        assert_eq!(s.stored(), vec![1, 2]);
        assert_eq!(s.totals().collected, vec![2, 3]);
        assert_eq!(
            (0..3).map(|i| s.entry(i).episode_id).collect::<Vec<_>>(),
            vec![3, 4, 2]
        );
        assert_eq!(unpacked(&mut s, 0), stack_of(3));
        assert_eq!(unpacked(&mut s, 2), stack_of(2));
        // Five constant stacks went in and three are held: the count follows the evictions.
        let held: u64 = (0..3).map(|i| s.packed(i).len() as u64).sum();
        assert_eq!(s.packed_bytes(), held);
        assert!(
            held < 3 * 100,
            "a constant stack packs to a few bytes ({held} for 3)"
        );
    }

    /// After many random inserts, every label's list holds exactly the slots of that label and
    /// every slot's back-pointer is right: checked against a recount from the entries.
    #[test]
    fn label_lists_stay_consistent_through_random_inserts() {
        let mut rng = Pcg64Mcg::new(7);
        let mut s = storage(4, 50);
        let small = [0u8; STACK_BYTES];
        for ep in 0..1_000u64 {
            let label = below(&mut rng, 4) as u32;
            s.insert(entry(label, ep), &small);
            for (label, list) in s.by_label.iter().enumerate() {
                for (at, &slot) in list.iter().enumerate() {
                    assert_eq!(s.entries[slot as usize].label as usize, label);
                    assert_eq!(s.position[slot as usize] as usize, at);
                }
            }
            let recount = (0..4)
                .map(|l| s.entries.iter().filter(|e| e.label == l).count() as u64)
                .collect::<Vec<_>>();
            assert_eq!(s.stored(), recount);
        }
        // The last 50 arrivals are what is held.
        let mut held: Vec<u64> = s.entries.iter().map(|e| e.episode_id).collect();
        held.sort_unstable();
        assert_eq!(held, (950..1_000).collect::<Vec<_>>());
    }

    #[test]
    fn sampling_is_distinct_when_a_label_holds_enough_and_counts_k() {
        let mut rng = Pcg64Mcg::new(1);
        let mut s = storage(3, 100);
        let small = [0u8; STACK_BYTES];
        for ep in 0..30u64 {
            s.insert(entry((ep % 3) as u32, ep), &small);
        }
        let mut out = Vec::new();
        s.sample(&[10, 0, 4], &mut rng, &mut out);
        assert_eq!(out.len(), 14);
        let (first, second) = out.split_at(10);
        let mut distinct = first.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(
            distinct.len(),
            10,
            "label 0 holds 10: all of them, once each"
        );
        assert!(first.iter().all(|&x| s.entry(x as usize).label == 0));
        assert!(second.iter().all(|&x| s.entry(x as usize).label == 2));
        // Asking label 1 (10 held) for 25: with replacement, all from label 1.
        s.sample(&[0, 25, 0], &mut rng, &mut out);
        assert_eq!(out.len(), 25);
        assert!(out.iter().all(|&x| s.entry(x as usize).label == 1));
        assert_eq!(s.totals().sampled, vec![10, 25, 4]);
    }

    /// Floyd's draw is uniform: 3 of 6 slots, 60,000 times, each slot picked 30,000 ± 1 %.
    #[test]
    fn sampling_without_replacement_is_uniform() {
        let mut rng = Pcg64Mcg::new(3);
        let mut s = storage(1, 6);
        for ep in 0..6u64 {
            s.insert(entry(0, ep), &[0u8; STACK_BYTES]);
        }
        let mut hits = [0u32; 6];
        let mut out = Vec::new();
        for _ in 0..60_000 {
            s.sample(&[3], &mut rng, &mut out);
            for &x in &out {
                hits[x as usize] += 1;
            }
        }
        assert!(
            hits.iter().all(|&h| (29_700..=30_300).contains(&h)),
            "{hits:?}"
        );
    }

    #[test]
    fn restore_rebuilds_the_label_lists() {
        let mut s = storage(2, 4);
        for ep in 0..6u64 {
            s.insert(entry((ep % 2) as u32, ep), &stack_of(ep as u8));
        }
        let mut r = GoalStorage::restore(
            (4, Packer::new(3).unwrap()),
            (s.entries().to_vec(), s.packed_stacks().to_vec()),
            s.inserted(),
            s.totals().clone(),
        );
        assert_eq!(r.stored(), s.stored());
        assert_eq!(r.entries(), s.entries());
        assert_eq!(r.packed_bytes(), s.packed_bytes());
        for slot in 0..4 {
            assert_eq!(unpacked(&mut r, slot), unpacked(&mut s, slot));
        }
        // The next insert replaces the same slot in both.
        assert_eq!(
            r.insert(entry(0, 6), &stack_of(6)),
            s.insert(entry(0, 6), &stack_of(6))
        );
    }
}

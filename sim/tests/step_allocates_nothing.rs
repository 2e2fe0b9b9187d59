//! The simulator's step loop allocates nothing: counted by a global allocator that tallies the
//! allocations of the calling thread (a test binary of its own, so no other test interferes).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use proto::{Action, MapName};
use sim::{Env, seeded_rng, uniform_index};

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards every call to the system allocator unchanged; it only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, passed on as is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn reset_and_step_allocate_nothing() {
    for map in MapName::ALL {
        let mut env = Env::new(map, 3);
        let mut rng = seeded_rng(3, 0);
        env.reset(0);
        let before = allocations();
        for _ in 0..5_000 {
            if env.step(Action::ALL[uniform_index(&mut rng, 3)]).done() {
                env.reset(uniform_index(&mut rng, map.targets().len()));
            }
        }
        assert_eq!(allocations(), before, "{map}: the step loop allocated");
    }
}

//! Goal states: the observation stack an actor acted on when it reached its target,
//! actor → storage daemon. Nothing is dropped (the publisher waits).

use std::fmt;

use iceoryx2::prelude::*;

use crate::geometry::{MAX_ACTORS, STACK_BYTES};
use crate::services::{EXTRA_SUBSCRIBERS, PubSubFactory, PubSubShape, ServiceNames, open_pub_sub};
use crate::version::{ProtoError, versioned};

/// A goal state, labelled with the instruction it fulfilled.
#[derive(Clone, Copy, ZeroCopySend)]
#[type_name("lsa::GoalState")]
#[repr(C)]
pub struct GoalState {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// The actor that reached the goal.
    pub actor_id: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// The actor's episode counter.
    pub episode_id: u64,
    /// Instruction index: the label.
    pub label: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// The observation stack, `[16][42][42]`.
    pub observation: [u8; STACK_BYTES],
}

versioned!(GoalState, "goal-state");

impl GoalState {
    /// Writes a whole goal state at `out` (a loaned, uninitialised sample): this build's
    /// protocol version, the given fields and the stack; no field is left unwritten.
    ///
    /// # Safety
    /// `out` must be valid for writes of one `GoalState`.
    pub unsafe fn fill(
        out: *mut GoalState,
        (actor_id, run_id, episode_id): (u32, u64, u64),
        label: u32,
        stack: &[u8],
    ) {
        use std::ptr::{addr_of_mut, copy_nonoverlapping};
        assert_eq!(stack.len(), STACK_BYTES, "one stack");
        // SAFETY: the caller's `out` is valid for one `GoalState`; each field is written once.
        unsafe {
            addr_of_mut!((*out).version).write(crate::PROTOCOL_VERSION);
            addr_of_mut!((*out).actor_id).write(actor_id);
            addr_of_mut!((*out).run_id).write(run_id);
            addr_of_mut!((*out).episode_id).write(episode_id);
            addr_of_mut!((*out).label).write(label);
            addr_of_mut!((*out).reserved).write(0);
            let observation = addr_of_mut!((*out).observation) as *mut u8;
            copy_nonoverlapping(stack.as_ptr(), observation, STACK_BYTES);
        }
    }
}

impl fmt::Debug for GoalState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GoalState")
            .field("version", &self.version)
            .field("actor_id", &self.actor_id)
            .field("episode_id", &self.episode_id)
            .field("label", &self.label)
            .finish_non_exhaustive()
    }
}

/// Opens (or creates) the goal-state service of a run.
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PubSubFactory<S, GoalState>, ProtoError> {
    let shape = PubSubShape {
        publishers: MAX_ACTORS + EXTRA_SUBSCRIBERS,
        subscribers: 2,
        buffer: 16,
        history: 0,
        safe_overflow: false,
    };
    open_pub_sub(node, "goal-state", &names.goal_states(), shape)
}

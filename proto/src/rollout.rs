//! Rollouts: one whole episode, actor → learner.
//!
//! Nothing is dropped: the service has no safe overflow, so an actor waits while the learner's
//! queue is full, which bounds the policy lag.

use std::fmt;

use iceoryx2::prelude::*;

use crate::geometry::{MAX_ACTORS, MAX_EPISODE_STEPS, STACK_BYTES};
use crate::services::{EXTRA_SUBSCRIBERS, PubSubFactory, PubSubShape, ServiceNames, open_pub_sub};
use crate::version::{ProtoError, versioned};

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Outcome {
    /// T steps passed without touching a target.
    Timeout = 0,
    /// The instructed target was touched.
    Success = 1,
    /// Another target was touched.
    WrongTarget = 2,
}

impl Outcome {
    /// The outcome with this wire code.
    pub fn from_code(code: u8) -> Option<Outcome> {
        match code {
            0 => Some(Outcome::Timeout),
            1 => Some(Outcome::Success),
            2 => Some(Outcome::WrongTarget),
            _ => None,
        }
    }
}

/// One episode: the observation stack the policy acted on at every step, its actions and the
/// rewards that followed. Steps at and beyond `steps` are unused.
#[derive(Clone, Copy, ZeroCopySend)]
#[type_name("lsa::Rollout")]
#[repr(C)]
pub struct Rollout {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// The actor that played the episode.
    pub actor_id: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// The actor's episode counter.
    pub episode_id: u64,
    /// Version of the weights the actor acted with.
    pub behaviour_version: u64,
    /// Instruction index (see [`crate::MapName::targets`]).
    pub instruction: u32,
    /// Valid steps, 1..=[`MAX_EPISODE_STEPS`].
    pub steps: u32,
    /// Reward after each step.
    pub rewards: [f32; MAX_EPISODE_STEPS],
    /// NGU's intrinsic reward r_i of each step (of the state it led to); zeros for every other
    /// method. The learner trains on `rewards + β·intrinsic`.
    pub intrinsic: [f32; MAX_EPISODE_STEPS],
    /// Action index of each step.
    pub actions: [u8; MAX_EPISODE_STEPS],
    /// [`Outcome`] code.
    pub outcome: u8,
    /// Padding, zero.
    pub reserved: u8,
    /// `steps` observation stacks of [`STACK_BYTES`] each, back to back.
    pub observations: [u8; MAX_EPISODE_STEPS * STACK_BYTES],
}

versioned!(Rollout, "rollout");

/// Every field of a rollout but its stacks and the protocol version.
#[derive(Debug, Clone, Copy)]
pub struct RolloutHeader {
    /// The actor that played the episode.
    pub actor_id: u32,
    /// The run it belongs to.
    pub run_id: u64,
    /// The actor's episode counter.
    pub episode_id: u64,
    /// The weights version the episode was played with.
    pub behaviour_version: u64,
    /// The instruction.
    pub instruction: u32,
    /// Steps played (1 to `MAX_EPISODE_STEPS`).
    pub steps: u32,
    /// The rewards, zeros after `steps`.
    pub rewards: [f32; MAX_EPISODE_STEPS],
    /// The intrinsic rewards, zeros after `steps` (and for methods without NGU).
    pub intrinsic: [f32; MAX_EPISODE_STEPS],
    /// The actions, zeros after `steps`.
    pub actions: [u8; MAX_EPISODE_STEPS],
    /// [`Outcome::code`] of how it ended.
    pub outcome: u8,
}

impl Rollout {
    /// Writes a whole rollout at `out` (a loaned, uninitialised sample): `header`, this
    /// build's protocol version, `stacks` (the played steps' observation stacks back to back)
    /// and zeros after them. No field is left unwritten, so the sample may be taken as
    /// initialised afterwards.
    ///
    /// # Safety
    /// `out` must be valid for writes of one `Rollout`.
    pub unsafe fn fill(out: *mut Rollout, header: &RolloutHeader, stacks: &[u8]) {
        use std::ptr::{addr_of_mut, copy_nonoverlapping, write_bytes};
        let all = MAX_EPISODE_STEPS * STACK_BYTES;
        assert!(stacks.len() <= all, "{} stack bytes", stacks.len());
        // SAFETY: the caller's `out` is valid for one `Rollout`; each field is written once,
        // through raw pointers, and the observations in full.
        unsafe {
            addr_of_mut!((*out).version).write(crate::PROTOCOL_VERSION);
            addr_of_mut!((*out).actor_id).write(header.actor_id);
            addr_of_mut!((*out).run_id).write(header.run_id);
            addr_of_mut!((*out).episode_id).write(header.episode_id);
            addr_of_mut!((*out).behaviour_version).write(header.behaviour_version);
            addr_of_mut!((*out).instruction).write(header.instruction);
            addr_of_mut!((*out).steps).write(header.steps);
            addr_of_mut!((*out).rewards).write(header.rewards);
            addr_of_mut!((*out).intrinsic).write(header.intrinsic);
            addr_of_mut!((*out).actions).write(header.actions);
            addr_of_mut!((*out).outcome).write(header.outcome);
            addr_of_mut!((*out).reserved).write(0);
            let obs = addr_of_mut!((*out).observations) as *mut u8;
            copy_nonoverlapping(stacks.as_ptr(), obs, stacks.len());
            write_bytes(obs.add(stacks.len()), 0, all - stacks.len());
        }
    }
}

impl fmt::Debug for Rollout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Rollout")
            .field("version", &self.version)
            .field("actor_id", &self.actor_id)
            .field("episode_id", &self.episode_id)
            .field("behaviour_version", &self.behaviour_version)
            .field("instruction", &self.instruction)
            .field("steps", &self.steps)
            .field("outcome", &self.outcome)
            .finish_non_exhaustive()
    }
}

impl Rollout {
    /// The observation stack of step `t`.
    pub fn observation(&self, t: usize) -> &[u8] {
        &self.observations[t * STACK_BYTES..(t + 1) * STACK_BYTES]
    }
}

/// Opens (or creates) the rollout service of a run.
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PubSubFactory<S, Rollout>, ProtoError> {
    let shape = PubSubShape {
        publishers: MAX_ACTORS + EXTRA_SUBSCRIBERS,
        subscribers: 2,
        buffer: 1,
        history: 0,
        safe_overflow: false,
    };
    open_pub_sub(node, "rollout", &names.rollouts(), shape)
}

//! Episode results, actor → storage daemon: what the success-rate windows are made of.

use iceoryx2::prelude::*;

use crate::geometry::MAX_ACTORS;
use crate::services::{EXTRA_SUBSCRIBERS, PubSubFactory, PubSubShape, ServiceNames, open_pub_sub};
use crate::version::{ProtoError, versioned};

/// The result of one training episode.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("lsa::EpisodeResult")]
#[repr(C)]
pub struct EpisodeResult {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// The actor that played the episode.
    pub actor_id: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// The actor's episode counter.
    pub episode_id: u64,
    /// Version of the weights the actor acted with (0 while warming up at random).
    pub behaviour_version: u64,
    /// Instruction index.
    pub instruction: u32,
    /// Agent steps taken.
    pub steps: u32,
    /// [`crate::rollout::Outcome`] code.
    pub outcome: u8,
    /// Padding, zero.
    pub reserved: [u8; 3],
    /// Undiscounted return.
    pub episode_return: f32,
}

versioned!(EpisodeResult, "episode-result");

/// Opens (or creates) the episode-result service of a run.
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PubSubFactory<S, EpisodeResult>, ProtoError> {
    let shape = PubSubShape {
        publishers: MAX_ACTORS + EXTRA_SUBSCRIBERS,
        subscribers: 2,
        buffer: 64,
        history: 0,
        safe_overflow: false,
    };
    open_pub_sub(node, "episode-result", &names.episode_results(), shape)
}

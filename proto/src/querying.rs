//! The querying distribution, storage daemon → actors: which instruction to practise next.
//!
//! One sample is kept as history, so an actor that starts late gets the current distribution
//! at once; a slow actor loses old distributions rather than blocking the daemon.

use iceoryx2::prelude::*;

use crate::geometry::{MAX_ACTORS, MAX_TARGETS};
use crate::services::{EXTRA_SUBSCRIBERS, PubSubFactory, PubSubShape, ServiceNames, open_pub_sub};
use crate::version::{ProtoError, versioned};

/// The distribution actors draw each episode's instruction from.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("lsa::QueryingDistribution")]
#[repr(C)]
pub struct QueryingDistribution {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Targets on the map; entries of `probabilities` beyond it are zero.
    pub n_targets: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// Goal states in the storage now.
    pub goal_states: u64,
    /// Goal states the warm-up needs before learning starts.
    pub warmup_goal_states: u64,
    /// Learner updates the daemon has seen.
    pub learner_updates: u64,
    /// Increases with every distribution the daemon publishes.
    pub revision: u64,
    /// Probability of each instruction (sums to 1 over `n_targets`).
    pub probabilities: [f64; MAX_TARGETS],
    /// 1 while warming up: actors act uniformly at random.
    pub warming_up: u8,
    /// Padding, zero.
    pub reserved: [u8; 7],
}

versioned!(QueryingDistribution, "querying");

/// Opens (or creates) the querying service of a run.
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<PubSubFactory<S, QueryingDistribution>, ProtoError> {
    let shape = PubSubShape {
        publishers: 2,
        subscribers: MAX_ACTORS + EXTRA_SUBSCRIBERS,
        buffer: 1,
        history: 1,
        safe_overflow: true,
    };
    open_pub_sub(node, "querying", &names.querying(), shape)
}

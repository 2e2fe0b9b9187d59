//! Policy weights, learner → actors: a header and the flat `f32` parameters.
//!
//! A slow actor loses old weights rather than blocking the learner (safe overflow), and the
//! last weights are kept as history so a late-joining actor receives them at once.

use iceoryx2::prelude::*;

use crate::geometry::MAX_ACTORS;
use crate::services::{EXTRA_SUBSCRIBERS, MAX_NODES, ServiceNames, service_error, service_name};
use crate::version::{ProtoError, versioned};

/// The user header of a weights sample.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("lsa::WeightsHeader")]
#[repr(C)]
pub struct WeightsHeader {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// Version of these weights (increases with every optimizer step).
    pub weights_version: u64,
    /// Learner updates (episodes) behind these weights.
    pub learner_updates: u64,
    /// Parameters in the slice.
    pub n_params: u64,
}

versioned!(WeightsHeader, "weights");

/// The port factory of the weights service.
pub type WeightsFactory<S> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, [f32], WeightsHeader>;

/// Opens (or creates) the weights service of a run (the slice length is chosen by the publisher).
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<WeightsFactory<S>, ProtoError> {
    let name = names.weights();
    node.service_builder(&service_name("weights", &name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>()
        .max_nodes(MAX_NODES)
        .max_publishers(2)
        .max_subscribers(MAX_ACTORS + EXTRA_SUBSCRIBERS)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| service_error("weights", &name, e))
}

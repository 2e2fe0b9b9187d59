//! SupCon batches, learner ↔ storage daemon, as iceoryx2 request-response.
//!
//! The learner asks for a batch and says how many updates it has made (so "every 50 updates"
//! means learner updates); the daemon answers with the stacks and labels drawn by its sampling
//! rule, written once, straight into shared memory.

use std::fmt;

use iceoryx2::prelude::*;

use crate::geometry::STACK_BYTES;
use crate::services::{MAX_NODES, ServiceNames, service_error, service_name};
use crate::version::{ProtoError, versioned};

/// Largest SupCon batch a response can carry (the paper uses 80).
pub const MAX_SUPCON_BATCH: usize = 128;

/// A request for one SupCon batch.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("lsa::SamplingRequest")]
#[repr(C)]
pub struct SamplingRequest {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Stacks wanted, at most [`MAX_SUPCON_BATCH`].
    pub batch_size: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// Chosen by the learner, echoed in the response.
    pub request_id: u64,
    /// Updates the learner has made so far.
    pub learner_updates: u64,
}

versioned!(SamplingRequest, "sampling-request");

/// A SupCon batch: `count` stacks and their labels.
#[derive(Clone, Copy, ZeroCopySend)]
#[type_name("lsa::SamplingResponse")]
#[repr(C)]
pub struct SamplingResponse {
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Stacks in this batch (0 while the storage is empty).
    pub count: u32,
    /// The run of the sender (its manifest's `run_id`; 0 for processes started by hand).
    pub run_id: u64,
    /// The request's id.
    pub request_id: u64,
    /// The target adaptive sampling focuses on, or -1 when none is.
    pub focused_target: i32,
    /// Padding, zero.
    pub reserved: u32,
    /// Label of each stack.
    pub labels: [u32; MAX_SUPCON_BATCH],
    /// `count` stacks of [`STACK_BYTES`] each, back to back.
    pub observations: [u8; MAX_SUPCON_BATCH * STACK_BYTES],
}

versioned!(SamplingResponse, "sampling-response");

impl SamplingResponse {
    /// Writes a whole response at `out` (a loaned, uninitialised sample): this build's
    /// protocol version, the header, the `labels` (at most `MAX_SUPCON_BATCH`), the stack of
    /// each written by `stack(i, room)` into its place, and zeros after them; no field is left
    /// unwritten. The first error of `stack` is returned, after every field is written.
    ///
    /// # Safety
    /// `out` must be valid for writes of one `SamplingResponse`.
    pub unsafe fn fill<E>(
        out: *mut SamplingResponse,
        (run_id, request_id, focused_target): (u64, u64, i32),
        labels: &[u32],
        mut stack: impl FnMut(usize, &mut [u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        use std::ptr::{addr_of_mut, write_bytes};
        let count = labels.len();
        assert!(count <= MAX_SUPCON_BATCH, "a batch of {count}");
        let mut first_error = Ok(());
        // SAFETY: the caller's `out` is valid for one `SamplingResponse`; each field is
        // written once. The stacks' bytes are zeroed before `stack` sees them, so the slice it
        // gets is initialised memory of the sample.
        unsafe {
            addr_of_mut!((*out).version).write(crate::PROTOCOL_VERSION);
            addr_of_mut!((*out).count).write(count as u32);
            addr_of_mut!((*out).run_id).write(run_id);
            addr_of_mut!((*out).request_id).write(request_id);
            addr_of_mut!((*out).focused_target).write(focused_target);
            addr_of_mut!((*out).reserved).write(0);
            let mut all = [0u32; MAX_SUPCON_BATCH];
            all[..count].copy_from_slice(labels);
            addr_of_mut!((*out).labels).write(all);
            let stacks = addr_of_mut!((*out).observations) as *mut u8;
            write_bytes(stacks, 0, MAX_SUPCON_BATCH * STACK_BYTES);
            for i in 0..count {
                let room = std::slice::from_raw_parts_mut(stacks.add(i * STACK_BYTES), STACK_BYTES);
                if let (Err(e), Ok(())) = (stack(i, room), &first_error) {
                    first_error = Err(e);
                }
            }
        }
        first_error
    }
}

impl fmt::Debug for SamplingResponse {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SamplingResponse")
            .field("version", &self.version)
            .field("count", &self.count)
            .field("request_id", &self.request_id)
            .field("focused_target", &self.focused_target)
            .finish_non_exhaustive()
    }
}

/// The port factory of the sampling service.
pub type SamplingFactory<S> = iceoryx2::service::port_factory::request_response::PortFactory<
    S,
    SamplingRequest,
    (),
    SamplingResponse,
    (),
>;

/// Opens (or creates) the sampling service of a run.
pub fn open_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<SamplingFactory<S>, ProtoError> {
    let name = names.sampling();
    node.service_builder(&service_name("sampling", &name)?)
        .request_response::<SamplingRequest, SamplingResponse>()
        .max_nodes(MAX_NODES)
        .max_servers(2)
        .max_clients(4)
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .open_or_create()
        .map_err(|e| service_error("sampling", &name, e))
}

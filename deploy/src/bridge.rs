//! `bridge`: one run's hosts joined over zenoh, without changing the processes.
//!
//! iceoryx2 is shared memory on one host. A bridge process on each host carries a run's
//! messages between its local iceoryx2 services and a zenoh session (plain zenoh 1.x: the
//! iceoryx2 tunnel crates stop at iceoryx2 0.8 and relay no request-response):
//!
//! - on the **learner host** (`bridge learner --listen E`) it takes the rollouts, goal states and
//!   episode results that actor hosts put on zenoh and publishes them into the local services,
//!   and puts the learner's weights and the daemon's querying distribution on zenoh;
//! - on an **actor host** (`bridge actors --connect E`) it forwards the local actors' rollouts,
//!   goal states and results to zenoh and publishes the weights and the distribution into the
//!   local services for them.
//!
//! The data channels never drop: zenoh's links are reliable (TCP or TLS), its congestion
//! control blocks, queues are bounded, and a full queue blocks the local actors through
//! iceoryx2 as on one host; an actor host forwards nothing until the learner host's subscribers
//! are there. Rollouts go as zenoh queries that the learner host answers once the rollout is in
//! its iceoryx2 service, and an actor host has at most [`ROLLOUTS_IN_FLIGHT`] unanswered:
//! without that bound the links' buffers held some 30 rollouts, which the learner then trained
//! on with weights that many versions old. Weights and the distribution are latest-value (the
//! newest taken from iceoryx2, a ring of one on the actor host); a joining actor host asks for
//! the current weights at once. The SupCon request/response stays on the learner host.
//!
//! Every zenoh message is sealed with the protocol version, the run id and the map
//! ([`seal`]); one of another build, run or map is refused with one line and never reaches
//! iceoryx2. An actor host first asks the learner host who it is (its probe, key `lsa/run`):
//! another map or run, or no answer, ends it with one line. The payloads travel as the bytes of
//! their `#[repr(C)]` types (a rollout only up to its last step), so both hosts must run the same
//! build on the same architecture, which the protocol version stands for.
//!
//! Scouting is off: a session talks only to the endpoints it is given.
//!
//! One concern per file: `security` (the endpoint, TLS and user/password, the zenoh
//! configuration), `wire` (the seal and the payloads' bytes), `local` (the run's iceoryx2
//! services on this host), `link` (the keys and what both sides count and say), `learner_host`
//! and `actor_host` (the two sides); this file names what the bridge offers.

mod actor_host;
mod learner_host;
mod link;
mod local;
mod security;
mod wire;

pub use actor_host::{ActorSide, PROBE_TIMEOUT, actor_side, join};
pub use learner_host::{LearnerSide, learner_side};
pub use link::{KEY_RUN, ROLLOUTS_IN_FLIGHT};
pub use security::{Security, endpoint};
pub use wire::{Announce, Seal, rollout_wire_len, seal, unseal};

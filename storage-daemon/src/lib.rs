//! The storage daemon's library.
//!
//! The daemon owns the goal storage and decides which targets' goal states feed the learner's
//! SupCon batches (adaptive sampling) and which instruction the actors practise next (active
//! querying). It does not own the simulator, the network or the losses.
//!
//! - [`rules`]: the L-SA rules of SPEC §5 and the baselines, as pure functions;
//! - [`storage`]: the goal storage, each goal state packed, replaced oldest first;
//! - [`state`]: the rules applied to the storage and the counts, as the daemon runs them;
//! - [`snapshot`]: that state on disk;
//! - [`config`]: methods, presets and the checked configuration;
//! - [`daemon`]: the process over iceoryx2 (others ask it for batches through
//!   `proto::sampling_client`);
//! - [`inspect`] and [`bench`]: the commands of the same names; [`played`]: goal states of
//!   random play in the simulator, which the bench and the tests store.

pub mod bench;
pub mod config;
pub mod daemon;
pub mod inspect;
pub mod played;
pub mod rules;
pub mod snapshot;
pub mod state;
pub mod storage;

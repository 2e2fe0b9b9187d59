//! The actor: the built-in simulator ([`sim`](::sim)) and the commands that drive it without a
//! policy: the uniformly random agent ([`random_agent`]), pictures of what the agent sees
//! ([`picture`]) and the simulator benchmark ([`bench`]); and the acting loop of a training run
//! ([`acting`]) and the evaluation of a checkpoint ([`eval`], its episodes as GIFs: [`video`]), with the learner's network as a
//! read-only policy.
//!
//! The actor does not own the goal storage, the learning rules or the network's training: those belong
//! to the storage daemon and the learner, and reach it over the channels of `proto`.

pub mod acting;
pub mod bench;
pub mod cli;
pub mod engines;
pub mod eval;
pub mod ipc_bench;
pub mod novelty;
pub mod picture;
pub mod random_agent;
pub mod signals;
pub mod stats;
pub mod video;
pub mod world;

//! The L-SA learner's library: the paper's policy network ([`model`]), its losses ([`loss`]),
//! the AMSGrad optimiser with gradient clipping ([`optim`]) and checkpoints ([`checkpoint`]).
//!
//! Actors reuse [`model::Policy`] read-only for inference. This crate owns the maths of
//! learning; it does not own the simulator, the goal storage or the sampling rules.

pub mod bench;
pub mod checkpoint;
pub mod conv;
mod fused;
pub mod init;
mod kernels;
pub mod loss;
mod lstm;
pub mod model;
pub mod optim;
pub mod process;
pub mod runtime;
mod tensor_ops;
pub mod train;

pub use init::SeededInit;
pub use model::{EpisodeOutput, LstmState, ModelConfig, Policy, StepOutput};

#[cfg(test)]
mod testing;

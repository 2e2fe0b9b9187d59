//! The paper's policy network (SPEC §4) in candle: [`policy::Policy`] with its conv block
//! ([`conv`]), drawn deterministically by [`init`], its flat weights export and import, and the
//! process-wide [`runtime`] settings every process that runs it makes first.
//!
//! On the CPU the conv block and the episode's unrolled LSTM run as fused ops with their own
//! backward (crate-private modules `fused` and `lstm`, checked against candle's stock ops).
//!
//! The learner trains this network and the actors run read-only copies of it. This crate owns
//! the function and its gradients; it does not own the losses, the optimiser or checkpoints
//! (the learner's), nor acting (the actor's).

pub mod checkpoint;
pub mod conv;
mod direct;
mod fused;
pub mod init;
mod kernels;
mod lstm;
pub mod ngu;
pub mod policy;
pub mod runtime;
pub mod tensor_ops;

pub use init::SeededInit;
pub use ngu::{FrameStats, Ngu};
pub use policy::{EpisodeOutput, LstmState, ModelConfig, Policy, StepOutput};

#[cfg(any(test, feature = "test-support"))]
pub mod testing;

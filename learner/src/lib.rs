//! The L-SA learner's library: the paper's policy network ([`model`], drawn deterministically
//! by [`init`]), its losses ([`loss`]), the AMSGrad optimiser with gradient clipping
//! ([`optim`]), one optimizer step over episodes and a SupCon batch ([`train`]), checkpoints
//! ([`checkpoint`]), the process of a training run ([`process`]) and the speed benchmark
//! ([`bench`](mod@bench)).
//!
//! On the CPU the conv block and the episode's unrolled LSTM run as fused ops with their own
//! backward (crate-private modules `fused` and `lstm`, checked against candle's stock ops).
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

//! The L-SA learner's library: the losses of the paper's network ([`loss`]), the AMSGrad
//! optimiser with gradient clipping ([`optim`]), the authors' running gradient sums
//! ([`accumulate`]), one optimizer step over episodes and a SupCon batch ([`train`]), K
//! gradient workers computing updates side by side ([`workers`]),
//! checkpoints ([`checkpoint`]), the process of a training run
//! ([`process`]) and the speed benchmark ([`bench`](mod@bench)).
//!
//! The network itself, with its fused CPU ops, is the `model` crate's. This crate owns the
//! maths of learning; it does not own the network's function, the simulator, the goal storage
//! or the sampling rules.

pub mod accumulate;
pub mod bench;
pub mod checkpoint;
pub mod loss;
pub mod optim;
pub mod process;
pub mod train;
pub mod workers;

//! The storage daemon's library: the L-SA decision rules of SPEC §5 as pure functions
//! ([`rules`]).
//!
//! The daemon owns the goal storage and decides which targets' goal states feed the learner's
//! SupCon batches (adaptive sampling) and which instruction the actors practise next (active
//! querying). It does not own the simulator, the network or the losses.

pub mod rules;

//! Reporting, outside the processes: what a run directory's CSV files say, drawn and tabled.
//!
//! - [`figures`]: a run's PNG figures from its CSV files (the supervisor redraws them during a
//!   run; `actor plot` on demand), drawn by [`plot`] (plotters, with an embedded font, which
//!   also writes the captions of `actor eval --video`'s films);
//! - [`summary`]: an experiment's runs over seeds: curves with bands, final and best success,
//!   SEI, and the paper's tables ([`paper`]) with our numbers beside them;
//! - [`error`]: [`ReportError`], what can go wrong, one line naming the file.

pub mod error;
pub mod figures;
pub mod paper;
pub mod plot;
pub mod summary;

pub use error::ReportError;

//! Reporting, outside the processes: what a run directory's CSV files say, drawn and tabled.
//!
//! - [`figures`]: a run's PNG figures from its CSV files (the supervisor redraws them during a
//!   run; `actor plot` on demand), drawn by [`plot`] (plotters, with an embedded font, which
//!   also writes the captions of `actor eval --video`'s films);
//! - [`curves`]: a run directory's evaluation curves and how the run was made, and the mean,
//!   interpolation, updates-to-a-rate and SEI on curves that the summary and the diagnostics
//!   share;
//! - [`summary`]: an experiment's runs over seeds: curves with bands, final and best success,
//!   SEI, and the paper's tables ([`paper`]) with our numbers beside them;
//! - [`diagnostics`]: the L-SA diagnostics per method over seeds (the paper's Figures 5, 6
//!   and 9), from the runs' storage.csv and eval.csv;
//! - [`rliable`]: the interquartile mean over seeds and its stratified-bootstrap interval, as
//!   rliable computes them, beside mean ± std in the summary;
//! - [`tail`]: a run's CSV file read as it grows, the new whole rows at each look (for the
//!   live page and the TensorBoard log);
//! - [`tensorboard`]: the same CSV files as TensorBoard event files in `tb/` (the supervisor
//!   keeps them up to date during a run; `actor plot` writes them on demand);
//! - [`error`]: [`ReportError`], what can go wrong, one line naming the file.

pub mod curves;
pub mod diagnostics;
pub mod error;
pub mod figures;
pub mod paper;
pub mod plot;
pub mod rliable;
pub mod summary;
pub mod tail;
pub mod tensorboard;

pub use error::ReportError;

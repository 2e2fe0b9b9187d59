//! What can go wrong reading a run's files and writing its reports, each error one line
//! naming the file or the column.

use std::path::PathBuf;

use crate::plot::PlotError;

/// Why a figure, a table or a summary could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file or folder could not be read, created or written.
    #[error("cannot {what} {}: {source}", path.display())]
    Io {
        /// `read`, `create` or `write`.
        what: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A CSV file could not be parsed.
    #[error("cannot read {}: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// What the `csv` crate said (the line is in it).
        source: csv::Error,
    },
    /// A CSV file has no header.
    #[error("{} is empty", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A table lacks a column the report needs.
    #[error("no column `{column}` (columns: {columns})")]
    NoColumn {
        /// The column asked for.
        column: String,
        /// The columns there are, comma-separated.
        columns: String,
    },
    /// A folder given as a run is not one.
    #[error("{} is not a run directory (no run.json)", dir.display())]
    NotARun {
        /// The folder.
        dir: PathBuf,
    },
    /// A run has not been evaluated yet.
    #[error("{} has no evaluation yet (eval.csv)", dir.display())]
    NoEvaluation {
        /// The run directory.
        dir: PathBuf,
    },
    /// A run's manifest names a map this version does not know.
    #[error("{}: {source}", dir.display())]
    UnknownMap {
        /// The run directory.
        dir: PathBuf,
        /// The name and the known ones.
        source: proto::maps::UnknownMap,
    },
    /// A run's manifest could not be read.
    #[error(transparent)]
    Manifest(#[from] proto::manifest::ManifestError),
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// None of the folders given to a summary is an evaluated run.
    #[error("no run with an evaluation among {count} director(ies): {skipped}")]
    NothingToSummarise {
        /// How many folders were given.
        count: usize,
        /// Why each was left out.
        skipped: String,
    },
}

/// A [`ReportError::Io`] for `what` on `path`.
pub(crate) fn io(
    what: &'static str,
    path: &std::path::Path,
) -> impl Fn(std::io::Error) -> ReportError {
    let path = path.to_path_buf();
    move |source| ReportError::Io {
        what,
        path: path.clone(),
        source,
    }
}

//! Evaluation for `liquids`: exact Euclidean distance transforms, pixel precision and recall
//! at slack over all thresholds in one pass, and reports (`pr.csv`, `summary.json`).

pub mod edt;
pub mod experiment;
pub mod metric;
pub mod network;
pub mod plot;
pub mod score;

pub use metric::{Accumulator, Counts, SlackSummary, DEFAULT_SLACKS, THRESHOLDS};

/// Errors of evaluation.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O error on a path.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// A dataset that cannot be read.
    #[error(transparent)]
    Data(#[from] liquids_data::Error),
    /// A network or training error.
    #[error(transparent)]
    Nets(#[from] liquids_nets::Error),
    /// A file that cannot be used.
    #[error("{path}: {what}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        what: String,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

//! Closed-loop pouring in simulation (Schenck & Fox's motivation, and their ICRA 2017
//! follow-up): a controller tilts the source frame by frame ([`liquids_sim::controlled`]),
//! watching an estimate of the volume in the target, and returns it upright so that the
//! requested amount lands there.
//!
//! - [`controller`]: the controller (approach, flow regulation, a return timed by the liquid
//!   in flight);
//! - [`trial`]: one trial into a directory (`sim/`, `series.csv`, `pour.json`), with the
//!   estimate from the truth (`oracle`, the controller alone) or from perception;
//! - [`estimator`]: where a trial's estimate comes from ([`Estimator`]);
//! - [`perception`]: the estimate from rendered frames, a tracking network and a volume
//!   model, and the trial's video;
//! - [`network`]: the tracking network a pour perceives with, opened from its training run;
//! - [`volume`]: the volume model (millilitres from the network's liquid probabilities);
//! - [`fit`]: the volume model's fit on controlled pours and a dataset's sequences;
//! - [`bench`]: many trials over scenes, fills and requests, and their errors.
//!
//! Volumes are in millilitres, times in seconds, angles in degrees.

pub mod bench;
pub mod controller;
pub mod estimator;
pub mod fit;
pub mod network;
pub mod perception;
pub mod trial;
pub mod volume;

pub use controller::{Controller, ControllerConfig, Phase};
pub use estimator::Estimator;
pub use trial::{Mode, Oracle, PourResult, TrialConfig};

/// Errors of pouring.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A request that cannot be poured, or settings that contradict each other.
    #[error("{0}")]
    Request(String),
    /// A file that is not what it should be.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        what: String,
    },
    /// An I/O error on a path.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// The simulation's error.
    #[error(transparent)]
    Sim(#[from] liquids_sim::Error),
    /// A scene error.
    #[error(transparent)]
    Scene(#[from] liquids_scene::Error),
    /// A render error.
    #[error(transparent)]
    Render(#[from] liquids_render::Error),
    /// A dataset error.
    #[error(transparent)]
    Data(#[from] liquids_data::Error),
    /// A network error.
    #[error(transparent)]
    Nets(#[from] liquids_nets::Error),
    /// An evaluation (figure, video) error.
    #[error(transparent)]
    Eval(#[from] liquids_eval::Error),
}

impl Error {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl From<liquids_sim::files::PathError> for Error {
    fn from(e: liquids_sim::files::PathError) -> Error {
        Error::Io {
            path: e.path,
            source: e.source,
        }
    }
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Writes `bytes` to `path` atomically (the project's one rule: `liquids_sim::files`).
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    Ok(liquids_sim::files::write_atomic(path, bytes)?)
}

//! The `liquids` liquid solver: position-based fluids with exact signed-distance boundaries that
//! move, writing particle frames to disk.
//!
//! - [`pbf`]: the solver ([`Fluid`], [`SolverConfig`]);
//! - [`csf`]: its surface tension (a continuum surface force, curvature from a smoothed grid);
//! - [`akinci`]: its adhesion to solids (Akinci et al. 2013);
//! - [`collider`]: solids and continuous collision;
//! - [`config`]: what determines a simulation ([`SimConfig`], [`Preset`]) and its figures;
//! - [`scripted`]: a pouring scene from `liquids-scene` simulated end to end along its scripted
//!   trajectory ([`simulate`]); [`setup`] holds what it shares with [`controlled`] (colliders,
//!   seeding, settling, the quality figures);
//! - [`controlled`]: the same scene with the tilt set frame by frame by a controller;
//! - [`foreign`]: pours simulated by other solvers: the request they are given and the import
//!   of their frames into a simulation directory;
//! - [`sim_dir`]: the simulation directory's documents (`sim.json`, `poses.json`), readers and
//!   writers;
//! - [`frames`]: the particle-frame file format and its reader;
//! - [`volumes`]: `volumes.csv`, the liquid in the source, the target, on the table and
//!   elsewhere at every frame (ml);
//! - [`dam_break`]: the Martin & Moyce validation;
//! - [`droplet`]: the surface tension against Rayleigh's oscillating drop.
//!
//! Units: metres, seconds, kilograms per cubic metre.

pub mod akinci;
pub mod collider;
pub mod config;
pub mod controlled;
pub mod csf;
pub mod dam_break;
pub mod droplet;
pub mod files;
pub mod foreign;
pub mod frames;
pub mod kernel;
pub mod neighbors;
pub mod pbf;
pub mod scripted;
pub mod setup;
pub mod sim_dir;
pub mod volumes;

pub use collider::{Collider, Motion};
pub use config::{Preset, SimConfig, SimReport};
pub use frames::{Frame, FramesReader, FramesWriter};
pub use pbf::{Fluid, SolverConfig, SolverStats};
pub use scripted::simulate;

/// The version of this code, written into every output.
pub const CODE_VERSION: &str = concat!("liquids-sim ", env!("CARGO_PKG_VERSION"));

/// Errors of the solver and its outputs.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A solver parameter out of range.
    #[error("solver parameter {name} = {value} is out of range")]
    BadParameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A duration that is not positive.
    #[error("duration must be positive, got {0} s")]
    BadDuration(f64),
    /// More colliders than the solver takes.
    #[error("{0} colliders given, at most {max} are supported", max = pbf::MAX_COLLIDERS)]
    TooManyColliders(usize),
    /// The solver produced a non-finite or unphysically fast particle.
    #[error("solver blew up at t = {time_s:.4} s: particle speed {speed} m/s")]
    BlowUp {
        /// Simulation time (s).
        time_s: f64,
        /// The offending speed (NaN for a non-finite state).
        speed: f64,
    },
    /// The same, located at an output frame.
    #[error("solver blew up in frame {frame}: {source}")]
    BlowUpInFrame {
        /// The output frame being computed.
        frame: usize,
        /// What happened.
        #[source]
        source: Box<Error>,
    },
    /// A scene error.
    #[error(transparent)]
    Scene(#[from] liquids_scene::Error),
    /// An I/O error on a path.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// A file that is not in the expected format.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// A JSON (de)serialisation error on a path.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: serde_json::Error,
    },
    /// An output directory that already holds a different simulation.
    #[error("{0} already holds a different simulation; remove it or choose another --out")]
    OutputExists(std::path::PathBuf),
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Writes `bytes` to `path` atomically: to `.NAME.tmp` beside it, then renamed over it.
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    Ok(files::write_atomic(path, bytes)?)
}

/// Writes `value` to `path` as pretty JSON, atomically.
pub(crate) fn write_json<T: serde::Serialize>(path: &std::path::Path, value: &T) -> Result<()> {
    let json = serde_json::to_vec_pretty(value).map_err(|source| Error::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, &json)
}

impl From<files::PathError> for Error {
    fn from(e: files::PathError) -> Error {
        Error::Io {
            path: e.path,
            source: e.source,
        }
    }
}

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

//! Datasets for `liquids`: presets and TOML configurations, the deterministic plan of
//! simulations and sequences (`dataset.json`), sharded and resumable generation,
//! verification and statistics, the experiment splits, and readers for training.
//!
//! Layout (readable with PIL and json alone):
//!
//! ```text
//! DATASET/dataset.json              format, config (seed, sizes, grid), sims, sequences + splits
//! DATASET/sims/<sim-id>/            liquids simulate output (sim.json, poses.json, particles.lqp)
//! DATASET/sequences/<seq-id>/       liquids render output (meta.json, rgb/, labels/, depth/)
//! ```
//!
//! A dataset of real recordings (`liquids real import`, [`real`]) has the same `sequences/`
//! layout and a `dataset.json` of format `liquids-real/1`.

pub mod augment;
pub mod config;
pub mod dataset_dir;
pub mod generate;
pub mod plan;
pub mod randomise;
pub mod reader;
pub mod real;
pub mod seed;
pub mod verify;

pub use augment::Augment;
pub use config::DatasetConfig;
pub use dataset_dir::DatasetDir;
pub use generate::{generate, Event, Phase, Shard, Summary};
/// What a network learns and is scored against: detection (visible liquid from RGB, E1 and
/// E2), tracking (all liquid from the segmented visible-object map, E3) or both (all liquid
/// from RGB, E4). Defined with the label convention (`liquids_render::labels`); this is the
/// path every later crate names it by.
pub use liquids_render::labels::Target;
pub use plan::{plan, DatasetJson, Experiment, Part, SequenceEntry};
pub use randomise::Randomise;
pub use reader::{Dataset, DatasetKind, FrameDataset, Input, Loader, RunDataset, Sample, Seq};
pub use real::{RealDatasetJson, Recording};

/// The version of this code, written into every `dataset.json`.
pub const CODE_VERSION: &str = concat!("liquids-data ", env!("CARGO_PKG_VERSION"));

/// Errors of dataset handling.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A name that is not one of the valid ones.
    #[error("unknown {what} '{given}' (valid: {valid})")]
    UnknownName {
        /// What kind of name it was.
        what: &'static str,
        /// The name given.
        given: String,
        /// The valid names.
        valid: String,
    },
    /// A value out of range.
    #[error("{name} = {value}: {why}")]
    BadValue {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        why: String,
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
    /// A file that is not what it should be.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        what: String,
    },
    /// An image that does not decode.
    #[error("{path}: {what}")]
    Image {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        what: String,
    },
    /// A simulation failed.
    #[error("simulation {path}: {source}")]
    Sim {
        /// The simulation directory.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: liquids_sim::Error,
    },
    /// A render failed.
    #[error(transparent)]
    Render(#[from] liquids_render::Error),
    /// A scene error (bad names).
    #[error(transparent)]
    Scene(#[from] liquids_scene::Error),
    /// The output directory holds a different dataset.
    #[error("{0} already holds a different dataset; remove it or choose another --out")]
    OutputExists(std::path::PathBuf),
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

/// Checks that each `(name, value, max)` is a finite value in `[0, max]`, naming the first
/// field that is not.
pub(crate) fn check_ranges(fields: &[(&'static str, f32, f32)]) -> Result<()> {
    for &(name, v, max) in fields {
        if !(v.is_finite() && (0.0..=max).contains(&v)) {
            return Err(Error::BadValue {
                name,
                value: v.to_string(),
                why: format!("must be in [0, {max}]"),
            });
        }
    }
    Ok(())
}

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

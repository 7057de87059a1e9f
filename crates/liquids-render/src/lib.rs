//! Rendering for `liquids`: the liquid's surface from the particles, a deterministic CPU ray
//! tracer (transparent liquid by refraction and reflection alone, textured opaque containers,
//! a moving background and an environment panorama), and exact per-pixel labels and depth.
//!
//! Units: metres; image coordinates in pixels from the top-left corner. A sequence directory
//! holds `meta.json`, `rgb/NNNNNN.png`, `labels/NNNNNN.png` (RGBA: R cup, G bowl, B liquid,
//! each 255 where that object alone covers the pixel centre; A the visible one: 0, 85, 170,
//! 255), `depth/NNNNNN.png` (16-bit, millimetres along the camera axis) and `timing.json`.

pub mod anisotropic;
pub mod background;
pub mod bvh;
pub mod camera;
pub mod export;
pub mod labels;
pub mod optics;
pub mod ray;
pub mod sequence;
pub mod sequence_dir;
pub mod surface;
pub mod texture;
pub mod thermal;
pub mod tone;
pub mod trace;
pub mod video;

pub use background::{Builtin, Environment, Image, Photo, Source, Video};
pub use bvh::Bvh;
pub use camera::{Camera, View};
pub use labels::{Label, Target};
pub use ray::Ray;
pub use sequence::{
    render_sequence, LiveRenderer, LiveTiming, RenderConfig, RenderMeta, RenderReport,
};
pub use sequence_dir::{frame_file, SequenceDir};
pub use surface::{Kernels, SurfaceConfig};
pub use thermal::{CalibrationBoard, ThermalConfig};
pub use trace::{FrameImages, LiquidOptics, Object, World};

/// The version of this code, written into every output.
pub const CODE_VERSION: &str = concat!("liquids-render ", env!("CARGO_PKG_VERSION"));

/// Errors of rendering.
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
    /// A parameter out of range.
    #[error("{name} = {value}: {why}")]
    BadValue {
        /// The parameter.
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
    /// An image (or video) that cannot be read or written.
    #[error("{path}: {what}")]
    Image {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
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
    /// The simulation directory could not be read.
    #[error("simulation {path}: {source}")]
    Sim {
        /// The simulation directory.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: liquids_sim::Error,
    },
    /// A scene error.
    #[error(transparent)]
    Scene(#[from] liquids_scene::Error),
    /// Surface reconstruction failed.
    #[error("liquid surface reconstruction failed: {0}")]
    Surface(String),
    /// The output directory holds a different sequence.
    #[error("{0} already holds a different sequence; remove it or choose another --out")]
    OutputExists(std::path::PathBuf),
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl From<liquids_sim::files::PathError> for Error {
    fn from(e: liquids_sim::files::PathError) -> Error {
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

//! Real video for `liquids` (spec section 8): an RGB camera and a thermal camera watch a pour
//! of heated water; hot pixels are liquid. This crate registers the thermal camera to the RGB
//! one ([`calibrate`]: checkerboard corners or clicked pairs, a RANSAC homography of the table
//! plane refined by least squares) and imports recordings into the dataset layout
//! ([`import`]: pairing in time, warping, Otsu thresholding, mask cleaning), so training,
//! evaluation and prediction work on them unchanged.
//!
//! Image coordinates are continuous pixels with the image's top-left corner at (0, 0): the
//! centre of pixel (i, j) is (i + 0.5, j + 0.5).

pub mod calibrate;
pub mod corners;
pub mod homography;
pub mod import;
pub mod mask;
pub mod media;
pub mod rig;

pub use calibrate::{Calibration, CalibrationConfig};
pub use homography::Homography;
pub use import::{import, ImportConfig, ImportReport};

/// The version of this code, written into every output.
pub const CODE_VERSION: &str = concat!("liquids-real ", env!("CARGO_PKG_VERSION"));

/// Errors of calibration and import.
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
    /// A file (image, video, CSV, JSON) that cannot be used.
    #[error("{path}: {what}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A rendering, image or video error.
    #[error(transparent)]
    Render(#[from] liquids_render::Error),
    /// A calibration that cannot be made or is not good enough.
    #[error("calibration: {0}")]
    Calibration(String),
    /// A setting out of range.
    #[error("{name} = {value}: {why}")]
    BadValue {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        why: String,
    },
    /// A dataset error.
    #[error(transparent)]
    Data(#[from] liquids_data::Error),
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

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

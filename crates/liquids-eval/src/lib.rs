//! Evaluation for `liquids`: exact Euclidean distance transforms, pixel precision and recall
//! at slack over all thresholds in one pass, and reports (`pr.csv`, `summary.json`, curves as
//! `pr.svg` and `pr.png`), heatmap videos and qualitative grids.

pub mod compare;
pub mod cross_engine;
pub mod edt;
pub mod evaluation;
pub mod experiment;
pub mod font;
pub mod grid;
pub mod metric;
pub mod network;
pub mod plot;
pub mod qualitative;
pub mod raster;
pub mod score;
pub mod visual;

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
    /// A rendering, image or video error.
    #[error(transparent)]
    Render(#[from] liquids_render::Error),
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

/// Encodes `img` as PNG and writes it atomically ([`write_atomic`]).
pub fn write_png(img: &image::DynamicImage, path: &std::path::Path) -> Result<()> {
    write_png_with(path, |w| img.write_to(w, image::ImageFormat::Png))
}

/// [`write_png`] of the bytes `encode` writes.
pub(crate) fn write_png_with(
    path: &std::path::Path,
    encode: impl FnOnce(&mut std::io::Cursor<&mut Vec<u8>>) -> image::ImageResult<()>,
) -> Result<()> {
    let mut bytes = Vec::new();
    encode(&mut std::io::Cursor::new(&mut bytes)).map_err(|e| Error::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` under a temporary name in the same folder, then renames it, so
/// that `path` is either absent, the old file or the whole new one.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    Ok(liquids_sim::files::write_atomic(path, bytes)?)
}

/// Writes `value` to `path` as pretty-printed JSON, atomically ([`write_atomic`]).
pub fn write_json<T: serde::Serialize + ?Sized>(path: &std::path::Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

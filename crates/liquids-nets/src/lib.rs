//! The networks of Schenck & Fox (2016) on burn: the single-frame CNN, the multi-frame CNN
//! and the LSTM-CNN, with checkpoints interchangeable with the PyTorch reference
//! (`torch_nets.py`), the weighted loss, training and inference.
//!
//! Tensors are `[N, C, H, W]` float32 images in `[0, 1]`; logits `[N, 2, H, W]`, channel 1 =
//! liquid. The default backend is burn's pure-Rust `flex` CPU backend; `cuda` and `wgpu` are
//! cargo features.

pub mod checkpoint;
pub mod cpu;
pub mod distil;
pub mod fourier_conv;
pub mod im2col;
pub mod inference;
pub mod loss;
pub mod model;
pub mod npy;
pub mod pool;
pub mod run_dir;
pub mod shipped;
pub mod training;
pub mod weights;

pub use model::{ModelKind, Net, NetConfig};

/// The version of this code, written into every checkpoint.
pub const CODE_VERSION: &str = concat!("liquids-nets ", env!("CARGO_PKG_VERSION"));

/// Errors of the networks.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration that cannot work, or contradicts a checkpoint.
    #[error("{0}")]
    Config(String),
    /// An input of the wrong shape.
    #[error("input: {0}")]
    Input(String),
    /// An I/O error on a path.
    #[error("{path}: {source}")]
    Io {
        /// The file.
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
    /// A dataset error.
    #[error(transparent)]
    Data(#[from] liquids_data::Error),
    /// A name error.
    #[error(transparent)]
    Scene(#[from] liquids_scene::Error),
    /// Neither a path nor the name of a shipped network.
    #[error("{given}: no such file or directory, nor a shipped network (shipped: {names}; `liquids models` lists them)")]
    UnknownModel {
        /// What was given.
        given: String,
        /// The shipped names, comma-separated.
        names: String,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Writes `bytes` to `path` atomically (the project's one rule: `liquids_sim::files`).
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    Ok(liquids_sim::files::write_atomic(path, bytes)?)
}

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

/// Helpers shared by the unit tests of our CPU kernels.
#[cfg(test)]
pub(crate) mod testing {
    use burn::tensor::Tensor;

    /// `(max |a - b|, max |b|)` over two tensors of the same shape.
    pub fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> (f32, f32) {
        let (a, b) = (
            a.into_data().try_into_vec::<f32>().unwrap(),
            b.into_data().try_into_vec::<f32>().unwrap(),
        );
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(&b)
            .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
        (err, scale)
    }
}

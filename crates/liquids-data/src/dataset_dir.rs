//! The dataset directory's layout, in one place: every path into a dataset is spelled here.
//!
//! ```text
//! DATASET/dataset.json         the plan and splits (`crate::plan::DatasetJson`), or a real
//!                              dataset's recordings (`crate::real::RealDatasetJson`)
//! DATASET/sims/<id>/           simulation directories (`liquids_sim::sim_dir`)
//! DATASET/sequences/<id>/      sequence directories (`liquids_render::SequenceDir`)
//! ```
//!
//! The documents themselves are read and written by their owners ([`crate::plan`],
//! [`crate::real`]); this module owns only where things are.

use std::path::{Path, PathBuf};

/// A dataset's root directory (which need not exist yet).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DatasetDir {
    root: PathBuf,
}

impl DatasetDir {
    /// The dataset's document.
    pub const DATASET_JSON: &'static str = "dataset.json";
    /// The folder of simulation directories.
    pub const SIMS: &'static str = "sims";
    /// The folder of sequence directories.
    pub const SEQUENCES: &'static str = "sequences";

    /// The dataset at `root`.
    pub fn new(root: impl Into<PathBuf>) -> DatasetDir {
        DatasetDir { root: root.into() }
    }

    /// Its root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `DATASET/dataset.json`.
    pub fn dataset_json(&self) -> PathBuf {
        self.root.join(Self::DATASET_JSON)
    }

    /// `DATASET/sims/`.
    pub fn sims(&self) -> PathBuf {
        self.root.join(Self::SIMS)
    }

    /// `DATASET/sequences/`.
    pub fn sequences(&self) -> PathBuf {
        self.root.join(Self::SEQUENCES)
    }

    /// `DATASET/sims/<id>`.
    pub fn sim(&self, id: &str) -> PathBuf {
        self.sims().join(id)
    }

    /// `DATASET/sequences/<id>`.
    pub fn sequence(&self, id: &str) -> PathBuf {
        self.sequences().join(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_path_of_a_dataset_is_under_its_root_in_the_documented_folders() {
        let d = DatasetDir::new("/data/ds");
        assert_eq!(d.dataset_json(), Path::new("/data/ds/dataset.json"));
        assert_eq!(d.sim("s1"), Path::new("/data/ds/sims/s1"));
        assert_eq!(d.sequence("q1"), Path::new("/data/ds/sequences/q1"));
        assert_eq!(d.root(), Path::new("/data/ds"));
    }
}

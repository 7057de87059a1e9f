//! The experiment directory: its one owner. Every name in it is a constant here.
//!
//! ```text
//! DIR/dataset/             the dataset (liquids_data::DatasetDir)
//! DIR/runs/<exp>-<net>/    each network's training run (liquids_nets::run_dir::RunDir)
//! DIR/eval/<exp>-<net>/    its evaluation on the test split (summary.json, pr.*, curves.png, ...)
//! DIR/figures/             the figure-4 grids
//! DIR/REPORT.md            the report
//! DIR/results.json         the figures, for machines (Results)
//! DIR/stages.json          each stage's wall time (StageTimes)
//! ```

use std::path::{Path, PathBuf};

use liquids_nets::run_dir::RunDir;

/// An experiment's directory (see the module's layout).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExperimentDir {
    path: PathBuf,
}

impl ExperimentDir {
    /// The dataset folder.
    pub const DATASET: &'static str = "dataset";
    /// The training runs' folder.
    pub const RUNS: &'static str = "runs";
    /// The evaluations' folder.
    pub const EVAL: &'static str = "eval";
    /// The figure grids' folder.
    pub const FIGURES: &'static str = "figures";
    /// The report.
    pub const REPORT: &'static str = "REPORT.md";
    /// The figures for machines.
    pub const RESULTS: &'static str = "results.json";

    /// The experiment in `path` (which need not exist yet).
    pub fn new(path: impl Into<PathBuf>) -> ExperimentDir {
        ExperimentDir { path: path.into() }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its dataset.
    pub fn dataset(&self) -> PathBuf {
        self.path.join(Self::DATASET)
    }

    /// The folder of its runs.
    pub fn runs(&self) -> PathBuf {
        self.path.join(Self::RUNS)
    }

    /// The run of the network `name` (`e1-cnn`).
    pub fn run(&self, name: &str) -> RunDir {
        RunDir::new(self.runs().join(name))
    }

    /// The evaluation of the network `name`.
    pub fn eval(&self, name: &str) -> PathBuf {
        self.path.join(Self::EVAL).join(name)
    }

    /// A file or folder of the experiment by its name (one of the constants).
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }
}

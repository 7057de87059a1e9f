//! What the cross-engine benchmark is asked: the four cells, the networks and the
//! configuration of a run.

use std::path::PathBuf;

use liquids_sim::foreign::ForeignSettings;
use serde::{Deserialize, Serialize};

/// In each evaluation directory: the weights file it scored and their SHA-256
/// (`liquids_nets::run_dir::InitRecord`), so a network retrained under the same name is
/// scored anew.
pub const NETWORK_FILE: &str = "network.json";

/// The slack the table is given at (pixels).
pub const SLACK: f64 = 2.0;

/// The four cells, in table order.
pub const CELLS: [Cell; 4] = [
    Cell {
        name: "ours-ours",
        foreign_solver: false,
        foreign_renderer: false,
    },
    Cell {
        name: "ours-mitsuba",
        foreign_solver: false,
        foreign_renderer: true,
    },
    Cell {
        name: "sph-ours",
        foreign_solver: true,
        foreign_renderer: false,
    },
    Cell {
        name: "sph-mitsuba",
        foreign_solver: true,
        foreign_renderer: true,
    },
];

/// One cell of the 2x2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    /// Its directory name.
    pub name: &'static str,
    /// Simulated by SPlisHSPlasH.
    pub foreign_solver: bool,
    /// Rendered by Mitsuba 3.
    pub foreign_renderer: bool,
}

impl Cell {
    pub(crate) fn solver(&self) -> &'static str {
        if self.foreign_solver {
            "SPlisHSPlasH DFSPH"
        } else {
            "ours (PBF)"
        }
    }

    pub(crate) fn renderer(&self) -> &'static str {
        if self.foreign_renderer {
            "Mitsuba 3 path tracer"
        } else {
            "ours"
        }
    }
}

/// A network to score: a name and its training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Network {
    /// Its name in the table (`e1-lstm`).
    pub name: String,
    /// Its run directory (latest checkpoint; its task from `config.json`).
    pub run: PathBuf,
    /// Its in-domain evaluation (`summary.json` of its test split), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub in_domain: Option<PathBuf>,
}

/// What the benchmark runs on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CrossEngineConfig {
    /// The dataset whose held-out sequences are the scenes.
    pub dataset: PathBuf,
    /// Held-out sequences taken (E1 test sequences with liquid, round-robin over the test
    /// simulations in id order).
    pub sequences: usize,
    /// The networks scored.
    pub networks: Vec<Network>,
    /// The Python that has `mitsuba` and `pysplishsplash` (see `bench/peer/cross-engine`).
    pub python: PathBuf,
    /// The folder of the peer scripts (`splishsplash_pour.py`, `mitsuba_sequence.py`).
    pub peers: PathBuf,
    /// Mitsuba's samples per pixel.
    pub spp: u32,
    /// What SPlisHSPlasH is asked for; `None`: water at the dataset's particle spacing
    /// ([`ForeignSettings::water`]).
    pub solver: Option<ForeignSettings>,
    /// Threads of the foreign solver (OpenMP).
    pub solver_threads: usize,
    /// Bootstrap resamples of the test sequences for the intervals.
    pub resamples: usize,
    /// Seed of the resamples and of Mitsuba's sampler and palette.
    pub seed: u64,
}

impl CrossEngineConfig {
    /// The benchmark of `networks` on `dataset`: 8 sequences, 16 spp, 1000 resamples.
    pub fn new(dataset: PathBuf, networks: Vec<Network>, python: PathBuf, peers: PathBuf) -> Self {
        CrossEngineConfig {
            dataset,
            sequences: 8,
            networks,
            python,
            peers,
            spp: 16,
            solver: None,
            solver_threads: 2,
            resamples: 1000,
            seed: 0,
        }
    }
}

/// What the benchmark reports as it goes.
#[derive(Clone, Debug)]
pub enum Progress {
    /// A stage began (what it does).
    Stage(String),
}

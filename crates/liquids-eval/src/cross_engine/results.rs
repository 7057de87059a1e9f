//! `results.json` of the cross-engine benchmark: each network's best F1 per cell with its
//! interval, the ratios and paired differences to our own cell, the temporal networks'
//! margins over the CNN, and the foreign pours against ours.

use std::path::PathBuf;
use std::time::Instant;

use liquids_data::SequenceEntry;
use liquids_data::Target;
use serde::{Deserialize, Serialize};

use super::config::{CrossEngineConfig, Network, CELLS, SLACK};
use crate::compare::Verdict;
use crate::metric::{bootstrap, bootstrap_difference, Accumulator};
use crate::Result;

/// One network in one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellScore {
    /// The cell.
    pub cell: String,
    /// Test sequences scored.
    pub sequences: usize,
    /// Best F1 at [`SLACK`].
    pub best_f1: Option<f64>,
    /// Its 95 % bootstrap interval over the sequences.
    pub best_f1_ci95: Option<[f64; 2]>,
    /// Precision and recall at t = 0.5.
    pub precision_recall_at_half: [Option<f64>; 2],
    /// `best_f1 / ours-ours best_f1`.
    pub ratio_to_ours: Option<f64>,
    /// Paired 95 % interval of `F1(cell) - F1(ours-ours)` over the same scenes.
    pub difference_to_ours_ci95: Option<[f64; 2]>,
}

/// A temporal network's margin over the CNN of the same experiment in one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Margin {
    /// The cell.
    pub cell: String,
    /// The temporal network.
    pub network: String,
    /// The CNN it is held against.
    pub cnn: String,
    /// `F1(network) - F1(cnn)`.
    pub difference: Option<f64>,
    /// Its paired 95 % interval.
    pub ci95: Option<[f64; 2]>,
    /// What the interval says.
    pub verdict: Option<Verdict>,
}

/// One network's row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetworkResult {
    /// Its name.
    pub network: String,
    /// Its task (`detection`, `tracking`, `both`).
    pub task: String,
    /// Its best F1 at [`SLACK`] on its own test split, when its evaluation was given.
    pub in_domain_best_f1: Option<f64>,
    /// Its score in each cell, in [`CELLS`] order.
    pub cells: Vec<CellScore>,
}

/// `results.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// Format.
    pub format: String,
    /// Slack of every figure (pixels).
    pub slack: f64,
    /// The scenes: sequence ids.
    pub sequences: Vec<String>,
    /// What made each cell.
    pub cells: Vec<CellInfo>,
    /// Per network.
    pub networks: Vec<NetworkResult>,
    /// Temporal networks against their CNN, per cell.
    pub margins: Vec<Margin>,
    /// The foreign solver's pours: per simulation, where the liquid ended (fractions).
    pub foreign_pours: Vec<ForeignPour>,
    /// The picture grids, one per task (`grid-detection.png`, ...).
    pub grids: Vec<String>,
    /// Wall time of this invocation (s).
    pub seconds: f64,
}

/// What made one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellInfo {
    /// Its name.
    pub cell: String,
    /// The solver.
    pub solver: String,
    /// The renderer.
    pub renderer: String,
}

/// A foreign solver's pour compared with ours of the same scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForeignPour {
    /// Simulation id.
    pub sim: String,
    /// Particles.
    pub particles: usize,
    /// In the target at the last frame: ours, the foreign solver's.
    pub in_target: [f64; 2],
    /// Still in the source at the last frame: ours, the foreign solver's.
    pub in_source: [f64; 2],
    /// Particles ever more than a quarter spacing inside a wall (foreign).
    pub leaked_particles: u64,
    /// The foreign solver's wall time (s).
    pub wall_time_s: f64,
}

pub(crate) fn best_f1(acc: &[(String, Accumulator)]) -> (Option<f64>, [Option<f64>; 2]) {
    let mut total: Option<Accumulator> = None;
    for (_, a) in acc {
        match &mut total {
            Some(t) => t.merge(a),
            None => total = Some(a.clone()),
        }
    }
    let Some(t) = total else {
        return (None, [None, None]);
    };
    t.counts
        .iter()
        .find(|c| c.slack == SLACK)
        .map(|c| {
            let s = c.summary();
            (s.best_f1, [s.precision_at_half, s.recall_at_half])
        })
        .unwrap_or((None, [None, None]))
}

pub(crate) fn slack_index(acc: &[(String, Accumulator)]) -> usize {
    acc.first()
        .and_then(|(_, a)| a.counts.iter().position(|c| c.slack == SLACK))
        .unwrap_or(0)
}

fn groups(acc: &[(String, Accumulator)]) -> Vec<Accumulator> {
    acc.iter().map(|(_, a)| a.clone()).collect()
}

pub(crate) fn tabulate(
    cfg: &CrossEngineConfig,
    chosen: &[SequenceEntry],
    nets: &[(&Network, Target, PathBuf)],
    per: &[Vec<Vec<(String, Accumulator)>>],
    foreign_pours: Vec<ForeignPour>,
    started: Instant,
) -> Result<Results> {
    let mut networks = Vec::new();
    for ((n, task, _), cells) in nets.iter().zip(per) {
        let (ours_f1, _) = best_f1(&cells[0]);
        let k = slack_index(&cells[0]);
        let mut scores = Vec::new();
        for (cell, acc) in CELLS.iter().zip(cells) {
            let (f1, pr) = best_f1(acc);
            let ci = bootstrap(&groups(acc), cfg.resamples, cfg.seed)
                .into_iter()
                .find(|i| i.slack == SLACK)
                .and_then(|i| i.best_f1);
            let diff = (cell.name != CELLS[0].name)
                .then(|| {
                    bootstrap_difference(
                        &groups(acc),
                        &groups(&cells[0]),
                        k,
                        true,
                        cfg.resamples,
                        cfg.seed,
                    )
                })
                .flatten();
            scores.push(CellScore {
                cell: cell.name.into(),
                sequences: acc.len(),
                best_f1: f1,
                best_f1_ci95: ci,
                precision_recall_at_half: pr,
                ratio_to_ours: match (f1, ours_f1) {
                    (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                    _ => None,
                },
                difference_to_ours_ci95: diff,
            });
        }
        let in_domain_best_f1 = n.in_domain.as_ref().and_then(|p| {
            let text = std::fs::read_to_string(p).ok()?;
            let s: crate::score::Summary = serde_json::from_str(&text).ok()?;
            s.slacks.iter().find(|x| x.slack == SLACK)?.best_f1
        });
        networks.push(NetworkResult {
            network: n.name.clone(),
            task: task.name().into(),
            in_domain_best_f1,
            cells: scores,
        });
    }
    // Temporal networks against the CNN of their experiment (`eN-cnn`), cell by cell.
    let mut margins = Vec::new();
    for (i, (n, task, _)) in nets.iter().enumerate() {
        let Some((exp, kind)) = n.name.split_once('-') else {
            continue;
        };
        if kind == "cnn" {
            continue;
        }
        let cnn = format!("{exp}-cnn");
        let Some(j) = nets.iter().position(|(m, t, _)| m.name == cnn && t == task) else {
            continue;
        };
        for (c, cell) in CELLS.iter().enumerate() {
            let (a, b) = (&per[i][c], &per[j][c]);
            let k = slack_index(a);
            let ci = bootstrap_difference(&groups(a), &groups(b), k, true, cfg.resamples, cfg.seed);
            let difference = match (best_f1(a).0, best_f1(b).0) {
                (Some(x), Some(y)) => Some(x - y),
                _ => None,
            };
            margins.push(Margin {
                cell: cell.name.into(),
                network: n.name.clone(),
                cnn: cnn.clone(),
                difference,
                ci95: ci,
                verdict: ci.map(|[lo, hi]| Verdict::of(lo, hi)),
            });
        }
    }
    Ok(Results {
        format: "liquids-cross-engine/1".into(),
        slack: SLACK,
        sequences: chosen.iter().map(|s| s.id.clone()).collect(),
        cells: CELLS
            .iter()
            .map(|c| CellInfo {
                cell: c.name.into(),
                solver: c.solver().into(),
                renderer: c.renderer().into(),
            })
            .collect(),
        networks,
        margins,
        foreign_pours,
        grids: Vec::new(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

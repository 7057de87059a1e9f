//! Evaluating a trained network into an evaluation directory: the one function that
//! `liquids eval` and the experiments call.
//!
//! ```text
//! EVAL_DIR/
//!   pr.csv, pr.svg, pr.png, summary.json   the scores (crate::score::write_report)
//!   sequences.json                         each test sequence's counts (for bootstrap intervals)
//!   grid.png, selected/                    the qualitative grid and its frames
//!   <sequence>.mp4 (or <sequence>/)        heatmap videos (crate::qualitative)
//! ```

use std::path::Path;

use burn::tensor::Device;
use liquids_data::Experiment;
use liquids_nets::training::{task_io, Task};
use liquids_nets::Net;

use crate::metric::Accumulator;
use crate::qualitative::{Qualitative, QualitativeOptions, QualitativeReport};
use crate::score::{write_report, Summary};
use crate::visual::VideoEncoder;
use crate::{write_atomic, Error, Result};

/// The counts of one test sequence, as `sequences.json` lists them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SequenceCounts {
    /// The sequence id.
    pub sequence: String,
    /// Its counts at every slack and threshold.
    pub counts: Accumulator,
}

/// Writes `dir/sequences.json`.
pub fn write_sequences(dir: &Path, per_sequence: &[(String, Accumulator)]) -> Result<()> {
    let rows: Vec<SequenceCounts> = per_sequence
        .iter()
        .map(|(id, a)| SequenceCounts {
            sequence: id.clone(),
            counts: a.clone(),
        })
        .collect();
    let p = dir.join("sequences.json");
    let text = serde_json::to_string(&rows).map_err(|e| Error::File {
        path: p.clone(),
        what: e.to_string(),
    })?;
    write_atomic(&p, text.as_bytes())
}

/// `dir/sequences.json`, if it is there and reads.
pub fn read_sequences(dir: &Path) -> Option<Vec<(String, Accumulator)>> {
    let text = std::fs::read_to_string(dir.join("sequences.json")).ok()?;
    let rows: Vec<SequenceCounts> = serde_json::from_str(&text).ok()?;
    Some(rows.into_iter().map(|r| (r.sequence, r.counts)).collect())
}

/// What [`evaluate_into`] measured and wrote.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Each test sequence's counts, in order (for bootstrap intervals).
    pub per_sequence: Vec<(String, Accumulator)>,
    /// The counts over every test frame.
    pub total: Accumulator,
    /// The summary written to `summary.json`.
    pub summary: Summary,
    /// The videos and the grid.
    pub shown: QualitativeReport,
}

/// Scores `net` on the test part of `split` of the dataset at `dataset` for `task` (truth:
/// visible liquid for detection, all liquid otherwise) at `slacks` (pixels), and writes the
/// scores, the grid and the videos chosen by `options` into `out`.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_into(
    net: &Net,
    dataset: &Path,
    split: Experiment,
    task: Task,
    slacks: &[f64],
    out: &Path,
    options: QualitativeOptions,
    encoder: VideoEncoder,
    device: &Device,
) -> Result<Evaluation> {
    let mut q = Qualitative::new(dataset, split, task.truth(), out, options, encoder)?;
    let per_sequence = crate::network::evaluate_visiting(
        net,
        dataset,
        split,
        task_io(task),
        slacks,
        device,
        &mut |f| q.visit(f),
    )?;
    let shown = q.finish()?;
    let mut total = Accumulator::new(slacks);
    for (_, a) in &per_sequence {
        total.merge(a);
    }
    let summary = write_report(&total, out)?;
    write_sequences(out, &per_sequence)?;
    Ok(Evaluation {
        per_sequence,
        total,
        summary,
        shown,
    })
}

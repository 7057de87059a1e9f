//! Evaluating a trained network into an evaluation directory: the one function that
//! `liquids eval` and the experiments call.
//!
//! ```text
//! EVAL_DIR/
//!   pr.csv, pr.svg, pr.png, summary.json   the scores (crate::score::write_report)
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
use crate::Result;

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
    Ok(Evaluation {
        per_sequence,
        total,
        summary,
        shown,
    })
}

//! Evaluating a trained network into an evaluation directory: the one function that
//! `liquids eval` and the experiments call.
//!
//! ```text
//! EVAL_DIR/
//!   pr.csv, pr.svg, pr.png, summary.json   the scores (crate::score::write_report)
//!   sequences.json                         each test sequence's counts (for bootstrap intervals)
//!   curves.svg, curves.png                 the run's learning curves (write_curves)
//!   grid.png, selected/                    the qualitative grid and its frames
//!   <sequence>.mp4 (or <sequence>/)        heatmap videos (crate::qualitative)
//! ```

use std::path::Path;

use burn::tensor::Device;
use liquids_data::Experiment;
use liquids_data::Target;
use liquids_nets::training::task_io;
use liquids_nets::Net;

use crate::metric::Accumulator;
use crate::network::{evaluate_limited, Limit};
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
    let p = dir.join(SEQUENCES);
    let text = serde_json::to_string(&rows).map_err(|e| Error::File {
        path: p.clone(),
        what: e.to_string(),
    })?;
    write_atomic(&p, text.as_bytes())
}

/// `dir/sequences.json`, if it is there and reads.
pub fn read_sequences(dir: &Path) -> Option<Vec<(String, Accumulator)>> {
    let text = std::fs::read_to_string(dir.join(SEQUENCES)).ok()?;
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
    task: Target,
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

/// The fixed held-out subset a run is scored on while it trains (`--eval-every`): the first
/// `sequences` test sequences of the split, in id order, `frames` frames of each from the
/// middle of the sequence; and, scored with it, the same-sized subset of the split's training
/// sequences (the gap between the two is what the network fails to generalise).
#[derive(Clone, Debug)]
pub struct HeldOutSubset {
    dataset: std::path::PathBuf,
    split: Experiment,
    task: Target,
    limit: Limit,
    weights: liquids_nets::loss::LossWeights,
}

/// An evaluation's per-sequence counts (what `liquids compare` and the bootstrap read).
pub const SEQUENCES: &str = "sequences.json";

/// Test sequences scored during training by default.
pub const HELDOUT_SEQUENCES: usize = 2;

/// Frames of each scored by default (consecutive, centred).
pub const HELDOUT_FRAMES: usize = 16;

impl HeldOutSubset {
    /// The subset of `dataset`'s test part of `split` for `task`, its loss weighted by
    /// `weights`; refused when the split has no test sequences.
    pub fn new(
        dataset: &Path,
        split: Experiment,
        task: Target,
        sequences: usize,
        frames: usize,
        weights: liquids_nets::loss::LossWeights,
    ) -> Result<HeldOutSubset> {
        let ds = liquids_data::Dataset::open(dataset)?;
        if ds.split(split, liquids_data::Part::Test).is_empty() {
            return Err(Error::File {
                path: liquids_data::DatasetDir::new(dataset).dataset_json(),
                what: format!(
                    "split {split} has no test sequences to score during training (--eval-every)"
                ),
            });
        }
        if sequences == 0 || frames == 0 {
            return Err(Error::File {
                path: dataset.to_path_buf(),
                what: "the held-out subset needs at least one sequence and one frame".into(),
            });
        }
        Ok(HeldOutSubset {
            dataset: dataset.to_path_buf(),
            split,
            task,
            limit: Limit {
                training: false,
                sequences: Some(sequences),
                frames: Some(frames),
            },
            weights,
        })
    }

    /// The network's weighted loss (as training's, from its probabilities) and best F1 at
    /// slack 2 on the held-out subset and on the training subset.
    pub fn score(&self, net: &Net) -> Result<liquids_nets::training::HeldOut> {
        let (loss, f1) = self.score_part(net, self.limit)?;
        let training = self.score_part(
            net,
            Limit {
                training: true,
                ..self.limit
            },
        )?;
        Ok(liquids_nets::training::HeldOut {
            loss,
            f1,
            training: Some(training),
        })
    }

    fn score_part(&self, net: &Net, limit: Limit) -> Result<(f64, Option<f64>)> {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        let (wp, wn) = (self.weights.positive as f64, self.weights.negative as f64);
        let per = evaluate_limited(
            net,
            &self.dataset,
            self.split,
            task_io(self.task),
            &[2.0],
            limit,
            &Device::flex(),
            &mut |f| {
                for (&p, &t) in f.probability.iter().zip(f.truth) {
                    let (w, pt) = if t { (wp, p) } else { (wn, 1.0 - p) };
                    num -= w * (pt as f64).max(1e-12).ln();
                    den += w;
                }
                Ok(())
            },
        )?;
        let mut total = Accumulator::new(&[2.0]);
        for (_, a) in &per {
            total.merge(a);
        }
        Ok((num / den.max(1e-12), total.counts[0].summary().best_f1))
    }

    /// The hook [`liquids_nets::training::train_observed`] takes: [`HeldOutSubset::score`]
    /// with its error as the training crate's.
    pub fn hook(
        &self,
    ) -> impl FnMut(&Net) -> liquids_nets::Result<liquids_nets::training::HeldOut> + '_ {
        move |n| {
            self.score(n).map_err(|e| {
                liquids_nets::Error::Config(format!("scoring the held-out subset: {e}"))
            })
        }
    }
}

/// Draws the learning curves of the run `run` (its `metrics.jsonl`) as `out/curves.svg` and
/// `out/curves.png`, titled `title`.
pub fn write_curves(run: &Path, out: &Path, title: &str) -> Result<()> {
    let metrics = liquids_nets::run_dir::RunDir::new(run).metrics()?;
    let figure = crate::plot::curves_figure(&metrics, title);
    std::fs::create_dir_all(out).map_err(|source| Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    write_atomic(&out.join("curves.svg"), figure.to_svg().as_bytes())?;
    crate::write_png(
        &image::DynamicImage::ImageRgb8(figure.to_image()),
        &out.join("curves.png"),
    )
}

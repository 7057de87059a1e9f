//! Evaluating a trained network on a dataset's test split: every frame of every test
//! sequence, in order (the MF-CNN and LSTM-CNN streamed through each sequence, the LSTM from
//! its zero state as at test time).

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use liquids_data::reader::{load_frame, Dataset, Input};
use liquids_data::Target;
use liquids_data::{Experiment, Part};
use liquids_nets::inference::Streamer;
use liquids_nets::Net;

use crate::metric::Accumulator;
use crate::{Error, Result};

/// Scores `net` on the test part of `split` of the dataset at `root`, with the reader input
/// and target of the task. Returns the counts and the number of sequences.
pub fn evaluate(
    net: &Net,
    root: &Path,
    split: Experiment,
    input: Input,
    target: Target,
    slacks: &[f64],
    device: &Device,
) -> Result<(Accumulator, usize)> {
    let per = evaluate_per_sequence(net, root, split, input, target, slacks, device)?;
    let mut acc = Accumulator::new(slacks);
    for (_, a) in &per {
        acc.merge(a);
    }
    Ok((acc, per.len()))
}

/// As [`evaluate`], the counts of each test sequence apart (for bootstrap intervals).
pub fn evaluate_per_sequence(
    net: &Net,
    root: &Path,
    split: Experiment,
    input: Input,
    target: Target,
    slacks: &[f64],
    device: &Device,
) -> Result<Vec<(String, Accumulator)>> {
    evaluate_visiting(
        net,
        root,
        split,
        (input, target),
        slacks,
        device,
        &mut |_| Ok(()),
    )
}

/// One evaluated frame, as [`evaluate_visiting`] shows it to its visitor.
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    /// The sequence id.
    pub sequence: &'a str,
    /// Whether the sequence has liquid (false: a negative sequence).
    pub liquid: bool,
    /// The sequence directory (`rgb/`, `labels/`).
    pub dir: &'a Path,
    /// The frame number.
    pub frame: usize,
    /// Width of the maps (the network's input size).
    pub width: usize,
    /// Height of the maps.
    pub height: usize,
    /// Liquid probability per pixel, row-major.
    pub probability: &'a [f32],
    /// Truth per pixel, row-major.
    pub truth: &'a [bool],
}

/// How much of the test part (or, with `training`, of the training part) an evaluation
/// covers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Limit {
    /// Evaluate the split's training sequences instead of its test sequences (the learning
    /// curves' training subset, to tell a network that does not learn from one that does not
    /// generalise).
    pub training: bool,
    /// Only the first this many sequences, in id order (`None`: all).
    pub sequences: Option<usize>,
    /// Only this many frames of each (`None`: all), centred in the sequence: the middle of a
    /// pour, where its liquid is, rather than its start. Streaming networks start from their
    /// zero state at the first of them.
    pub frames: Option<usize>,
}

impl Limit {
    /// The frames of a sequence with frames `all` that the limit keeps.
    pub fn frames_of(&self, all: std::ops::Range<usize>) -> std::ops::Range<usize> {
        match self.frames {
            Some(n) if n < all.len() => {
                let start = all.start + (all.len() - n) / 2;
                start..start + n
            }
            _ => all,
        }
    }
}

/// As [`evaluate_per_sequence`] (reader input and target as `io`), showing every frame in
/// order to `visit` after scoring it; an error from `visit` stops the evaluation.
pub fn evaluate_visiting(
    net: &Net,
    root: &Path,
    split: Experiment,
    io: (Input, Target),
    slacks: &[f64],
    device: &Device,
    visit: &mut dyn FnMut(&FrameView) -> Result<()>,
) -> Result<Vec<(String, Accumulator)>> {
    evaluate_limited(
        net,
        root,
        split,
        io,
        slacks,
        Limit::default(),
        device,
        visit,
    )
}

/// [`evaluate_visiting`] on the part of the test split that `limit` leaves.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_limited(
    net: &Net,
    root: &Path,
    split: Experiment,
    io: (Input, Target),
    slacks: &[f64],
    limit: Limit,
    device: &Device,
    visit: &mut dyn FnMut(&FrameView) -> Result<()>,
) -> Result<Vec<(String, Accumulator)>> {
    let (input, target) = io;
    let ds = Dataset::open(root)?;
    let part = if limit.training {
        Part::Train
    } else {
        Part::Test
    };
    let mut seqs = ds.split(split, part);
    if let Some(n) = limit.sequences {
        seqs.sort_by(|a, b| a.id.cmp(&b.id));
        seqs.truncate(n);
    }
    if seqs.is_empty() {
        return Err(Error::File {
            path: liquids_data::DatasetDir::new(root).dataset_json(),
            what: format!(
                "no {} sequences for {split}",
                if limit.training { "training" } else { "test" }
            ),
        });
    }
    let cfg = net.config();
    if input.channels() != cfg.channels {
        return Err(Error::File {
            path: root.to_path_buf(),
            what: format!(
                "the task's input has {} channels, the {} network takes {}",
                input.channels(),
                cfg.kind,
                cfg.channels
            ),
        });
    }
    let mut out = Vec::with_capacity(seqs.len());
    for s in &seqs {
        let mut acc = Accumulator::new(slacks);
        let dir = ds.dir(s);
        let mut stream = Streamer::new(net);
        for k in limit.frames_of(s.frames.clone()) {
            let f = load_frame(&dir, k, input, target)?;
            let (w, h) = (f.width as usize, f.height as usize);
            let x = Tensor::<4>::from_data(TensorData::new(f.input, [1, f.channels, h, w]), device);
            let (_, prob) = stream.push(x)?;
            let truth: Vec<bool> = f.target.iter().map(|&t| t == 1).collect();
            acc.add(&prob, &truth, w, h);
            visit(&FrameView {
                sequence: &s.id,
                liquid: s.liquid,
                dir: &dir,
                frame: k,
                width: w,
                height: h,
                probability: &prob,
                truth: &truth,
            })?;
        }
        out.push((s.id.clone(), acc));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_limit_keeps_the_middle_of_each_sequence() {
        let l = Limit {
            frames: Some(16),
            ..Default::default()
        };
        assert_eq!(l.frames_of(75..135), 97..113);
        assert_eq!(l.frames_of(0..10), 0..10);
        assert_eq!(Limit::default().frames_of(5..9), 5..9);
        let odd = Limit {
            frames: Some(3),
            ..Default::default()
        };
        assert_eq!(odd.frames_of(0..8), 2..5);
    }
}

//! Batches: the training items of a run (frames, windows or sequences from the dataset
//! readers), the seeded order they are consumed in, and their stacking into tensors.

use std::sync::Arc;

use burn::tensor::{Device, Int, Tensor, TensorData};
use liquids_data::reader::{shuffled, Dataset, FrameDataset, RunDataset, Sample, Seq};
use liquids_data::Part;

use super::config::{task_io, TrainConfig};
use crate::model::ModelKind;
use crate::{Error, Result};

/// The batch source of a run.
pub(crate) enum Items {
    Frames(Arc<FrameDataset>),
    Runs(Arc<RunDataset>),
}

impl Items {
    pub(crate) fn len(&self) -> usize {
        match self {
            Items::Frames(d) => d.len(),
            Items::Runs(d) => d.len(),
        }
    }
}

/// One item's frames (a single frame for the CNN).
pub(crate) type Item = Vec<Sample>;

pub(crate) fn items_for(cfg: &TrainConfig) -> Result<Items> {
    let ds = Dataset::open(&cfg.dataset)?;
    let seqs = with_negatives_repeated(ds.split(cfg.split, Part::Train), cfg.negative_repeat);
    if seqs.is_empty() {
        return Err(Error::Config(format!(
            "{} has no training sequences for {}",
            cfg.dataset.display(),
            cfg.split
        )));
    }
    let (input, target) = task_io(cfg.task);
    let items = match cfg.net.kind {
        ModelKind::Cnn => Items::Frames(Arc::new(FrameDataset::new(
            &ds, &seqs, input, target, cfg.crop, cfg.seed,
        ))),
        ModelKind::MfCnn => Items::Runs(Arc::new(
            RunDataset::windows(&ds, &seqs, cfg.net.window, input, target)
                .with_crop(cfg.crop, cfg.seed),
        )),
        ModelKind::Lstm => Items::Runs(Arc::new(
            RunDataset::sequences(&ds, &seqs, cfg.unroll, cfg.unroll, input, target)
                .with_crop(cfg.crop, cfg.seed),
        )),
    };
    if items.len() == 0 {
        return Err(Error::Config(format!(
            "{}: no training items (sequences shorter than the window or unroll?)",
            cfg.dataset.display()
        )));
    }
    Ok(items)
}

/// The training part with each negative sequence (no liquid rendered) `repeat` times, the
/// copies after the part's own sequences, in its order (`repeat` 1: the part unchanged).
fn with_negatives_repeated(seqs: Vec<&Seq>, repeat: usize) -> Vec<&Seq> {
    let negatives: Vec<&Seq> = seqs.iter().copied().filter(|s| !s.liquid).collect();
    let mut out = seqs;
    for _ in 1..repeat {
        out.extend(negatives.iter().copied());
    }
    out
}

/// About `budget` training frames for [`crate::distil`]: up to 64 items spread evenly over
/// the training part, frames spread evenly over each.
pub(crate) fn distil_frames(items: &Items, budget: usize) -> Result<Vec<Sample>> {
    let Items::Runs(d) = items else {
        return Err(Error::Config(
            "--lstm-start distil is for the LSTM-CNN".into(),
        ));
    };
    let n = d.len();
    let picked = n.min(64);
    let per = (budget / picked.max(1)).max(1);
    let mut out = Vec::with_capacity(picked * per);
    for k in 0..picked {
        let mut item = d.get(k * n / picked)?;
        let len = item.len();
        let take: Vec<usize> = (0..per.min(len)).map(|j| j * len / per.min(len)).collect();
        for (j, s) in item.drain(..).enumerate() {
            if take.contains(&j) {
                out.push(s);
            }
        }
    }
    Ok(out)
}

/// The item consumed at global position `p`: epoch `p / n` is a seeded permutation.
pub(crate) fn item_at(p: u64, n: usize, seed: u64, cache: &mut Option<(u64, Vec<usize>)>) -> usize {
    let epoch = p / n as u64;
    if cache.as_ref().is_none_or(|(e, _)| *e != epoch) {
        *cache = Some((
            epoch,
            shuffled(n, liquids_data::plan::derive_seed(seed, epoch)),
        ));
    }
    cache
        .as_ref()
        .map_or(0, |(_, perm)| perm[(p % n as u64) as usize])
}

/// The input frames `frames` as one batch `[N, C, H, W]`.
pub(crate) fn stack_input(frames: &[&Sample], device: &Device) -> Tensor<4> {
    let s = frames[0];
    let mut v = Vec::with_capacity(frames.len() * s.input.len());
    for f in frames {
        v.extend_from_slice(&f.input);
    }
    Tensor::from_data(
        TensorData::new(
            v,
            [
                frames.len(),
                s.channels,
                s.height as usize,
                s.width as usize,
            ],
        ),
        device,
    )
}

/// The targets of `frames` as one batch `[N, H, W]` of class indices.
pub(crate) fn stack_target(frames: &[&Sample], device: &Device) -> Tensor<3, Int> {
    let s = frames[0];
    let v: Vec<i64> = frames
        .iter()
        .flat_map(|f| f.target.iter().map(|&t| t as i64))
        .collect();
    Tensor::from_data(
        TensorData::new(v, [frames.len(), s.height as usize, s.width as usize]),
        device,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_negatives_follow_the_part_and_a_repeat_of_one_leaves_it_unchanged() {
        let seq = |id: &str, liquid: bool| Seq {
            id: id.into(),
            frames: 0..1,
            size: (1, 1),
            liquid,
            splits: Default::default(),
        };
        let part = [
            seq("a", true),
            seq("n1", false),
            seq("b", true),
            seq("n2", false),
        ];
        let ids = |r: usize| -> Vec<String> {
            with_negatives_repeated(part.iter().collect(), r)
                .iter()
                .map(|s| s.id.clone())
                .collect()
        };
        assert_eq!(ids(1), ["a", "n1", "b", "n2"]);
        assert_eq!(ids(3), ["a", "n1", "b", "n2", "n1", "n2", "n1", "n2"]);
    }
}

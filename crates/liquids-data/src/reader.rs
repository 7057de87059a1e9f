//! Readers for training: single frames (full size or crops around liquid), windows of the
//! last W frames, sequences of L frames, RGB or segmented input, detection or tracking
//! targets; and a loader that decodes in background threads and delivers in order.
//!
//! Tensors are plain `Vec`s in channel-major order (`C x H x W`), ready for any framework:
//! RGB in `[0, 1]`; segmented input as a 4-channel one-hot of the visible object (background
//! or table, cup, bowl, liquid); targets `H x W` with 1 for liquid, 0 elsewhere.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use liquids_render::SequenceDir;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::plan::{derive_seed, read_dataset_json, DatasetJson, Experiment, Part, Splits};
use crate::real::{parse_real, RealDatasetJson, REAL_FORMAT};
use crate::{Error, Result};

/// What the network is asked to find: the one [`liquids_render::labels::Target`] of every
/// crate (a reader's target is its truth: `Both` reads as all liquid, like `Tracking`).
use liquids_render::labels::Target;

/// What the network sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Input {
    /// The rendered colour image, 3 channels.
    Rgb,
    /// The visible-object map as a 4-channel one-hot, resized (nearest) to `width x height`
    /// (the paper's tracking input, 130x100).
    Segmented {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
    },
}

impl Input {
    /// What the network sees for `task`: the segmented 130x100 map for tracking, RGB for
    /// detection and both.
    pub fn of(task: Target) -> Input {
        match task {
            Target::Tracking => Input::Segmented {
                width: 130,
                height: 100,
            },
            Target::Detection | Target::Both => Input::Rgb,
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        match self {
            Input::Rgb => 3,
            Input::Segmented { .. } => 4,
        }
    }
}

/// One frame ready for a network.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Channels of `input`.
    pub channels: usize,
    /// `channels x height x width`.
    pub input: Vec<f32>,
    /// `height x width`, 1 for liquid.
    pub target: Vec<u8>,
}

fn decode(path: &Path) -> Result<image::DynamicImage> {
    image::open(path).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

/// An 8-bit RGB image as `3 x H x W` values in `[0, 1]`.
pub fn rgb_to_chw(img: &image::RgbImage) -> Vec<f32> {
    let n = (img.width() * img.height()) as usize;
    let mut v = vec![0f32; 3 * n];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..3 {
            v[c * n + i] = p[c] as f32 / 255.0;
        }
    }
    v
}

/// Loads frame `k` of the sequence in `dir`.
pub fn load_frame(dir: &Path, k: usize, input: Input, target: Target) -> Result<Sample> {
    let seq = SequenceDir::new(dir);
    let lp = seq.labels(k);
    let labels = decode(&lp)?;
    let labels = labels.as_rgba8().ok_or_else(|| Error::Image {
        path: lp.clone(),
        what: "labels must be 8-bit RGBA".into(),
    })?;
    let (lw, lh) = labels.dimensions();
    let (w, h, channels, data) = match input {
        Input::Rgb => {
            let rp = seq.rgb(k);
            let rgb = decode(&rp)?;
            let rgb = rgb.as_rgb8().ok_or_else(|| Error::Image {
                path: rp.clone(),
                what: "colour frames must be 8-bit RGB".into(),
            })?;
            if rgb.dimensions() != (lw, lh) {
                return Err(Error::Image {
                    path: rp,
                    what: format!("is {:?}, its labels are {lw}x{lh}", rgb.dimensions()),
                });
            }
            (lw, lh, 3, rgb_to_chw(rgb))
        }
        Input::Segmented { width, height } => (width, height, 4, segmented(labels, width, height)),
    };
    // The target at the input's size (nearest, like the input).
    let mut t = vec![0u8; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let px = labels.get_pixel(nearest(x, w, lw), nearest(y, h, lh));
            t[(y * w + x) as usize] = liquids_render::labels::mask(px.0, target) as u8;
        }
    }
    Ok(Sample {
        width: w,
        height: h,
        channels,
        input: data,
        target: t,
    })
}

/// The visible-object map of the label image `labels` as the segmented input: a 4-channel
/// one-hot `4 x height x width` (background or table, cup, bowl, liquid), resampled to
/// `width x height` by nearest pixel centres.
pub fn segmented(labels: &image::RgbaImage, width: u32, height: u32) -> Vec<f32> {
    let (lw, lh) = labels.dimensions();
    let n = (width * height) as usize;
    let mut v = vec![0f32; 4 * n];
    for y in 0..height {
        for x in 0..width {
            let (sx, sy) = (nearest(x, width, lw), nearest(y, height, lh));
            let class = liquids_render::labels::visible_class(labels.get_pixel(sx, sy).0);
            v[class * n + (y * width + x) as usize] = 1.0;
        }
    }
    v
}

/// Source index of output pixel `i` of `out` pixels resampled from `src` (nearest centre).
pub fn nearest(i: u32, out: u32, src: u32) -> u32 {
    (((i as u64 * 2 + 1) * src as u64) / (out as u64 * 2)).min(src as u64 - 1) as u32
}

/// The top-left corner of a `size x size` crop of `s` whose centre is a random liquid pixel
/// of the target, shifted by up to a quarter of the size and kept inside the image; a random
/// crop when there is no liquid. `None` when the image is smaller than `size`.
pub fn crop_origin(s: &Sample, size: u32, rng: &mut ChaCha8Rng) -> Option<(u32, u32)> {
    if s.width < size || s.height < size {
        return None;
    }
    let liquid: Vec<usize> = s
        .target
        .iter()
        .enumerate()
        .filter(|(_, &t)| t == 1)
        .map(|(i, _)| i)
        .collect();
    let (cx, cy) = if liquid.is_empty() {
        (
            rng.random_range(0..s.width) as i64,
            rng.random_range(0..s.height) as i64,
        )
    } else {
        let i = liquid[rng.random_range(0..liquid.len() as u32) as usize];
        let j = (size / 4) as i64;
        (
            (i as u32 % s.width) as i64 + rng.random_range(-j..=j),
            (i as u32 / s.width) as i64 + rng.random_range(-j..=j),
        )
    };
    let half = size as i64 / 2;
    Some((
        (cx - half).clamp(0, (s.width - size) as i64) as u32,
        (cy - half).clamp(0, (s.height - size) as i64) as u32,
    ))
}

/// The `size x size` crop of `s` at `(x0, y0)` (which must fit).
pub fn crop_at(s: &Sample, x0: u32, y0: u32, size: u32) -> Sample {
    let (n_in, n_out) = ((s.width * s.height) as usize, (size * size) as usize);
    let mut input = vec![0f32; s.channels * n_out];
    let mut target = vec![0u8; n_out];
    for y in 0..size {
        let src = ((y0 + y) * s.width + x0) as usize;
        let dst = (y * size) as usize;
        for c in 0..s.channels {
            input[c * n_out + dst..c * n_out + dst + size as usize]
                .copy_from_slice(&s.input[c * n_in + src..c * n_in + src + size as usize]);
        }
        target[dst..dst + size as usize].copy_from_slice(&s.target[src..src + size as usize]);
    }
    Sample {
        width: size,
        height: size,
        channels: s.channels,
        input,
        target,
    }
}

/// A `size x size` crop of `s` centred near liquid ([`crop_origin`]); images smaller than
/// `size` are returned whole.
pub fn crop_near_liquid(s: &Sample, size: u32, rng: &mut ChaCha8Rng) -> Sample {
    match crop_origin(s, size, rng) {
        Some((x0, y0)) => crop_at(s, x0, y0, size),
        None => s.clone(),
    }
}

/// One sequence of a dataset, synthetic or real, as the readers see it.
#[derive(Clone, Debug, PartialEq)]
pub struct Seq {
    /// Id, also its directory name under `sequences/`.
    pub id: String,
    /// Its frame numbers.
    pub frames: Range<usize>,
    /// Frame size (pixels).
    pub size: (u32, u32),
    /// Whether liquid was rendered (false: a negative sequence) or, for a real recording,
    /// whether any frame has liquid.
    pub liquid: bool,
    /// Its part in each experiment.
    pub splits: Splits,
}

/// What a dataset holds.
#[derive(Clone, Debug)]
pub enum DatasetKind {
    /// Rendered from simulations (`liquids generate`).
    Synthetic(DatasetJson),
    /// Real recordings (`liquids real import`).
    Real(RealDatasetJson),
}

/// A dataset opened for reading.
#[derive(Clone, Debug)]
pub struct Dataset {
    root: PathBuf,
    kind: DatasetKind,
    seqs: Vec<Seq>,
}

impl Dataset {
    /// Opens `root/dataset.json`, synthetic or real.
    pub fn open(root: &Path) -> Result<Dataset> {
        let path = crate::dataset_dir::DatasetDir::new(root).dataset_json();
        let text = std::fs::read_to_string(&path).map_err(crate::io_err(&path))?;
        #[derive(Deserialize)]
        struct Probe {
            format: String,
        }
        let probe: Probe = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: path.clone(),
            what: e.to_string(),
        })?;
        let kind = if probe.format == REAL_FORMAT {
            DatasetKind::Real(parse_real(&path, &text)?)
        } else {
            DatasetKind::Synthetic(read_dataset_json(root)?)
        };
        let seqs = match &kind {
            DatasetKind::Synthetic(d) => d
                .sequences
                .iter()
                .map(|s| Seq {
                    id: s.id.clone(),
                    frames: d.config.frames[0]..d.config.frames[1],
                    size: (d.config.width, d.config.height),
                    liquid: s.liquid,
                    splits: s.splits.clone(),
                })
                .collect(),
            DatasetKind::Real(d) => d
                .recordings
                .iter()
                .map(|r| Seq {
                    id: r.id.clone(),
                    frames: 0..r.frames,
                    size: (r.width, r.height),
                    liquid: r.liquid,
                    splits: r.splits.clone(),
                })
                .collect(),
        };
        Ok(Dataset {
            root: root.to_path_buf(),
            kind,
            seqs,
        })
    }

    /// What it holds.
    pub fn kind(&self) -> &DatasetKind {
        &self.kind
    }

    /// The plan of a synthetic dataset (`None` for real recordings).
    pub fn synthetic(&self) -> Option<&DatasetJson> {
        match &self.kind {
            DatasetKind::Synthetic(d) => Some(d),
            DatasetKind::Real(_) => None,
        }
    }

    /// Every sequence, in dataset order.
    pub fn sequences(&self) -> &[Seq] {
        &self.seqs
    }

    /// The sequences of `part` of experiment `e`, in dataset order.
    pub fn split(&self, e: Experiment, part: Part) -> Vec<&Seq> {
        self.seqs
            .iter()
            .filter(|s| s.splits.get(e) == Some(part))
            .collect()
    }

    /// Directory of a sequence.
    pub fn dir(&self, s: &Seq) -> PathBuf {
        crate::dataset_dir::DatasetDir::new(&self.root).sequence(&s.id)
    }
}

/// Frames one at a time (full size or crops).
#[derive(Clone, Debug)]
pub struct FrameDataset {
    items: Vec<(PathBuf, usize)>,
    /// Input kind.
    pub input: Input,
    /// Target kind.
    pub target: Target,
    /// Crop size (160 in the paper's pre-training), or full frames.
    pub crop: Option<u32>,
    /// Seed of the crops.
    pub seed: u64,
}

impl FrameDataset {
    /// Every frame of `sequences`.
    pub fn new(
        ds: &Dataset,
        sequences: &[&Seq],
        input: Input,
        target: Target,
        crop: Option<u32>,
        seed: u64,
    ) -> FrameDataset {
        let items = sequences
            .iter()
            .flat_map(|s| s.frames.clone().map(move |k| (ds.dir(s), k)))
            .collect();
        FrameDataset {
            items,
            input,
            target,
            crop,
            seed,
        }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Item `i`: a frame (cropped with a crop that depends on `(seed, i)` only).
    pub fn get(&self, i: usize) -> Result<Sample> {
        let (dir, k) = &self.items[i];
        let s = load_frame(dir, *k, self.input, self.target)?;
        Ok(match self.crop {
            Some(size) => crop_near_liquid(
                &s,
                size,
                &mut ChaCha8Rng::seed_from_u64(derive_seed(self.seed, i as u64)),
            ),
            None => s,
        })
    }
}

/// Runs of consecutive frames: windows of the last `length` frames ending at each frame
/// (MF-CNN), or sequences of `length` frames starting at each offset (LSTM unrolls).
#[derive(Clone, Debug)]
pub struct RunDataset {
    /// `(sequence directory, first frame)`.
    items: Vec<(PathBuf, usize)>,
    /// Frames per item.
    pub length: usize,
    /// Input kind.
    pub input: Input,
    /// Target kind.
    pub target: Target,
    /// Crop size: every frame of an item is cropped at the same place, chosen near the
    /// liquid of its last frame; full frames when absent.
    pub crop: Option<u32>,
    /// Seed of the crops.
    pub seed: u64,
}

impl RunDataset {
    /// Windows of the last `window` frames ending at every frame that has that many before it.
    pub fn windows(
        ds: &Dataset,
        sequences: &[&Seq],
        window: usize,
        input: Input,
        target: Target,
    ) -> RunDataset {
        let items = sequences
            .iter()
            .flat_map(|s| {
                let (dir, f) = (ds.dir(s), s.frames.clone());
                (f.start + window.max(1) - 1..f.end)
                    .map(move |end| (dir.clone(), end + 1 - window.max(1)))
            })
            .collect();
        RunDataset {
            items,
            length: window.max(1),
            input,
            target,
            crop: None,
            seed: 0,
        }
    }

    /// Sequences of `length` frames from offsets `stride` apart.
    pub fn sequences(
        ds: &Dataset,
        sequences: &[&Seq],
        length: usize,
        stride: usize,
        input: Input,
        target: Target,
    ) -> RunDataset {
        let length = length.max(1);
        let items = sequences
            .iter()
            .flat_map(|s| {
                let (dir, f) = (ds.dir(s), s.frames.clone());
                (f.start..f.end.saturating_sub(length - 1))
                    .step_by(stride.max(1))
                    .map(move |a| (dir.clone(), a))
            })
            .collect();
        RunDataset {
            items,
            length,
            input,
            target,
            crop: None,
            seed: 0,
        }
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The same runs, cropped (`size` pixels, seeded by `seed` and the item).
    pub fn with_crop(mut self, size: Option<u32>, seed: u64) -> RunDataset {
        self.crop = size;
        self.seed = seed;
        self
    }

    /// Item `i`: its frames in time order.
    pub fn get(&self, i: usize) -> Result<Vec<Sample>> {
        let (dir, a) = &self.items[i];
        let frames: Vec<Sample> = (*a..*a + self.length)
            .map(|k| load_frame(dir, k, self.input, self.target))
            .collect::<Result<_>>()?;
        let Some(size) = self.crop else {
            return Ok(frames);
        };
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(self.seed, i as u64));
        match frames
            .last()
            .and_then(|last| crop_origin(last, size, &mut rng))
        {
            Some((x0, y0)) => Ok(frames.iter().map(|s| crop_at(s, x0, y0, size)).collect()),
            None => Ok(frames),
        }
    }
}

/// Delivers `f(order[0]), f(order[1]), ...` in that order, computed ahead by `workers`
/// background threads (at most `depth` items ahead), so that training never waits on decoding.
pub struct Loader<T> {
    rx: Receiver<(usize, Result<T>)>,
    pending: BTreeMap<usize, Result<T>>,
    next: usize,
    total: usize,
    stop: Arc<AtomicBool>,
}

impl<T: Send + 'static> Loader<T> {
    /// Starts the workers.
    pub fn new<F>(order: Vec<usize>, workers: usize, depth: usize, f: F) -> Loader<T>
    where
        F: Fn(usize) -> Result<T> + Send + Sync + 'static,
    {
        let total = order.len();
        let (tx, rx) = sync_channel(depth.max(1));
        let cursor = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let order = Arc::new(order);
        let f = Arc::new(f);
        for _ in 0..workers.max(1) {
            let (tx, cursor, stop, order, f) = (
                tx.clone(),
                cursor.clone(),
                stop.clone(),
                order.clone(),
                f.clone(),
            );
            std::thread::spawn(move || loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let p = cursor.fetch_add(1, Ordering::Relaxed);
                if p >= order.len() {
                    return;
                }
                if tx.send((p, f(order[p]))).is_err() {
                    return;
                }
            });
        }
        Loader {
            rx,
            pending: BTreeMap::new(),
            next: 0,
            total,
            stop,
        }
    }
}

impl<T> Iterator for Loader<T> {
    type Item = Result<T>;
    fn next(&mut self) -> Option<Result<T>> {
        if self.next >= self.total {
            return None;
        }
        loop {
            if let Some(v) = self.pending.remove(&self.next) {
                self.next += 1;
                return Some(v);
            }
            match self.rx.recv() {
                Ok((p, v)) => {
                    self.pending.insert(p, v);
                }
                Err(_) => return None,
            }
        }
    }
}

impl<T> Drop for Loader<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A seeded permutation of `0..n` (an epoch's order).
pub fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i as u64) as usize;
        v.swap(i, j);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_resampling_picks_centres() {
        assert_eq!(
            (0..4).map(|i| nearest(i, 4, 8)).collect::<Vec<_>>(),
            vec![1, 3, 5, 7]
        );
        assert_eq!(
            (0..3).map(|i| nearest(i, 3, 3)).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert_eq!(nearest(99, 100, 300), 298);
    }

    #[test]
    fn crops_stay_inside_and_contain_liquid() {
        let (w, h) = (400u32, 300u32);
        let mut target = vec![0u8; (w * h) as usize];
        for y in 280..290 {
            for x in 380..390 {
                target[(y * w + x) as usize] = 1;
            }
        }
        let s = Sample {
            width: w,
            height: h,
            channels: 1,
            input: (0..w * h).map(|i| i as f32).collect(),
            target,
        };
        for seed in 0..20 {
            let c = crop_near_liquid(&s, 160, &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!((c.width, c.height), (160, 160));
            assert!(c.target.contains(&1));
            // Pixel values are the source's, row by row.
            let x0 = c.input[0] as u32 % w;
            let y0 = c.input[0] as u32 / w;
            assert_eq!(c.input[161], ((y0 + 1) * w + x0 + 1) as f32);
        }
    }

    #[test]
    fn the_loader_delivers_in_order_and_passes_errors() {
        let order = shuffled(200, 3);
        let got: Vec<Result<usize>> = Loader::new(order.clone(), 3, 4, |i| {
            if i == 17 {
                Err(Error::Image {
                    path: PathBuf::from("frame17.png"),
                    what: "truncated".into(),
                })
            } else {
                Ok(i * 2)
            }
        })
        .collect();
        assert_eq!(got.len(), 200);
        for (o, g) in order.iter().zip(&got) {
            match g {
                Ok(v) => assert_eq!(*v, o * 2),
                Err(e) => {
                    assert_eq!(*o, 17);
                    assert!(e.to_string().contains("frame17.png"));
                }
            }
        }
        let mut sorted = shuffled(50, 1);
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
    }
}

//! The volume estimator: millilitres in the target from a tracking network's liquid
//! probabilities, model-free as Schenck & Fox's follow-up (ICRA 2017) found best.
//!
//! The robot knows where the target stands, so the estimator looks at the target's region of
//! the image: the bounding box of the target container's projection, raised by
//! [`ABOVE_BRIM`] of its height. From a level view the liquid inside an opaque target is
//! hidden, and a tracking network's guess of it is a prior more than a measurement (its
//! pool looks the same at 40 ml and at 230: `docs/results/pour/`). What it does see, and
//! what a segmented map shows exactly, is the liquid *entering*: the stream in the band
//! between the raised top and the brim. The model therefore integrates the inflow: per frame,
//! the stream's width in each row of the band (the probabilities summed along the row, in
//! pixels) gives two features, its mean and the mean of its square (a round stream's
//! cross-section, and so its flow at the speed it falls through the band, grows as the width
//! squared; a sheet's as the width); their sums over the frames so far, times the frame
//! time, are mapped to millilitres by a ridge regression without intercept (no inflow, no
//! volume) and with non-negative weights (no stream flows backwards) on features scaled to
//! unit RMS. It is fitted on controlled pours ([`TrainVolume::pours`]: oracle trials on the
//! scenes of a dataset's training simulations, rendered as their sequences are; the thin,
//! regulated stream a closed-loop pour makes, which a fast trajectory's thick one does not
//! read like) against the liquid added to the target since each pour's first frame (the
//! particle count in the target's cavity times the particle volume, `volumes.csv`,
//! [`liquids_sim::volumes`]), and scored on the pours of the held-out simulations' scenes,
//! on the dataset's sequences (the `pour` dataset's start upright with the target empty, as
//! a pour does), and on every pour with its container pair left out of the fit.
//!
//! The baseline beside it counts the pixels over 0.5 in the whole region, frame by frame,
//! and scales them by one factor fitted by least squares on the same training frames: the
//! estimate a single frame's visible and guessed liquid gives.
//!
//! A volume model's directory:
//!
//! ```text
//! VOLRUN/volume.json     the model (VolumeModel): the network it reads, the render settings
//!                        and view of its data, the regression, the fit's figures
//! VOLRUN/frames.csv      every frame it was fitted and scored on: part, kind (sequence or
//!                        pour), sequence, frame, truth_ml, estimate_ml, baseline_ml
//! VOLRUN/pours/NNN/      the controlled pours: trial directories (liquids_pour::trial), each
//!                        rendered into seq/ (a sequence directory)
//! VOLRUN/heldout/SEQ.png each held-out sequence and pour at a quarter, half, three quarters
//!                        and the end of its frames: the network's heatmap over the colour
//!                        frame, the region outlined, the truth and the estimate
//! ```

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use liquids_data::reader::{Dataset, Input};
use liquids_data::{Experiment, Part};
use liquids_nets::inference::Streamer;
use liquids_render::{Camera, RenderConfig, RenderMeta, View};
use liquids_scene::Scene;
use serde::{Deserialize, Serialize};

use crate::perception::NetworkInfo;
use crate::{Error, Result};

/// Format of `volume.json`.
pub const FORMAT: &str = "liquids-volume-model/2";

/// How far the region reaches above the target's projection, as a share of its height.
pub const ABOVE_BRIM: f64 = 0.25;

/// A rectangle of an image as shares of its width and height (`0..1`, origin top-left).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Left edge.
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y1: f64,
    /// The target's top (its projection's), between `y0` and `y1`: the inflow band is
    /// `y0..brim`.
    pub brim: f64,
}

impl Region {
    /// Pixel rows and columns `[x0, x1) x [y0, y1)` of a `w x h` map (at least one of each).
    pub fn pixels(&self, w: usize, h: usize) -> [usize; 4] {
        let clamp = |v: f64, n: usize| ((v * n as f64).round().max(0.0) as usize).min(n);
        let (x0, y0) = (clamp(self.x0, w).min(w - 1), clamp(self.y0, h).min(h - 1));
        let (x1, y1) = (clamp(self.x1, w).max(x0 + 1), clamp(self.y1, h).max(y0 + 1));
        [x0, y0, x1, y1]
    }
}

/// The target's region in `camera`'s image: the bounding box of the target container's mesh
/// (at its pose) projected, raised by [`ABOVE_BRIM`] of its height, within the image.
pub fn target_region(scene: &Scene, camera: &Camera) -> Region {
    let mesh = scene.target.mesh(48);
    let pose = scene.target_pose();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for p in &mesh.positions {
        if let Some((x, y, _)) = camera.project(pose.apply(*p)) {
            let (x, y) = (x as f64 / w, y as f64 / h);
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
    }
    if b[0] > b[2] {
        // Nothing of it in front of the camera: the whole image.
        return Region {
            x0: 0.0,
            y0: 0.0,
            x1: 1.0,
            y1: 1.0,
            brim: 0.5,
        };
    }
    let raise = ABOVE_BRIM * (b[3] - b[1]);
    Region {
        x0: b[0].clamp(0.0, 1.0),
        y0: (b[1] - raise).clamp(0.0, 1.0),
        x1: b[2].clamp(0.0, 1.0),
        y1: b[3].clamp(0.0, 1.0),
        brim: b[1].clamp(0.0, 1.0),
    }
}

/// Names of the [`features`], in order.
pub fn feature_names() -> Vec<String> {
    ["inflow_width_px", "inflow_width_squared_px2"]
        .map(String::from)
        .to_vec()
}

/// How far (pixels of the network's map) the source's silhouette is grown, by default, before
/// it is left out of the inflow band: the network's map blurs the liquid inside the source
/// over its edge by about this much. Measured on controlled pours, each container pair
/// scored by a model fitted on the other pairs (the figure `liquids pour train-volume`
/// reports as `cross_pair`): 3 px read 23.0 ml per frame, 7 px 8.3, 12 px 6.2; from a dump
/// of the same features, 5 px 12.8, 9 px 6.9, 16 px 8.9 and 20 px 24.7 (the stream itself is
/// masked then). `docs/results/pour/`.
pub const SOURCE_GROW_PX: usize = 12;

/// Where the source container is in a `w x h` map (row-major), from the label image
/// `labels` (its cup channel: the source's whole silhouette, seen or not; the robot knows
/// where its own container is), resampled by nearest pixel centres and grown by `grow`
/// pixels (a square of `2 grow + 1` pixels around each pixel of the silhouette).
pub fn source_mask(labels: &image::RgbaImage, w: usize, h: usize, grow: usize) -> Vec<bool> {
    use liquids_data::reader::nearest;
    let (lw, lh) = labels.dimensions();
    let inside: Vec<bool> = (0..h * w)
        .map(|i| {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            labels.get_pixel(nearest(x, w as u32, lw), nearest(y, h as u32, lh))[0] == 255
        })
        .collect();
    // The square grown in two passes, along the rows and then along the columns: the same
    // mask as looking at the whole square around each pixel, at 2 (2 grow + 1) looks a pixel
    // instead of (2 grow + 1)^2 (measured on a perception trial at 12 px on the network's
    // 130x100 map: 0.61 ms a frame against 4.59, the same estimates byte for byte).
    let across: Vec<bool> = (0..h * w)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            (x.saturating_sub(grow)..(x + grow + 1).min(w)).any(|xx| inside[y * w + xx])
        })
        .collect();
    (0..h * w)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            (y.saturating_sub(grow)..(y + grow + 1).min(h)).any(|yy| across[yy * w + x])
        })
        .collect()
}

/// The inflow features of one frame's probability map `prob` (`w x h`, row-major) in
/// `region`, outside the source (`source`, as [`source_mask`]): over the rows of the band
/// `y0..brim` (at least one), the mean of the row's probabilities summed across the
/// region's columns (the stream's width, pixels), and the mean of its square.
pub fn features(prob: &[f32], w: usize, h: usize, region: &Region, source: &[bool]) -> [f64; 2] {
    let [x0, y0, x1, _] = region.pixels(w, h);
    let brim = ((region.brim * h as f64).round() as usize).clamp(y0 + 1, h);
    let (mut m1, mut m2) = (0.0, 0.0);
    for y in y0..brim {
        let width: f64 = (x0..x1)
            .filter(|&x| !source[y * w + x])
            .map(|x| prob[y * w + x] as f64)
            .sum();
        m1 += width;
        m2 += width * width;
    }
    let n = (brim - y0) as f64;
    [m1 / n, m2 / n]
}

/// The baseline's measure: pixels over 0.5 in `region`.
pub fn liquid_pixels(prob: &[f32], w: usize, h: usize, region: &Region) -> f64 {
    let [x0, y0, x1, y1] = region.pixels(w, h);
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| y * w + x))
        .filter(|&i| prob[i] > 0.5)
        .count() as f64
}

/// The figures of a fit on one part of the data.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitFigures {
    /// Sequences.
    pub sequences: usize,
    /// Frames.
    pub frames: usize,
    /// Mean |estimate - truth| per frame (ml).
    pub mean_abs_error_ml: f64,
    /// The same for the pixel-count baseline (ml).
    pub baseline_mean_abs_error_ml: f64,
    /// Mean of the truth (ml), for scale.
    pub mean_truth_ml: f64,
    /// Mean over the sequences of |estimate - truth| at their last frame (ml): what a pour
    /// that stops on the estimate is off by.
    pub end_abs_error_ml: f64,
}

/// The figures on one kind of sequence (the dataset's, or the controlled pours).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KindFigures {
    /// Those of the training part.
    pub train: FitFigures,
    /// Those held out.
    pub heldout: FitFigures,
    /// Controlled pours: every pour, each scored by the same regression fitted without its
    /// container pair (source and target), the error on a pair never seen, as a bench's
    /// trials are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_pair: Option<FitFigures>,
}

/// A fitted volume model (`volume.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeModel {
    /// [`FORMAT`].
    pub format: String,
    /// The network whose probabilities it reads.
    pub network: NetworkInfo,
    /// The render settings of its data (view, size, samples, backdrop; `frames` unused): the
    /// live renderer of a perception trial uses them.
    pub render: RenderConfig,
    /// The dataset it was fitted on.
    pub dataset: PathBuf,
    /// The simulations of its training part.
    pub train_sims: Vec<String>,
    /// Names of the features.
    pub features: Vec<String>,
    /// RMS of each feature's running sum (times the frame time, s) on the training frames
    /// (1 where it is 0).
    pub scale: Vec<f64>,
    /// Ridge coefficients of the scaled sums (ml).
    pub weights: Vec<f64>,
    /// Ridge penalty, per training frame.
    pub ridge: f64,
    /// What the regression was fitted on.
    pub fit_on: FitOn,
    /// How far the source's silhouette is grown before it is left out (pixels of the
    /// network's map).
    pub source_grow_px: usize,
    /// The baseline: ml per liquid pixel of the network's map.
    pub baseline_ml_per_pixel: f64,
    /// The fit on the training part (the dataset's sequences and the pours).
    pub train: FitFigures,
    /// The same model on the held-out part.
    pub heldout: FitFigures,
    /// The same on the dataset's sequences alone.
    pub sequences: KindFigures,
    /// The same on the controlled pours alone (absent when none were made).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pours: Option<KindFigures>,
}

impl VolumeModel {
    /// The view of its data.
    pub fn view(&self) -> View {
        self.render.view
    }

    /// Millilitres from the features' running sums times the frame time (at least 0).
    pub fn predict(&self, sums: &[f64]) -> f64 {
        let z: f64 = sums
            .iter()
            .zip(&self.scale)
            .zip(&self.weights)
            .map(|((v, s), w)| v / s * w)
            .sum();
        z.max(0.0)
    }

    /// A fitted frame's estimate of the liquid in the target: the liquid added, plus what
    /// the target held at its sequence's first frame (nothing in a `pour` dataset).
    fn estimate(&self, r: &Row) -> f64 {
        self.predict(&r.sums) + (r.truth_ml - r.added_ml)
    }

    /// A fitted frame, scored.
    fn scored<'r>(&self, r: &'r Row) -> Scored<'r> {
        Scored {
            sequence: &r.sequence,
            estimate_ml: self.estimate(r),
            baseline_ml: self.baseline(r.pixels),
            truth_ml: r.truth_ml,
        }
    }

    /// The figures of the frames `rows` (their sequences in order, frames in order).
    fn figures(&self, rows: &[&Row]) -> FitFigures {
        figures(&rows.iter().map(|r| self.scored(r)).collect::<Vec<_>>())
    }

    /// The baseline's millilitres from a pixel count.
    pub fn baseline(&self, pixels: f64) -> f64 {
        self.baseline_ml_per_pixel * pixels
    }

    /// Reads `dir/volume.json` (or the file itself).
    pub fn read(path: &Path) -> Result<VolumeModel> {
        let file = if path.is_dir() {
            path.join("volume.json")
        } else {
            path.to_path_buf()
        };
        let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
        let m: VolumeModel = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: file.clone(),
            what: e.to_string(),
        })?;
        if m.format != FORMAT || [m.scale.len(), m.weights.len()] != [m.features.len(); 2] {
            return Err(Error::Format {
                path: file,
                what: format!("not a {FORMAT} model, or its sizes disagree"),
            });
        }
        Ok(m)
    }

    /// Writes `dir/volume.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let path = dir.join("volume.json");
        let json = serde_json::to_vec_pretty(self).map_err(|e| Error::Format {
            path: path.clone(),
            what: e.to_string(),
        })?;
        crate::write_atomic(&path, &json)
    }
}

/// One frame's estimate, the baseline's and the truth (ml).
struct Scored<'r> {
    sequence: &'r str,
    estimate_ml: f64,
    baseline_ml: f64,
    truth_ml: f64,
}

/// The figures of the frames `scored` (their sequences in order, frames in order).
fn figures(scored: &[Scored]) -> FitFigures {
    let n = scored.len().max(1) as f64;
    let mut fig = FitFigures {
        frames: scored.len(),
        ..Default::default()
    };
    for (i, s) in scored.iter().enumerate() {
        fig.mean_abs_error_ml += (s.estimate_ml - s.truth_ml).abs() / n;
        fig.baseline_mean_abs_error_ml += (s.baseline_ml - s.truth_ml).abs() / n;
        fig.mean_truth_ml += s.truth_ml / n;
        if scored
            .get(i + 1)
            .is_none_or(|next| next.sequence != s.sequence)
        {
            fig.sequences += 1;
            fig.end_abs_error_ml += (s.estimate_ml - s.truth_ml).abs();
        }
    }
    fig.end_abs_error_ml /= fig.sequences.max(1) as f64;
    fig
}

/// Solves the symmetric positive-definite system `a x = b` (`n x n`, row-major) by Cholesky.
/// Hand-written: the systems are 9 x 9, and no linear-algebra crate is otherwise needed.
fn solve_spd(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for j in 0..n {
        let d = a[j * n + j] - (0..j).map(|k| a[j * n + k].powi(2)).sum::<f64>();
        if d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let s = a[i * n + j] - (0..j).map(|k| a[i * n + k] * a[j * n + k]).sum::<f64>();
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        b[i] = (b[i] - (0..i).map(|k| a[i * n + k] * b[k]).sum::<f64>()) / a[i * n + i];
    }
    for i in (0..n).rev() {
        b[i] = (b[i] - (i + 1..n).map(|k| a[k * n + i] * b[k]).sum::<f64>()) / a[i * n + i];
    }
    Some(b)
}

/// The ridge regression of `y` on the rows of `x` without intercept and with non-negative
/// weights (no stream gives negative inflow: unconstrained, the fit on fast pours' thick
/// streams gave thin ones a negative flow), the columns scaled to unit RMS: `(scale,
/// weights)`, the penalty `ridge * rows` on the weights. The constraint is met exactly by
/// fitting every subset of the columns and keeping the best fit whose weights are all
/// non-negative (the columns are few).
pub fn fit_ridge(x: &[Vec<f64>], y: &[f64], ridge: f64) -> Option<(Vec<f64>, Vec<f64>)> {
    let (n, d) = (x.len(), x.first()?.len());
    let scale: Vec<f64> = (0..d)
        .map(|j| {
            let v = x.iter().map(|r| r[j] * r[j]).sum::<f64>() / n as f64;
            if v > 1e-24 {
                v.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let z: Vec<Vec<f64>> = x
        .iter()
        .map(|r| (0..d).map(|j| r[j] / scale[j]).collect())
        .collect();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for subset in 1..(1usize << d) {
        let cols: Vec<usize> = (0..d).filter(|j| subset >> j & 1 == 1).collect();
        let k = cols.len();
        let mut a = vec![0.0; k * k];
        let mut b = vec![0.0; k];
        for (r, &t) in z.iter().zip(y) {
            for (i, &ci) in cols.iter().enumerate() {
                b[i] += r[ci] * t;
                for (j, &cj) in cols.iter().enumerate() {
                    a[i * k + j] += r[ci] * r[cj];
                }
            }
        }
        for i in 0..k {
            a[i * k + i] += ridge * n as f64;
        }
        let Some(ws) = solve_spd(a, b, k) else {
            continue;
        };
        if ws.iter().any(|&w| w < 0.0) {
            continue;
        }
        let mut w = vec![0.0; d];
        for (i, &c) in cols.iter().enumerate() {
            w[c] = ws[i];
        }
        let sse: f64 = z
            .iter()
            .zip(y)
            .map(|(r, t)| (r.iter().zip(&w).map(|(v, w)| v * w).sum::<f64>() - t).powi(2))
            .sum();
        if best.as_ref().is_none_or(|(e, _)| sse < *e) {
            best = Some((sse, w));
        }
    }
    best.map(|(_, w)| (scale, w))
}

/// The running estimate of one pour or sequence: the inflow features summed over its frames.
#[derive(Clone, Debug)]
pub struct VolumeEstimator<'a> {
    model: &'a VolumeModel,
    sums: [f64; 2],
    dt: f64,
}

impl<'a> VolumeEstimator<'a> {
    /// At the first frame, frames `1 / fps` s apart.
    pub fn new(model: &'a VolumeModel, fps: f64) -> Self {
        VolumeEstimator {
            model,
            sums: [0.0; 2],
            dt: 1.0 / fps,
        }
    }

    /// The model it runs.
    pub fn model(&self) -> &'a VolumeModel {
        self.model
    }

    /// The estimate (ml added since the first frame) after the next frame's map, the source
    /// at `source` ([`source_mask`], grown by the model's `source_grow_px`).
    pub fn push(
        &mut self,
        prob: &[f32],
        (w, h): (usize, usize),
        region: &Region,
        source: &[bool],
    ) -> f64 {
        let f = features(prob, w, h, region, source);
        for (s, v) in self.sums.iter_mut().zip(f) {
            *s += v * self.dt;
        }
        self.model.predict(&self.sums)
    }
}

/// What `liquids pour train-volume` fits on.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainVolume {
    /// The dataset (with `volumes.csv` in its simulations).
    pub dataset: PathBuf,
    /// The network's split of it (E3 or E4), as it was trained; `None`: the network's own.
    pub split: Option<Experiment>,
    /// Only sequences of this view (`None`: the view of most training sequences).
    pub view: Option<View>,
    /// Ridge penalty per frame.
    pub ridge: f64,
    /// Controlled pours (the oracle controller, [`crate::trial`]) made for the fit and its
    /// scoring, on the scenes of the dataset's simulations in turn: the pours a perception
    /// trial makes (a thin, regulated stream), which the dataset's fixed trajectories do not
    /// show.
    pub pours: usize,
    /// Longest controlled pour (s).
    pub pour_max_seconds: f64,
    /// What the regression is fitted on (both are scored).
    pub fit_on: FitOn,
    /// How far the source's silhouette is grown (pixels of the network's map,
    /// [`SOURCE_GROW_PX`]).
    pub source_grow_px: usize,
}

impl TrainVolume {
    /// The defaults on `dataset`: 12 controlled pours of at most 20 s, fitted on them.
    pub fn new(dataset: PathBuf) -> TrainVolume {
        TrainVolume {
            dataset,
            split: None,
            view: None,
            ridge: 1e-3,
            pours: 12,
            pour_max_seconds: 20.0,
            fit_on: FitOn::Pours,
            source_grow_px: SOURCE_GROW_PX,
        }
    }
}

liquids_scene::cli_names!(FitOn, "volume-model fit", {
    Pours => "pours",
    Sequences => "sequences",
    Both => "both",
});

/// What a volume model's regression is fitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitOn {
    /// The controlled pours (measured best for pouring: the streams a pour makes).
    Pours,
    /// The dataset's sequences (fixed trajectories).
    Sequences,
    /// Both.
    Both,
}

impl FitOn {
    /// Every choice, for the CLI.
    pub const ALL: [FitOn; 3] = [FitOn::Pours, FitOn::Sequences, FitOn::Both];

    fn takes(self, kind: Kind) -> bool {
        match self {
            FitOn::Pours => kind == Kind::Pour,
            FitOn::Sequences => kind == Kind::Sequence,
            FitOn::Both => true,
        }
    }
}

/// The requests of the controlled pours of a fit, in turn (ml).
pub const POUR_REQUESTS_ML: [f64; 3] = [50.0, 100.0, 150.0];

/// One controlled pour of a fit.
struct PlannedPour {
    /// The part of its simulation's scene in the split.
    part: Part,
    /// The trial (oracle mode).
    trial: crate::trial::TrialConfig,
    /// How it is rendered: as its scene's first sequence of the view, every frame.
    render: RenderConfig,
}

/// The controlled pours of a fit: pour `i` is from the scene (source, target, fill) of the
/// `i mod S`-th of the `S` simulations of the sequences (training ones first), in that
/// simulation's part, requesting `POUR_REQUESTS_ML[(i + i / S) mod 3]` (at most 80 % of the
/// source's content, in whole ml), seed `1000 + i`.
fn pour_plan(
    cfg: &TrainVolume,
    train: &[(String, PathBuf, RenderMeta)],
    test: &[(String, PathBuf, RenderMeta)],
) -> Result<Vec<PlannedPour>> {
    let mut sims: Vec<(Part, &RenderMeta)> = Vec::new();
    for (part, seqs) in [(Part::Train, train), (Part::Test, test)] {
        for (_, _, m) in seqs {
            if !sims.iter().any(|(_, s)| s.sim_id == m.sim_id) {
                sims.push((part, m));
            }
        }
    }
    let n = sims.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    (0..cfg.pours)
        .map(|i| {
            let (part, meta) = sims[i % n];
            let request = POUR_REQUESTS_ML[(i + i / n) % POUR_REQUESTS_ML.len()];
            let mut trial = crate::trial::TrialConfig::new(
                meta.sim_config.scene,
                meta.sim_config.preset,
                request,
                crate::trial::Mode::Oracle,
            );
            // Whole millilitres: a request read back from `pour.json` is then the same.
            trial.target_ml = request.min((0.8 * trial.content_ml()?).floor());
            trial.seed = 1000 + i as u64;
            trial.max_seconds = cfg.pour_max_seconds;
            trial.validate()?;
            let mut render = meta.config.clone();
            render.frames = None;
            Ok(PlannedPour {
                part,
                trial,
                render,
            })
        })
        .collect()
}

/// Where a fitted sequence comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A dataset's sequence (a fixed trajectory).
    Sequence,
    /// A controlled pour ([`TrainVolume::pours`]).
    Pour,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Sequence => "sequence",
            Kind::Pour => "pour",
        }
    }
}

/// A sequence to fit or score on.
struct Item {
    part: Part,
    kind: Kind,
    id: String,
    seq_dir: PathBuf,
    sim_dir: PathBuf,
    meta: RenderMeta,
}

/// One frame's measures.
struct Row {
    part: Part,
    kind: Kind,
    /// The container pair, `source>target`.
    pair: String,
    sequence: String,
    frame: usize,
    /// The features' running sums times the frame time.
    sums: Vec<f64>,
    pixels: f64,
    /// Liquid in the target now (ml).
    truth_ml: f64,
    /// Liquid added since the sequence's first frame (ml): what the model estimates.
    added_ml: f64,
}

/// The image at `path`.
fn decode(path: &Path) -> Result<image::DynamicImage> {
    image::open(path).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

/// Fits a volume model on `cfg.dataset` with the network `net` (described by `info`), writes
/// `out/volume.json` and `out/frames.csv`, and returns it. `progress(done, total)` after each
/// sequence.
pub fn train(
    cfg: &TrainVolume,
    net: &liquids_nets::Net,
    info: &NetworkInfo,
    device: &Device,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<VolumeModel> {
    let ds = Dataset::open(&cfg.dataset)?;
    let split = cfg.split.unwrap_or(info.split);
    let input = info.input;
    let metas = |part: Part| -> Result<Vec<(String, PathBuf, RenderMeta)>> {
        ds.split(split, part)
            .into_iter()
            .filter(|s| s.liquid)
            .map(|s| {
                let dir = ds.dir(s);
                let meta = RenderMeta::read(&dir)?;
                Ok((s.id.clone(), dir, meta))
            })
            .collect()
    };
    let (train_seqs, test_seqs) = (metas(Part::Train)?, metas(Part::Test)?);
    let view = match cfg.view {
        Some(v) => v,
        None => {
            let mut counts: Vec<(View, usize)> = Vec::new();
            for (_, _, m) in &train_seqs {
                match counts.iter_mut().find(|(v, _)| *v == m.config.view) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((m.config.view, 1)),
                }
            }
            counts
                .iter()
                .max_by_key(|(_, n)| *n)
                .map(|(v, _)| *v)
                .ok_or_else(|| {
                    Error::Request(format!(
                        "{}: no training sequences with liquid in split {split}",
                        cfg.dataset.display()
                    ))
                })?
        }
    };
    let of_view = |v: Vec<(String, PathBuf, RenderMeta)>| -> Vec<_> {
        v.into_iter()
            .filter(|(_, _, m)| m.config.view == view)
            .collect()
    };
    let (train_seqs, test_seqs) = (of_view(train_seqs), of_view(test_seqs));
    if train_seqs.is_empty() || test_seqs.is_empty() {
        return Err(Error::Request(format!(
            "{}: split {split} has {} training and {} held-out sequences from {view}; a volume \
             model needs both",
            cfg.dataset.display(),
            train_seqs.len(),
            test_seqs.len()
        )));
    }
    let render = {
        let mut r = train_seqs[0].2.config.clone();
        r.frames = None;
        r
    };
    // What is fitted and scored: the dataset's sequences, then the controlled pours.
    let mut items: Vec<Item> = Vec::new();
    for (part, seqs) in [(Part::Train, &train_seqs), (Part::Test, &test_seqs)] {
        for (id, dir, meta) in seqs.iter() {
            items.push(Item {
                part,
                kind: Kind::Sequence,
                id: id.clone(),
                seq_dir: dir.clone(),
                sim_dir: liquids_data::generate::sim_dir(&cfg.dataset, &meta.sim_id),
                meta: meta.clone(),
            });
        }
    }
    let plan = pour_plan(cfg, &train_seqs, &test_seqs)?;
    // Each pour: its simulation, its render, its stream.
    let total = items.len() + 3 * plan.len();
    let mut done = 0;
    for (i, p) in plan.iter().enumerate() {
        let dir = out.join("pours").join(format!("{i:03}"));
        crate::trial::run(&p.trial, &dir, &mut crate::trial::Oracle)?;
        done += 1;
        progress(done, total);
        let seq_dir = dir.join("seq");
        liquids_render::render_sequence(&dir.join("sim"), &seq_dir, &p.render, &mut |_, _| {})?;
        done += 1;
        progress(done, total);
        items.push(Item {
            part: p.part,
            kind: Kind::Pour,
            id: format!("pour-{i:03}"),
            meta: RenderMeta::read(&seq_dir)?,
            seq_dir,
            sim_dir: dir.join("sim"),
        });
    }
    let mut rows: Vec<Row> = Vec::new();
    #[allow(clippy::type_complexity)]
    let mut shows: Vec<(
        String,
        PathBuf,
        Region,
        Vec<(usize, Vec<f32>, (usize, usize))>,
    )> = Vec::new();
    for item in &items {
        let Item {
            part,
            kind,
            id,
            seq_dir: dir,
            sim_dir,
            meta,
        } = item;
        let part = *part;
        let volumes = liquids_sim::volumes::read_or_measure(sim_dir)?;
        let scene = Scene::new(meta.sim_config.scene)?;
        let region = target_region(&scene, &meta.camera);
        let mut stream = Streamer::new(net);
        let mut sums = [0.0f64; 2];
        let dt = 1.0 / meta.fps;
        let n = meta.frames[1] - meta.frames[0];
        let shown: Vec<usize> = (1..=4)
            .map(|q| meta.frames[0] + (q * n / 4).min(n - 1))
            .collect();
        let mut panels = Vec::new();
        let ml = |k: usize| {
            volumes
                .get(k)
                .map(|v| v.target_ml)
                .ok_or_else(|| Error::Format {
                    path: sim_dir.join("volumes.csv"),
                    what: format!("no frame {k}, sequence {id} renders it"),
                })
        };
        let first_ml = ml(meta.frames[0])?;
        let pair = format!(
            "{}>{}",
            meta.sim_config.scene.source, meta.sim_config.scene.target
        );
        let seq = liquids_render::SequenceDir::new(dir);
        for k in meta.frames[0]..meta.frames[1] {
            let labels = decode(&seq.labels(k))?.to_rgba8();
            let rgb = match input {
                Input::Rgb => Some(decode(&seq.rgb(k))?.to_rgb8()),
                Input::Segmented { .. } => None,
            };
            let (x, (w, h)) =
                crate::perception::network_input(input, rgb.as_ref(), &labels, device)?;
            let (_, prob) = stream.push(x)?;
            if part == Part::Test && shown.contains(&k) {
                panels.push((k, prob.clone(), (w, h)));
            }
            let source = source_mask(&labels, w, h, cfg.source_grow_px);
            for (s, v) in sums.iter_mut().zip(features(&prob, w, h, &region, &source)) {
                *s += v * dt;
            }
            let truth_ml = ml(k)?;
            rows.push(Row {
                part,
                kind: *kind,
                pair: pair.clone(),
                sequence: id.clone(),
                frame: k,
                sums: sums.to_vec(),
                pixels: liquid_pixels(&prob, w, h, &region),
                truth_ml,
                added_ml: truth_ml - first_ml,
            });
        }
        if !panels.is_empty() {
            shows.push((id.clone(), dir.clone(), region, panels));
        }
        done += 1;
        progress(done, total);
    }
    let fitted = |r: &&Row| cfg.fit_on.takes(r.kind);
    let train_rows: Vec<&Row> = rows
        .iter()
        .filter(|r| r.part == Part::Train)
        .filter(fitted)
        .collect();
    if train_rows.is_empty() {
        return Err(Error::Request(format!(
            "nothing to fit on: --fit-on {} with {} controlled pours",
            cfg.fit_on.name(),
            plan.len()
        )));
    }
    let fit = |rs: &[&Row]| {
        let x: Vec<Vec<f64>> = rs.iter().map(|r| r.sums.clone()).collect();
        let y: Vec<f64> = rs.iter().map(|r| r.added_ml).collect();
        fit_ridge(&x, &y, cfg.ridge)
            .ok_or_else(|| Error::Request("the regression is singular".into()))
    };
    let (scale, weights) = fit(&train_rows)?;
    let baseline = |rs: &[&Row]| {
        let pp: f64 = rs.iter().map(|r| r.pixels * r.pixels).sum();
        if pp > 0.0 {
            rs.iter().map(|r| r.pixels * r.truth_ml).sum::<f64>() / pp
        } else {
            0.0
        }
    };
    let baseline_ml_per_pixel = baseline(&train_rows);
    let mut sims: Vec<String> = train_seqs
        .iter()
        .map(|(_, _, m)| m.sim_id.clone())
        .collect();
    sims.sort();
    sims.dedup();
    let mut model = VolumeModel {
        format: FORMAT.into(),
        network: info.clone(),
        render,
        dataset: cfg.dataset.clone(),
        train_sims: sims,
        features: feature_names(),
        scale,
        weights,
        ridge: cfg.ridge,
        fit_on: cfg.fit_on,
        source_grow_px: cfg.source_grow_px,
        baseline_ml_per_pixel,
        train: FitFigures::default(),
        heldout: FitFigures::default(),
        sequences: KindFigures::default(),
        pours: None,
    };
    let mut csv = String::from("part,kind,sequence,frame,truth_ml,estimate_ml,baseline_ml\n");
    for r in &rows {
        let (e, b) = (model.estimate(r), model.baseline(r.pixels));
        csv.push_str(&format!(
            "{},{},{},{},{:.3},{:.3},{:.3}\n",
            if r.part == Part::Train {
                "train"
            } else {
                "test"
            },
            r.kind.name(),
            r.sequence,
            r.frame,
            r.truth_ml,
            e,
            b
        ));
    }
    let of = |part: Part, kind: Option<Kind>| -> Vec<&Row> {
        rows.iter()
            .filter(|r| r.part == part && kind.is_none_or(|k| r.kind == k))
            .collect()
    };
    model.train = model.figures(&of(Part::Train, None));
    model.heldout = model.figures(&of(Part::Test, None));
    model.sequences = KindFigures {
        train: model.figures(&of(Part::Train, Some(Kind::Sequence))),
        heldout: model.figures(&of(Part::Test, Some(Kind::Sequence))),
        cross_pair: None,
    };
    if !plan.is_empty() {
        // Each container pair's pours scored by a model fitted without that pair.
        let mut pairs: Vec<&str> = rows
            .iter()
            .filter(|r| r.kind == Kind::Pour)
            .map(|r| r.pair.as_str())
            .collect();
        pairs.sort();
        pairs.dedup();
        let mut cross: Vec<Scored> = Vec::new();
        for pair in pairs {
            let others: Vec<&Row> = rows
                .iter()
                .filter(fitted)
                .filter(|r| r.pair != pair)
                .collect();
            if others.is_empty() {
                continue;
            }
            let mut m = model.clone();
            (m.scale, m.weights) = fit(&others)?;
            m.baseline_ml_per_pixel = baseline(&others);
            cross.extend(
                rows.iter()
                    .filter(|r| r.kind == Kind::Pour && r.pair == pair)
                    .map(|r| m.scored(r)),
            );
        }
        model.pours = Some(KindFigures {
            train: model.figures(&of(Part::Train, Some(Kind::Pour))),
            heldout: model.figures(&of(Part::Test, Some(Kind::Pour))),
            cross_pair: Some(figures(&cross)),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    crate::write_atomic(&out.join("frames.csv"), csv.as_bytes())?;
    let figs = out.join("heldout");
    std::fs::create_dir_all(&figs).map_err(|e| Error::io(&figs, e))?;
    for (id, dir, region, panels) in &shows {
        let mut row = Vec::new();
        for (k, prob, size) in panels {
            let p = liquids_render::SequenceDir::new(dir).rgb(*k);
            let rgb = decode(&p)?.to_rgb8();
            let mut panel = crate::perception::heat_panel(&rgb, prob, *size, region);
            let r = rows
                .iter()
                .find(|r| &r.sequence == id && r.frame == *k && r.part == Part::Test);
            if let Some(r) = r {
                liquids_eval::raster::text(
                    &mut panel,
                    3.0,
                    12.0,
                    &format!("{:.0} ml, est. {:.0}", r.truth_ml, model.estimate(r)),
                    liquids_eval::raster::Anchor::Start,
                    false,
                    [255, 255, 255],
                );
            }
            row.push(panel);
        }
        liquids_eval::visual::save_png(
            &liquids_eval::visual::side_by_side(&row),
            &figs.join(format!("{id}.png")),
        )?;
    }
    model.write(out)?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ridge_regression_recovers_a_linear_relation_with_positive_weights() {
        let x: Vec<Vec<f64>> = (0..50)
            .map(|i| {
                let a = i as f64 / 10.0;
                vec![a, (a * 1.7).sin(), a * a]
            })
            .collect();
        let y: Vec<f64> = x
            .iter()
            .map(|r| 2.0 * r[0] + 5.0 * r[1] + 0.5 * r[2])
            .collect();
        let (scale, w) = fit_ridge(&x, &y, 0.0).unwrap();
        for (r, t) in x.iter().zip(&y) {
            let p: f64 = (0..3).map(|j| r[j] / scale[j] * w[j]).sum::<f64>();
            assert!((p - t).abs() < 1e-8, "{p} vs {t}");
        }
    }

    #[test]
    fn no_weight_of_the_regression_is_negative() {
        // y falls with the second column: unconstrained its weight is negative; constrained
        // it is dropped and the first column alone is fitted.
        let x: Vec<Vec<f64>> = (1..40).map(|i| vec![i as f64, (i * i) as f64]).collect();
        let y: Vec<f64> = x.iter().map(|r| 3.0 * r[0] - 0.01 * r[1]).collect();
        let (scale, w) = fit_ridge(&x, &y, 0.0).unwrap();
        assert!(w.iter().all(|&v| v >= 0.0) && w[1] == 0.0, "{w:?}");
        let slope = w[0] / scale[0];
        let best = x.iter().zip(&y).map(|(r, t)| r[0] * t).sum::<f64>()
            / x.iter().map(|r| r[0] * r[0]).sum::<f64>();
        assert!((slope - best).abs() < 1e-9, "{slope} vs {best}");
    }

    #[test]
    fn the_source_mask_is_the_cup_channel_grown() {
        let mut labels = image::RgbaImage::new(8, 6);
        labels.put_pixel(4, 2, image::Rgba([255, 0, 0, 85]));
        let m = source_mask(&labels, 8, 6, 1);
        let set: Vec<usize> = (0..48).filter(|&i| m[i]).collect();
        assert_eq!(set, vec![11, 12, 13, 19, 20, 21, 27, 28, 29]);
    }

    #[test]
    fn the_source_mask_is_the_whole_square_around_the_silhouette() {
        let (w, h) = (23, 17);
        let mut labels = image::RgbaImage::new(w, h);
        for (x, y) in [(0, 0), (11, 8), (12, 8), (22, 3), (5, 16)] {
            labels.put_pixel(x, y, image::Rgba([255, 0, 0, 85]));
        }
        for grow in [0, 1, 3, 12] {
            let m = source_mask(&labels, w as usize, h as usize, grow);
            for (i, &got) in m.iter().enumerate() {
                let (x, y) = ((i % w as usize) as i64, (i / w as usize) as i64);
                let g = grow as i64;
                let want = labels.enumerate_pixels().any(|(sx, sy, p)| {
                    p[0] == 255 && (sx as i64 - x).abs() <= g && (sy as i64 - y).abs() <= g
                });
                assert_eq!(got, want, "grow {grow} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn the_features_see_the_stream_entering_the_target_only() {
        let (w, h) = (20, 12);
        let region = Region {
            x0: 0.25,
            y0: 0.25,
            x1: 0.75,
            y1: 1.0,
            brim: 0.5,
        };
        let mut prob = vec![0f32; w * h];
        // Liquid above the band, and the pool below the brim, count for nothing.
        prob[..w * 3].fill(1.0);
        prob[w * 6..].fill(1.0);
        let none = vec![false; w * h];
        assert_eq!(features(&prob, w, h, &region, &none), [0.0, 0.0]);
        // A stream 2 pixels wide through the band's 3 rows (3..6).
        for y in 3..6 {
            prob[y * w + 9] = 1.0;
            prob[y * w + 10] = 1.0;
        }
        // Outside the columns: not counted.
        prob[4 * w + 1] = 1.0;
        assert_eq!(features(&prob, w, h, &region, &none), [2.0, 4.0]);
        // Where the source is, nothing counts.
        let mut source = none.clone();
        source[3 * w + 9] = true;
        assert_eq!(
            features(&prob, w, h, &region, &source),
            [5.0 / 3.0, 9.0 / 3.0]
        );
        assert_eq!(liquid_pixels(&prob, w, h, &region), 2.0 * 3.0 + 10.0 * 6.0);
    }
}

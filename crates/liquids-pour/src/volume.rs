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
//! unit RMS. It is fitted by [`crate::fit`]
//! ([`VolumeModel`] records the fit's figures).
//!
//! The baseline beside it counts the pixels over 0.5 in the whole region, frame by frame,
//! and scales them by one factor fitted by least squares on the same training frames: the
//! estimate a single frame's visible and guessed liquid gives.
//!

use std::path::{Path, PathBuf};

use liquids_render::{Camera, RenderConfig, View};
use liquids_scene::Scene;
use serde::{Deserialize, Serialize};

use crate::network::NetworkInfo;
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

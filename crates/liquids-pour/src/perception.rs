//! Perception in the loop: each frame of the controlled pour is rendered from a fixed view
//! ([`liquids_render::LiveRenderer`], the renderer of the datasets), a tracking network
//! streams over the frames ([`liquids_nets::inference::Streamer`]: the LSTM-CNN one frame and
//! its state at a time), and the volume model ([`crate::volume`]) turns its liquid
//! probabilities in the target's region into millilitres.
//!
//! The networks that can pour are those that see all the liquid, hidden in the target too:
//! - E4's, detection and tracking from the rendered colour image (`--task both`);
//! - E3's, tracking from the segmented visible-object map (`--task tracking`), which in the
//!   loop is the renderer's label image (a perfect detector of visible objects, as in the
//!   paper's E3).
//!
//! Detection networks (visible liquid only) and the MF-CNN (a window model) are refused.
//!
//! The estimate the controller sees is filtered ([`FilterConfig`]): the median of the last
//! few frames' estimates (a single frame's misreading does not move it), held from falling
//! (liquid in a target does not leave it, short of a spill), less the estimate of the empty
//! target at the start (the tare).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use glam::Vec3;
use image::RgbImage;
use liquids_data::reader::Input;
use liquids_nets::inference::Streamer;
use liquids_nets::Net;
use liquids_render::{LiveRenderer, View};
use liquids_scene::{FramePoses, Scene};
use serde::{Deserialize, Serialize};

use crate::estimator::{Estimator, PerceptionTiming};
use crate::network::NetworkInfo;
use crate::volume::{self, Region, VolumeEstimator, VolumeModel};
use crate::{Error, Result};

/// How the per-frame estimate is filtered for the controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Frames of the running median.
    pub median_frames: usize,
    /// First frames whose median is the empty target's estimate, subtracted (the tare).
    pub tare_frames: usize,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            median_frames: 3,
            tare_frames: 5,
        }
    }
}

/// The filter of [`FilterConfig`].
#[derive(Clone, Debug, Default)]
pub struct EstimateFilter {
    cfg: FilterConfig,
    raw: Vec<f64>,
    tare: Option<f64>,
    held: f64,
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

impl EstimateFilter {
    /// A filter at the start of a pour.
    pub fn new(cfg: FilterConfig) -> Self {
        EstimateFilter {
            cfg,
            ..Default::default()
        }
    }

    /// The filtered estimate after the raw estimate `ml` of the next frame.
    pub fn push(&mut self, ml: f64) -> f64 {
        self.raw.push(ml);
        let n = self.raw.len();
        if self.tare.is_none() && n >= self.cfg.tare_frames.max(1) {
            self.tare = Some(median(&self.raw));
        }
        let Some(tare) = self.tare else {
            return 0.0;
        };
        let m = median(&self.raw[n.saturating_sub(self.cfg.median_frames.max(1))..]);
        self.held = self.held.max(m - tare);
        self.held
    }
}

/// What the network of input `input` sees of a frame: the colour image `rgb` (needed for
/// RGB input) or the label image `labels` made the segmented map, as a `[1, C, H, W]`
/// tensor, and the map size `(W, H)` of its output.
pub fn network_input(
    input: Input,
    rgb: Option<&RgbImage>,
    labels: &image::RgbaImage,
    device: &Device,
) -> Result<(Tensor<4>, (usize, usize))> {
    let (values, (w, h)) = match (input, rgb) {
        (Input::Rgb, Some(rgb)) => {
            if rgb.dimensions() != labels.dimensions() {
                return Err(Error::Request(format!(
                    "a {:?} colour frame with {:?} labels",
                    rgb.dimensions(),
                    labels.dimensions()
                )));
            }
            (liquids_data::reader::rgb_to_chw(rgb), rgb.dimensions())
        }
        (Input::Rgb, None) => {
            return Err(Error::Request(
                "an RGB network needs the colour frame".into(),
            ))
        }
        (Input::Segmented { width, height }, _) => (
            liquids_data::reader::segmented(labels, width, height),
            (width, height),
        ),
    };
    let (w, h) = (w as usize, h as usize);
    let x = Tensor::<4>::from_data(TensorData::new(values, [1, input.channels(), h, w]), device);
    Ok((x, (w, h)))
}

/// What one frame of perception saw.
pub struct Percept {
    /// The rendered colour image.
    pub rgb: RgbImage,
    /// Liquid probability at the network's size, row-major.
    pub probability: Vec<f32>,
    /// The network's map size `(w, h)`.
    pub size: (usize, usize),
    /// The volume model's estimate at this frame (ml).
    pub raw_ml: f64,
    /// The filtered estimate the controller sees (ml).
    pub estimate_ml: f64,
    /// The seconds it took.
    pub timing: PerceptionTiming,
}

/// Rendering, the network's stream and the volume model, frame by frame.
pub struct Perceiver<'a> {
    renderer: LiveRenderer,
    stream: Streamer<'a>,
    input: Input,
    estimator: VolumeEstimator<'a>,
    region: Region,
    filter: EstimateFilter,
    device: Device,
}

impl<'a> Perceiver<'a> {
    /// Perception of `scene` from `view` (the volume model's when `None`) with the network
    /// `net` (as `info` describes it) and `model`; particles of `spacing` (m) at `fps`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        net: &'a Net,
        info: &NetworkInfo,
        model: &'a VolumeModel,
        scene: Scene,
        view: Option<View>,
        filter: FilterConfig,
        (spacing, fps, max_frames): (f32, f64, usize),
        device: &Device,
    ) -> Result<Perceiver<'a>> {
        let mut render = model.render.clone();
        if let Some(v) = view {
            render.view = v;
        }
        let renderer = LiveRenderer::new(scene, &render, spacing, fps, max_frames)?;
        let region = volume::target_region(renderer.scene(), renderer.camera());
        Ok(Perceiver {
            renderer,
            stream: Streamer::new(net),
            input: info.input,
            estimator: VolumeEstimator::new(model, fps),
            region,
            filter: EstimateFilter::new(filter),
            device: device.clone(),
        })
    }

    /// The target's region.
    pub fn region(&self) -> Region {
        self.region
    }

    /// Renders the frame (containers at `poses`, particles at `positions`), steps the
    /// network, and estimates the volume in the target.
    pub fn perceive(&mut self, poses: &FramePoses, positions: &[Vec3]) -> Result<Percept> {
        let (img, rt) = self.renderer.render(poses, positions)?;
        let t0 = Instant::now();
        let (w, h) = (img.width, img.height);
        let rgb = RgbImage::from_raw(w, h, img.rgb.iter().flatten().copied().collect())
            .ok_or_else(|| Error::Request("a rendered frame of the wrong size".into()))?;
        let labels =
            image::RgbaImage::from_raw(w, h, img.labels.iter().flatten().copied().collect())
                .ok_or_else(|| Error::Request("a label image of the wrong size".into()))?;
        let (x, (iw, ih)) = network_input(self.input, Some(&rgb), &labels, &self.device)?;
        let (_, probability) = self.stream.push(x)?;
        let t1 = Instant::now();
        let source = volume::source_mask(&labels, iw, ih, self.estimator.model().source_grow_px);
        let raw_ml = self
            .estimator
            .push(&probability, (iw, ih), &self.region, &source);
        let estimate_ml = self.filter.push(raw_ml);
        let t2 = Instant::now();
        Ok(Percept {
            rgb,
            probability,
            size: (iw, ih),
            raw_ml,
            estimate_ml,
            timing: PerceptionTiming {
                surface_s: rt.surface_s,
                rgb_s: rt.rgb_s,
                labels_s: rt.labels_s,
                network_s: (t1 - t0).as_secs_f64(),
                estimate_s: (t2 - t1).as_secs_f64(),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_tares_takes_medians_and_never_falls() {
        let mut f = EstimateFilter::new(FilterConfig {
            median_frames: 3,
            tare_frames: 3,
        });
        // The empty target reads 4 ml: tared away.
        assert_eq!([4.0, 5.0, 3.0].map(|v| f.push(v)), [0.0, 0.0, 0.0]);
        // A single spike does not move it; a rise does.
        assert_eq!(f.push(40.0), 1.0);
        assert_eq!(f.push(4.0), 1.0);
        assert_eq!(f.push(14.0), 10.0);
        assert_eq!(f.push(24.0), 10.0);
        assert_eq!(f.push(24.0), 20.0);
        // A dip is held.
        assert_eq!(f.push(0.0), 20.0);
        assert_eq!(f.push(0.0), 20.0);
    }
}

/// `rgb` with the liquid probabilities `prob` (at `size`, resampled to the image's) as a
/// heatmap, and the target's `region` outlined in white.
pub fn heat_panel(rgb: &RgbImage, prob: &[f32], size: (usize, usize), region: &Region) -> RgbImage {
    use liquids_eval::{raster, visual};
    let (w, h) = (rgb.width(), rgb.height());
    let prob = visual::resize_map(prob, size, (w as usize, h as usize));
    let mut heat = visual::heatmap_overlay(rgb, &prob);
    let [x0, y0, x1, y1] = region.pixels(w as usize, h as usize);
    let (x0, y0, x1, y1) = (x0 as f64, y0 as f64, x1 as f64 - 1.0, y1 as f64 - 1.0);
    raster::polyline(
        &mut heat,
        &[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]],
        1.0,
        [255, 255, 255],
    );
    heat
}

/// Scale of the video's picture panels over the rendered frame.
const VIDEO_SCALE: u32 = 2;

/// The perception trial's estimator: a [`Perceiver`] on the pour, and the video of what it
/// saw (RGB | heatmap with the target's region | the estimate, the truth and the request
/// over time), written as PNG frames while the pour runs and encoded at the end.
pub struct Watcher<'a> {
    perceiver: Perceiver<'a>,
    frames_dir: Option<PathBuf>,
    history: Vec<(f64, f64, f64)>,
    target_ml: f64,
    fps: f64,
    spent: PerceptionTiming,
    video_s: f64,
}

impl<'a> Watcher<'a> {
    /// Watches with `perceiver`; with `video`, into `out` (frames in `out/.video.frames`).
    pub fn new(
        perceiver: Perceiver<'a>,
        out: &Path,
        video: bool,
        target_ml: f64,
        fps: f64,
    ) -> Result<Watcher<'a>> {
        let frames_dir = if video {
            let d = out.join(".video.frames");
            if d.exists() {
                std::fs::remove_dir_all(&d).map_err(|e| Error::io(&d, e))?;
            }
            std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
            Some(d)
        } else {
            None
        };
        Ok(Watcher {
            perceiver,
            frames_dir,
            history: Vec::new(),
            target_ml,
            fps,
            spent: PerceptionTiming::default(),
            video_s: 0.0,
        })
    }

    fn video_frame(&self, p: &Percept, k: usize) -> Result<()> {
        let Some(dir) = &self.frames_dir else {
            return Ok(());
        };
        use liquids_eval::visual;
        let (w, h) = (p.rgb.width(), p.rgb.height());
        let heat = heat_panel(&p.rgb, &p.probability, p.size, &self.perceiver.region());
        let up = |i: &RgbImage| {
            image::imageops::resize(
                i,
                w * VIDEO_SCALE,
                h * VIDEO_SCALE,
                image::imageops::FilterType::Nearest,
            )
        };
        let curve = self.curve(w * VIDEO_SCALE, h * VIDEO_SCALE);
        let frame = visual::side_by_side(&[up(&p.rgb), up(&heat), curve]);
        visual::save_png(&frame, &dir.join(liquids_render::frame_file(k)))?;
        Ok(())
    }

    /// The volume panel: estimate (blue) and truth (black) so far, the request (red).
    fn curve(&self, w: u32, h: u32) -> RgbImage {
        use liquids_eval::raster::{self, Anchor};
        let mut img = raster::canvas(w, h, [255, 255, 255]);
        let (l, t, r, b) = (34.0, 18.0, w as f64 - 8.0, h as f64 - 22.0);
        let t_max = self.history.last().map_or(1.0, |h| h.0).max(6.0).ceil();
        let v_max = self
            .history
            .iter()
            .map(|h| h.1.max(h.2))
            .fold(self.target_ml * 1.3, f64::max);
        let px = |t_s: f64, ml: f64| {
            [
                l + (r - l) * t_s / t_max,
                b - (b - t) * (ml / v_max).clamp(0.0, 1.0),
            ]
        };
        let grey = [120, 120, 120];
        raster::polyline(&mut img, &[[l, t], [l, b], [r, b]], 1.0, grey);
        raster::polyline(
            &mut img,
            &[px(0.0, self.target_ml), px(t_max, self.target_ml)],
            1.0,
            [220, 40, 40],
        );
        let line = |img: &mut RgbImage, which: usize, colour| {
            let pts: Vec<[f64; 2]> = self
                .history
                .iter()
                .map(|h| px(h.0, if which == 1 { h.1 } else { h.2 }))
                .collect();
            raster::polyline(img, &pts, 1.5, colour);
        };
        line(&mut img, 2, [0, 0, 0]);
        line(&mut img, 1, [30, 90, 220]);
        let (_, est, truth) = self.history.last().copied().unwrap_or_default();
        raster::text(
            &mut img,
            l,
            13.0,
            &format!("estimate {est:.0} ml"),
            Anchor::Start,
            false,
            [30, 90, 220],
        );
        raster::text(
            &mut img,
            r,
            13.0,
            &format!("true {truth:.0} ml"),
            Anchor::End,
            false,
            [0, 0, 0],
        );
        raster::text(
            &mut img,
            r,
            h as f64 - 6.0,
            &format!("{t_max:.0} s"),
            Anchor::End,
            false,
            grey,
        );
        raster::text(
            &mut img,
            l - 3.0,
            px(0.0, self.target_ml)[1] + 4.0,
            &format!("{:.0}", self.target_ml),
            Anchor::End,
            false,
            [220, 40, 40],
        );
        img
    }
}

impl Estimator for Watcher<'_> {
    fn estimate(&mut self, pour: &liquids_sim::controlled::ControlledPour) -> Result<f64> {
        let p = self.perceiver.perceive(&pour.poses(), pour.positions())?;
        self.spent.add(&p.timing);
        self.history.push((
            pour.frame() as f64 / self.fps,
            p.estimate_ml,
            pour.volumes().target_ml,
        ));
        let t = Instant::now();
        self.video_frame(&p, pour.frame())?;
        self.video_s += t.elapsed().as_secs_f64();
        Ok(p.estimate_ml)
    }

    fn spent(&self) -> (PerceptionTiming, f64) {
        (self.spent, self.video_s)
    }

    fn finish(&mut self, out: &Path) -> Result<()> {
        let Some(dir) = self.frames_dir.take() else {
            return Ok(());
        };
        let t = Instant::now();
        // pour.mp4, or the frames in pour/ without ffmpeg.
        liquids_eval::visual::encode_video(&dir, self.fps.round() as u32, &out.join("pour.mp4"))?;
        self.video_s += t.elapsed().as_secs_f64();
        Ok(())
    }
}

//! Qualitative results of a network evaluation: heatmap videos of whole test sequences and a
//! grid like the paper's figure 4 (rows: test sequences at their frame with the most liquid,
//! plus one negative sequence; columns: input, labels, a heatmap per network).
//!
//! An evaluation ([`Qualitative`], fed by [`crate::network::evaluate_visiting`]) writes
//! `videos/<sequence>.mp4` (or `videos/<sequence>/NNNNNN.png` without `ffmpeg`), the selected
//! frames' probability maps `selected/<sequence>-<frame>.png` (8-bit grey) with
//! `selected/index.json` ([`crate::grid`]), and `grid.png`; [`compose_grid`] puts the selections of several
//! evaluations side by side.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;

use image::RgbImage;
use liquids_data::{Dataset, Experiment, Part, Target};
use liquids_nets::ModelKind;
use liquids_render::{frame_file, SequenceDir};

use crate::grid::{
    compose_grid, grid_sequences, read_rgb, write_selection, FrameChoice, Selected, GRID_POSITIVES,
};
use crate::network::FrameView;
use crate::raster::{self, Anchor};
use crate::visual::{
    heatmap_overlay, mask_overlay, resize_map, resize_mask, side_by_side, VideoEncoder,
    VideoOutput, TRUTH_COLOUR,
};
use crate::{write_png, Error, Result};

/// Frames per second of the videos.
pub const VIDEO_FPS: u32 = 30;

/// The paper's name of a network.
pub fn display_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Cnn => "CNN",
        ModelKind::MfCnn => "MF-CNN",
        ModelKind::Lstm => "LSTM-CNN",
    }
}

/// Which sequences get what.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct QualitativeOptions {
    /// Videos of the first this many test sequences in id order (`None`: all).
    pub videos: Option<usize>,
    /// Positive sequences in the grid.
    pub grid_positives: usize,
    /// Frames per second of the videos.
    pub fps: u32,
    /// The heatmap column's title (the network's name).
    pub title: String,
}

impl QualitativeOptions {
    /// Videos of the first `videos` sequences, the default grid, titled `title`.
    pub fn new(videos: Option<usize>, title: &str) -> QualitativeOptions {
        QualitativeOptions {
            videos,
            grid_positives: GRID_POSITIVES,
            fps: VIDEO_FPS,
            title: title.to_string(),
        }
    }
}

/// What [`Qualitative::finish`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct QualitativeReport {
    /// The videos (or frame folders), in sequence order.
    pub videos: Vec<VideoOutput>,
    /// The grid's rows.
    pub selected: Vec<Selected>,
    /// `grid.png`.
    pub grid: PathBuf,
}

struct Pick {
    liquid: bool,
    choice: FrameChoice,
    size: (usize, usize),
    prob: Vec<f32>,
}

/// Collects an evaluation's videos and grid frames, frame by frame ([`Qualitative::visit`]).
pub struct Qualitative {
    root: PathBuf,
    out: PathBuf,
    target: Target,
    opts: QualitativeOptions,
    encoder: Arc<VideoEncoder>,
    video_ids: BTreeSet<String>,
    picks: BTreeMap<String, Pick>,
    order: Vec<String>,
    /// The sequence whose video frames are being written, and their folder.
    current: Option<(String, PathBuf)>,
    pending: Option<JoinHandle<Result<VideoOutput>>>,
    videos: Vec<VideoOutput>,
}

impl Qualitative {
    /// Qualitative output of the evaluation of the test part of `split` of the dataset at
    /// `root` (truth `target`) into `out`.
    pub fn new(
        root: &Path,
        split: Experiment,
        target: Target,
        out: &Path,
        opts: QualitativeOptions,
        encoder: VideoEncoder,
    ) -> Result<Qualitative> {
        let ds = Dataset::open(root)?;
        let seqs = ds.split(split, Part::Test);
        let mut ids: Vec<String> = seqs.iter().map(|s| s.id.clone()).collect();
        ids.sort();
        let video_ids = ids
            .into_iter()
            .take(opts.videos.unwrap_or(usize::MAX))
            .collect();
        let rows = grid_sequences(
            seqs.iter().map(|s| (s.id.as_str(), s.liquid)),
            opts.grid_positives,
        );
        let order = rows.iter().map(|(id, _)| id.clone()).collect();
        let picks = rows
            .into_iter()
            .filter_map(|(id, liquid)| {
                let seq = seqs.iter().find(|s| s.id == id)?;
                let p = Pick {
                    liquid,
                    choice: FrameChoice::new(seq.frames.clone()),
                    size: (0, 0),
                    prob: Vec::new(),
                };
                Some((id, p))
            })
            .collect();
        Ok(Qualitative {
            root: root.to_path_buf(),
            out: out.to_path_buf(),
            target,
            opts,
            encoder: Arc::new(encoder),
            video_ids,
            picks,
            order,
            current: None,
            pending: None,
            videos: Vec::new(),
        })
    }

    /// Takes one evaluated frame (frames of a sequence in order, sequences one after another).
    pub fn visit(&mut self, f: &FrameView) -> Result<()> {
        if let Some(p) = self.picks.get_mut(f.sequence) {
            let liquid = f.truth.iter().filter(|&&t| t).count();
            if p.choice.offer(f.frame, liquid) {
                p.size = (f.width, f.height);
                p.prob = f.probability.to_vec();
            }
        }
        if self
            .current
            .as_ref()
            .is_some_and(|(id, _)| id != f.sequence)
        {
            self.end_video()?;
        }
        if !self.video_ids.contains(f.sequence) {
            return Ok(());
        }
        let io = |p: &Path| {
            let p = p.to_path_buf();
            move |source| Error::Io { path: p, source }
        };
        if self.current.is_none() {
            let dir = self
                .out
                .join("videos")
                .join(format!(".{}.frames", f.sequence));
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
            }
            std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            self.current = Some((f.sequence.to_string(), dir));
        }
        let rgb = read_rgb(&SequenceDir::new(f.dir).rgb(f.frame))?;
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let truth = resize_mask(f.truth, (f.width, f.height), (w, h));
        let prob = resize_map(f.probability, (f.width, f.height), (w, h));
        let panels = [
            rgb.clone(),
            mask_overlay(&rgb, &truth, TRUTH_COLOUR),
            heatmap_overlay(&rgb, &prob),
        ];
        let titles = ["input", "labels", self.opts.title.as_str()];
        let frame = titled(&side_by_side(&panels), w as u32, &titles);
        if let Some((_, dir)) = &self.current {
            let p = dir.join(frame_file(f.frame));
            crate::visual::save_png(&frame, &p)?;
        }
        Ok(())
    }

    /// Starts encoding the current sequence's video (in the background, one at a time).
    fn end_video(&mut self) -> Result<()> {
        let Some((id, dir)) = self.current.take() else {
            return Ok(());
        };
        self.join_pending()?;
        let out = self.out.join("videos").join(format!("{id}.mp4"));
        let (enc, fps) = (Arc::clone(&self.encoder), self.opts.fps);
        self.pending = Some(std::thread::spawn(move || Ok(enc.encode(&dir, fps, &out)?)));
        Ok(())
    }

    fn join_pending(&mut self) -> Result<()> {
        if let Some(h) = self.pending.take() {
            let v = h.join().map_err(|_| Error::File {
                path: self.out.join("videos"),
                what: "the video encoding thread panicked".into(),
            })??;
            self.videos.push(v);
        }
        Ok(())
    }

    /// Finishes the videos and writes `selected/` and `grid.png`.
    pub fn finish(mut self) -> Result<QualitativeReport> {
        self.end_video()?;
        self.join_pending()?;
        prune_videos(&self.out.join("videos"), &self.video_ids)?;
        let rows: Vec<(Selected, (usize, usize), &[f32])> = self
            .order
            .iter()
            .filter_map(|id| {
                let p = &self.picks[id];
                let (frame, liquid_pixels) = p.choice.best()?;
                let s = Selected {
                    sequence: id.clone(),
                    frame,
                    liquid: p.liquid,
                    liquid_pixels,
                };
                Some((s, p.size, p.prob.as_slice()))
            })
            .collect();
        let (selected, dir) = write_selection(&self.out, &rows)?;
        let grid = self.out.join("grid.png");
        let columns = [(self.opts.title.clone(), dir)];
        let img = compose_grid(&self.root, self.target, &selected, &columns)?;
        write_png(&image::DynamicImage::ImageRgb8(img), &grid)?;
        Ok(QualitativeReport {
            videos: self.videos,
            selected,
            grid,
        })
    }
}

/// Removes from `dir` the videos (`<id>.mp4`) and frame folders (`<id>/`) of sequences not in
/// `keep`: what an earlier evaluation into the same directory left for sequences this one did
/// not film. Other files, and the hidden work folders, stay.
fn prune_videos(dir: &Path, keep: &BTreeSet<String>) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        let id = name.strip_suffix(".mp4").unwrap_or(&name);
        let ours = path.is_dir() || name.ends_with(".mp4");
        if ours && !name.starts_with('.') && !keep.contains(id) {
            let gone = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            gone.map_err(|source| Error::Io { path, source })?;
        }
    }
    Ok(())
}

/// Height of the title band above panels.
const TITLE_BAND: u32 = 20;

/// `img` (panels of width `panel` side by side) under a white band with a title per panel.
fn titled(img: &RgbImage, panel: u32, titles: &[&str]) -> RgbImage {
    let mut out = raster::canvas(img.width(), img.height() + TITLE_BAND, [255; 3]);
    image::imageops::replace(&mut out, img, 0, TITLE_BAND as i64);
    for (i, t) in titles.iter().enumerate() {
        let x = (i as u32 * panel) as f64 + panel as f64 / 2.0;
        raster::text(&mut out, x, 15.0, t, Anchor::Middle, false, [0; 3]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_smaller_rerun_removes_the_videos_it_did_not_make() {
        let d = tempfile::tempdir().unwrap();
        let v = d.path().join("videos");
        for f in ["s1.mp4", "s2.mp4", "notes.txt"] {
            std::fs::create_dir_all(&v).unwrap();
            std::fs::write(v.join(f), b"x").unwrap();
        }
        for dir in ["s3", ".s4.frames"] {
            std::fs::create_dir_all(v.join(dir)).unwrap();
        }
        let keep: BTreeSet<String> = ["s1".to_string()].into();
        prune_videos(&v, &keep).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&v)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, [".s4.frames", "notes.txt", "s1.mp4"]);
        // No videos folder at all: nothing to do.
        prune_videos(&d.path().join("none"), &keep).unwrap();
    }
}

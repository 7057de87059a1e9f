//! Qualitative results of a network evaluation: heatmap videos of whole test sequences and a
//! grid like the paper's figure 4 (rows: test sequences at their frame with the most liquid,
//! plus one negative sequence; columns: input, labels, a heatmap per network).
//!
//! An evaluation ([`Qualitative`], fed by [`crate::network::evaluate_visiting`]) writes
//! `videos/<sequence>.mp4` (or `videos/<sequence>/NNNNNN.png` without `ffmpeg`), the selected
//! frames' probability maps `selected/<sequence>-<frame>.png` (8-bit grey) with
//! `selected/index.json`, and `grid.png`; [`compose_grid`] puts the selections of several
//! evaluations side by side.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;

use image::{GrayImage, Luma, RgbImage};
use liquids_data::generate::sequence_dir;
use liquids_data::{Dataset, Experiment, Part, Target};
use liquids_nets::ModelKind;
use liquids_render::{frame_file, SequenceDir};
use serde::{Deserialize, Serialize};

use crate::network::FrameView;
use crate::raster::{self, Anchor};
use crate::visual::{
    heatmap_overlay, mask_overlay, resize_map, resize_mask, side_by_side, VideoEncoder,
    VideoOutput, TRUTH_COLOUR,
};
use crate::{write_atomic, write_png, Error, Result};

/// Positive sequences in a grid by default (the paper's figure 4 has about this many).
pub const GRID_POSITIVES: usize = 8;

/// Frames per second of the videos.
pub const VIDEO_FPS: u32 = 30;

/// Tiles of a grid are scaled up (by a whole factor) to at least this width, so that column
/// titles fit.
const MIN_TILE_WIDTH: u32 = 120;

/// The paper's name of a network.
pub fn display_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Cnn => "CNN",
        ModelKind::MfCnn => "MF-CNN",
        ModelKind::Lstm => "LSTM-CNN",
    }
}

/// The frame of a sequence with the most truth liquid pixels, ties broken toward the middle
/// frame (and, equally far from it, toward the earlier frame). Frames are offered in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameChoice {
    /// Twice the middle frame number (first + last).
    middle2: usize,
    best: Option<(usize, usize)>,
}

impl FrameChoice {
    /// A choice among the frames `frames`.
    pub fn new(frames: Range<usize>) -> FrameChoice {
        FrameChoice {
            middle2: frames.start + frames.end.saturating_sub(1).max(frames.start),
            best: None,
        }
    }

    /// Offers `frame` with `liquid` truth pixels; true if it is now the choice.
    pub fn offer(&mut self, frame: usize, liquid: usize) -> bool {
        let off = |f: usize| (2 * f).abs_diff(self.middle2);
        let better = match self.best {
            None => true,
            Some((bf, bl)) => liquid > bl || (liquid == bl && off(frame) < off(bf)),
        };
        if better {
            self.best = Some((frame, liquid));
        }
        better
    }

    /// The chosen frame and its liquid pixels.
    pub fn best(&self) -> Option<(usize, usize)> {
        self.best
    }
}

/// The grid's sequences among `(id, has liquid)` pairs: the first `positives` sequences with
/// liquid in id order, then the first negative sequence (no liquid rendered) if there is one.
pub fn grid_sequences<'a>(
    seqs: impl IntoIterator<Item = (&'a str, bool)>,
    positives: usize,
) -> Vec<(String, bool)> {
    let mut sorted: Vec<(&str, bool)> = seqs.into_iter().collect();
    sorted.sort();
    let mut rows: Vec<(String, bool)> = sorted
        .iter()
        .filter(|s| s.1)
        .take(positives)
        .map(|s| (s.0.to_string(), true))
        .collect();
    if let Some(n) = sorted.iter().find(|s| !s.1) {
        rows.push((n.0.to_string(), false));
    }
    rows
}

/// One row of a grid: a sequence and its chosen frame.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Selected {
    /// The sequence id.
    pub sequence: String,
    /// The frame number.
    pub frame: usize,
    /// Whether the sequence has liquid.
    pub liquid: bool,
    /// Truth liquid pixels in the frame (at the network's size).
    pub liquid_pixels: usize,
}

impl Selected {
    /// The probability map's file name in `selected/`.
    pub fn file_name(&self) -> String {
        format!("{}-{:06}.png", self.sequence, self.frame)
    }
}

/// The selection an evaluation left in `eval_dir/selected/`, if its index and every map in it
/// exist.
pub fn read_selection(eval_dir: &Path) -> Option<Vec<Selected>> {
    let dir = eval_dir.join("selected");
    let text = std::fs::read_to_string(dir.join("index.json")).ok()?;
    let rows: Vec<Selected> = serde_json::from_str(&text).ok()?;
    rows.iter()
        .all(|r| dir.join(r.file_name()).is_file())
        .then_some(rows)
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
        let rgb = read_rgb(&SequenceDir::new(&f.dir).rgb(f.frame))?;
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
        let io = |p: &Path| {
            let p = p.to_path_buf();
            move |source| Error::Io { path: p, source }
        };
        prune_videos(&self.out.join("videos"), &self.video_ids)?;
        let dir = self.out.join("selected");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
        }
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let mut selected = Vec::new();
        for id in &self.order {
            let p = &self.picks[id];
            let Some((frame, liquid_pixels)) = p.choice.best() else {
                continue;
            };
            let s = Selected {
                sequence: id.clone(),
                frame,
                liquid: p.liquid,
                liquid_pixels,
            };
            let (w, h) = p.size;
            let grey = GrayImage::from_fn(w as u32, h as u32, |x, y| {
                let v = p.prob[y as usize * w + x as usize];
                Luma([(v.clamp(0.0, 1.0) * 255.0).round() as u8])
            });
            write_png(
                &image::DynamicImage::ImageLuma8(grey),
                &dir.join(s.file_name()),
            )?;
            selected.push(s);
        }
        let index = dir.join("index.json");
        let text = serde_json::to_string_pretty(&selected).map_err(|e| Error::File {
            path: index.clone(),
            what: e.to_string(),
        })?;
        write_atomic(&index, text.as_bytes())?;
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

fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(image::open(path)
        .map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?
        .to_rgb8())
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

/// The grid of `rows` of the dataset at `root` (truth `target`): columns input, labels (the
/// truth overlaid) and one heatmap per `(title, selected folder)` column, each titled, with
/// each row labelled by its sequence and frame.
pub fn compose_grid(
    root: &Path,
    target: Target,
    rows: &[Selected],
    columns: &[(String, PathBuf)],
) -> Result<RgbImage> {
    let task = target;
    // Tiles at the size of the first row's frame, scaled up by a whole factor.
    let mut tiles: Vec<Vec<RgbImage>> = Vec::with_capacity(rows.len());
    let mut size = None;
    for r in rows {
        let dir = SequenceDir::new(sequence_dir(root, &r.sequence));
        let rgb = read_rgb(&dir.rgb(r.frame))?;
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let (lw, lh, truth) = crate::score::read_truth(&dir.labels(r.frame), task)?;
        let truth = resize_mask(&truth, (lw, lh), (w, h));
        let mut row = vec![rgb.clone(), mask_overlay(&rgb, &truth, TRUTH_COLOUR)];
        for (_, sel) in columns {
            let (pw, ph, prob) = crate::score::read_probability(&sel.join(r.file_name()))?;
            row.push(heatmap_overlay(&rgb, &resize_map(&prob, (pw, ph), (w, h))));
        }
        let (tw, th) = *size.get_or_insert_with(|| {
            let s = MIN_TILE_WIDTH.div_ceil(w as u32).max(1);
            (w as u32 * s, h as u32 * s)
        });
        let row = row
            .into_iter()
            .map(|t| {
                if t.dimensions() == (tw, th) {
                    t
                } else {
                    image::imageops::resize(&t, tw, th, image::imageops::FilterType::Nearest)
                }
            })
            .collect();
        tiles.push(row);
    }
    let (tw, th) = size.unwrap_or((MIN_TILE_WIDTH, MIN_TILE_WIDTH * 3 / 4));
    let (left, top, gap, margin) = (20u32, 22u32, 4u32, 6u32);
    let ncol = 2 + columns.len() as u32;
    let nrow = rows.len() as u32;
    let width = left + ncol * tw + (ncol - 1) * gap + margin;
    let height = top + nrow * th + nrow.saturating_sub(1) * gap + margin;
    let mut img = raster::canvas(width, height, [255; 3]);
    let mut titles = vec!["input".to_string(), "labels".to_string()];
    titles.extend(columns.iter().map(|(t, _)| t.clone()));
    for (c, t) in titles.iter().enumerate() {
        let x = (left + c as u32 * (tw + gap)) as f64 + tw as f64 / 2.0;
        raster::text(&mut img, x, 16.0, t, Anchor::Middle, false, [0; 3]);
    }
    for (r, (row, sel)) in tiles.iter().zip(rows).enumerate() {
        let y = top + r as u32 * (th + gap);
        for (c, tile) in row.iter().enumerate() {
            let x = left + c as u32 * (tw + gap);
            image::imageops::replace(&mut img, tile, x as i64, y as i64);
        }
        let label = if sel.liquid {
            format!("{} #{}", sel.sequence, sel.frame)
        } else {
            format!("{} #{} (none)", sel.sequence, sel.frame)
        };
        let cy = y as f64 + th as f64 / 2.0;
        raster::text(&mut img, 15.0, cy, &label, Anchor::Middle, true, [0x40; 3]);
    }
    Ok(img)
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

    #[test]
    fn the_choice_is_the_frame_with_the_most_liquid() {
        let mut c = FrameChoice::new(10..20);
        for (f, n) in [(10, 3), (11, 9), (12, 4), (13, 9), (14, 0)] {
            c.offer(f, n);
        }
        // 11 and 13 tie at 9; 13 is nearer the middle (14.5).
        assert_eq!(c.best(), Some((13, 9)));
        let mut c = FrameChoice::new(0..5);
        assert!(c.offer(0, 5));
        assert!(!c.offer(1, 4));
        assert!(c.offer(2, 7));
        assert_eq!(c.best(), Some((2, 7)));
    }

    #[test]
    fn ties_go_to_the_middle_frame_then_the_earlier() {
        // No liquid anywhere (a negative sequence): the middle frame.
        let mut c = FrameChoice::new(20..29);
        for f in 20..29 {
            c.offer(f, 0);
        }
        assert_eq!(c.best(), Some((24, 0)));
        // An even count has two middle frames: the earlier.
        let mut c = FrameChoice::new(0..4);
        for f in 0..4 {
            c.offer(f, 2);
        }
        assert_eq!(c.best(), Some((1, 2)));
        assert_eq!(FrameChoice::new(0..0).best(), None);
    }

    #[test]
    fn grid_sequences_take_the_first_positives_by_id_and_one_negative() {
        let all = [
            ("s5", true),
            ("s2", false),
            ("s3", true),
            ("s1", true),
            ("s4", false),
        ];
        let rows = grid_sequences(all, 2);
        let want = [("s1", true), ("s3", true), ("s2", false)];
        assert_eq!(rows, want.map(|(i, l)| (i.to_string(), l)));
        assert_eq!(grid_sequences(all, 0), [("s2".to_string(), false)]);
        assert_eq!(
            grid_sequences(all[..1].iter().copied(), 8),
            [("s5".to_string(), true)]
        );
    }
}

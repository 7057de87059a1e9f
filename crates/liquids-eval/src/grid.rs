//! The qualitative grid (the paper's figure 4): which sequences and frames it shows, the
//! selection an evaluation leaves in `EVAL_DIR/selected/` (an 8-bit grey probability map per
//! row, `<sequence>-<frame>.png`, and `index.json`), and the composition of one or more
//! evaluations' selections into one image.

use std::ops::Range;
use std::path::{Path, PathBuf};

use image::{GrayImage, Luma, RgbImage};
use liquids_data::DatasetDir;
use liquids_data::Target;
use liquids_render::SequenceDir;
use serde::{Deserialize, Serialize};

use crate::raster::{self, Anchor};
use crate::visual::{heatmap_overlay, mask_overlay, resize_map, resize_mask, TRUTH_COLOUR};
use crate::{write_png, Error, Result};

/// Positive sequences in a grid by default (the paper's figure 4 has about this many).
pub const GRID_POSITIVES: usize = 8;

/// Tiles of a grid are scaled up (by a whole factor) to at least this width, so that column
/// titles fit.
const MIN_TILE_WIDTH: u32 = 120;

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

/// Writes the selection `rows` (each with its probability map, `width * height` values in
/// 0..1, row-major) into `eval_dir/selected/`, replacing what was there; the rows and the folder.
pub fn write_selection(
    eval_dir: &Path,
    rows: &[(Selected, (usize, usize), &[f32])],
) -> Result<(Vec<Selected>, PathBuf)> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    let dir = eval_dir.join("selected");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    for (s, (w, h), prob) in rows {
        let grey = GrayImage::from_fn(*w as u32, *h as u32, |x, y| {
            let v = prob[y as usize * w + x as usize];
            Luma([(v.clamp(0.0, 1.0) * 255.0).round() as u8])
        });
        write_png(
            &image::DynamicImage::ImageLuma8(grey),
            &dir.join(s.file_name()),
        )?;
    }
    let selected: Vec<Selected> = rows.iter().map(|r| r.0.clone()).collect();
    crate::write_json(&dir.join("index.json"), &selected)?;
    Ok((selected, dir))
}

/// A colour frame as 8-bit RGB.
pub(crate) fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(image::open(path)
        .map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?
        .to_rgb8())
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
        let dir = SequenceDir::new(DatasetDir::new(root).sequence(&r.sequence));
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
            // A negative's frame number says little; it gives way when the label would run
            // past its row (120-pixel rows at 160x120).
            let full = format!("{} #{} (none)", sel.sequence, sel.frame);
            let [x0, _, x1, _] = raster::text_box(0.0, 0.0, &full, Anchor::Middle);
            if (x1 - x0) as u32 > th {
                format!("{} (none)", sel.sequence)
            } else {
                full
            }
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

//! Importing a recording: RGB frames and thermal frames paired in time, each thermal frame
//! warped into the RGB image by the calibration, hot pixels thresholded (Otsu's threshold of
//! the whole recording's thermal histogram, or a given value), the mask cleaned (opening,
//! small blobs removed), written as a sequence of the dataset layout.
//!
//! The sequence is assembled as `sequences/.ID.partial/` and renamed when complete; then
//! `dataset.json` is rewritten (atomically) with the recording listed. A sequence directory
//! that `dataset.json` does not list is an interrupted import and is replaced.

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageDecoder, ImageEncoder};
use liquids_data::plan::{Part, Splits};
use liquids_data::real::{read_real, RealDatasetJson, Recording};
use liquids_data::DatasetDir;
use liquids_render::labels::{mask, Label, Target, Visible};
use liquids_render::SequenceDir;
use liquids_sim::files::{Existing, Staged};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::calibrate::Calibration;
use crate::homography::Homography;
use crate::mask::{open, remove_small_blobs, Histogram, Otsu};
use crate::media::{read_gray, Gray};
use crate::{io_err, Error, Result};
use liquids_render::video::{is_image, list_frames, video_fps, Decoder, PixelFormat};

/// How hot pixels are told apart.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Threshold {
    /// Otsu's threshold of the histogram of every thermal pixel that falls in the RGB image,
    /// over the whole recording.
    Auto,
    /// This value, in the thermal files' own units (centikelvin for radiometric 16-bit PNGs;
    /// thermal videos are decoded to 16-bit grey, 8-bit ones scaled by 257).
    Value(f64),
}

impl std::str::FromStr for Threshold {
    type Err = Error;
    fn from_str(s: &str) -> Result<Threshold> {
        if s == "auto" {
            return Ok(Threshold::Auto);
        }
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .map(Threshold::Value)
            .ok_or_else(|| Error::BadValue {
                name: "threshold",
                value: s.into(),
                why: "auto or a number in the thermal images' units".into(),
            })
    }
}

/// Settings of an import.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImportConfig {
    /// Recording id (its directory under `sequences/`).
    pub id: String,
    /// Thermal frames ahead of the RGB frames: RGB frame `i` pairs with thermal frame
    /// `i + offset` (at equal frame rates).
    pub offset: i64,
    /// Frame rate of the RGB recording (frames/s): from the video, else 30.
    pub rgb_fps: Option<f64>,
    /// Frame rate of the thermal recording (frames/s): from the video, else the RGB rate.
    pub thermal_fps: Option<f64>,
    /// Pair recordings of different frame rates by nearest time (else refused).
    pub resample: bool,
    /// Timestamps of the RGB frames (a file of seconds, one per frame and line); with
    /// `thermal_times`, frames pair by nearest timestamp instead of by frame rate.
    pub rgb_times: Option<PathBuf>,
    /// Timestamps of the thermal frames (same clock as `rgb_times`).
    pub thermal_times: Option<PathBuf>,
    /// Import only the RGB frames that have a thermal partner (else recordings of
    /// different lengths are refused).
    pub trim: bool,
    /// Hot-pixel threshold.
    pub threshold: Threshold,
    /// With `auto`: the hot class's mean must exceed the cold one's by at least this, in the
    /// thermal units (default: 300 = 3 K for 16-bit centikelvin, 20 for 8-bit).
    pub min_contrast: Option<f64>,
    /// Radius of the morphological opening (RGB pixels; 0 = none).
    pub open_px: usize,
    /// Blobs smaller than this are removed (RGB pixels).
    pub min_blob_px: usize,
    /// The recording's part in the detection experiments (e1, e2, e4).
    pub part: Part,
    /// Replace a recording of the same id.
    pub replace: bool,
}

impl Default for ImportConfig {
    fn default() -> Self {
        ImportConfig {
            id: "recording".into(),
            offset: 0,
            rgb_fps: None,
            thermal_fps: None,
            resample: false,
            rgb_times: None,
            thermal_times: None,
            trim: false,
            threshold: Threshold::Auto,
            min_contrast: None,
            open_px: 1,
            min_blob_px: 12,
            part: Part::Test,
            replace: false,
        }
    }
}

/// What an import did (also `meta.json` of the sequence).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImportReport {
    /// Format of `meta.json`.
    pub format: String,
    /// Code that imported it.
    pub code_version: String,
    /// The settings.
    pub config: ImportConfig,
    /// The RGB recording.
    pub rgb: String,
    /// The thermal recording.
    pub thermal: String,
    /// The calibration file and its RMS error (px).
    pub calibration: String,
    /// The calibration's homography.
    pub thermal_to_rgb: Homography,
    /// Frames imported.
    pub frames: usize,
    /// RGB frame size.
    pub size: [usize; 2],
    /// Frame rates used (RGB, thermal).
    pub fps: [f64; 2],
    /// Thermal frame paired with RGB frames 0 and `frames - 1`.
    pub thermal_frames: [usize; 2],
    /// Threshold used (thermal units).
    pub threshold: f64,
    /// Otsu's split (with `auto`).
    pub otsu: Option<OtsuReport>,
    /// Share of RGB pixels the thermal camera sees.
    pub coverage: f64,
    /// Share of labelled liquid pixels over all frames.
    pub liquid_fraction: f64,
    /// Wall time (s).
    pub seconds: f64,
    /// Frames per second of the import.
    pub frames_per_s: f64,
    /// What the labels mean.
    pub labels_note: String,
}

/// Otsu's split, as reported.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OtsuReport {
    /// Mean of the cold class (thermal units).
    pub cold_mean: f64,
    /// Mean of the hot class (thermal units).
    pub hot_mean: f64,
    /// Share of the (seen) thermal pixels that are hot.
    pub hot_fraction: f64,
}

impl From<Otsu> for OtsuReport {
    fn from(o: Otsu) -> Self {
        OtsuReport {
            cold_mean: o.cold_mean,
            hot_mean: o.hot_mean,
            hot_fraction: o.hot_fraction,
        }
    }
}

/// A recording's frames and rate.
struct Frames {
    files: Vec<PathBuf>,
    /// Given, or the video's; `None` for a folder without one.
    fps: Option<f64>,
    /// Whether the files are our own scratch copies (decoded from a video), to be moved.
    scratch: bool,
}

fn open_frames(src: &Path, decode_into: &Path, gray16: bool, fps: Option<f64>) -> Result<Frames> {
    if src.is_dir() {
        return Ok(Frames {
            files: list_frames(src)?,
            fps,
            scratch: false,
        });
    }
    if !src.exists() {
        return Err(Error::File {
            path: src.to_path_buf(),
            what: "no such file or folder".into(),
        });
    }
    if is_image(src) {
        return Err(Error::File {
            path: src.to_path_buf(),
            what: "one image is not a recording: give a folder of frames or a video".into(),
        });
    }
    let format = if gray16 {
        PixelFormat::Gray16
    } else {
        PixelFormat::Rgb8
    };
    let files = Decoder::new(src).format(format).to_folder(decode_into)?;
    Ok(Frames {
        fps: fps.or_else(|| video_fps(src)),
        files,
        scratch: true,
    })
}

/// Whether a PNG is 8-bit RGB (so it can be copied as it is).
fn is_rgb8_png(p: &Path) -> bool {
    let is_png = p
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    is_png
        && std::fs::File::open(p)
            .ok()
            .and_then(|f| image::codecs::png::PngDecoder::new(BufReader::new(f)).ok())
            .is_some_and(|d| d.color_type() == image::ColorType::Rgb8)
}

fn save_png(
    path: &Path,
    w: usize,
    h: usize,
    bytes: &[u8],
    colour: ExtendedColorType,
) -> Result<()> {
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    PngEncoder::new_with_quality(
        std::io::BufWriter::new(f),
        CompressionType::Fast,
        FilterType::Adaptive,
    )
    .write_image(bytes, w as u32, h as u32, colour)
    .map_err(|e| Error::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

/// For every RGB pixel centre, the thermal index coordinates it sees (`None` outside).
fn warp_map(h: &Homography, rgb: [usize; 2]) -> Result<Vec<Option<[f64; 2]>>> {
    let inv = h
        .inverse()
        .ok_or_else(|| Error::Calibration("the homography is singular".into()))?;
    Ok((0..rgb[0] * rgb[1])
        .map(|i| {
            let (x, y) = ((i % rgb[0]) as f64 + 0.5, (i / rgb[0]) as f64 + 0.5);
            inv.apply([x, y]).map(|q| [q[0] - 0.5, q[1] - 0.5])
        })
        .collect())
}

fn warp(t: &Gray, map: &[Option<[f64; 2]>]) -> Vec<f32> {
    map.iter()
        .map(|q| q.and_then(|q| t.bilinear(q[0], q[1])).unwrap_or(f32::NAN))
        .collect()
}

/// Reads `n` timestamps (seconds, one per line; a header line and `#` comments allowed),
/// non-decreasing.
fn read_times(path: &Path, n: usize) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let bad = |what: String| Error::File {
        path: path.to_path_buf(),
        what,
    };
    let mut v = Vec::with_capacity(n);
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        // The last comma-separated field, so `frame,time` files work too.
        let field = line.rsplit(',').next().unwrap_or(line).trim();
        match field.parse::<f64>() {
            Ok(t) if t.is_finite() => {
                if v.last().is_some_and(|&l| t < l) {
                    return Err(bad(format!("line {}: time {t} s goes backwards", k + 1)));
                }
                v.push(t);
            }
            _ if v.is_empty() && k == 0 => continue,
            _ => {
                return Err(bad(format!(
                    "line {}: '{line}' is not a time in seconds",
                    k + 1
                )))
            }
        }
    }
    if v.len() != n {
        return Err(bad(format!("{} timestamps for {n} frames", v.len())));
    }
    Ok(v)
}

/// For each RGB time, the thermal frame nearest in time, shifted by `offset` frames; `None`
/// when that is more than half the thermal recording's median frame interval away or outside.
fn pair_by_time(rgb: &[f64], thermal: &[f64], offset: i64) -> Vec<Option<usize>> {
    let mut d: Vec<f64> = thermal.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    let half = d.get(d.len() / 2).map_or(f64::INFINITY, |m| 0.5 * m + 1e-9);
    let mut j = 0usize;
    rgb.iter()
        .map(|&t| {
            while j + 1 < thermal.len() && (thermal[j + 1] - t).abs() <= (thermal[j] - t).abs() {
                j += 1;
            }
            if thermal.is_empty() || (thermal[j] - t).abs() > half {
                return None;
            }
            let k = j as i64 + offset;
            (k >= 0 && (k as usize) < thermal.len()).then_some(k as usize)
        })
        .collect()
}

/// The thermal frame paired with each RGB frame (`None`: outside the thermal recording).
fn pair(n_rgb: usize, n_th: usize, fps: [f64; 2], offset: i64) -> Vec<Option<usize>> {
    (0..n_rgb)
        .map(|i| {
            let j = (i as f64 / fps[0] * fps[1]).round() as i64 + offset;
            (j >= 0 && (j as usize) < n_th).then_some(j as usize)
        })
        .collect()
}

/// Imports the recording `rgb` + `thermal` with `calib` into the real dataset `root`
/// (created if absent). On an error nothing of this recording is left behind.
pub fn import(
    rgb: &Path,
    thermal: &Path,
    calib_path: &Path,
    root: &Path,
    cfg: &ImportConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportReport> {
    if !liquids_data::plan::is_safe_name(&cfg.id) || cfg.id.starts_with('.') {
        return Err(Error::BadValue {
            name: "id",
            value: cfg.id.clone(),
            why: "must be a plain directory name".into(),
        });
    }
    let staged = Staged::begin(&DatasetDir::new(root).sequence(&cfg.id))?;
    let tmp = staged.path().to_path_buf();
    let r = import_into(rgb, thermal, calib_path, root, staged, cfg, progress);
    if r.is_err() && tmp.exists() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    r
}

/// The real dataset at `root` (a new one if there is none yet), refusing a recording already
/// in it unless it is to be replaced.
fn open_dataset(root: &Path, cfg: &ImportConfig) -> Result<RealDatasetJson> {
    let ds = match std::fs::metadata(DatasetDir::new(root).dataset_json()) {
        Ok(_) => read_real(root)
            .map_err(|e| Error::File {
                path: DatasetDir::new(root).dataset_json(),
                what: format!("not a dataset of real recordings: {e}"),
            })?
            .unwrap_or_default(),
        Err(_) => RealDatasetJson::new(),
    };
    if ds.recordings.iter().any(|r| r.id == cfg.id) && !cfg.replace {
        return Err(Error::File {
            path: DatasetDir::new(root).sequence(&cfg.id),
            what: "this recording is already imported (pass --replace to import it again)".into(),
        });
    }
    Ok(ds)
}

/// Two recordings' frames paired: the frame rates and, for each RGB frame kept, its thermal
/// frame.
struct Pairing {
    /// Frame rates (RGB, thermal; frames/s).
    fps: [f64; 2],
    /// `(RGB frame, thermal frame)` indices, in RGB order.
    keep: Vec<(usize, usize)>,
}

/// Pairs the frames of `rf` (from `rgb`) and `tf` (from `thermal`) by timestamps, or by frame
/// rate and offset; refuses rates or lengths that differ unless told to resample or trim.
fn pair_recordings(
    rgb: &Path,
    thermal: &Path,
    rf: &Frames,
    tf: &Frames,
    cfg: &ImportConfig,
) -> Result<Pairing> {
    // Folders run at 30 frames/s, thermal ones at the RGB rate, unless told otherwise.
    let rgb_fps = rf.fps.unwrap_or(30.0);
    let fps = [rgb_fps, tf.fps.unwrap_or(rgb_fps)];
    let times = match (&cfg.rgb_times, &cfg.thermal_times) {
        (Some(a), Some(b)) => Some((
            read_times(a, rf.files.len())?,
            read_times(b, tf.files.len())?,
        )),
        (None, None) => None,
        _ => {
            return Err(Error::BadValue {
                name: "timestamps",
                value: "one file".into(),
                why: "give the timestamps of both recordings (--rgb-times and --thermal-times)"
                    .into(),
            })
        }
    };
    let pairs = match &times {
        Some((tr, tt)) => pair_by_time(tr, tt, cfg.offset),
        None => {
            if (fps[0] - fps[1]).abs() > 1e-6 * fps[0] && !cfg.resample {
                return Err(Error::File {
                    path: thermal.to_path_buf(),
                    what: format!(
                        "{} fps, but the RGB recording {} is {} fps: pass --resample to pair \
                         frames by nearest time, or give both recordings' timestamps",
                        fps[1],
                        rgb.display(),
                        fps[0]
                    ),
                });
            }
            pair(rf.files.len(), tf.files.len(), fps, cfg.offset)
        }
    };
    let keep: Vec<(usize, usize)> = pairs
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.map(|j| (i, j)))
        .collect();
    let expected_th = ((rf.files.len() as f64) / fps[0] * fps[1]).round() as usize;
    let same_length = times.is_some() || tf.files.len() == expected_th;
    if (keep.len() != rf.files.len() || (!cfg.trim && !same_length))
        && (!cfg.trim || keep.is_empty())
    {
        return Err(Error::File {
            path: thermal.to_path_buf(),
            what: format!(
                "{} thermal frames for {} RGB frames of {} (offset {}): the recordings differ \
                 in length{}",
                tf.files.len(),
                rf.files.len(),
                rgb.display(),
                cfg.offset,
                if keep.is_empty() {
                    ", and no frame overlaps"
                } else {
                    "; pass --trim to import only the overlap"
                }
            ),
        });
    }
    Ok(Pairing { fps, keep })
}

/// Checks the first paired frames' sizes against the calibration; the first thermal frame.
fn check_sizes(
    calib: &Calibration,
    calib_path: &Path,
    rgb_file: &Path,
    thermal_file: &Path,
) -> Result<Gray> {
    let first_rgb = image::image_dimensions(rgb_file).map_err(|e| Error::File {
        path: rgb_file.to_path_buf(),
        what: e.to_string(),
    })?;
    let first_th = read_gray(thermal_file)?;
    let mismatch = |path: &Path, got: [usize; 2], want: [usize; 2], kind: &str| Error::File {
        path: path.to_path_buf(),
        what: format!(
            "{}x{} frames, but the calibration {} is for {}x{} {kind} images",
            got[0],
            got[1],
            calib_path.display(),
            want[0],
            want[1]
        ),
    };
    let rgb_size = [first_rgb.0 as usize, first_rgb.1 as usize];
    if rgb_size != calib.rgb_size {
        return Err(mismatch(rgb_file, rgb_size, calib.rgb_size, "RGB"));
    }
    let th_size = [first_th.width, first_th.height];
    if th_size != calib.thermal_size {
        return Err(mismatch(
            thermal_file,
            th_size,
            calib.thermal_size,
            "thermal",
        ));
    }
    Ok(first_th)
}

/// The thermal frames of a recording, read as grey, warped into the RGB camera.
struct ThermalFrames<'a> {
    files: &'a [PathBuf],
    /// The first frame's size; every frame must have it.
    size: (usize, usize),
    /// Where each RGB pixel looks in the thermal image.
    map: Vec<Option<[f64; 2]>>,
}

impl ThermalFrames<'_> {
    /// Thermal frame `j` in the RGB camera (the thermal file's units; NaN where an RGB pixel
    /// sees outside the thermal image).
    fn warped(&self, j: usize) -> Result<Vec<f32>> {
        let g = read_gray(&self.files[j])?;
        if (g.width, g.height) != self.size {
            return Err(Error::File {
                path: self.files[j].clone(),
                what: format!(
                    "{}x{}, the recording's first frame is {}x{}",
                    g.width, g.height, self.size.0, self.size.1
                ),
            });
        }
        Ok(warp(&g, &self.map))
    }
}

/// The hot-liquid threshold: the configured one, or Otsu's over every paired frame (refused
/// when its two classes are too close to be hot liquid and its surroundings).
fn choose_threshold(
    cfg: &ImportConfig,
    thermal: &Path,
    frames: &ThermalFrames,
    keep: &[(usize, usize)],
    full_scale: f32,
) -> Result<(f64, Option<OtsuReport>)> {
    if let Threshold::Value(v) = cfg.threshold {
        return Ok((v, None));
    }
    let bins = full_scale as usize + 1;
    let hists: Vec<Result<Histogram>> = keep
        .par_iter()
        .map(|&(_, j)| {
            let mut hi = Histogram::new(0.0, bins as f64, bins);
            hi.add(&frames.warped(j)?);
            Ok(hi)
        })
        .collect();
    let mut hist = Histogram::new(0.0, bins as f64, bins);
    for x in hists {
        hist.merge(&x?);
    }
    let o = hist.otsu().ok_or_else(|| Error::File {
        path: thermal.to_path_buf(),
        what: "the thermal frames are all one value: no hot liquid to find".into(),
    })?;
    let need = cfg
        .min_contrast
        .unwrap_or(if full_scale > 255.0 { 300.0 } else { 20.0 });
    if o.hot_mean - o.cold_mean < need {
        return Err(Error::File {
            path: thermal.to_path_buf(),
            what: format!(
                "no hot liquid found: Otsu's two classes differ by {:.1} (means {:.1} and {:.1}), \
                 less than {need}; heat the water, or give --threshold",
                o.hot_mean - o.cold_mean,
                o.cold_mean,
                o.hot_mean
            ),
        });
    }
    Ok((o.threshold, Some(OtsuReport::from(o))))
}

/// Writes frame `k` of the sequence `seq`: labels from thermal frame `j` (hot is seen
/// liquid), and the colour of RGB frame `i` (moved from scratch, copied, or re-encoded as
/// 8-bit RGB). The number of liquid pixels.
#[allow(clippy::too_many_arguments)]
fn write_frame(
    seq: &SequenceDir,
    k: usize,
    (i, j): (usize, usize),
    rf: &Frames,
    frames: &ThermalFrames,
    threshold: f64,
    cfg: &ImportConfig,
    (w, h): (usize, usize),
) -> Result<u64> {
    let v = frames.warped(j)?;
    let hot: Vec<bool> = v.iter().map(|&x| x as f64 >= threshold).collect();
    let m = remove_small_blobs(&open(&hot, w, h, cfg.open_px), w, h, cfg.min_blob_px);
    // Hot is liquid, and seen (a real camera sees no hidden liquid); the containers
    // are not labelled in real recordings.
    let liquid = Label {
        cup: false,
        bowl: false,
        liquid: true,
        visible: Visible::Liquid,
    }
    .encode();
    let mut px = vec![0u8; 4 * w * h];
    let mut n = 0;
    for (p, &l) in px.chunks_exact_mut(4).zip(&m) {
        if l {
            p.copy_from_slice(&liquid);
            n += 1;
        }
    }
    save_png(&seq.labels(k), w, h, &px, ExtendedColorType::Rgba8)?;
    let dst = seq.rgb(k);
    let src = &rf.files[i];
    if rf.scratch {
        std::fs::rename(src, &dst).map_err(io_err(&dst))?;
    } else if is_rgb8_png(src) {
        std::fs::copy(src, &dst).map_err(io_err(&dst))?;
    } else {
        let img = image::open(src)
            .map_err(|e| Error::File {
                path: src.clone(),
                what: e.to_string(),
            })?
            .to_rgb8();
        if img.dimensions() != (w as u32, h as u32) {
            return Err(Error::File {
                path: src.clone(),
                what: format!("{:?}, the recording is {w}x{h}", img.dimensions()),
            });
        }
        save_png(&dst, w, h, img.as_raw(), ExtendedColorType::Rgb8)?;
    }
    Ok(n)
}

/// [`import`] into the staged directory: open the dataset and both recordings, pair them,
/// check sizes, choose the threshold, write the frames and `meta.json`, commit, list it.
fn import_into(
    rgb: &Path,
    thermal: &Path,
    calib_path: &Path,
    root: &Path,
    staged: Staged,
    cfg: &ImportConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ImportReport> {
    let start = Instant::now();
    let tmp = staged.path().to_path_buf();
    let calib = Calibration::read(calib_path)?;
    let mut ds = open_dataset(root, cfg)?;
    for d in [SequenceDir::RGB, SequenceDir::LABELS] {
        let p = tmp.join(d);
        std::fs::create_dir_all(&p).map_err(io_err(&p))?;
    }
    // Both recordings decode at once (ffmpeg for videos).
    let (rf, tf) = rayon::join(
        || open_frames(rgb, &tmp.join(".rgb"), false, cfg.rgb_fps),
        || open_frames(thermal, &tmp.join(".thermal"), true, cfg.thermal_fps),
    );
    let (rf, tf) = (rf?, tf?);
    let Pairing { fps, keep } = pair_recordings(rgb, thermal, &rf, &tf, cfg)?;
    let first_th = check_sizes(
        &calib,
        calib_path,
        &rf.files[keep[0].0],
        &tf.files[keep[0].1],
    )?;
    let (w, h) = (calib.rgb_size[0], calib.rgb_size[1]);
    let map = warp_map(&calib.thermal_to_rgb, calib.rgb_size)?;
    let coverage = map
        .iter()
        .filter(|q| q.is_some_and(|q| first_th.bilinear(q[0], q[1]).is_some()))
        .count() as f64
        / map.len() as f64;
    let frames = ThermalFrames {
        files: &tf.files,
        size: (first_th.width, first_th.height),
        map,
    };
    let total = keep.len();
    // Pass 1: the threshold. Pass 2: labels and colour frames.
    let (threshold, otsu) = choose_threshold(cfg, thermal, &frames, &keep, first_th.full_scale)?;
    let seq = SequenceDir::new(&tmp);
    let liquid: Vec<Result<u64>> = keep
        .par_iter()
        .enumerate()
        .map(|(k, &pair)| write_frame(&seq, k, pair, &rf, &frames, threshold, cfg, (w, h)))
        .collect();
    let mut liquid_px = 0u64;
    for n in liquid {
        liquid_px += n?;
    }
    progress(total, total);
    // The decoded frames left over (not paired).
    for d in [".rgb", ".thermal"] {
        let p = tmp.join(d);
        if p.exists() {
            std::fs::remove_dir_all(&p).map_err(io_err(&p))?;
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let report = ImportReport {
        format: "liquids-real-sequence/1".into(),
        code_version: crate::CODE_VERSION.into(),
        config: cfg.clone(),
        rgb: rgb.display().to_string(),
        thermal: thermal.display().to_string(),
        calibration: format!("{} (RMS {:.3} px)", calib_path.display(), calib.rms_px),
        thermal_to_rgb: calib.thermal_to_rgb,
        frames: total,
        size: [w, h],
        fps,
        thermal_frames: [keep[0].1, keep[total - 1].1],
        threshold,
        otsu,
        coverage,
        liquid_fraction: liquid_px as f64 / (total * w * h) as f64,
        seconds,
        frames_per_s: total as f64 / seconds,
        labels_note: liquids_data::real::LABELS_NOTE.into(),
    };
    let meta = SequenceDir::new(&tmp).meta();
    let text = serde_json::to_string_pretty(&report).map_err(|e| Error::File {
        path: meta.clone(),
        what: e.to_string(),
    })?;
    std::fs::write(&meta, text).map_err(io_err(&meta))?;
    // A recording being replaced (--replace) goes as the new one takes its place.
    staged.commit(Existing::Replace)?;
    let part = Some(cfg.part);
    ds.upsert(Recording {
        id: cfg.id.clone(),
        frames: total,
        width: w as u32,
        height: h as u32,
        fps: fps[0],
        liquid: liquid_px > 0,
        splits: Splits {
            e1: part,
            e2: part,
            e3: None,
            e4: part,
        },
    });
    ds.write(root)?;
    Ok(report)
}

/// Intersection and union, over frames `0..n`, of the liquid of the imported labels in `a`
/// (B = 255) and the visible liquid of the rendered labels in `truth` (A = 255).
pub fn label_iou(a: &Path, truth: &Path, truth_first: usize, n: usize) -> Result<(u64, u64)> {
    let per: Vec<Result<(u64, u64)>> = (0..n)
        .into_par_iter()
        .map(|k| {
            let pa = SequenceDir::new(a).labels(k);
            let pt = SequenceDir::new(truth).labels(truth_first + k);
            let read = |p: &Path| {
                image::open(p)
                    .map(|i| i.to_rgba8())
                    .map_err(|e| Error::File {
                        path: p.to_path_buf(),
                        what: e.to_string(),
                    })
            };
            let (ia, it) = (read(&pa)?, read(&pt)?);
            if ia.dimensions() != it.dimensions() {
                return Err(Error::File {
                    path: pa,
                    what: format!("{:?}, the truth is {:?}", ia.dimensions(), it.dimensions()),
                });
            }
            let ma: Vec<bool> = ia.pixels().map(|p| mask(p.0, Target::Tracking)).collect();
            let mt: Vec<bool> = it.pixels().map(|p| mask(p.0, Target::Detection)).collect();
            Ok(crate::mask::intersection_union(&ma, &mt))
        })
        .collect();
    let (mut i, mut u) = (0, 0);
    for x in per {
        let (a, b) = x?;
        i += a;
        u += b;
    }
    Ok((i, u))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairing_applies_the_offset_and_marks_frames_outside_the_thermal_recording() {
        assert_eq!(
            pair(4, 4, [30.0, 30.0], 0),
            [Some(0), Some(1), Some(2), Some(3)]
        );
        assert_eq!(
            pair(4, 4, [30.0, 30.0], 1),
            [Some(1), Some(2), Some(3), None]
        );
        assert_eq!(pair(3, 5, [30.0, 15.0], 0), [Some(0), Some(1), Some(1)]);
    }

    #[test]
    fn timestamps_pair_by_nearest_time_within_half_a_frame() {
        let rgb = [0.0, 0.033, 0.066, 0.1, 0.2];
        let th = [0.01, 0.06, 0.11];
        assert_eq!(
            pair_by_time(&rgb, &th, 0),
            [Some(0), Some(0), Some(1), Some(2), None]
        );
        assert_eq!(
            pair_by_time(&rgb, &th, 1),
            [Some(1), Some(1), Some(2), None, None]
        );
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.csv");
        std::fs::write(&p, "frame,time_s\n0,0.0\n1,0.5\n").unwrap();
        assert_eq!(read_times(&p, 2).unwrap(), [0.0, 0.5]);
        assert!(read_times(&p, 3)
            .unwrap_err()
            .to_string()
            .contains("2 timestamps for 3"));
        std::fs::write(&p, "0.5\n0.2\n").unwrap();
        assert!(read_times(&p, 2)
            .unwrap_err()
            .to_string()
            .contains("backwards"));
    }

    #[test]
    fn thresholds_parse() {
        assert_eq!("auto".parse::<Threshold>().unwrap(), Threshold::Auto);
        assert_eq!(
            "31000".parse::<Threshold>().unwrap(),
            Threshold::Value(31000.0)
        );
        assert!("hot".parse::<Threshold>().is_err());
    }
}

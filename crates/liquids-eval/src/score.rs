//! Scoring prediction files against label files, and writing `pr.csv` and `summary.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use liquids_render::labels::{mask, Label, CONVENTION};

use crate::metric::{threshold, Accumulator, SlackSummary, THRESHOLDS};
use crate::{write_atomic, Error, Result};

/// Which liquid the truth is: [`Target::truth`] of the target (A = 255 for detection, B = 255
/// for tracking and both).
use liquids_data::Target;

/// The truth mask of a label PNG (our RGBA convention, [`liquids_render::labels`]), checking
/// its values.
pub fn read_truth(path: &Path, target: Target) -> Result<(usize, usize, Vec<bool>)> {
    let img = image::open(path)
        .map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?
        .to_rgba8();
    if let Some(px) = img.pixels().find(|p| Label::decode(p.0).is_none()) {
        return Err(Error::File {
            path: path.to_path_buf(),
            what: format!(
                "label value {:?} is outside the convention ({CONVENTION})",
                px.0
            ),
        });
    }
    let truth = img.pixels().map(|p| mask(p.0, target)).collect();
    Ok((img.width() as usize, img.height() as usize, truth))
}

/// A liquid-probability map: an 8- or 16-bit grey PNG (full scale = 1) or a float32 `.npy`
/// of shape `H x W` (or `1 x 1 x H x W`, or `1 x 2 x H x W` logits, softmaxed).
pub fn read_probability(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext == "npy" {
        let (shape, v) = liquids_nets::npy::read(path).map_err(|e| Error::File {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        return match shape[..] {
            [h, w] | [1, 1, h, w] => Ok((w, h, v)),
            [1, 2, h, w] => {
                let n = h * w;
                Ok((
                    w,
                    h,
                    (0..n)
                        .map(|i| 1.0 / (1.0 + (v[i] - v[n + i]).exp()))
                        .collect(),
                ))
            }
            _ => Err(Error::File {
                path: path.to_path_buf(),
                what: format!(
                    "shape {shape:?}: expected H x W probabilities or 1 x 2 x H x W logits"
                ),
            }),
        };
    }
    let img = image::open(path).map_err(|e| Error::File {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let v = match img {
        image::DynamicImage::ImageLuma8(g) => g.pixels().map(|p| p.0[0] as f32 / 255.0).collect(),
        image::DynamicImage::ImageLuma16(g) => {
            g.pixels().map(|p| p.0[0] as f32 / 65535.0).collect()
        }
        other => {
            return Err(Error::File {
                path: path.to_path_buf(),
                what: format!(
                    "{:?} image: probabilities must be 8- or 16-bit grey",
                    other.color()
                ),
            })
        }
    };
    Ok((w, h, v))
}

/// Pairs every label `X.png` of `labels` with `X.png` or `X.npy` in `predictions`.
pub fn pair_files(predictions: &Path, labels: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(labels)
        .map_err(|source| Error::Io {
            path: labels.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(Error::File {
            path: labels.to_path_buf(),
            what: "no label .png files".into(),
        });
    }
    names
        .into_iter()
        .map(|l| {
            let stem = l
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let png = predictions.join(format!("{stem}.png"));
            let npy = predictions.join(format!("{stem}.npy"));
            let p = if png.exists() {
                png
            } else if npy.exists() {
                npy
            } else {
                return Err(Error::File {
                    path: png,
                    what: format!("no prediction for label {}", l.display()),
                });
            };
            Ok((p, l))
        })
        .collect()
}

/// Scores the pairs at `slacks`.
pub fn score_pairs(
    pairs: &[(PathBuf, PathBuf)],
    task: Target,
    slacks: &[f64],
) -> Result<Accumulator> {
    let per: Vec<Result<Accumulator>> = pairs
        .par_iter()
        .map(|(p, l)| {
            let (w, h, truth) = read_truth(l, task)?;
            let (pw, ph, prob) = read_probability(p)?;
            if (pw, ph) != (w, h) {
                return Err(Error::File {
                    path: p.clone(),
                    what: format!(
                        "prediction is {pw}x{ph}, its label {} is {w}x{h}",
                        l.display()
                    ),
                });
            }
            let mut a = Accumulator::new(slacks);
            a.add(&prob, &truth, w, h);
            Ok(a)
        })
        .collect();
    let mut acc = Accumulator::new(slacks);
    for a in per {
        acc.merge(&a?);
    }
    Ok(acc)
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Frames evaluated.
    pub frames: usize,
    /// Per slack level.
    pub slacks: Vec<SlackSummary>,
    /// How the numbers are defined.
    pub definition: String,
}

/// An evaluation directory's precision and recall at every slack and threshold.
pub const PR_CSV: &str = "pr.csv";
/// The curves, as SVG.
pub const PR_SVG: &str = "pr.svg";
/// The curves, as PNG.
pub const PR_PNG: &str = "pr.png";
/// The [`Summary`].
pub const SUMMARY: &str = "summary.json";
/// The bootstrap intervals of `liquids eval --bootstrap` ([`crate::metric::bootstrap`]).
pub const BOOTSTRAP: &str = "bootstrap.json";

/// Writes `pr.csv`, `pr.svg` and `pr.png` (the curves) and `summary.json` into `out`, each
/// atomically; returns the summary.
pub fn write_report(acc: &Accumulator, out: &Path) -> Result<Summary> {
    std::fs::create_dir_all(out).map_err(|source| Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut csv = String::from("slack,threshold,correct,predicted,found,truth,precision,recall\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
    for c in &acc.counts {
        for k in 0..THRESHOLDS {
            let _ = writeln!(
                csv,
                "{},{:.2},{},{},{},{},{},{}",
                c.slack,
                threshold(k),
                c.correct[k],
                c.predicted[k],
                c.found[k],
                c.truth,
                opt(c.precision(k)),
                opt(c.recall(k))
            );
        }
    }
    write_atomic(&out.join(PR_CSV), csv.as_bytes())?;
    let summary = Summary {
        frames: acc.frames,
        slacks: acc.counts.iter().map(|c| c.summary()).collect(),
        definition: "Pixel precision and recall at slack n (Euclidean distance): a predicted pixel \
                     (p >= t) is correct if a truth pixel lies within n; a truth pixel is found if a \
                     predicted one lies within n; counts summed over all frames before dividing. \
                     Empty cells (null) are undefined (no predictions or no truth)."
            .into(),
    };
    let figure = crate::plot::pr_figure(acc, "precision-recall at slack");
    write_atomic(&out.join(PR_SVG), figure.to_svg().as_bytes())?;
    crate::write_png(
        &image::DynamicImage::ImageRgb8(figure.to_image()),
        &out.join(PR_PNG),
    )?;
    crate::write_json(&out.join(SUMMARY), &summary)?;
    Ok(summary)
}

/// Writes the bootstrap intervals `intervals` as `dir/bootstrap.json`, atomically.
pub fn write_bootstrap(dir: &Path, intervals: &[crate::metric::Interval]) -> Result<()> {
    crate::write_json(&dir.join(BOOTSTRAP), intervals)
}

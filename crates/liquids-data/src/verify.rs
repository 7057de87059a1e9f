//! Checking a dataset (`liquids dataset verify`), repairing it, and its statistics
//! (`liquids dataset stats`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use liquids_render::labels::{mask, Label, Target};
use liquids_render::{frame_file, RenderMeta, SequenceDir};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dataset_dir::DatasetDir;
use crate::plan::{read_dataset_json, DatasetJson, SequenceEntry};
use crate::real::{read_real, RealDatasetJson};
use crate::{Error, Result};

/// One problem found, with the file or directory it is in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    /// The file or directory.
    pub path: PathBuf,
    /// What is wrong.
    pub what: String,
    /// The sequence it belongs to (absent: a simulation or the dataset).
    pub sequence: Option<String>,
    /// The simulation it belongs to.
    pub sim: Option<String>,
}

/// Checks every simulation and sequence of the dataset at `root`; an unreadable
/// `dataset.json` is an error, everything else is reported as problems.
pub fn verify(root: &Path) -> Result<(DatasetJson, Vec<Problem>)> {
    let d = read_dataset_json(root)?;
    let mut problems: Vec<Problem> = d
        .sims
        .par_iter()
        .filter_map(|s| {
            let dir = DatasetDir::new(root).sim(&s.id);
            let bad = |what: String| Problem {
                path: dir.clone(),
                what,
                sequence: None,
                sim: Some(s.id.clone()),
            };
            if !dir.exists() {
                return Some(bad("simulation missing".into()));
            }
            match liquids_sim::sim_dir::is_done(&dir, &s.config) {
                Ok(true) => None,
                Ok(false) => Some(bad("simulation missing".into())),
                Err(e) => Some(bad(format!(
                    "not the planned simulation or unreadable: {e}"
                ))),
            }
        })
        .collect();
    let per_seq: Vec<Vec<Problem>> = d
        .sequences
        .par_iter()
        .map(|s| check_sequence(root, &d, s))
        .collect();
    problems.extend(per_seq.into_iter().flatten());
    Ok((d, problems))
}

fn check_sequence(root: &Path, d: &DatasetJson, s: &SequenceEntry) -> Vec<Problem> {
    let dir = DatasetDir::new(root).sequence(&s.id);
    let mut out = Vec::new();
    let mut bad = |path: PathBuf, what: String| {
        out.push(Problem {
            path,
            what,
            sequence: Some(s.id.clone()),
            sim: Some(s.sim.clone()),
        })
    };
    let meta_path = SequenceDir::new(&dir).meta();
    if !dir.exists() {
        bad(dir.clone(), "sequence missing".into());
        return out;
    }
    let meta = match RenderMeta::read(&dir) {
        Ok(m) => m,
        Err(e) => {
            bad(meta_path, format!("unreadable meta.json: {e}"));
            return out;
        }
    };
    let want = s.render_config(&d.config);
    if meta.config != want || meta.sim_id != s.sim {
        bad(
            meta_path.clone(),
            "meta.json does not match the dataset's plan for this sequence".into(),
        );
    }
    let (w, h) = (d.config.width, d.config.height);
    check_frames(
        &dir,
        d.config.frames[0]..d.config.frames[1],
        (w, h),
        &SequenceDir::FRAME_FOLDERS,
        s.liquid,
        &mut bad,
    );
    out
}

/// Checks frames `frames` of the sequence in `dir`: each of `subs` decodes, at `size`, with
/// its pixel type, and label values follow the convention (no liquid when `liquid` is false).
fn check_frames(
    dir: &Path,
    frames: std::ops::Range<usize>,
    (w, h): (u32, u32),
    subs: &[&str],
    liquid: bool,
    bad: &mut dyn FnMut(PathBuf, String),
) {
    for k in frames {
        let file = frame_file(k);
        for sub in subs {
            let p = dir.join(sub).join(&file);
            if !p.exists() {
                bad(p, "frame missing".into());
                continue;
            }
            let img = match image::open(&p) {
                Ok(i) => i,
                Err(e) => {
                    bad(p, format!("does not decode: {e}"));
                    continue;
                }
            };
            if (img.width(), img.height()) != (w, h) {
                bad(
                    p.clone(),
                    format!(
                        "is {}x{}, the dataset is {w}x{h}",
                        img.width(),
                        img.height()
                    ),
                );
            }
            let kind_ok = match *sub {
                SequenceDir::RGB => matches!(img, image::DynamicImage::ImageRgb8(_)),
                SequenceDir::LABELS => matches!(img, image::DynamicImage::ImageRgba8(_)),
                _ => matches!(img, image::DynamicImage::ImageLuma16(_)),
            };
            if !kind_ok {
                bad(p.clone(), format!("wrong pixel type {:?}", img.color()));
                continue;
            }
            if let image::DynamicImage::ImageRgba8(l) = &img {
                // Inside the convention, the visible object among those present, and no
                // liquid in a negative sequence.
                let odd = l.pixels().find(|px| {
                    Label::decode(px.0)
                        .is_none_or(|lab| !lab.is_consistent() || (!liquid && lab.liquid))
                });
                if let Some(px) = odd {
                    bad(p.clone(), format!("label value {:?} is not allowed", px.0));
                }
            }
        }
    }
}

/// Checks every recording of the real dataset at `root`: its `meta.json` and every colour
/// and label frame.
pub fn verify_real(root: &Path) -> Result<(RealDatasetJson, Vec<Problem>)> {
    let d = read_real(root)?.ok_or_else(|| Error::Format {
        path: DatasetDir::new(root).dataset_json(),
        what: "missing".into(),
    })?;
    let per: Vec<Vec<Problem>> = d
        .recordings
        .par_iter()
        .map(|r| {
            let dir = DatasetDir::new(root).sequence(&r.id);
            let mut out = Vec::new();
            let mut bad = |path: PathBuf, what: String| {
                out.push(Problem {
                    path,
                    what,
                    sequence: Some(r.id.clone()),
                    sim: None,
                })
            };
            if !SequenceDir::new(&dir).meta().exists() {
                bad(
                    SequenceDir::new(&dir).meta(),
                    "recording missing or incomplete".into(),
                );
                return out;
            }
            check_frames(
                &dir,
                0..r.frames,
                (r.width, r.height),
                &[SequenceDir::RGB, SequenceDir::LABELS],
                r.liquid,
                &mut bad,
            );
            out
        })
        .collect();
    Ok((d, per.into_iter().flatten().collect()))
}

/// Removes the broken sequences and simulations found by [`verify`] so that [`generate`]
/// (called by the CLI right after) redoes exactly those. Returns what was removed.
///
/// [`generate`]: crate::generate::generate
pub fn remove_broken(root: &Path, problems: &[Problem]) -> Result<Vec<PathBuf>> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    for p in problems {
        let dir = match (&p.sequence, &p.sim) {
            (Some(seq), _) => DatasetDir::new(root).sequence(seq),
            (None, Some(sim)) => DatasetDir::new(root).sim(sim),
            _ => continue,
        };
        if !dirs.contains(&dir) {
            dirs.push(dir);
        }
    }
    for d in &dirs {
        if d.exists() {
            std::fs::remove_dir_all(d).map_err(crate::io_err(d))?;
        }
    }
    Ok(dirs)
}

/// Dataset statistics.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Sequences.
    pub sequences: usize,
    /// Sequences present on disk.
    pub sequences_present: usize,
    /// Frames (planned).
    pub frames: u64,
    /// Sequences per value of each variable: variable -> value -> count.
    pub per_variable: BTreeMap<String, BTreeMap<String, usize>>,
    /// Share of labelled pixels where liquid is visible (A = 255), over the present frames.
    pub visible_liquid_fraction: f64,
    /// Share of labelled pixels with liquid at all, visible or hidden (B = 255).
    pub all_liquid_fraction: f64,
    /// Bytes on disk under the dataset.
    pub bytes: u64,
}

/// Computes [`Stats`] (reads every label image).
pub fn stats(root: &Path) -> Result<Stats> {
    let d = read_dataset_json(root)?;
    let mut st = Stats {
        sequences: d.sequences.len(),
        frames: (d.sequences.len() * (d.config.frames[1] - d.config.frames[0])) as u64,
        ..Default::default()
    };
    for s in &d.sequences {
        let mut add = |var: &str, val: String| {
            *st.per_variable
                .entry(var.into())
                .or_default()
                .entry(val)
                .or_default() += 1;
        };
        add("sim", s.sim.clone());
        add("view", s.view.to_string());
        add("azimuth", s.view.azimuth.to_string());
        add("elevation", s.view.elevation.to_string());
        add("distance", s.view.distance.to_string());
        add("background", s.background.to_string());
        add("env", s.env.to_string());
        add("cup_texture", s.cup_texture.to_string());
        add("bowl_texture", s.bowl_texture.to_string());
        add("ior", s.ior.to_string());
        add("reflectivity", s.reflectivity.to_string());
        add("liquid", s.liquid.to_string());
    }
    let counts: Vec<Result<(u64, u64, u64, bool)>> = d
        .sequences
        .par_iter()
        .map(|s| {
            let dir = DatasetDir::new(root).sequence(&s.id);
            if !SequenceDir::new(&dir).meta().exists() {
                return Ok((0, 0, 0, false));
            }
            let (mut vis, mut all, mut px) = (0u64, 0u64, 0u64);
            for k in d.config.frames[0]..d.config.frames[1] {
                let p = SequenceDir::new(&dir).labels(k);
                let img = image::open(&p)
                    .map_err(|e| Error::Image {
                        path: p.clone(),
                        what: e.to_string(),
                    })?
                    .to_rgba8();
                for q in img.pixels() {
                    vis += mask(q.0, Target::Detection) as u64;
                    all += mask(q.0, Target::Tracking) as u64;
                }
                px += (img.width() * img.height()) as u64;
            }
            Ok((vis, all, px, true))
        })
        .collect();
    let (mut vis, mut all, mut px) = (0u64, 0u64, 0u64);
    for c in counts {
        let (v, a, p, present) = c?;
        vis += v;
        all += a;
        px += p;
        st.sequences_present += present as usize;
    }
    st.visible_liquid_fraction = vis as f64 / px.max(1) as f64;
    st.all_liquid_fraction = all as f64 / px.max(1) as f64;
    st.bytes = dir_bytes(root);
    Ok(st)
}

fn dir_bytes(p: &Path) -> u64 {
    let Ok(rd) = std::fs::read_dir(p) else {
        return 0;
    };
    rd.filter_map(|e| e.ok())
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            Ok(_) => e.metadata().map(|m| m.len()).unwrap_or(0),
            Err(_) => 0,
        })
        .sum()
}

/// Every file under `root` except the non-reproducible `timing.json` files, with its bytes,
/// keyed by its path relative to `root`: two runs of the same configuration give equal maps.
pub fn reproducible_files(root: &Path) -> Result<BTreeMap<PathBuf, Vec<u8>>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) -> Result<()> {
        for e in std::fs::read_dir(dir).map_err(crate::io_err(dir))? {
            let p = e.map_err(crate::io_err(dir))?.path();
            if p.is_dir() {
                walk(root, &p, out)?;
            } else if p.file_name().is_some_and(|n| n != "timing.json") {
                let bytes = std::fs::read(&p).map_err(crate::io_err(&p))?;
                out.insert(p.strip_prefix(root).unwrap_or(&p).to_path_buf(), bytes);
            }
        }
        Ok(())
    }
    let mut m = BTreeMap::new();
    walk(root, root, &mut m)?;
    Ok(m)
}

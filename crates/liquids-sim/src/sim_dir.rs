//! The simulation directory: its documents, their readers and writers.
//!
//! ```text
//! SIM_DIR/
//!   sim.json        scene, resolved configuration (seed included), code version, quality figures
//!   poses.json      source and target poses at every frame
//!   timing.json     wall time and threads (not reproducible, so kept apart)
//!   particles.lqp   particle positions and velocities at every frame (see [`crate::frames`])
//!   volumes.csv     the liquid in source, target, on the table, elsewhere per frame, ml
//!                   (see [`crate::volumes`])
//!   ply/000000.ply  optional point clouds
//! ```
//!
//! This module owns `sim.json`, `poses.json` and `timing.json`; [`crate::frames`] owns
//! `particles.lqp`; [`crate::foreign`] owns the request to a foreign solver and its output. Every other crate reads a simulation directory through them.

use std::path::Path;

use glam::Vec3;
use liquids_scene::FramePoses;
use serde::{Deserialize, Serialize};

use crate::config::{SimConfig, SimReport};
use crate::{io_err, write_json, Error, Result, CODE_VERSION};

/// The `sim.json` document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimMeta {
    /// Document format.
    pub format: String,
    /// Simulation id (`cup-bowl-60-slow`).
    pub id: String,
    /// Code that produced it.
    pub code_version: String,
    /// The resolved configuration.
    pub config: SimConfig,
    /// Derived scene geometry: pivot (world), lip (source local), fill height (source local),
    /// capacities.
    pub geometry: Geometry,
    /// Frame files.
    pub files: Files,
    /// Quality figures.
    pub quality: SimReport,
    /// Set when another solver made the frames and they were imported
    /// ([`crate::foreign`]); absent for ours.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imported: Option<crate::foreign::request::Imported>,
}

/// Scene geometry derived from the configuration, recorded for later stages.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    /// World point on the pouring axis (m).
    pub pivot: Vec3,
    /// The source's lip in its local frame (m).
    pub lip: Vec3,
    /// Height of the initial liquid surface in the source's local frame (m).
    pub fill_height_m: f32,
    /// Brimful volume of the source (m^3).
    pub source_capacity_m3: f64,
    /// Brimful volume of the target (m^3).
    pub target_capacity_m3: f64,
}

/// Names of the files in a simulation directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Files {
    /// Particle frames.
    pub particles: String,
    /// Container poses per frame.
    pub poses: String,
    /// PLY folder, if exported.
    pub ply: Option<String>,
}

/// `poses.json`: the container poses at every output frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosesFile {
    /// Frame rate (frames/s).
    pub fps: f64,
    /// Per frame.
    pub frames: Vec<FramePoses>,
}

/// `timing.json` of a simulation: what is not reproducible.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimTiming {
    /// Wall-clock time of the simulation (s).
    pub wall_time_s: f64,
    /// Rayon threads used.
    pub threads: usize,
}

/// Reads `SIM_DIR/sim.json` (and the wall time from `timing.json` when present).
pub fn read_meta(dir: &Path) -> Result<SimMeta> {
    let path = dir.join("sim.json");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let mut meta: SimMeta =
        serde_json::from_str(&text).map_err(|source| Error::Json { path, source })?;
    if let Some(t) = std::fs::read_to_string(dir.join("timing.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<SimTiming>(&t).ok())
    {
        meta.quality.wall_time_s = t.wall_time_s;
        meta.quality.threads = t.threads;
    }
    Ok(meta)
}

/// Reads `SIM_DIR/poses.json`.
pub fn read_poses(dir: &Path) -> Result<PosesFile> {
    let path = dir.join("poses.json");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|source| Error::Json { path, source })
}

pub(crate) fn is_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_none())
}

/// Whether `dir` holds a finished simulation of exactly `cfg`: `Ok(true)` if so, `Ok(false)`
/// if `dir` does not exist, an error if it holds something else.
pub fn is_done(dir: &Path, cfg: &SimConfig) -> Result<bool> {
    if !dir.exists() || is_empty_dir(dir) {
        return Ok(false);
    }
    match read_meta(dir) {
        Ok(meta) if &meta.config == cfg && crate::FramesReader::open(dir).is_ok() => Ok(true),
        _ => Err(Error::OutputExists(dir.to_path_buf())),
    }
}

/// Writes `poses.json`, `timing.json` and, last, `sim.json` (whose presence marks the
/// documents complete) into `dir`.
pub fn write_outputs(
    dir: &Path,
    cfg: &SimConfig,
    poses: &PosesFile,
    geometry: Geometry,
    report: &SimReport,
) -> Result<()> {
    write_outputs_of(dir, cfg, poses, geometry, report, None)
}

/// [`write_outputs`] of frames that `imported` names the solver of.
pub(crate) fn write_outputs_of(
    dir: &Path,
    cfg: &SimConfig,
    poses: &PosesFile,
    geometry: Geometry,
    report: &SimReport,
    imported: Option<&crate::foreign::request::Imported>,
) -> Result<()> {
    let poses_path = dir.join("poses.json");
    write_json(&poses_path, poses)?;
    let meta = SimMeta {
        format: "liquids-sim/1".into(),
        id: cfg.scene.id(),
        code_version: CODE_VERSION.into(),
        config: cfg.clone(),
        geometry,
        files: Files {
            particles: crate::frames::PARTICLES_FILE.into(),
            poses: "poses.json".into(),
            ply: cfg.export_ply.then(|| "ply".into()),
        },
        quality: report.clone(),
        imported: imported.cloned(),
    };
    let timing_path = dir.join("timing.json");
    let timing = SimTiming {
        wall_time_s: report.wall_time_s,
        threads: report.threads,
    };
    write_json(&timing_path, &timing)?;
    let meta_path = dir.join("sim.json");
    write_json(&meta_path, &meta)?;
    Ok(())
}

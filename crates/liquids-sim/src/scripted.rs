//! The scripted pour: a pouring scene simulated end to end along its trajectory, written to
//! one simulation directory (its format: [`crate::sim_dir`]).
//!
//! The directory is assembled under a temporary name beside it and renamed when complete, so a
//! directory with the final name is always a finished simulation.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use liquids_scene::Scene;

use crate::config::{SimConfig, SimReport};
use crate::files::{Existing, Staged};
use crate::frames::{write_ply, Frame, FramesWriter};
use crate::pbf::{Fluid, SolverStats};
use crate::setup::{clear_empty_output, geometry, report, scene_colliders, seed_particles, settle};
use crate::sim_dir::{write_outputs, PosesFile};
use crate::{io_err, Error, Result};

/// What [`simulate`] reports as it goes.
#[derive(Clone, Copy, Debug)]
pub enum Progress {
    /// The liquid is settling before the pour.
    Settling,
    /// `done` of `total` frames written.
    Frame {
        /// Frames written.
        done: usize,
        /// Frames in all.
        total: usize,
    },
}

/// Runs the simulation of `cfg` into the directory `out` (created; must not exist or be empty), calling
/// `progress` as it goes. Returns the quality figures, also written to `out/sim.json`.
pub fn simulate(
    cfg: &SimConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<SimReport> {
    cfg.validate()?;
    clear_empty_output(out)?;
    let started = Instant::now();
    let staged = Staged::begin(out)?;
    let report = run(cfg, staged.path(), progress, started);
    staged.finish(report, Existing::ReplaceEmpty)
}

fn run(
    cfg: &SimConfig,
    dir: &Path,
    progress: &mut dyn FnMut(Progress),
    started: Instant,
) -> Result<SimReport> {
    let scene = Arc::new(Scene::new(cfg.scene)?);
    let colliders = scene_colliders(&scene);
    let s = cfg.solver.spacing;
    let x0 = seed_particles(&scene, s, cfg.jitter, cfg.seed);
    let mut fluid = Fluid::new(x0, cfg.solver.clone())?;
    let n = fluid.len();
    let frames = cfg.frames();
    let fps = cfg.fps;

    progress(Progress::Settling);
    settle(&mut fluid, &colliders, cfg.settle_seconds)?;

    let ply_dir = dir.join("ply");
    if cfg.export_ply {
        std::fs::create_dir(&ply_dir).map_err(io_err(&ply_dir))?;
    }
    let particles_path = dir.join(crate::frames::PARTICLES_FILE);
    let mut writer = FramesWriter::create(&particles_path, n, fps as f32, true)?;
    let mut stats = SolverStats::default();
    let mut volumes = Vec::with_capacity(frames);
    for k in 0..frames {
        writer.write_frame(&fluid.x, &fluid.v)?;
        volumes.push(crate::volumes::measure(
            &scene,
            &scene.source_pose(k as f64 / fps),
            &fluid.x,
            s,
            k,
            fps,
        ));
        if cfg.export_ply {
            let f = Frame {
                positions: fluid.x.clone(),
                velocities: fluid.v.clone(),
            };
            write_ply(&ply_dir.join(format!("{k:06}.ply")), &f)?;
        }
        progress(Progress::Frame {
            done: k + 1,
            total: frames,
        });
        if k + 1 < frames {
            let (t0, t1) = (k as f64 / fps, (k + 1) as f64 / fps);
            fluid
                .advance(&colliders, t0, t1, Some(&mut stats))
                .map_err(|e| Error::BlowUpInFrame {
                    frame: k + 1,
                    source: Box::new(e),
                })?;
        }
    }
    writer.finish()?;

    let t_end = (frames - 1) as f64 / fps;
    let report = report(
        &scene,
        &fluid,
        &stats,
        frames,
        &scene.source_pose(t_end),
        started,
    );

    let poses = PosesFile {
        fps,
        frames: scene.frame_poses(frames, fps),
    };
    let geometry = geometry(&scene);
    crate::volumes::write(dir, &volumes)?;
    write_outputs(dir, cfg, &poses, geometry, &report)?;
    Ok(report)
}

//! A pouring scene simulated end to end, written to one simulation directory (its format:
//! [`crate::sim_dir`]).
//!
//! The directory is assembled under a temporary name beside it and renamed when complete, so a
//! directory with the final name is always a finished simulation.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{Scene, Sdf};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::collider::Collider;
pub use crate::config::{Fractions, Leaks, Preset, SimConfig, SimReport, Volumes};
use crate::files::{Existing, Staged};
use crate::frames::{write_ply, Frame, FramesWriter};
use crate::pbf::{Fluid, SolverStats};
pub use crate::sim_dir::{
    is_done, read_meta, read_poses, Files, Geometry, PosesFile, SimMeta, SimTiming,
};
use crate::sim_dir::{is_empty_dir, write_outputs};
use crate::{io_err, Error, Result};

/// The colliders of a pouring scene: the moving source, the target, the table.
pub fn scene_colliders(scene: &Arc<Scene>) -> Vec<Collider> {
    let s = scene.clone();
    vec![
        Collider::new(
            "source",
            Arc::new(scene.source.clone()),
            Arc::new(move |t| s.source_pose(t)),
        ),
        Collider::fixed(
            "target",
            Arc::new(scene.target.clone()),
            scene.target_pose(),
        ),
        Collider::fixed(
            "table",
            Arc::new(scene.table),
            liquids_scene::Pose::IDENTITY,
        ),
    ]
}

/// The centres of a lattice of `spacing` (m) filling the upright source's cavity up to the
/// height `z_top` (m), in the source's local frame, in a fixed order (layers from the
/// bottom, then rows, then columns).
pub fn cavity_lattice(scene: &Scene, spacing: f32, z_top: f32) -> Vec<Vec3> {
    let c = &scene.source.cavity;
    let rmax = c.radius.iter().copied().fold(0.0f32, f32::max);
    let n = (rmax / spacing).ceil() as i32 + 1;
    let mut out = Vec::new();
    let mut k = 0;
    loop {
        let z = c.z_bottom + (k as f32 + 0.5) * spacing;
        if z >= z_top {
            break;
        }
        for j in -n..n {
            for i in -n..n {
                let p = Vec3::new((i as f32 + 0.5) * spacing, (j as f32 + 0.5) * spacing, z);
                if scene.source.in_cavity(p, 0.0) && scene.source.distance(p).0 >= 0.0 {
                    out.push(p);
                }
            }
        }
        k += 1;
    }
    out
}

/// Initial particles: the [`cavity_lattice`] up to the fill height, jittered, in world
/// coordinates.
pub fn seed_particles(scene: &Scene, spacing: f32, jitter: f32, seed: u64) -> Vec<Vec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pose = scene.source_pose(0.0);
    cavity_lattice(scene, spacing, scene.fill_height)
        .into_iter()
        .map(|p| {
            let mut jit = || rng.random_range(-1.0f32..1.0) * jitter * spacing;
            let q = p + Vec3::new(jit(), jit(), jit());
            pose.apply(q)
        })
        .collect()
}

fn fractions(
    scene: &Scene,
    source_pose: &liquids_scene::Pose,
    x: &[Vec3],
    spacing: f32,
) -> Fractions {
    let [src, tgt, table, _] = crate::volumes::counts(scene, source_pose, x, spacing);
    let n = x.len().max(1) as f64;
    let (s, t, b) = (src as f64 / n, tgt as f64 / n, table as f64 / n);
    Fractions {
        in_target: t,
        in_source: s,
        on_table: b,
        elsewhere: (1.0 - s - t - b).max(0.0),
    }
}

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

/// Refuses an output directory that holds anything, and removes an empty one (so that the
/// staged directory can be renamed into place).
pub(crate) fn clear_empty_output(out: &Path) -> Result<()> {
    if out.exists() {
        if !is_empty_dir(out) {
            return Err(Error::OutputExists(out.to_path_buf()));
        }
        std::fs::remove_dir(out).map_err(io_err(out))?;
    }
    Ok(())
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
    let particles_path = dir.join("particles.lqp");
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

/// The quality figures of a finished pour of `frames` frames, the source at `source_pose` at
/// the end.
pub(crate) fn report(
    scene: &Scene,
    fluid: &Fluid,
    stats: &SolverStats,
    frames: usize,
    source_pose: &liquids_scene::Pose,
    started: Instant,
) -> SimReport {
    let vp = fluid.particle_volume();
    let n = fluid.len();
    let nominal = scene.config.fill * scene.source.capacity();
    let start = n as f64 * vp;
    let end = fluid.len() as f64 * vp;
    SimReport {
        particles: n,
        frames,
        substeps: stats.substeps,
        iterations_per_substep: stats.iterations as f64 / stats.substeps.max(1) as f64,
        density_error_mean: stats.density_error_mean(),
        density_error_max: stats.density_error_max,
        max_speed_m_s: stats.max_speed,
        volume: Volumes {
            nominal_m3: nominal,
            start_m3: start,
            end_m3: end,
            seeding_error: start / nominal - 1.0,
            change: end / start - 1.0,
        },
        leaks: Leaks {
            particles_ever_inside: stats.ever_inside.iter().filter(|b| **b).count() as u64,
            source: stats.wall_violations.first().copied().unwrap_or(0),
            target: stats.wall_violations.get(1).copied().unwrap_or(0),
            below_table: stats.wall_violations.get(2).copied().unwrap_or(0),
        },
        fractions: fractions(scene, source_pose, &fluid.x, fluid.config().spacing),
        wall_time_s: started.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
    }
}

/// The scene's derived geometry, as `sim.json` records it.
pub(crate) fn geometry(scene: &Scene) -> Geometry {
    Geometry {
        pivot: scene.pivot,
        lip: scene.lip,
        fill_height_m: scene.fill_height,
        source_capacity_m3: scene.source.capacity(),
        target_capacity_m3: scene.target.capacity(),
    }
}

/// Lets the liquid settle for `seconds` in the upright source (the time before 0), then
/// stops it, so the pour starts from rest.
pub(crate) fn settle(fluid: &mut Fluid, colliders: &[Collider], seconds: f64) -> Result<()> {
    if seconds > 0.0 {
        fluid
            .advance(colliders, -seconds, 0.0, None)
            .map_err(|e| Error::BlowUpInFrame {
                frame: 0,
                source: Box::new(e),
            })?;
        fluid.v.iter_mut().for_each(|v| *v = Vec3::ZERO);
    }
    Ok(())
}

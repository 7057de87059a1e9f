//! What both pours set up and report the same way, the scripted one ([`crate::scripted`]) and
//! the controlled one ([`crate::controlled`]): the scene's colliders, the seeded liquid and its
//! settling, the output directory's check, and the quality figures and geometry of `sim.json`.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{Scene, Sdf};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::collider::Collider;
use crate::config::{Fractions, Leaks, SimReport, Volumes};
use crate::pbf::{Fluid, SolverStats};
use crate::sim_dir::{is_empty_dir, Geometry};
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

/// Refuses an output directory that holds anything, and removes an empty one (so that the
/// staged directory can be renamed into place).
pub fn clear_empty_output(out: &Path) -> Result<()> {
    if out.exists() {
        if !is_empty_dir(out) {
            return Err(Error::OutputExists(out.to_path_buf()));
        }
        std::fs::remove_dir(out).map_err(io_err(out))?;
    }
    Ok(())
}

/// The quality figures of a finished pour of `frames` frames, the source at `source_pose` at
/// the end.
pub fn report(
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
pub fn geometry(scene: &Scene) -> Geometry {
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
pub fn settle(fluid: &mut Fluid, colliders: &[Collider], seconds: f64) -> Result<()> {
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

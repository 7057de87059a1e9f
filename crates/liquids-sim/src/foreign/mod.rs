//! Pours simulated by other solvers: the request a foreign solver is given for one of our
//! scenes, and the import of the particle frames it writes back into a simulation directory
//! that the renderer, `dataset verify` and the readers take like one of ours.
//!
//! ```text
//! REQUEST_DIR/                      written by write_request
//!   request.json     fps, frames, settle_seconds, particle_radius_m, density_kg_m3,
//!                    viscosity, surface_tension, gravity (z up), fluid, bodies
//!   fluid.xyz        the initial particles, world frame (m), one "x y z" a line
//!   source.obj target.obj table.obj    each body's surface in its local frame (m)
//!   source_poses.csv target_poses.csv  frame,tx,ty,tz,qx,qy,qz,qw: world = R(q) local + t
//! SOLVER_OUT/                       written by the foreign solver
//!   ply/000000.ply   one point cloud a frame (x y z [vx vy vz]; see crate::frames::read_ply),
//!                    the same particles in the same order in every frame
//!   solver.json      what the solver says it did (kept in sim.json as `imported.solver`)
//! ```
//!
//! The imported directory's `sim.json` holds the scene's configuration as ours would, its
//! `solver.spacing` the particle spacing the request asked for (twice the radius, which is
//! what the surface reconstruction reads), and an `imported` record naming the engine, so
//! the directory never passes for one of ours.

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use liquids_scene::{Pose, Scene, Sdf, TriMesh};

use crate::config::{Fractions, Leaks, SimConfig, SimReport, Volumes};
use crate::files::{Existing, Staged};
use crate::frames::{read_ply, FramesWriter};
use crate::setup::{clear_empty_output, geometry, seed_particles};
use crate::sim_dir::{write_outputs_of, PosesFile};
use crate::{io_err, write_atomic, write_json, Error, Result};

pub mod request;

pub use request::{Body, ForeignSettings, Imported, Request};

/// The request's document name.
pub const REQUEST_FILE: &str = "request.json";
/// The solver's account of its run, in its output directory.
pub const SOLVER_FILE: &str = "solver.json";
/// The folder of per-frame point clouds in the solver's output directory.
pub const PLY_DIR: &str = "ply";
/// A particle centre counts as leaked when it is deeper than this many spacings inside a
/// wall or below the table top (the seeded lattice's jitter alone puts centres a few
/// hundredths of a spacing into a wall).
pub const LEAK_DEPTH: f32 = 0.25;
/// Segments around the axis of the container meshes given to the solver.
pub const MESH_SEGMENTS: usize = 48;

const IMPORT_NOTE: &str = "Simulated by a foreign solver and imported: the solver fields of \
    config are the request's particle spacing, not the settings it ran with (see solver); \
    substeps and density figures are not ours to measure (0); leaks count particle-frames \
    whose centre is more than a quarter spacing inside a wall or below the table top at the \
    output frames, not particle-substeps; the volume is the particle count, which an import \
    keeps fixed (a solver that loses particles is refused), so its change is 0 by construction; \
    wall_time_s is the solver's, from its solver.json.";

/// Writes the request for the pour of `cfg` over its first `frames` output frames into `dir`
/// (created).
pub fn write_request(
    cfg: &SimConfig,
    frames: usize,
    settings: &ForeignSettings,
    dir: &Path,
) -> Result<Request> {
    cfg.validate()?;
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let scene = Scene::new(cfg.scene)?;
    let poses = scene.frame_poses(frames, cfg.fps);
    let fluid = seed_particles(&scene, cfg.solver.spacing, cfg.jitter, cfg.seed);
    let mut xyz = String::with_capacity(fluid.len() * 30);
    for p in &fluid {
        let _ = writeln!(xyz, "{} {} {}", p.x, p.y, p.z);
    }
    write_atomic(&dir.join("fluid.xyz"), xyz.as_bytes())?;
    let bodies: [(&str, TriMesh, Option<Vec<Pose>>); 3] = [
        (
            "source",
            scene.source.mesh(MESH_SEGMENTS),
            Some(poses.iter().map(|p| p.source).collect()),
        ),
        (
            "target",
            scene.target.mesh(MESH_SEGMENTS),
            Some(poses.iter().map(|p| p.target).collect()),
        ),
        ("table", scene.table.mesh(), None),
    ];
    let mut out = Vec::new();
    for (name, mesh, poses) in bodies {
        let obj = format!("{name}.obj");
        write_atomic(&dir.join(&obj), obj_text(&mesh).as_bytes())?;
        let csv = match poses {
            Some(poses) => {
                let csv = format!("{name}_poses.csv");
                write_atomic(&dir.join(&csv), poses_csv(&poses).as_bytes())?;
                Some(csv)
            }
            None => None,
        };
        out.push(Body {
            name: name.into(),
            mesh: obj,
            poses: csv,
        });
    }
    let request = Request {
        fps: cfg.fps,
        frames,
        settle_seconds: cfg.settle_seconds,
        particle_radius_m: settings.particle_radius_m,
        density_kg_m3: settings.density_kg_m3,
        viscosity: settings.viscosity,
        surface_tension: settings.surface_tension,
        gravity: [0.0, 0.0, -9.81],
        fluid: "fluid.xyz".into(),
        bodies: out,
    };
    write_json(&dir.join(REQUEST_FILE), &request)?;
    Ok(request)
}

fn obj_text(mesh: &TriMesh) -> String {
    let mut s = String::with_capacity(40 * (mesh.positions.len() + mesh.triangles.len()));
    s.push_str("# liquids-sim foreign request, metres, local frame\n");
    for p in &mesh.positions {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

fn poses_csv(poses: &[Pose]) -> String {
    let mut s = String::from("frame,tx,ty,tz,qx,qy,qz,qw\n");
    for (k, p) in poses.iter().enumerate() {
        let (t, q) = (p.translation, p.rotation);
        let _ = writeln!(
            s,
            "{k},{},{},{},{},{},{},{}",
            t.x, t.y, t.z, q.x, q.y, q.z, q.w
        );
    }
    s
}

/// Reads the request in `dir`.
pub fn read_request(dir: &Path) -> Result<Request> {
    let path = dir.join(REQUEST_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|source| Error::Json { path, source })
}

/// Imports the frames a foreign solver wrote into `solver_out` for the request in
/// `request_dir` (made by [`write_request`] from `cfg`) as the simulation directory `out`
/// (staged, so a directory with the final name is a finished import). Returns the quality
/// figures, measured on the imported frames as [`crate::setup`] measures ours where they can
/// be.
pub fn import(
    cfg: &SimConfig,
    request_dir: &Path,
    solver_out: &Path,
    out: &Path,
) -> Result<SimReport> {
    let request = read_request(request_dir)?;
    let solver_path = solver_out.join(SOLVER_FILE);
    let text = std::fs::read_to_string(&solver_path).map_err(io_err(&solver_path))?;
    let solver: serde_json::Value = serde_json::from_str(&text).map_err(|source| Error::Json {
        path: solver_path.clone(),
        source,
    })?;
    let engine = solver
        .get("engine")
        .and_then(|e| e.as_str())
        .ok_or_else(|| Error::Format {
            path: solver_path.clone(),
            what: "no \"engine\" name".into(),
        })?
        .to_string();
    clear_empty_output(out)?;
    let staged = Staged::begin(out)?;
    let imported = Imported {
        engine,
        request,
        solver,
        note: IMPORT_NOTE.into(),
    };
    let report = import_into(cfg, &imported, solver_out, staged.path());
    staged.finish(report, Existing::ReplaceEmpty)
}

fn import_into(
    cfg: &SimConfig,
    imported: &Imported,
    solver_out: &Path,
    dir: &Path,
) -> Result<SimReport> {
    let scene = Scene::new(cfg.scene)?;
    let frames = imported.request.frames;
    let fps = imported.request.fps;
    let spacing = 2.0 * imported.request.particle_radius_m;
    let mut cfg = cfg.clone();
    cfg.seconds = frames as f64 / fps;
    cfg.fps = fps;
    cfg.solver.spacing = spacing;
    let ply = solver_out.join(PLY_DIR);
    let mut writer: Option<FramesWriter> = None;
    let mut volumes = Vec::with_capacity(frames);
    let mut leaks = Leaks {
        particles_ever_inside: 0,
        source: 0,
        target: 0,
        below_table: 0,
    };
    let mut ever_inside: Vec<bool> = Vec::new();
    let mut max_speed = 0.0f64;
    let mut last = Vec::new();
    let mut n = 0;
    let poses = scene.frame_poses(frames, fps);
    for (k, pose) in poses.iter().enumerate() {
        let path = ply.join(format!("{k:06}.ply"));
        let frame = read_ply(&path)?;
        let w = match &mut writer {
            Some(w) => w,
            None => {
                n = frame.positions.len();
                ever_inside = vec![false; n];
                let vel = !frame.velocities.is_empty();
                writer.insert(FramesWriter::create(
                    &dir.join(crate::frames::PARTICLES_FILE),
                    n,
                    fps as f32,
                    vel,
                )?)
            }
        };
        if frame.positions.len() != n {
            return Err(Error::Format {
                path,
                what: format!(
                    "{} particles, frame 0 has {n}: a foreign solver must keep every particle",
                    frame.positions.len()
                ),
            });
        }
        let deep = -LEAK_DEPTH * spacing;
        for (i, p) in frame.positions.iter().enumerate() {
            let inside = [
                scene.source.distance(pose.source.inverse_apply(*p)).0 < deep,
                scene.target.distance(pose.target.inverse_apply(*p)).0 < deep,
                below_table(&scene, *p, deep),
            ];
            leaks.source += inside[0] as u64;
            leaks.target += inside[1] as u64;
            leaks.below_table += inside[2] as u64;
            ever_inside[i] |= inside.iter().any(|b| *b);
        }
        for v in &frame.velocities {
            max_speed = max_speed.max(v.length() as f64);
        }
        w.write_frame(&frame.positions, &frame.velocities)?;
        volumes.push(crate::volumes::measure(
            &scene,
            &pose.source,
            &frame.positions,
            spacing,
            k,
            fps,
        ));
        last = frame.positions;
    }
    match writer {
        Some(w) => w.finish()?,
        None => {
            return Err(Error::Format {
                path: ply,
                what: "the request asks for no frames".into(),
            })
        }
    }
    leaks.particles_ever_inside = ever_inside.iter().filter(|b| **b).count() as u64;
    let vp = (spacing as f64).powi(3);
    let nominal = scene.config.fill * scene.source.capacity();
    let start = n as f64 * vp;
    let end_pose = poses.last().map_or(Pose::IDENTITY, |p| p.source);
    let [s, t, b, _] = crate::volumes::counts(&scene, &end_pose, &last, spacing);
    let nf = n.max(1) as f64;
    let report = SimReport {
        particles: n,
        frames,
        substeps: imported
            .solver
            .get("substeps")
            .and_then(|s| s.as_u64())
            .unwrap_or(0),
        iterations_per_substep: 0.0,
        density_error_mean: 0.0,
        density_error_max: 0.0,
        max_speed_m_s: max_speed,
        volume: Volumes {
            nominal_m3: nominal,
            start_m3: start,
            end_m3: start,
            seeding_error: start / nominal - 1.0,
            change: 0.0,
        },
        leaks,
        fractions: Fractions {
            in_target: t as f64 / nf,
            in_source: s as f64 / nf,
            on_table: b as f64 / nf,
            elsewhere: (1.0 - (s + t + b) as f64 / nf).max(0.0),
        },
        // The foreign solver's own time, as its solver.json gives it (the import's is not
        // the simulation's).
        wall_time_s: imported
            .solver
            .get("wall_time_s")
            .and_then(|s| s.as_f64())
            .unwrap_or(0.0),
        threads: rayon::current_num_threads(),
    };
    crate::volumes::write(dir, &volumes)?;
    let poses = PosesFile { fps, frames: poses };
    write_outputs_of(dir, &cfg, &poses, geometry(&scene), &report, Some(imported))?;
    Ok(report)
}

fn below_table(scene: &Scene, p: Vec3, deep: f32) -> bool {
    let t = &scene.table;
    p.z < deep && p.z > -t.thickness && p.x.abs() < 0.5 * t.size[0] && p.y.abs() < 0.5 * t.size[1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{write_ply, Frame};
    use crate::Preset;
    use liquids_scene::SceneConfig;

    fn quick() -> SimConfig {
        let mut cfg = SimConfig::new(SceneConfig::default(), Preset::Quick);
        cfg.seconds = 0.2;
        cfg
    }

    #[test]
    fn a_request_holds_the_scene_the_poses_and_the_seeded_liquid() {
        let cfg = quick();
        let d = tempfile::tempdir().unwrap();
        let r = write_request(&cfg, 4, &ForeignSettings::water(&cfg), d.path()).unwrap();
        assert_eq!(read_request(d.path()).unwrap(), r);
        assert_eq!(r.particle_radius_m, 0.5 * cfg.solver.spacing);
        let fluid = std::fs::read_to_string(d.path().join("fluid.xyz")).unwrap();
        let scene = Scene::new(cfg.scene).unwrap();
        let seeded = seed_particles(&scene, cfg.solver.spacing, cfg.jitter, cfg.seed);
        assert_eq!(fluid.lines().count(), seeded.len());
        let csv = std::fs::read_to_string(d.path().join("source_poses.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + 4);
        let obj = std::fs::read_to_string(d.path().join("source.obj")).unwrap();
        let mesh = scene.source.mesh(MESH_SEGMENTS);
        assert_eq!(
            obj.lines().filter(|l| l.starts_with("f ")).count(),
            mesh.triangles.len()
        );
        assert!(r
            .bodies
            .iter()
            .any(|b| b.name == "table" && b.poses.is_none()));
    }

    fn solver_output(dir: &Path, frames: &[Vec<Vec3>]) {
        std::fs::create_dir_all(dir.join(PLY_DIR)).unwrap();
        for (k, x) in frames.iter().enumerate() {
            let f = Frame {
                positions: x.clone(),
                velocities: vec![Vec3::new(0.0, 0.0, -0.5); x.len()],
            };
            write_ply(&dir.join(PLY_DIR).join(format!("{k:06}.ply")), &f).unwrap();
        }
        std::fs::write(
            dir.join(SOLVER_FILE),
            r#"{"engine": "TestSolver", "substeps": 12, "wall_time_s": 1.5}"#,
        )
        .unwrap();
    }

    /// A request of `frames` frames in `DIR/req`, and its seeded particles.
    fn requested(frames: usize) -> (SimConfig, tempfile::TempDir, Vec<Vec3>) {
        let cfg = quick();
        let d = tempfile::tempdir().unwrap();
        write_request(
            &cfg,
            frames,
            &ForeignSettings::water(&cfg),
            &d.path().join("req"),
        )
        .unwrap();
        let scene = Scene::new(cfg.scene).unwrap();
        let x0 = seed_particles(&scene, cfg.solver.spacing, cfg.jitter, cfg.seed);
        (cfg, d, x0)
    }

    #[test]
    fn an_import_is_a_simulation_directory_that_names_its_engine_and_counts_leaks() {
        let (cfg, d, x0) = requested(3);
        let (req, sol, out) = (
            d.path().join("req"),
            d.path().join("sol"),
            d.path().join("sim"),
        );
        let mut x2 = x0.clone();
        x2[0] = Vec3::new(0.0, 0.0, -0.005); // below the table top
        solver_output(&sol, &[x0.clone(), x0.clone(), x2]);
        let report = import(&cfg, &req, &sol, &out).unwrap();
        assert_eq!((report.particles, report.frames), (x0.len(), 3));
        assert_eq!(report.leaks.below_table, 1);
        assert_eq!(report.leaks.particles_ever_inside, 1);
        assert_eq!(report.substeps, 12);
        assert_eq!(report.wall_time_s, 1.5, "the solver's own time");
        let meta = crate::sim_dir::read_meta(&out).unwrap();
        assert_eq!(meta.imported.as_ref().unwrap().engine, "TestSolver");
        assert_eq!(meta.config.fps, cfg.fps);
        let mut r = crate::FramesReader::open(&out).unwrap();
        assert_eq!(r.len(), 3);
        let f = r.frame(1).unwrap();
        assert!((f.positions[5] - x0[5]).length() < 1e-5);
        assert_eq!(crate::sim_dir::read_poses(&out).unwrap().frames.len(), 3);
        // The directory is finished: a second import into it is refused.
        assert!(matches!(
            import(&cfg, &req, &sol, &out),
            Err(Error::OutputExists(_))
        ));
    }

    #[test]
    fn an_import_refuses_a_solver_that_lost_particles_and_leaves_nothing() {
        let (cfg, d, x0) = requested(2);
        let (req, sol, out) = (
            d.path().join("req"),
            d.path().join("sol"),
            d.path().join("sim"),
        );
        solver_output(&sol, &[x0.clone(), x0[1..].to_vec()]);
        let e = import(&cfg, &req, &sol, &out).unwrap_err().to_string();
        assert!(
            e.contains("000001.ply") && e.contains("keep every particle"),
            "{e}"
        );
        assert!(!out.exists());
    }
}

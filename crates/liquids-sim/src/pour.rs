//! A pouring scene simulated end to end, written to one directory per simulation.
//!
//! ```text
//! SIM_DIR/
//!   sim.json        scene, resolved configuration (seed included), code version, quality figures
//!   poses.json      source and target poses at every frame
//!   particles.lqp   particle positions and velocities at every frame (see [`crate::frames`])
//!   ply/000000.ply  optional point clouds (`export_ply`)
//! ```
//!
//! The directory is assembled under a temporary name beside it and renamed when complete, so a
//! directory with the final name is always a finished simulation.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{FramePoses, Scene, SceneConfig, Sdf};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::collider::Collider;
use crate::frames::{write_ply, Frame, FramesWriter};
use crate::pbf::{Fluid, SolverConfig, SolverStats};
use crate::{io_err, write_atomic, Error, Result, CODE_VERSION};

/// Resolution presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// 4.0 mm particles: a few thousand per pour, seconds per simulation; for tests and quick
    /// experiments.
    Quick,
    /// 2.4 mm particles: >= 10,000 for a 60 % cup, minutes per simulation.
    Default,
    /// 1.7 mm particles: ~3x the default's count.
    Fine,
}

impl Preset {
    /// All presets.
    pub const ALL: [Preset; 3] = [Preset::Quick, Preset::Default, Preset::Fine];

    /// The particle spacing (m) of this preset.
    pub fn spacing(self) -> f32 {
        match self {
            Preset::Quick => 0.0040,
            Preset::Default => 0.0024,
            Preset::Fine => 0.0017,
        }
    }

    /// The solver configuration of this preset.
    pub fn solver(self) -> SolverConfig {
        SolverConfig {
            spacing: self.spacing(),
            ..SolverConfig::default()
        }
    }
}

liquids_scene::cli_names!(Preset, "preset", {
    Quick => "quick",
    Default => "default",
    Fine => "fine",
});

/// Everything that determines one simulation's output bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// The scene.
    pub scene: SceneConfig,
    /// The preset the solver configuration came from.
    pub preset: Preset,
    /// Solver parameters.
    pub solver: SolverConfig,
    /// Simulated duration (s), from the start of the pour.
    pub seconds: f64,
    /// Output frame rate (frames/s).
    pub fps: f64,
    /// The liquid settles this long (s) in the upright source before the pour starts; not
    /// recorded.
    pub settle_seconds: f64,
    /// Seed of the initial jitter.
    pub seed: u64,
    /// Random displacement of the initial lattice, as a fraction of the spacing.
    pub jitter: f32,
    /// Also write one PLY point cloud per frame.
    pub export_ply: bool,
}

impl SimConfig {
    /// The configuration of `scene` at `preset`, 15 s at 30 frames/s, seed 0.
    pub fn new(scene: SceneConfig, preset: Preset) -> SimConfig {
        SimConfig {
            scene,
            preset,
            solver: preset.solver(),
            seconds: 15.0,
            fps: 30.0,
            settle_seconds: 0.5,
            seed: 0,
            jitter: 0.02,
            export_ply: false,
        }
    }

    /// Number of output frames, at `k / fps` for `k = 0..frames`.
    pub fn frames(&self) -> usize {
        (self.seconds * self.fps).round().max(1.0) as usize
    }

    /// Checks durations and the scene.
    pub fn validate(&self) -> Result<()> {
        self.scene.validate()?;
        self.solver.validate()?;
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err(Error::BadDuration(self.seconds));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(Error::BadParameter {
                name: "fps",
                value: self.fps,
            });
        }
        if !(self.settle_seconds.is_finite() && self.settle_seconds >= 0.0) {
            return Err(Error::BadDuration(self.settle_seconds));
        }
        Ok(())
    }
}

/// Volumes of liquid (m^3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Volumes {
    /// Fill fraction times the source's capacity: what was asked for.
    pub nominal_m3: f64,
    /// Particle count times rest volume at the start.
    pub start_m3: f64,
    /// Particle count times rest volume at the end.
    pub end_m3: f64,
    /// `start / nominal - 1`.
    pub seeding_error: f64,
    /// `end / start - 1`.
    pub change: f64,
}

/// Where the liquid is at the end, as fractions of the particles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fractions {
    /// Inside the target's cavity (up to two spacings above its brim).
    pub in_target: f64,
    /// Still inside the source's cavity.
    pub in_source: f64,
    /// On the table top (within three spacings of it), outside both containers.
    pub on_table: f64,
    /// Anywhere else: in the air, or clinging to the outside of a container.
    pub elsewhere: f64,
}

/// Wall leaks: particle centres found inside a solid after a substep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Leaks {
    /// Particles whose centre was ever inside a wall or below the table top.
    pub particles_ever_inside: u64,
    /// Particle-substeps inside the source's wall.
    pub source: u64,
    /// Particle-substeps inside the target's wall.
    pub target: u64,
    /// Particle-substeps below the table top.
    pub below_table: u64,
}

/// The quality figures of one simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimReport {
    /// Particles simulated.
    pub particles: usize,
    /// Output frames.
    pub frames: usize,
    /// Substeps over the recorded pour.
    pub substeps: u64,
    /// Mean density iterations per substep.
    pub iterations_per_substep: f64,
    /// Mean over substeps of the mean compression `max(rho/rho_0 - 1, 0)`.
    pub density_error_mean: f64,
    /// Largest mean compression of any substep.
    pub density_error_max: f64,
    /// Fastest particle (m/s).
    pub max_speed_m_s: f64,
    /// Liquid volume.
    pub volume: Volumes,
    /// Leak counts (all zero for a sound simulation).
    pub leaks: Leaks,
    /// Where the liquid ended.
    pub fractions: Fractions,
    /// Wall-clock time of the simulation (s); not reproducible, so written to `timing.json`
    /// rather than `sim.json`.
    #[serde(skip)]
    pub wall_time_s: f64,
    /// Rayon threads used (in `timing.json`).
    #[serde(skip)]
    pub threads: usize,
}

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

/// Initial particles: a lattice of the given spacing filling the upright source's cavity up to
/// the fill height, jittered, in world coordinates.
pub fn seed_particles(scene: &Scene, spacing: f32, jitter: f32, seed: u64) -> Vec<Vec3> {
    let c = &scene.source.cavity;
    let rmax = c.radius.iter().copied().fold(0.0f32, f32::max);
    let n = (rmax / spacing).ceil() as i32 + 1;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pose = scene.source_pose(0.0);
    let mut out = Vec::new();
    let mut k = 0;
    loop {
        let z = c.z_bottom + (k as f32 + 0.5) * spacing;
        if z >= scene.fill_height {
            break;
        }
        for j in -n..n {
            for i in -n..n {
                let p = Vec3::new((i as f32 + 0.5) * spacing, (j as f32 + 0.5) * spacing, z);
                if scene.source.in_cavity(p, 0.0) && scene.source.distance(p).0 >= 0.0 {
                    let mut jit = || rng.random_range(-1.0f32..1.0) * jitter * spacing;
                    let q = p + Vec3::new(jit(), jit(), jit());
                    out.push(pose.apply(q));
                }
            }
        }
        k += 1;
    }
    out
}

fn fractions(scene: &Scene, x: &[Vec3], t: f64, spacing: f32) -> Fractions {
    let pose = scene.source_pose(t);
    let (mut src, mut tgt, mut table) = (0usize, 0usize, 0usize);
    for p in x {
        if scene.source.in_cavity(pose.inverse_apply(*p), spacing) {
            src += 1;
        } else if scene.target.in_cavity(*p, 2.0 * spacing) {
            tgt += 1;
        } else if p.z < 3.0 * spacing {
            table += 1;
        }
    }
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

fn is_empty_dir(dir: &Path) -> bool {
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

/// Runs the simulation of `cfg` into the directory `out` (created; must not exist or be empty), calling
/// `progress` as it goes. Returns the quality figures, also written to `out/sim.json`.
pub fn simulate(
    cfg: &SimConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<SimReport> {
    cfg.validate()?;
    if out.exists() {
        if !is_empty_dir(out) {
            return Err(Error::OutputExists(out.to_path_buf()));
        }
        std::fs::remove_dir(out).map_err(io_err(out))?;
    }
    let started = Instant::now();
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sim".into());
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io_err(&parent))?;
    let tmp = parent.join(format!(".{name}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    std::fs::create_dir(&tmp).map_err(io_err(&tmp))?;
    let result = run(cfg, &tmp, progress, started);
    match result {
        Ok(report) => {
            std::fs::rename(&tmp, out).map_err(io_err(out))?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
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
    if cfg.settle_seconds > 0.0 {
        fluid
            .advance(&colliders, -cfg.settle_seconds, 0.0, None)
            .map_err(|e| Error::BlowUpInFrame {
                frame: 0,
                source: Box::new(e),
            })?;
        // Start the pour from rest.
        fluid.v.iter_mut().for_each(|v| *v = Vec3::ZERO);
    }

    let ply_dir = dir.join("ply");
    if cfg.export_ply {
        std::fs::create_dir(&ply_dir).map_err(io_err(&ply_dir))?;
    }
    let particles_path = dir.join("particles.lqp");
    let mut writer = FramesWriter::create(&particles_path, n, fps as f32, true)?;
    let mut stats = SolverStats::default();
    for k in 0..frames {
        writer.write_frame(&fluid.x, &fluid.v)?;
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
    let vp = fluid.particle_volume();
    let nominal = cfg.scene.fill * scene.source.capacity();
    let start = n as f64 * vp;
    let end = fluid.len() as f64 * vp;
    let leaks = Leaks {
        particles_ever_inside: stats.ever_inside.iter().filter(|b| **b).count() as u64,
        source: stats.wall_violations.first().copied().unwrap_or(0),
        target: stats.wall_violations.get(1).copied().unwrap_or(0),
        below_table: stats.wall_violations.get(2).copied().unwrap_or(0),
    };
    let report = SimReport {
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
        leaks,
        fractions: fractions(&scene, &fluid.x, t_end, s),
        wall_time_s: started.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
    };

    let poses = PosesFile {
        fps,
        frames: scene.frame_poses(frames, fps),
    };
    let poses_path = dir.join("poses.json");
    let json = serde_json::to_vec_pretty(&poses).map_err(|source| Error::Json {
        path: poses_path.clone(),
        source,
    })?;
    write_atomic(&poses_path, &json)?;
    let meta = SimMeta {
        format: "liquids-sim/1".into(),
        id: cfg.scene.id(),
        code_version: CODE_VERSION.into(),
        config: cfg.clone(),
        geometry: Geometry {
            pivot: scene.pivot,
            lip: scene.lip,
            fill_height_m: scene.fill_height,
            source_capacity_m3: scene.source.capacity(),
            target_capacity_m3: scene.target.capacity(),
        },
        files: Files {
            particles: "particles.lqp".into(),
            poses: "poses.json".into(),
            ply: cfg.export_ply.then(|| "ply".into()),
        },
        quality: report.clone(),
    };
    let timing_path = dir.join("timing.json");
    let timing = SimTiming {
        wall_time_s: report.wall_time_s,
        threads: report.threads,
    };
    let json = serde_json::to_vec_pretty(&timing).map_err(|source| Error::Json {
        path: timing_path.clone(),
        source,
    })?;
    write_atomic(&timing_path, &json)?;
    let meta_path = dir.join("sim.json");
    let json = serde_json::to_vec_pretty(&meta).map_err(|source| Error::Json {
        path: meta_path.clone(),
        source,
    })?;
    write_atomic(&meta_path, &json)?;
    Ok(report)
}

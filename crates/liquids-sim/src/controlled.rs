//! Pours whose tilt a controller sets frame by frame, instead of a fixed trajectory (the
//! closed-loop pouring of `liquids-pour`).
//!
//! [`ControlledPour::begin`] seeds and settles the liquid as [`crate::scripted::simulate`] does and
//! records frame 0. Each [`ControlledPour::step`] takes a commanded tilt rate (deg/s), limits
//! it by [`TiltLimits`] (speed, acceleration, tilt range), and advances one output frame
//! (`1 / fps` s) with the source turning at that rate, linearly in time within the frame.
//! [`ControlledPour::finish`] writes the usual simulation directory (`sim.json` with the limits
//! in `config.control`, `poses.json` with the tilts actually taken, `particles.lqp`,
//! `volumes.csv`) plus `actions.csv`, so a trial can be re-rendered and re-scored like any
//! other simulation. The directory is staged under a temporary name until `finish`; a trial
//! that is dropped or killed leaves no directory with the final name.

use std::path::Path;
use std::sync::{Arc, RwLock};
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{FramePoses, Scene};

use crate::collider::Collider;
use crate::config::{SimConfig, SimReport, TiltLimits};
use crate::files::{Existing, Staged};
use crate::frames::FramesWriter;
use crate::pbf::{Fluid, SolverStats};
use crate::sim_dir::{write_outputs, PosesFile};
use crate::volumes::FrameVolumes;
use crate::{write_atomic, Error, Result};

/// The file of the controller's actions in a controlled simulation's directory.
pub const ACTIONS_FILE: &str = "actions.csv";

/// One frame's action: commanded and applied tilt rate, and the tilt it led to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action {
    /// The frame the action ends at (1-based: the action from frame `k - 1` to `k`).
    pub frame: usize,
    /// Time at the frame's end (s).
    pub t_s: f64,
    /// The controller's rate (deg/s).
    pub commanded_deg_s: f64,
    /// The rate taken, within the limits (deg/s).
    pub applied_deg_s: f64,
    /// Tilt at the frame's end (degrees).
    pub tilt_deg: f64,
}

/// The CSV text of `actions`.
pub fn actions_csv(actions: &[Action]) -> String {
    let mut s = String::from("frame,t_s,commanded_deg_s,applied_deg_s,tilt_deg\n");
    for a in actions {
        s.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.6}\n",
            a.frame, a.t_s, a.commanded_deg_s, a.applied_deg_s, a.tilt_deg
        ));
    }
    s
}

/// The tilt path so far: knots `(t, tilt)` joined linearly; upright before the first.
#[derive(Debug)]
struct TiltPath {
    knots: Vec<(f64, f64)>,
}

impl TiltPath {
    fn angle(&self, t: f64) -> f64 {
        let k = &self.knots;
        match k.iter().position(|&(tk, _)| tk > t) {
            Some(0) => k[0].1,
            Some(i) => {
                let ((t0, a0), (t1, a1)) = (k[i - 1], k[i]);
                a0 + (a1 - a0) * ((t - t0) / (t1 - t0))
            }
            None => k.last().map_or(0.0, |k| k.1),
        }
    }
}

/// A pour in progress, stepped one frame at a time.
pub struct ControlledPour {
    cfg: SimConfig,
    limits: TiltLimits,
    scene: Arc<Scene>,
    fluid: Fluid,
    colliders: Vec<Collider>,
    path: Arc<RwLock<TiltPath>>,
    frame: usize,
    rate: f64,
    tilt: f64,
    writer: FramesWriter,
    volumes: Vec<FrameVolumes>,
    actions: Vec<Action>,
    stats: SolverStats,
    staged: Staged,
    started: Instant,
}

impl ControlledPour {
    /// Seeds the source of `cfg.scene` (its trajectory unused), settles the liquid, and
    /// records frame 0 into a staged directory for `out` (which must not exist, or be empty).
    /// At most `cfg.frames()` frames may be recorded.
    pub fn begin(cfg: &SimConfig, limits: TiltLimits, out: &Path) -> Result<ControlledPour> {
        cfg.validate()?;
        limits.validate()?;
        crate::setup::clear_empty_output(out)?;
        let mut cfg = cfg.clone();
        cfg.control = Some(limits);
        let started = Instant::now();
        let scene = Arc::new(Scene::new(cfg.scene)?);
        let path = Arc::new(RwLock::new(TiltPath {
            knots: vec![(0.0, 0.0)],
        }));
        let (s, p) = (scene.clone(), path.clone());
        let motion: crate::collider::Motion = Arc::new(move |t| {
            let a = p.read().map(|p| p.angle(t)).unwrap_or(0.0);
            s.source_pose_at(a)
        });
        let mut colliders = crate::setup::scene_colliders(&scene);
        colliders[0] = Collider::new("source", Arc::new(scene.source.clone()), motion);
        let x0 = crate::setup::seed_particles(&scene, cfg.solver.spacing, cfg.jitter, cfg.seed);
        let mut fluid = Fluid::new(x0, cfg.solver.clone())?;
        crate::setup::settle(&mut fluid, &colliders, cfg.settle_seconds)?;
        let staged = Staged::begin(out)?;
        let writer = FramesWriter::create(
            &staged.path().join(crate::frames::PARTICLES_FILE),
            fluid.len(),
            cfg.fps as f32,
            true,
        )?;
        let mut pour = ControlledPour {
            cfg,
            limits,
            scene,
            fluid,
            colliders,
            path,
            frame: 0,
            rate: 0.0,
            tilt: 0.0,
            writer,
            volumes: Vec::new(),
            actions: Vec::new(),
            stats: SolverStats::default(),
            staged,
            started,
        };
        pour.record()?;
        Ok(pour)
    }

    fn record(&mut self) -> Result<()> {
        self.writer.write_frame(&self.fluid.x, &self.fluid.v)?;
        self.volumes.push(crate::volumes::measure(
            &self.scene,
            &self.scene.source_pose_at(self.tilt),
            &self.fluid.x,
            self.cfg.solver.spacing,
            self.frame,
            self.cfg.fps,
        ));
        Ok(())
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The configuration (with the limits in `control`).
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The last recorded frame.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// Time of the last recorded frame (s).
    pub fn time_s(&self) -> f64 {
        self.frame as f64 / self.cfg.fps
    }

    /// The source's tilt (degrees) and tilt rate (deg/s) now.
    pub fn tilt(&self) -> (f64, f64) {
        (self.tilt, self.rate)
    }

    /// The containers' poses now.
    pub fn poses(&self) -> liquids_scene::FramePoses {
        liquids_scene::FramePoses {
            frame: self.frame,
            time_s: self.time_s(),
            tilt_deg: self.tilt,
            source: self.scene.source_pose_at(self.tilt),
            target: self.scene.target_pose(),
        }
    }

    /// The particles' positions now (m, world).
    pub fn positions(&self) -> &[Vec3] {
        &self.fluid.x
    }

    /// The true volumes of the last recorded frame.
    pub fn volumes(&self) -> FrameVolumes {
        *self.volumes.last().expect("frame 0 is recorded in begin")
    }

    /// Whether the configuration's duration allows another frame.
    pub fn can_step(&self) -> bool {
        self.frame + 1 < self.cfg.frames()
    }

    /// Advances one frame with the source turning at `commanded_deg_s` (limited); returns the
    /// new frame's true volumes. Past the configuration's duration it is an error.
    pub fn step(&mut self, commanded_deg_s: f64) -> Result<FrameVolumes> {
        if !self.can_step() {
            return Err(Error::BadDuration(self.cfg.seconds));
        }
        let dt = 1.0 / self.cfg.fps;
        let (t0, t1) = (self.time_s(), (self.frame + 1) as f64 / self.cfg.fps);
        let rate = self.limits.apply(commanded_deg_s, self.rate, self.tilt, dt);
        // Arrivals at the ends of the range are exact (upright is 0, not a rounding off it).
        let max = self.limits.max_tilt_deg;
        let tilt = if rate <= -self.tilt / dt {
            0.0
        } else if rate >= (max - self.tilt) / dt {
            max
        } else {
            (self.tilt + rate * dt).clamp(0.0, max)
        };
        if let Ok(mut p) = self.path.write() {
            p.knots.push((t1, tilt));
        }
        self.fluid
            .advance(&self.colliders, t0, t1, Some(&mut self.stats))
            .map_err(|e| Error::BlowUpInFrame {
                frame: self.frame + 1,
                source: Box::new(e),
            })?;
        self.frame += 1;
        self.rate = rate;
        self.tilt = tilt;
        self.actions.push(Action {
            frame: self.frame,
            t_s: t1,
            commanded_deg_s,
            applied_deg_s: rate,
            tilt_deg: tilt,
        });
        self.record()?;
        Ok(self.volumes())
    }

    /// Writes the simulation directory and moves it into place; returns its quality figures.
    pub fn finish(self) -> Result<SimReport> {
        let ControlledPour {
            mut cfg,
            scene,
            fluid,
            writer,
            volumes,
            actions,
            stats,
            staged,
            started,
            frame,
            ..
        } = self;
        let dir = staged.path().to_path_buf();
        let result = (|| {
            writer.finish()?;
            let frames = frame + 1;
            // The recorded duration: what was stepped.
            cfg.seconds = frames as f64 / cfg.fps;
            // Upright at frame 0, then the tilt each action reached.
            let tilts: Vec<f64> = std::iter::once(0.0)
                .chain(actions.iter().map(|a| a.tilt_deg))
                .collect();
            let end_pose = scene.source_pose_at(tilts[tilts.len() - 1]);
            let report = crate::setup::report(&scene, &fluid, &stats, frames, &end_pose, started);
            let poses = PosesFile {
                fps: cfg.fps,
                frames: tilts
                    .iter()
                    .enumerate()
                    .map(|(k, &a)| FramePoses {
                        frame: k,
                        time_s: k as f64 / cfg.fps,
                        tilt_deg: a,
                        source: scene.source_pose_at(a),
                        target: scene.target_pose(),
                    })
                    .collect(),
            };
            let geometry = crate::setup::geometry(&scene);
            write_atomic(&dir.join(ACTIONS_FILE), actions_csv(&actions).as_bytes())?;
            crate::volumes::write(&dir, &volumes)?;
            write_outputs(&dir, &cfg, &poses, geometry, &report)?;
            Ok(report)
        })();
        staged.finish(result, Existing::ReplaceEmpty)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limits_bound_speed_acceleration_and_range() {
        let l = TiltLimits {
            max_speed_deg_s: 30.0,
            max_accel_deg_s2: 60.0,
            max_tilt_deg: 120.0,
        };
        let dt = 0.1;
        // Acceleration: from rest, at most 6 deg/s after a frame of 0.1 s.
        assert!((l.apply(100.0, 0.0, 10.0, dt) - 6.0).abs() < 1e-12);
        // Speed.
        assert!((l.apply(100.0, 29.0, 10.0, dt) - 30.0).abs() < 1e-12);
        assert!((l.apply(-100.0, -29.0, 60.0, dt) + 30.0).abs() < 1e-12);
        // Braking: 30 deg/s needs 7.5 degrees to stop at 60 deg/s^2; at 5 from upright the
        // rate is cut to sqrt(2 x 60 x 5), within the frame's 6 deg/s of deceleration.
        assert!((l.apply(-30.0, -30.0, 5.0, dt) + 600f64.sqrt()).abs() < 1e-12);
        // Never past upright, nor the largest tilt.
        assert!((l.apply(-30.0, -12.0, 1.0, dt) + 10.0).abs() < 1e-12);
        assert!((l.apply(30.0, 12.0, 119.0, dt) - 10.0).abs() < 1e-12);
        // A non-finite command is a stop (within the acceleration limit).
        assert!((l.apply(f64::NAN, 10.0, 50.0, dt) - 4.0).abs() < 1e-12);
        assert!(TiltLimits {
            max_tilt_deg: 200.0,
            ..l
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_tilt_path_interpolates_its_knots() {
        let p = TiltPath {
            knots: vec![(0.0, 0.0), (0.1, 1.0), (0.2, 3.0)],
        };
        assert_eq!(p.angle(-1.0), 0.0);
        assert!((p.angle(0.05) - 0.5).abs() < 1e-12);
        assert!((p.angle(0.15) - 2.0).abs() < 1e-12);
        assert_eq!(p.angle(5.0), 3.0);
    }
}

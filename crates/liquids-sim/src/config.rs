//! What determines a simulation's bytes ([`SimConfig`], its [`Preset`]s) and the quality
//! figures it reports ([`SimReport`]).

use serde::{Deserialize, Serialize};

use liquids_scene::SceneConfig;

use crate::pbf::SolverConfig;
use crate::{Error, Result};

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
    /// Set when a controller turned the source frame by frame ([`crate::controlled`]) within
    /// these limits, instead of `scene.trajectory`: the tilts taken are in `poses.json` and
    /// `actions.csv`. Absent for a fixed trajectory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<TiltLimits>,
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
            control: None,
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

/// What the source's motion may do: a robot's wrist, or the paper's pours (which turn at
/// 9-20 deg/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltLimits {
    /// Largest tilt speed (deg/s), either way.
    pub max_speed_deg_s: f64,
    /// Largest change of tilt speed (deg/s^2).
    pub max_accel_deg_s2: f64,
    /// Largest tilt (degrees; 0 upright, 90 on its side).
    pub max_tilt_deg: f64,
}

impl Default for TiltLimits {
    fn default() -> Self {
        TiltLimits {
            max_speed_deg_s: 30.0,
            max_accel_deg_s2: 90.0,
            max_tilt_deg: 150.0,
        }
    }
}

impl TiltLimits {
    /// Checks that every limit is positive and finite (the tilt at most 180 degrees).
    pub fn validate(&self) -> Result<()> {
        for (v, name) in [
            (self.max_speed_deg_s, "max_speed_deg_s"),
            (self.max_accel_deg_s2, "max_accel_deg_s2"),
            (self.max_tilt_deg, "max_tilt_deg"),
        ] {
            if !(v.is_finite() && v > 0.0) || (name == "max_tilt_deg" && v > 180.0) {
                return Err(Error::BadParameter { name, value: v });
            }
        }
        Ok(())
    }

    /// The rate (deg/s) the source turns at over the next `dt` s, given the commanded rate, the
    /// current rate and tilt: within the speed limit; braking ahead of upright and of
    /// `max_tilt_deg` (at most `sqrt(2 a d)` at distance `d`); within the acceleration limit;
    /// and never beyond either end. The acceleration limit holds on every frame but the one
    /// that arrives at an end, which covers the remaining distance (under one frame of
    /// braking) within the frame.
    pub fn apply(&self, commanded: f64, rate: f64, tilt: f64, dt: f64) -> f64 {
        let c = if commanded.is_finite() {
            commanded
        } else {
            0.0
        };
        let a = self.max_accel_deg_s2;
        let dv = a * dt;
        let (down, up) = (tilt.max(0.0), (self.max_tilt_deg - tilt).max(0.0));
        let r = c
            .clamp(-self.max_speed_deg_s, self.max_speed_deg_s)
            .clamp(-(2.0 * a * down).sqrt(), (2.0 * a * up).sqrt())
            .clamp(rate - dv, rate + dv);
        r.clamp(-down / dt, up / dt)
    }
}

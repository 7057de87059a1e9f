//! One pouring trial: a controlled simulation, the controller in the loop on a volume
//! estimate, then the settled truth.
//!
//! ```text
//! DIR/
//!   sim/          the controlled simulation (a simulation directory: liquids_sim::controlled)
//!   series.csv    per frame: t_s, tilt_deg, rate_deg_s, estimate_ml, truth_ml, phase
//!   pour.json     the result (PourResult); written last, so its presence marks a finished trial
//! ```
//!
//! A trial whose `pour.json` exists with the same settings is finished and is not redone; one
//! killed before that is redone from the start (its simulation is staged and never counts).

use std::path::Path;

use liquids_scene::{Scene, SceneConfig};
use liquids_sim::controlled::{ControlledPour, TiltLimits};
use liquids_sim::{Preset, SimConfig};
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, ControllerConfig, Phase, Plant};
use crate::{Error, Result};

/// Where the volume estimate comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The true volume in the target (the controller alone).
    Oracle,
    /// A network's perception of the rendered frames and a volume model.
    Perception,
}

/// Everything that determines a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialConfig {
    /// Source, target and fill (the trajectory is unused: the controller tilts).
    pub scene: SceneConfig,
    /// The solver's preset.
    pub preset: Preset,
    /// The amount requested in the target (ml).
    pub target_ml: f64,
    /// Seed of the initial particles.
    pub seed: u64,
    /// Limits of the source's motion.
    pub limits: TiltLimits,
    /// The controller's settings.
    pub controller: ControllerConfig,
    /// Once upright, the liquid settles this long (s) before the poured amount is read.
    pub settle_after_s: f64,
    /// Longest trial (s): a pour not back upright by then is stopped and reported as such.
    pub max_seconds: f64,
    /// Where the estimate comes from.
    pub mode: Mode,
}

impl TrialConfig {
    /// A trial of `target_ml` from `scene` at `preset`, with the default limits and controller.
    pub fn new(scene: SceneConfig, preset: Preset, target_ml: f64, mode: Mode) -> TrialConfig {
        TrialConfig {
            scene,
            preset,
            target_ml,
            seed: 0,
            limits: TiltLimits::default(),
            controller: ControllerConfig::default(),
            settle_after_s: 1.0,
            max_seconds: 20.0,
            mode,
        }
    }

    /// The simulation the trial steps: the preset's, for at most `max_seconds`.
    pub fn sim_config(&self) -> SimConfig {
        let mut sim = SimConfig::new(self.scene, self.preset);
        sim.seconds = self.max_seconds;
        sim.seed = self.seed;
        sim
    }

    /// The source's content at the start (ml): fill times its brimful volume.
    pub fn content_ml(&self) -> Result<f64> {
        let scene = Scene::new(self.scene)?;
        Ok(self.scene.fill * scene.source.capacity() * 1e6)
    }

    /// Refuses a request that is not positive or above the source's content, and bad limits.
    pub fn validate(&self) -> Result<()> {
        let content = self.content_ml()?;
        if !(self.target_ml.is_finite() && self.target_ml > 0.0 && self.target_ml <= content) {
            return Err(Error::Request(format!(
                "--target-ml {}: the request must be above 0 and at most the source's content, \
                 {content:.0} ml ({} filled to {:.0} %)",
                self.target_ml,
                self.scene.source,
                100.0 * self.scene.fill
            )));
        }
        self.limits.validate()?;
        for (v, name) in [
            (self.settle_after_s, "settle_after_s"),
            (self.max_seconds, "max_seconds"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Request(format!("{name} = {v}: must be >= 0")));
            }
        }
        Ok(())
    }
}

/// The result of a trial (`pour.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PourResult {
    /// Requested (ml).
    pub target_ml: f64,
    /// In the target once the liquid has settled, the truth (ml).
    pub poured_ml: f64,
    /// The estimate at that time (ml).
    pub estimated_ml: f64,
    /// On the table, in flight or on a container's outside at that time (ml).
    pub spilled_ml: f64,
    /// `poured_ml - target_ml` (ml).
    pub error_ml: f64,
    /// When the controller began the return (s; `None`: it never did).
    pub stopped_at_s: Option<f64>,
    /// When the source was upright again (s; `None`: not within `max_seconds`).
    pub upright_at_s: Option<f64>,
    /// Frames simulated.
    pub frames: usize,
    /// `oracle` or `perception`.
    pub mode: Mode,
    /// The settings.
    pub settings: TrialConfig,
}

const SERIES_HEADER: &str = "frame,t_s,tilt_deg,rate_deg_s,estimate_ml,truth_ml,phase\n";

/// The tilt (degrees) at which the liquid in the source first reaches its lip: the smallest
/// tilt at which the cavity below the horizontal plane through the lip holds less than the
/// liquid. Both are counted on a lattice of `spacing` (m) filling the brimful cavity, the
/// liquid being the lattice points below the fill height; tilts in steps of 0.25 degrees.
pub fn spill_tilt_deg(scene: &Scene, spacing: f32) -> f64 {
    let points = liquids_sim::pour::cavity_lattice(scene, spacing, scene.source.cavity.z_spill);
    let liquid = points.iter().filter(|p| p.z < scene.fill_height).count();
    (0..=720)
        .map(|q| q as f64 * 0.25)
        .find(|&tilt| {
            let pose = scene.source_pose_at(tilt);
            let below = points
                .iter()
                .filter(|p| pose.apply(**p).z < scene.pivot.z)
                .count();
            below < liquid
        })
        .unwrap_or(180.0)
}

/// The oracle estimate: the true volume in the target now.
pub fn oracle(pour: &ControlledPour) -> Result<f64> {
    Ok(pour.volumes().target_ml)
}

/// Runs the trial `cfg` into `out`, the estimate from `estimate` (called once per frame with
/// the pour in progress); returns the finished result (from `out/pour.json` if the same trial
/// already finished there).
pub fn run(
    cfg: &TrialConfig,
    out: &Path,
    estimate: &mut dyn FnMut(&ControlledPour) -> Result<f64>,
) -> Result<PourResult> {
    cfg.validate()?;
    let result_path = out.join("pour.json");
    if let Ok(text) = std::fs::read_to_string(&result_path) {
        let done: PourResult = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: result_path.clone(),
            what: e.to_string(),
        })?;
        if &done.settings == cfg {
            return Ok(done);
        }
        return Err(Error::Request(format!(
            "{} holds a trial with other settings; use another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let sim_dir = out.join("sim");
    if sim_dir.exists() {
        // A trial killed after its simulation but before its result: redone from the start.
        std::fs::remove_dir_all(&sim_dir).map_err(|e| Error::io(&sim_dir, e))?;
    }
    let sim = cfg.sim_config();
    let mut pour = ControlledPour::begin(&sim, cfg.limits, &sim_dir)?;
    let scene = pour.scene();
    // The truth counts liquid once it is inside the target's cavity, below its brim: the fall
    // that matters is from the lip to the brim.
    let drop = (scene.pivot.z - scene.target.cavity.z_spill).max(0.0) as f64;
    let plant = Plant {
        max_speed_deg_s: cfg.limits.max_speed_deg_s,
        max_accel_deg_s2: cfg.limits.max_accel_deg_s2,
        fall_s: (2.0 * drop / sim.solver.gravity as f64).sqrt(),
        spill_tilt_deg: spill_tilt_deg(scene, sim.solver.spacing),
    };
    let mut controller = Controller::new(cfg.controller, plant, cfg.target_ml);
    let mut series = String::from(SERIES_HEADER);
    let mut upright_at = None;
    let mut row = |pour: &ControlledPour, est: f64, phase: Phase| {
        let (tilt, rate) = pour.tilt();
        let phase = match phase {
            Phase::Approach => "approach",
            Phase::Pour => "pour",
            Phase::Return => "return",
        };
        series.push_str(&format!(
            "{},{:.6},{:.4},{:.4},{:.3},{:.3},{phase}\n",
            pour.frame(),
            pour.time_s(),
            tilt,
            rate,
            est,
            pour.volumes().target_ml
        ));
    };
    let mut est = estimate(&pour)?;
    loop {
        let (tilt, rate) = pour.tilt();
        let cmd = if upright_at.is_some() {
            0.0
        } else {
            controller.command(pour.time_s(), est, tilt, rate)
        };
        row(&pour, est, controller.phase());
        if let Some(t) = upright_at {
            if pour.time_s() >= t + cfg.settle_after_s - 1e-9 {
                break;
            }
        }
        if !pour.can_step() {
            break;
        }
        pour.step(cmd)?;
        est = estimate(&pour)?;
        if upright_at.is_none() && controller.phase() == Phase::Return && pour.tilt().0 == 0.0 {
            upright_at = Some(pour.time_s());
        }
    }
    let v = pour.volumes();
    let frames = pour.frame() + 1;
    pour.finish()?;
    let result = PourResult {
        target_ml: cfg.target_ml,
        poured_ml: v.target_ml,
        estimated_ml: est,
        spilled_ml: v.table_ml + v.elsewhere_ml,
        error_ml: v.target_ml - cfg.target_ml,
        stopped_at_s: controller.stopped_at_s(),
        upright_at_s: upright_at,
        frames,
        mode: cfg.mode,
        settings: cfg.clone(),
    };
    crate::write_atomic(&out.join("series.csv"), series.as_bytes())?;
    let json = serde_json::to_vec_pretty(&result).map_err(|e| Error::Format {
        path: result_path.clone(),
        what: e.to_string(),
    })?;
    crate::write_atomic(&result_path, &json)?;
    Ok(result)
}

//! One pouring trial: a controlled simulation, the controller in the loop on a volume
//! estimate, then the settled truth.
//!
//! ```text
//! DIR/
//!   sim/          the controlled simulation (a simulation directory: liquids_sim::controlled)
//!   series.csv    per frame: t_s, tilt_deg, rate_deg_s, estimate_ml, truth_ml, phase
//!   pour.mp4      perception trials: RGB | liquid heatmap | the estimate, truth and request
//!                 over time (PNG frames in pour/ without ffmpeg)
//!   pour.json     the result (PourResult); written last, so its presence marks a finished trial
//! ```
//!
//! A trial whose `pour.json` exists with the same settings is finished and is not redone; one
//! killed before that is redone from the start (its simulation is staged and never counts).

use std::path::{Path, PathBuf};
use std::time::Instant;

use liquids_scene::{Scene, SceneConfig};
use liquids_sim::config::TiltLimits;
use liquids_sim::controlled::ControlledPour;
use liquids_sim::{Preset, SimConfig};
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, ControllerConfig, Phase, Plant};
use crate::estimator::{Estimator, PerceptionTiming};
use crate::perception::FilterConfig;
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

impl Mode {
    /// Its name, as in `pour.json`: `oracle`, `perception`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Oracle => "oracle",
            Mode::Perception => "perception",
        }
    }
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
    /// Perception's settings (perception mode only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perception: Option<PerceptionSettings>,
}

/// What a perception trial watches with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptionSettings {
    /// The tracking network's checkpoint (weights file).
    pub checkpoint: PathBuf,
    /// The volume model's directory.
    pub volume_model: PathBuf,
    /// The view rendered.
    pub view: liquids_render::View,
    /// The estimate's filter.
    pub filter: FilterConfig,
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
            perception: None,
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
        if (self.mode == Mode::Perception) != self.perception.is_some() {
            return Err(Error::Request(
                "perception settings are for perception mode, and perception mode needs them"
                    .into(),
            ));
        }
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
    /// Where a frame's time went (means per frame; absent in trials made before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<FrameCost>,
}

/// Seconds per frame of a trial, by stage (means over its frames).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameCost {
    /// Frames.
    pub frames: usize,
    /// The solver's step.
    pub simulate_s: f64,
    /// Perception (zero in oracle mode).
    pub perception: PerceptionTiming,
    /// The video's frame.
    pub video_s: f64,
    /// The rest: seeding and settling the liquid, the controller, writing the simulation.
    pub other_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// The oracle: the true volume in the target.
pub struct Oracle;

impl Estimator for Oracle {
    fn estimate(&mut self, pour: &ControlledPour) -> Result<f64> {
        oracle(pour)
    }
}

const SERIES_HEADER: &str = "frame,t_s,tilt_deg,rate_deg_s,estimate_ml,truth_ml,phase\n";

/// The tilt (degrees) at which the liquid in the source first reaches its lip: the smallest
/// tilt at which the cavity below the horizontal plane through the lip holds less than the
/// liquid. Both are counted on a lattice of `spacing` (m) filling the brimful cavity, the
/// liquid being the lattice points below the fill height; tilts in steps of 0.25 degrees.
pub fn spill_tilt_deg(scene: &Scene, spacing: f32) -> f64 {
    let points = liquids_sim::setup::cavity_lattice(scene, spacing, scene.source.cavity.z_spill);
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

/// The finished trial in `out` with the settings `cfg`, if there is one; an error if `out`
/// holds a finished trial of other settings.
pub fn finished(cfg: &TrialConfig, out: &Path) -> Result<Option<PourResult>> {
    let result_path = out.join("pour.json");
    let Ok(text) = std::fs::read_to_string(&result_path) else {
        return Ok(None);
    };
    let done: PourResult = serde_json::from_str(&text).map_err(|e| Error::Format {
        path: result_path.clone(),
        what: e.to_string(),
    })?;
    if &done.settings == cfg {
        return Ok(Some(done));
    }
    Err(Error::Request(format!(
        "{} holds a trial with other settings; use another --out",
        out.display()
    )))
}

/// Runs the trial `cfg` into `out`, the estimate from `estimator` (asked once per frame with
/// the pour in progress); returns the finished result (from `out/pour.json` if the same trial
/// already finished there).
pub fn run(cfg: &TrialConfig, out: &Path, estimator: &mut dyn Estimator) -> Result<PourResult> {
    cfg.validate()?;
    if let Some(done) = finished(cfg, out)? {
        return Ok(done);
    }
    let result_path = out.join("pour.json");
    let started = Instant::now();
    let mut simulate_s = 0.0;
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
    let mut est = estimator.estimate(&pour)?;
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
        let t = Instant::now();
        pour.step(cmd)?;
        simulate_s += t.elapsed().as_secs_f64();
        est = estimator.estimate(&pour)?;
        if upright_at.is_none() && controller.phase() == Phase::Return && pour.tilt().0 == 0.0 {
            upright_at = Some(pour.time_s());
        }
    }
    let v = pour.volumes();
    let frames = pour.frame() + 1;
    pour.finish()?;
    estimator.finish(out)?;
    let (perception, video_s) = estimator.spent();
    let total_s = started.elapsed().as_secs_f64();
    let n = frames as f64;
    let cost = FrameCost {
        frames,
        simulate_s: simulate_s / n,
        perception: perception.scaled(1.0 / n),
        video_s: video_s / n,
        other_s: (total_s - simulate_s - perception.total_s() - video_s).max(0.0) / n,
        total_s: total_s / n,
    };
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
        cost: Some(cost),
    };
    crate::write_atomic(&out.join("series.csv"), series.as_bytes())?;
    let json = serde_json::to_vec_pretty(&result).map_err(|e| Error::Format {
        path: result_path.clone(),
        what: e.to_string(),
    })?;
    crate::write_atomic(&result_path, &json)?;
    Ok(result)
}

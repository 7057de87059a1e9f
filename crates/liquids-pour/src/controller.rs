//! The pouring controller: it tilts the source, regulates the flow into the target from the
//! volume estimate, and returns upright when the liquid already in the target, plus what is in
//! flight and what will still cross the lip while the source turns back, reaches the request.
//!
//! Three phases:
//! 1. **Approach**: tilt at the speed limit towards the tilt at which the liquid reaches the
//!    lip (from the source's geometry and fill, [`Plant::spill_tilt_deg`]), braking so as to
//!    be at `approach_deg_s` (the paper's slow pour, 9 deg/s) `approach_margin_deg` before
//!    it, then on at that speed until the estimate shows liquid arriving (`detect_ml` in the
//!    target): a first gush from a full source is then a slow one.
//! 2. **Pour**: the flow `q` (ml/s, the estimate's slope over `flow_window_s`) is driven
//!    towards `q* = clamp((V* - V) / tau_s, min_flow_ml_s, max_flow_ml_s)` by a proportional
//!    law on the tilt rate, `rate = gain (q* - q)`: fast while far from the request, slow near
//!    it, so that little is in flight when the source turns back.
//! 3. **Return**: upright at the speed limit (the simulation brakes within the limits). It
//!    starts when `V + q (t_fall + t_stop / 2) >= V*`: the liquid in flight lands within the
//!    fall time `t_fall = sqrt(2 h / g)` from the lip to the target's brim (where the
//!    volume in the target counts it), and the flow over
//!    the lip falls about linearly to 0 over `t_stop`, the time to brake from the present rate
//!    and turn back by what is left of `cutoff_deg` below the largest tilt so far (a source
//!    already turning back has done part of it).

use serde::{Deserialize, Serialize};

/// The controller's settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Liquid in the target (ml) that ends the approach.
    pub detect_ml: f64,
    /// Tilt speed of the approach's last part, near the lip (deg/s).
    pub approach_deg_s: f64,
    /// How far before the spill tilt the approach is down to `approach_deg_s` (degrees).
    pub approach_margin_deg: f64,
    /// Time over which the estimate's slope gives the flow (s).
    pub flow_window_s: f64,
    /// Time constant of the flow set-point: `q* = (V* - V) / tau_s` (s).
    pub tau_s: f64,
    /// Smallest flow set-point (ml/s).
    pub min_flow_ml_s: f64,
    /// Largest flow set-point (ml/s).
    pub max_flow_ml_s: f64,
    /// Tilt rate per unit of flow error ((deg/s) per (ml/s)).
    pub gain_deg_per_ml: f64,
    /// How far back (degrees) the source turns before the flow over its lip stops.
    pub cutoff_deg: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            detect_ml: 1.0,
            approach_deg_s: 9.0,
            approach_margin_deg: 5.0,
            flow_window_s: 0.2,
            tau_s: 1.0,
            min_flow_ml_s: 10.0,
            max_flow_ml_s: 80.0,
            gain_deg_per_ml: 0.3,
            cutoff_deg: 6.0,
        }
    }
}

/// The phase the controller is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// Tilting until liquid arrives.
    Approach,
    /// Regulating the flow.
    Pour,
    /// Turning back upright.
    Return,
}

/// What the controller knows of the motion and the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plant {
    /// Speed limit (deg/s).
    pub max_speed_deg_s: f64,
    /// Acceleration limit (deg/s^2).
    pub max_accel_deg_s2: f64,
    /// Fall time from the lip to the target's brim (s).
    pub fall_s: f64,
    /// The tilt at which the liquid first reaches the lip (degrees).
    pub spill_tilt_deg: f64,
}

/// A controller for one pour.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    plant: Plant,
    target_ml: f64,
    phase: Phase,
    history: Vec<(f64, f64)>,
    stopped_at_s: Option<f64>,
    peak_tilt_deg: f64,
}

impl Controller {
    /// A controller pouring `target_ml`.
    pub fn new(cfg: ControllerConfig, plant: Plant, target_ml: f64) -> Controller {
        Controller {
            cfg,
            plant,
            target_ml,
            phase: Phase::Approach,
            history: Vec::new(),
            stopped_at_s: None,
            peak_tilt_deg: 0.0,
        }
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// When the return began (s), once it has.
    pub fn stopped_at_s(&self) -> Option<f64> {
        self.stopped_at_s
    }

    /// The flow (ml/s): the estimate's slope over the window, 0 before there is one.
    pub fn flow_ml_s(&self) -> f64 {
        let Some(&(t1, v1)) = self.history.last() else {
            return 0.0;
        };
        let from = t1 - self.cfg.flow_window_s;
        match self.history.iter().find(|(t, _)| *t >= from - 1e-9) {
            Some(&(t0, v0)) if t1 > t0 => (v1 - v0) / (t1 - t0),
            _ => 0.0,
        }
    }

    /// The tilt rate (deg/s) to command, given the time `t_s`, the estimate `estimate_ml` of
    /// the liquid in the target, and the present tilt and tilt rate (degrees, deg/s).
    pub fn command(&mut self, t_s: f64, estimate_ml: f64, tilt_deg: f64, rate_deg_s: f64) -> f64 {
        self.history.push((t_s, estimate_ml));
        self.peak_tilt_deg = self.peak_tilt_deg.max(tilt_deg);
        let q = self.flow_ml_s().max(0.0);
        if self.phase == Phase::Approach && estimate_ml >= self.cfg.detect_ml {
            self.phase = Phase::Pour;
        }
        if self.phase != Phase::Return {
            let brake = rate_deg_s.max(0.0) / self.plant.max_accel_deg_s2;
            let back = (self.cfg.cutoff_deg - (self.peak_tilt_deg - tilt_deg)).max(0.0);
            let t_stop = brake + back / self.plant.max_speed_deg_s;
            let predicted = estimate_ml + q * (self.plant.fall_s + 0.5 * t_stop);
            if predicted >= self.target_ml {
                self.phase = Phase::Return;
                self.stopped_at_s = Some(t_s);
            }
        }
        match self.phase {
            Phase::Approach => {
                let (v, slow, a) = (
                    self.plant.max_speed_deg_s,
                    self.cfg.approach_deg_s.min(self.plant.max_speed_deg_s),
                    self.plant.max_accel_deg_s2,
                );
                let brake = (rate_deg_s.max(slow).powi(2) - slow * slow) / (2.0 * a);
                if tilt_deg + brake < self.plant.spill_tilt_deg - self.cfg.approach_margin_deg {
                    v
                } else {
                    slow
                }
            }
            Phase::Pour => {
                let set = ((self.target_ml - estimate_ml) / self.cfg.tau_s)
                    .clamp(self.cfg.min_flow_ml_s, self.cfg.max_flow_ml_s);
                (self.cfg.gain_deg_per_ml * (set - q))
                    .clamp(-self.plant.max_speed_deg_s, self.plant.max_speed_deg_s)
            }
            Phase::Return => -self.plant.max_speed_deg_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> Plant {
        Plant {
            max_speed_deg_s: 30.0,
            max_accel_deg_s2: 90.0,
            fall_s: 0.15,
            spill_tilt_deg: 60.0,
        }
    }

    #[test]
    fn the_phases_follow_the_estimate() {
        let mut c = Controller::new(ControllerConfig::default(), plant(), 100.0);
        assert_eq!(c.command(0.0, 0.0, 0.0, 0.0), 30.0);
        assert_eq!(c.phase(), Phase::Approach);
        // Braking from 30 to 9 deg/s takes 4.55 degrees at 90 deg/s^2: slow from 50.45 on
        // (the spill tilt 60, less the margin 5).
        let mut a = c.clone();
        assert_eq!(a.command(0.0, 0.0, 50.0, 30.0), 30.0);
        assert_eq!(a.command(0.0, 0.0, 50.5, 30.0), 9.0);
        assert_eq!(a.command(0.0, 0.0, 58.0, 9.0), 9.0);
        // Liquid arrives at 20 ml/s: pouring, the set-point far above the flow, so tilt on.
        let mut t = 0.0;
        let mut v = 0.0;
        let mut rate = 0.0;
        while v < 20.0 {
            t += 1.0 / 30.0;
            v += 20.0 / 30.0;
            rate = c.command(t, v, 50.0, rate);
        }
        assert_eq!(c.phase(), Phase::Pour);
        assert!((c.flow_ml_s() - 20.0).abs() < 1e-6, "{}", c.flow_ml_s());
        assert!(rate > 0.0);
        // Near the request the prediction turns it back, and it stays back.
        while c.phase() != Phase::Return {
            t += 1.0 / 30.0;
            v += 20.0 / 30.0;
            c.command(t, v, 50.0, 0.0);
        }
        let stop = c.stopped_at_s().unwrap();
        // 100 - 20 x (0.15 + 0.1) = 95 ml: stopped as the estimate passed it.
        assert!((v - 95.0).abs() < 1.0, "stopped at {v} ml, t = {stop}");
        assert_eq!(c.command(t + 0.1, 0.0, 45.0, -30.0), -30.0);
    }
}

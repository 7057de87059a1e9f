//! Where a trial's estimate of the liquid in the target comes from, frame by frame: the
//! [`Estimator`] a trial asks (the oracle in [`crate::trial`], perception in
//! [`crate::perception`]), and the time perception spent.

use std::path::Path;

use liquids_sim::controlled::ControlledPour;
use serde::{Deserialize, Serialize};

use crate::Result;

/// Where the estimate comes from, frame by frame.
pub trait Estimator {
    /// The estimate (ml in the target) at the pour's last frame.
    fn estimate(&mut self, pour: &ControlledPour) -> Result<f64>;
    /// Seconds spent so far, by stage: perception's and the video's.
    fn spent(&self) -> (PerceptionTiming, f64) {
        (PerceptionTiming::default(), 0.0)
    }
    /// After the last frame, before the result is written: what the estimator writes into
    /// the trial's directory `out` (a video).
    fn finish(&mut self, _out: &Path) -> Result<()> {
        Ok(())
    }
}

/// Seconds one frame of perception took, by stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerceptionTiming {
    /// The liquid's surface and BVH.
    pub surface_s: f64,
    /// The colour image.
    pub rgb_s: f64,
    /// Labels and depth.
    pub labels_s: f64,
    /// The network's step.
    pub network_s: f64,
    /// Features and the volume model.
    pub estimate_s: f64,
}

impl PerceptionTiming {
    fn stages_mut(&mut self) -> [&mut f64; 5] {
        [
            &mut self.surface_s,
            &mut self.rgb_s,
            &mut self.labels_s,
            &mut self.network_s,
            &mut self.estimate_s,
        ]
    }

    /// Adds `o`'s seconds.
    pub fn add(&mut self, o: &PerceptionTiming) {
        let mut o = *o;
        for (a, b) in self.stages_mut().into_iter().zip(o.stages_mut()) {
            *a += *b;
        }
    }

    /// Every stage's seconds times `f`.
    pub fn scaled(mut self, f: f64) -> PerceptionTiming {
        for v in self.stages_mut() {
            *v *= f;
        }
        self
    }

    /// All stages' seconds.
    pub fn total_s(&self) -> f64 {
        self.surface_s + self.rgb_s + self.labels_s + self.network_s + self.estimate_s
    }
}

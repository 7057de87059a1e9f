//! A training run's configuration: everything a run depends on ([`TrainConfig`]), the
//! paper's defaults, the learning-rate schedule and the LSTM-CNN's start.

use std::path::PathBuf;

use liquids_data::reader::Input;
use liquids_data::Target;
use liquids_data::{Augment, Experiment};
use serde::{Deserialize, Serialize};

use crate::loss::LossWeights;
use crate::model::{ModelKind, NetConfig};
use crate::{Error, Result};

/// The reader input and target of `task`: what the network sees, and the truth it learns.
pub fn task_io(task: Target) -> (Input, Target) {
    (Input::of(task), task.truth())
}

/// Everything a training run depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The network.
    pub net: NetConfig,
    /// The task.
    pub task: Target,
    /// The dataset directory.
    pub dataset: PathBuf,
    /// Experiment whose training part is used.
    pub split: Experiment,
    /// Crop size for crop pre-training (160 in the paper), or full frames.
    pub crop: Option<u32>,
    /// Weights to start from (a checkpoint file or a run directory's latest), by name where
    /// the shapes agree (e.g. the LSTM-CNN's trunk from a CNN).
    pub init: Option<PathBuf>,
    /// Iterations.
    pub iterations: usize,
    /// Items per iteration (frames, windows or sequences).
    pub batch: usize,
    /// LSTM unroll length (frames per sequence).
    pub unroll: usize,
    /// Truncated back-propagation: the unroll is trained in chunks of this many frames, the
    /// state carried (detached) between them, one Adam step per chunk.
    pub bptt: usize,
    /// Adam learning rate (the peak, with a schedule).
    pub lr: f64,
    /// How the learning rate changes over the run.
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// The trunk's learning rate as a fraction of `lr`, in [0, 1] (1: one rate for every
    /// layer, the paper's). A network that starts from another's trained trunk and adds new
    /// layers (the MF-CNN's fusion, the LSTM) can fine-tune the trunk more gently than the new
    /// layers learn; at 0 the trunk is frozen, and its backward pass is not computed.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub trunk_lr: f64,
    /// How an LSTM-CNN started from a CNN (`init`) gets the layers the CNN does not have:
    /// drawn at random, or fitted to the CNN's head ([`crate::distil`]).
    #[serde(default, skip_serializing_if = "LstmStart::is_random")]
    pub lstm_start: LstmStart,
    /// Each training sequence rendered without liquid (a negative) is in the training part
    /// this many times (1: once, the paper's). The networks' false alarms on pours without
    /// liquid (the liquid they expect under a tilted container) are learnt from these few
    /// sequences (a tenth of the part at the dataset's `negative_share` 0.1); repeating them
    /// weights them as that many sequences without drawing new ones. No preset repeats them:
    /// 3 times left the false alarms where they were (BENCHMARKS.md, "What moves held-out F1").
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub negative_repeat: usize,
    /// Loss weights.
    pub loss: LossWeights,
    /// Augmentation of the training items (a mirror, a colour jitter; off: the paper's).
    #[serde(default)]
    pub augment: Augment,
    /// Seed of the initial weights, the data order, the crops and the augmentation.
    pub seed: u64,
    /// A checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
    /// Decoding threads.
    pub workers: usize,
    /// Score the network on a fixed subset of the split's test part every this many
    /// iterations (and at the end), into `metrics.jsonl` (`heldout_loss`, `heldout_f1`); the
    /// scoring itself is the caller's ([`train_observed`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_every: Option<usize>,
}

/// 1, the default of the fields that are left out of a config when they hold it.
fn one<T: From<u8>>() -> T {
    T::from(1)
}

fn is_one<T: From<u8> + PartialEq>(v: &T) -> bool {
    *v == T::from(1)
}

/// The learning rate over a run of `T` iterations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// `lr` throughout (the paper's).
    #[default]
    Constant,
    /// Cosine decay from `lr` at the first iteration to 0 after the last: iteration `t`
    /// (from 0) uses `lr (1 + cos(pi t / T)) / 2`.
    Cosine,
}

/// How an LSTM-CNN started from a CNN gets its LSTM and the 1x1 layer after it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LstmStart {
    /// Drawn at random (seeded); only the trunk and the deconvolution come from the CNN.
    #[default]
    Random,
    /// Fitted to the CNN's two 1x1 layers on training frames, the recurrent paths closed:
    /// the LSTM-CNN starts as a 20-unit approximation of its CNN ([`crate::distil`]).
    Distil,
}

liquids_scene::cli_names!(LstmStart, "LSTM start", { Random => "random", Distil => "distil" });

impl LstmStart {
    /// Both.
    pub const ALL: [LstmStart; 2] = [LstmStart::Random, LstmStart::Distil];

    fn is_random(&self) -> bool {
        *self == LstmStart::Random
    }
}

liquids_scene::cli_names!(LrSchedule, "learning-rate schedule", { Constant => "constant", Cosine => "cosine" });

impl LrSchedule {
    /// Both.
    pub const ALL: [LrSchedule; 2] = [LrSchedule::Constant, LrSchedule::Cosine];
}

impl TrainConfig {
    /// The learning rate of iteration `t` (from 0) of the run.
    pub fn lr_at(&self, t: usize) -> f64 {
        match self.lr_schedule {
            LrSchedule::Constant => self.lr,
            LrSchedule::Cosine => {
                let x = t as f64 / self.iterations.max(1) as f64;
                self.lr * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
            }
        }
    }

    /// The paper's defaults for a model and task: batch 32 (CNN), 1 (MF-CNN, window 32),
    /// 5 (LSTM-CNN, unroll 32 for detection, 160 for tracking); tracking nets have 3 trunk
    /// layers and 4 input channels.
    pub fn paper(
        kind: ModelKind,
        task: Target,
        dataset: PathBuf,
        split: Experiment,
    ) -> TrainConfig {
        let tracking = task == Target::Tracking;
        TrainConfig {
            net: NetConfig {
                kind,
                channels: if tracking { 4 } else { 3 },
                layers: if tracking { 3 } else { 5 },
                window: 32,
            },
            task,
            dataset,
            split,
            crop: None,
            init: None,
            iterations: 61_000,
            batch: match kind {
                ModelKind::Cnn => 32,
                ModelKind::MfCnn => 1,
                ModelKind::Lstm => 5,
            },
            unroll: if task == Target::Detection { 32 } else { 160 },
            bptt: 32,
            lr: 1e-4,
            lr_schedule: LrSchedule::Constant,
            trunk_lr: 1.0,
            lstm_start: LstmStart::Random,
            negative_repeat: 1,
            loss: LossWeights::default(),
            augment: Augment::default(),
            seed: 0,
            checkpoint_every: 500,
            workers: 2,
            eval_every: None,
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        self.net.validate()?;
        self.augment.validate()?;
        let (input, _) = task_io(self.task);
        if input.channels() != self.net.channels {
            return Err(Error::Config(format!(
                "task {} takes {} input channels, the network has {}",
                self.task,
                input.channels(),
                self.net.channels
            )));
        }
        for (name, v) in [
            ("iterations", self.iterations),
            ("batch", self.batch),
            ("unroll", self.unroll),
            ("bptt", self.bptt),
            ("checkpoint_every", self.checkpoint_every),
            ("negative_repeat", self.negative_repeat),
        ] {
            if v == 0 {
                return Err(Error::Config(format!("{name} must be at least 1")));
            }
        }
        if self.eval_every == Some(0) {
            return Err(Error::Config("eval_every must be at least 1".into()));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::Config(format!("lr = {}: must be positive", self.lr)));
        }
        if self.lstm_start == LstmStart::Distil
            && (self.net.kind != ModelKind::Lstm || self.init.is_none())
        {
            return Err(Error::Config(
                "lstm_start = distil fits an LSTM-CNN to the CNN it starts from: it needs \
                 model lstm and init (a CNN's run or weights)"
                    .into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.trunk_lr) {
            return Err(Error::Config(format!(
                "trunk_lr = {}: must be in [0, 1] (a fraction of lr)",
                self.trunk_lr
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's detection config of `kind` for E1, on a dataset path that is never opened.
    fn detection_e1(kind: ModelKind) -> TrainConfig {
        TrainConfig::paper(kind, Target::Detection, PathBuf::from("d"), Experiment::E1)
    }

    #[test]
    fn a_negative_repeat_of_zero_is_refused_and_one_is_not_written() {
        let mut c = detection_e1(ModelKind::Lstm);
        c.negative_repeat = 0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("negative_repeat"));
        // Not written when 1, so the configs of runs before it read back the same.
        c.negative_repeat = 1;
        let text = serde_json::to_string(&c).unwrap();
        assert!(!text.contains("negative_repeat"));
        c.negative_repeat = 3;
        let back: TrainConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back.negative_repeat, 3);
    }

    #[test]
    fn the_cosine_schedule_falls_from_lr_to_near_zero_and_constant_stays() {
        let mut c = detection_e1(ModelKind::Cnn);
        c.iterations = 100;
        c.lr = 1e-3;
        assert_eq!(c.lr_at(0), 1e-3);
        assert_eq!(c.lr_at(99), 1e-3);
        c.lr_schedule = LrSchedule::Cosine;
        assert_eq!(c.lr_at(0), 1e-3);
        assert!((c.lr_at(50) - 0.5e-3).abs() < 1e-12);
        assert!(c.lr_at(99) > 0.0 && c.lr_at(99) < 1e-6);
        assert!((1..100).all(|t| c.lr_at(t) < c.lr_at(t - 1)));
        // Old configurations, without the field, read as constant.
        let mut v = serde_json::to_value(&c).unwrap();
        v.as_object_mut().unwrap().remove("lr_schedule");
        let back: TrainConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back.lr_schedule, LrSchedule::Constant);
    }

    #[test]
    fn a_trunk_rate_outside_zero_to_one_is_refused() {
        let mut c = detection_e1(ModelKind::Cnn);
        c.trunk_lr = 1.5;
        assert!(c.validate().unwrap_err().to_string().contains("trunk_lr"));
    }

    #[test]
    fn a_fitted_lstm_start_is_refused_without_an_lstm_started_from_a_cnn() {
        let mut c = detection_e1(ModelKind::Cnn);
        c.lstm_start = LstmStart::Distil;
        c.init = Some(PathBuf::from("cnn"));
        assert!(c.validate().unwrap_err().to_string().contains("lstm_start"));
        c.net.kind = ModelKind::Lstm;
        c.init = None;
        assert!(c.validate().unwrap_err().to_string().contains("init"));
        c.init = Some(PathBuf::from("cnn"));
        assert!(c.validate().is_ok());
        // Written only when it is not the default, so older configurations read the same.
        let text = serde_json::to_string(&c).unwrap();
        assert!(text.contains("\"lstm_start\":\"distil\""));
        c.lstm_start = LstmStart::Random;
        assert!(!serde_json::to_string(&c).unwrap().contains("lstm_start"));
    }
}

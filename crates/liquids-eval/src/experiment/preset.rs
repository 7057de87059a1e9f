//! The experiment presets: the sizes of a run (dataset, schedule, the init chain and the
//! training choices) and the training configuration of each stage.

use std::path::{Path, PathBuf};

use liquids_data::Target;
use liquids_data::{Augment, DatasetConfig, Experiment};
use liquids_nets::loss::LossWeights;
use liquids_nets::training::{LrSchedule, LstmStart, TrainConfig};
use liquids_nets::ModelKind;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Sizes of an experiment run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExperimentPreset {
    /// Name (`quick`, `paper`, ...).
    pub name: String,
    /// The dataset.
    pub dataset: DatasetConfig,
    /// Training iterations of each stage: the one place a preset sets them.
    pub iterations: Iterations,
    /// Loss weights of the detection networks (E1's and E2's, which learn visible liquid
    /// from RGB), when they differ from the paper's 1.0 on liquid and 0.1 elsewhere; the
    /// tracking networks (E3) and E4 keep the paper's.
    #[serde(default)]
    pub detection_loss: Option<LossWeights>,
    /// The paper's init chain: E1's MF-CNN and LSTM-CNN and E2's LSTM-CNN start from E1's
    /// trained CNN (every tensor whose name and shape fit: the trunk, the second 1x1 layer and
    /// the deconvolution; the MF-CNN also the first 1x1 layer, as its last frame's slice), as
    /// the paper's LSTM-CNN and full-image networks start from its CNN. E4 always starts from
    /// E1's LSTM-CNN; E3's tracking networks start at random unless `tracking_chain`.
    #[serde(default)]
    pub init_chain: bool,
    /// The same chain for tracking: E3's MF-CNN and LSTM-CNN start from E3's trained CNN
    /// (the paper trains E3's networks from random weights).
    #[serde(default)]
    pub tracking_chain: bool,
    /// CNN batch.
    pub cnn_batch: usize,
    /// MF-CNN window.
    pub window: usize,
    /// LSTM unroll of the detection networks (E1, E2; E4's with `e4_detection_unroll`), in
    /// frames per training item.
    pub detection_unroll: usize,
    /// LSTM unroll of the tracking networks (E3; E4's without `e4_detection_unroll`), in
    /// frames per training item.
    pub tracking_unroll: usize,
    /// Truncated back-propagation of the LSTM-CNNs: each unroll is trained in chunks of this
    /// many frames, the state carried between them (`None`: the unroll, at most 32). With an
    /// unroll as long as the sequences, the network is trained as it is tested, from frame 0
    /// on, fed back its own output, not for a few frames after the truth.
    #[serde(default)]
    pub bptt: Option<usize>,
    /// E4's LSTM-CNN (all liquid from RGB) trains on the detection LSTM-CNNs' items of
    /// `detection_unroll` frames (with whole-sequence unrolls: trained as it is tested, from
    /// frame 0 fed back its own output). `false`: the tracking unroll `tracking_unroll`, as
    /// the paper's E4 is a tracking network. Its iterations are `iterations.e4_lstm` either way.
    #[serde(default)]
    pub e4_detection_unroll: bool,
    /// Score each network on a fixed held-out subset every this many iterations while it
    /// trains (learning curves in `eval/<e>-<net>/curves.png`); `None`: only at the end.
    #[serde(default)]
    pub eval_every: Option<usize>,
    /// LSTM batch.
    pub lstm_batch: usize,
    /// Learning rate (the peak, with a schedule).
    pub lr: f64,
    /// Learning rate of the networks that start from another's trained weights (with the
    /// init chains: E1's MF-CNN and LSTM-CNN, E2's LSTM-CNN, E3's MF-CNN and LSTM-CNN;
    /// always E4), when it differs from `lr`: fine-tuning everything at a CNN's rate undoes
    /// what the trunk learnt. No preset sets it: freezing the trunk (`init_trunk_lr` 0) at
    /// `lr` scored higher than fine-tuning everything at a lower rate (BENCHMARKS.md and
    /// docs/history/, the standard preset's A/Bs).
    #[serde(default)]
    pub init_lr: Option<f64>,
    /// The trunk's learning rate, as a fraction of the network's own, for the networks that
    /// start from another's trained weights (the same networks as `init_lr`); `None`: 1, one
    /// rate for every layer (the paper's). At 0 their trunk is frozen: only the layers they
    /// add to it (the MF-CNN's fusion, the LSTM) and the head learn, as in fine-tuning a
    /// pre-trained backbone, and the trunk's backward pass is not computed.
    #[serde(default)]
    pub init_trunk_lr: Option<f64>,
    /// The learning rate over each run (constant: the paper's).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// How the LSTM-CNNs that start from a CNN (with the init chains: E1's, E2's, E3's) get
    /// their LSTM and the layer after it: drawn at random (the paper's), or fitted to that
    /// CNN's head so that they start as it does ([`liquids_nets::distil`]). Every preset draws
    /// them at random: the fitted start scored the same on held-out data (BENCHMARKS.md, "What
    /// moves held-out F1"); it stays for the A/B and for starts where it may pay.
    #[serde(default)]
    pub lstm_start: LstmStart,
    /// Augmentation of every network's training items (off: the paper's).
    #[serde(default)]
    pub augment: Augment,
}

/// Training iterations of each stage of an experiment, one field per stage. An iteration is one
/// batch: `cnn_batch` frames for a CNN, one window for an MF-CNN, `lstm_batch` items of the
/// unroll for an LSTM-CNN (so a longer unroll needs fewer iterations for the same frames).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Iterations {
    /// E1's CNN, whose weights start the detection chain (so it pays to train it longest).
    pub detection_cnn: usize,
    /// E1's MF-CNN.
    pub detection_mfcnn: usize,
    /// The detection LSTM-CNNs, E1's and E2's.
    pub detection_lstm: usize,
    /// E3's CNN.
    pub tracking_cnn: usize,
    /// E3's MF-CNN and LSTM-CNN.
    pub tracking: usize,
    /// E4's LSTM-CNN.
    pub e4_lstm: usize,
}

impl Iterations {
    /// `n` for every stage.
    pub fn all(n: usize) -> Iterations {
        Iterations {
            detection_cnn: n,
            detection_mfcnn: n,
            detection_lstm: n,
            tracking_cnn: n,
            tracking: n,
            e4_lstm: n,
        }
    }
}

impl ExperimentPreset {
    /// The names [`ExperimentPreset::named`] takes.
    pub const NAMES: [&'static str; 3] = ["quick", "standard", "paper"];

    /// `quick` (minutes on 2 cores), `standard` (about two hours on 2 cores) or
    /// `paper` (the paper's schedule, for a GPU cluster).
    pub fn named(name: &str) -> Result<ExperimentPreset> {
        let bad = || Error::File {
            path: PathBuf::from(name),
            what: "unknown experiment preset (valid: quick, standard, paper)".into(),
        };
        match name {
            "paper" => Ok(ExperimentPreset {
                name: "paper".into(),
                dataset: DatasetConfig::preset("paper").map_err(|_| bad())?,
                iterations: Iterations::all(61_000),
                cnn_batch: 32,
                window: 32,
                detection_unroll: 32,
                tracking_unroll: 160,
                bptt: None,
                e4_detection_unroll: false,
                eval_every: Some(1000),
                lstm_batch: 5,
                lr: 1e-4,
                detection_loss: None,
                init_chain: true,
                tracking_chain: false,
                init_lr: None,
                init_trunk_lr: None,
                lr_schedule: LrSchedule::Constant,
                lstm_start: LstmStart::Random,
                augment: Augment::default(),
            }),
            "quick" => Ok(ExperimentPreset {
                name: "quick".into(),
                dataset: DatasetConfig::preset("quick").map_err(|_| bad())?,
                iterations: Iterations {
                    detection_cnn: 480,
                    tracking_cnn: 480,
                    ..Iterations::all(120)
                },
                cnn_batch: 4,
                window: 4,
                detection_unroll: 6,
                tracking_unroll: 6,
                bptt: None,
                e4_detection_unroll: false,
                eval_every: Some(30),
                lstm_batch: 1,
                lr: 1e-3,
                detection_loss: None,
                init_chain: true,
                tracking_chain: false,
                init_lr: None,
                init_trunk_lr: None,
                lr_schedule: LrSchedule::Constant,
                lstm_start: LstmStart::Random,
                augment: Augment::default(),
            }),
            // Sized for one 2-core machine (under three hours, build apart), each choice
            // where an A/B on held-out simulations said it pays (the measurements, with
            // their commands: BENCHMARKS.md, "What moves held-out F1", and for the ones made
            // on earlier datasets docs/history/ and docs/results/diagnosis-*/):
            // - more simulations (36, 144 sequences): the networks over-fit fewer;
            // - a mirror and a colour jitter, and a cosine learning-rate decay;
            // - the init chain, extended to tracking (E3's MF-CNN and LSTM-CNN from E3's CNN);
            // - the networks that start from another's weights keep its trunk frozen and
            //   train what they add at lr 1e-3 (fine-tuning everything undid the trunk; E4
            //   fine-tuned whole diverged); the MF-CNN starts as its CNN on the last frame;
            // - 600 iterations for the networks that are not CNNs, 300 for E3's (whose
            //   LSTM-CNN's loss rises again past 300);
            // - the MF-CNN window and the tracking unroll as near the paper's 32 as the
            //   budget allows;
            // - the detection and E4 LSTM-CNNs unrolled over whole sequences in chunks
            //   (trained as they are tested, from frame 0 fed back their own output; unrolled
            //   after the truth they lean on it and stay unsure at test);
            // - E1's CNN 3,000 iterations and the detection loss weights 1.0 / 0.3;
            // - the LSTM starts at random (a start fitted to the CNN scored the same).
            "standard" => Ok(ExperimentPreset {
                name: "standard".into(),
                dataset: DatasetConfig::preset("standard").map_err(|_| bad())?,
                iterations: Iterations {
                    detection_cnn: 3000,
                    detection_mfcnn: 600,
                    detection_lstm: 320,
                    tracking_cnn: 1500,
                    tracking: 300,
                    e4_lstm: 320,
                },
                detection_loss: Some(LossWeights {
                    positive: 1.0,
                    negative: 0.3,
                }),
                init_chain: true,
                tracking_chain: true,
                cnn_batch: 4,
                window: 8,
                detection_unroll: 90,
                tracking_unroll: 12,
                bptt: Some(12),
                e4_detection_unroll: true,
                eval_every: Some(100),
                lstm_batch: 1,
                lr: 1e-3,
                init_lr: None,
                init_trunk_lr: Some(0.0),
                lr_schedule: LrSchedule::Cosine,
                lstm_start: LstmStart::Random,
                augment: Augment {
                    flip: true,
                    colour: 0.2,
                    ..Augment::default()
                },
            }),
            _ => Err(bad()),
        }
    }

    /// The networks of an experiment: (model, task).
    pub fn networks(e: Experiment) -> Vec<(ModelKind, Target)> {
        match e {
            Experiment::E1 => vec![
                (ModelKind::Cnn, Target::Detection),
                (ModelKind::MfCnn, Target::Detection),
                (ModelKind::Lstm, Target::Detection),
            ],
            Experiment::E2 => vec![(ModelKind::Lstm, Target::Detection)],
            Experiment::E3 => vec![
                (ModelKind::Cnn, Target::Tracking),
                (ModelKind::MfCnn, Target::Tracking),
                (ModelKind::Lstm, Target::Tracking),
            ],
            Experiment::E4 => vec![(ModelKind::Lstm, Target::Both)],
        }
    }

    pub(crate) fn train_config(
        &self,
        e: Experiment,
        kind: ModelKind,
        task: Target,
        dataset: &Path,
        out: &Path,
    ) -> TrainConfig {
        let mut c = TrainConfig::paper(kind, task, dataset.to_path_buf(), e);
        c.iterations = self.iterations_of(e, kind);
        if let (Target::Detection, Some(w)) = (task, self.detection_loss) {
            c.loss = w;
        }
        c.lr = self.lr;
        c.lr_schedule = self.lr_schedule;
        c.augment = self.augment;
        c.net.window = self.window;
        c.batch = match kind {
            ModelKind::Cnn => self.cnn_batch,
            ModelKind::MfCnn => 1,
            ModelKind::Lstm => self.lstm_batch,
        };
        c.unroll = if self.unrolls_as_detection(e) {
            self.detection_unroll
        } else {
            self.tracking_unroll
        };
        c.bptt = self.bptt.unwrap_or(c.unroll.min(32)).min(c.unroll);
        c.checkpoint_every = (c.iterations / 4).max(1);
        c.eval_every = self.eval_every;
        // E4 starts from E1's LSTM-CNN; with the chain, E1's and E2's recurrent and
        // multi-frame networks from E1's CNN.
        c.init = match (e, kind) {
            (Experiment::E4, _) => Some(out.join("runs/e1-lstm")),
            (Experiment::E1, ModelKind::MfCnn | ModelKind::Lstm)
            | (Experiment::E2, ModelKind::Lstm)
                if self.init_chain =>
            {
                Some(out.join("runs/e1-cnn"))
            }
            (Experiment::E3, ModelKind::MfCnn | ModelKind::Lstm) if self.tracking_chain => {
                Some(out.join("runs/e3-cnn"))
            }
            _ => None,
        };
        if kind == ModelKind::Lstm && c.init.is_some() && e != Experiment::E4 {
            c.lstm_start = self.lstm_start;
        }
        // The networks that start from another's weights: at `init_lr`, their trunk at
        // `init_trunk_lr` of it.
        if c.init.is_some() {
            if let Some(lr) = self.init_lr {
                c.lr = lr;
            }
            if let Some(f) = self.init_trunk_lr {
                c.trunk_lr = f;
            }
        }
        c
    }

    /// Training iterations of a network of `kind` in experiment `e` (its stage's field of
    /// [`Iterations`]).
    pub fn iterations_of(&self, e: Experiment, kind: ModelKind) -> usize {
        let n = &self.iterations;
        match (e, kind) {
            (Experiment::E3, ModelKind::Cnn) => n.tracking_cnn,
            (Experiment::E3, _) => n.tracking,
            (Experiment::E4, _) => n.e4_lstm,
            (_, ModelKind::Cnn) => n.detection_cnn,
            (_, ModelKind::MfCnn) => n.detection_mfcnn,
            (_, ModelKind::Lstm) => n.detection_lstm,
        }
    }

    /// Whether the LSTM-CNN of experiment `e` trains on the detection unroll
    /// (`detection_unroll`): E1's and E2's, and E4's with `e4_detection_unroll`.
    pub(crate) fn unrolls_as_detection(&self, e: Experiment) -> bool {
        matches!(e, Experiment::E1 | Experiment::E2)
            || (e == Experiment::E4 && self.e4_detection_unroll)
    }

    /// Whether experiment `e` starts from weights of E1's runs.
    pub(crate) fn needs_e1(&self, e: Experiment) -> bool {
        e == Experiment::E4 || (e == Experiment::E2 && self.init_chain)
    }
}

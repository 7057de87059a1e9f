//! The paper's four experiments end to end: the dataset, each network's training (the paper's
//! schedule scaled by a preset), evaluation on the test split, and `REPORT.md`. Every stage
//! leaves its output in `DIR/` and is skipped when rerun, so a crashed run resumes from the
//! last finished stage (a training stage resumes from its last checkpoint). A stage is kept
//! only while it is what the preset asks for: a run whose recorded configuration differs from
//! the preset's in more than its iteration count (which a rerun lengthens), or that grew from
//! other weights than its start now holds (a start trained again, in this invocation or an
//! interrupted one: by the digest in the run's `init.json`), is trained anew, and so is
//! everything downstream of it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use liquids_data::{generate, Augment, DatasetConfig, Experiment, Phase, Shard};
use liquids_nets::loss::LossWeights;
use liquids_nets::training::{
    init_file, latest_checkpoint, read_config, train_observed, InitRecord, LrSchedule, LstmStart,
    Task, TrainConfig,
};
use liquids_nets::ModelKind;
use serde::{Deserialize, Serialize};

use crate::evaluation::{
    read_sequences, write_curves, HeldOutSubset, HELDOUT_FRAMES, HELDOUT_SEQUENCES,
};
use crate::grid::{compose_grid, read_selection};
use crate::metric::{bootstrap, bootstrap_difference, Interval};
use crate::qualitative::{display_name, QualitativeOptions};
use crate::score::Summary;
use crate::visual::VideoEncoder;
use crate::Accumulator;
use crate::{write_atomic, write_json, write_png, Error, Result};

/// Sizes of an experiment run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExperimentPreset {
    /// Name (`quick`, `paper`, ...).
    pub name: String,
    /// The dataset.
    pub dataset: DatasetConfig,
    /// Training iterations per network (every CNN's is `cnn_iterations` when given).
    pub iterations: usize,
    /// Training iterations of the CNNs (E1, E3), when they differ from `iterations`: the
    /// CNN's weights start the init chain, so it pays to train it longest.
    #[serde(default)]
    pub cnn_iterations: Option<usize>,
    /// Training iterations of E3's MF-CNN and LSTM-CNN, when they differ from `iterations`.
    #[serde(default)]
    pub tracking_iterations: Option<usize>,
    /// Training iterations of E3's CNN, when they differ from `cnn_iterations`.
    #[serde(default)]
    pub tracking_cnn_iterations: Option<usize>,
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
    /// LSTM unroll for detection and for tracking (frames per training item).
    pub unroll: [usize; 2],
    /// Truncated back-propagation of the LSTM-CNNs: each unroll is trained in chunks of this
    /// many frames, the state carried between them (`None`: the unroll, at most 32). With an
    /// unroll as long as the sequences, the network is trained as it is tested, from frame 0
    /// on, fed back its own output, not for a few frames after the truth.
    #[serde(default)]
    pub bptt: Option<usize>,
    /// Training iterations of the detection LSTM-CNNs (E1, E2), when they differ from
    /// `iterations`: an iteration is one item of `unroll[0]` frames, so a longer unroll
    /// needs fewer of them for the same frames.
    #[serde(default)]
    pub detection_lstm_iterations: Option<usize>,
    /// E4's LSTM-CNN (all liquid from RGB) trains as the detection LSTM-CNNs do: items of
    /// `unroll[0]` frames, `detection_lstm_iterations` of them (with whole-sequence unrolls:
    /// trained as it is tested, from frame 0 fed back its own output). `false`: the tracking
    /// unroll `unroll[1]` and `iterations`, as the paper's E4 is a tracking network.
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
    /// what the trunk learnt.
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
    /// CNN's head so that they start as it does ([`liquids_nets::distil`]).
    #[serde(default)]
    pub lstm_start: LstmStart,
    /// Augmentation of every network's training items (off: the paper's).
    #[serde(default)]
    pub augment: Augment,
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
                iterations: 61_000,
                cnn_batch: 32,
                window: 32,
                unroll: [32, 160],
                bptt: None,
                detection_lstm_iterations: None,
                e4_detection_unroll: false,
                eval_every: Some(1000),
                lstm_batch: 5,
                lr: 1e-4,
                cnn_iterations: None,
                tracking_iterations: None,
                tracking_cnn_iterations: None,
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
                iterations: 120,
                cnn_batch: 4,
                window: 4,
                unroll: [6, 6],
                bptt: None,
                detection_lstm_iterations: None,
                e4_detection_unroll: false,
                eval_every: Some(30),
                lstm_batch: 1,
                lr: 1e-3,
                cnn_iterations: Some(480),
                tracking_iterations: None,
                tracking_cnn_iterations: None,
                detection_loss: None,
                init_chain: true,
                tracking_chain: false,
                init_lr: None,
                init_trunk_lr: None,
                lr_schedule: LrSchedule::Constant,
                lstm_start: LstmStart::Random,
                augment: Augment::default(),
            }),
            // Sized for one 2-core machine (about two hours, build apart), spent where the
            // diagnoses say it pays (docs/results/diagnosis-quick/, diagnosis-standard/,
            // BENCHMARKS.md):
            // - the data: 36 simulations, 144 sequences (the networks over-fit 6 training
            //   simulations: training F1 0.9, held-out 0.3-0.4; 12 instead of 6 moved E1's
            //   CNN most, 0.418 -> 0.729 on the water before surface tension; on the glassy
            //   water the CNN over-fits its 12 again after iteration 800);
            // - augmentation, a mirror and a colour jitter of 0.2 (E1 CNN best F1 0.324 ->
            //   0.375 on the 9-simulation data), and a cosine learning-rate decay (0.204 ->
            //   0.324: no late spike in Adam's loss, the evaluated last weights are good ones);
            // - each CNN 1,500 iterations, and the paper's init chain (E1's MF-CNN and
            //   LSTM-CNN and E2's LSTM-CNN from E1's CNN, which doubled to quadrupled them at
            //   quick), extended to tracking (E3's MF-CNN and LSTM-CNN from E3's CNN: E3
            //   LSTM-CNN 0.867 at random, 0.911 from the CNN);
            // - the networks that start from another's weights for the same task keep that
            //   trunk frozen and train what they add at lr 1e-3 (E1 LSTM-CNN: 0.559
            //   fine-tuning everything at 3e-4, 0.570 with the trunk at 0.1 of it, 0.605
            //   frozen, 0.627 frozen at 1e-3). E4 too, though it learns a new task: frozen it
            //   gives 0.230, and fine-tuned whole at 3e-4 from this E1 LSTM-CNN it diverged
            //   (0.119, its losses rising from iteration 100);
            //   the MF-CNN starts as its CNN on the last frame (0.647 -> 0.728);
            // - 600 iterations for the networks that are not CNNs: with the trunk frozen they
            //   under-fit at 300 and cost less (E1 LSTM-CNN 0.627 -> 0.697); but 300 for E3's,
            //   whose LSTM-CNN's loss rises again past 300, training subset too (0.911 at 300,
            //   0.836 at 600);
            // - the MF-CNN window (8) and the tracking LSTM unroll (12) move toward the
            //   paper's 32 as far as the budget allows;
            // - the detection LSTM-CNNs are unrolled over whole sequences (90 frames) in
            //   chunks of 12: trained as they are tested, from frame 0 fed back their own
            //   output. Unrolled 12 after the truth they learnt to lean on it and at test,
            //   from zeros, stayed unsure (best threshold 0.03, recall at 0.5 0.18): 0.400 ->
            //   0.430, best threshold 0.24. 320 of them (the frames of 2,400 items of 12): at
            //   80 they under-fit (training subset loss 0.080 against the CNN's 0.067); 160
            //   gave 0.501 against 0.470 (paired interval +0.007 .. +0.056), still below the
            //   CNN, and 320 gave 0.602 (+0.063 .. +0.133 over 160, +0.041 .. +0.111 over
            //   the CNN) on an AVX-512 Xeon; on an AVX2 EPYC the whole run gave 0.396, its
            //   CNN 0.440 (0.521 there), inside training's seed-to-seed spread
            //   (docs/results/standard/README.md);
            // - E4's LSTM-CNN likewise (`e4_detection_unroll`): from the E1 LSTM-CNN at 0.3,
            //   600 items of 12 frames left it unsure (best threshold 0.03) at 0.229; 320
            //   whole sequences gave 0.354 (paired +0.089 .. +0.162, best threshold 0.62),
            //   for about 1,200 s more training (BENCHMARKS.md, "What moved held-out F1");
            // - E1's CNN trains 3,000 iterations, the detection networks (E1's, E2's) with
            //   loss weights 1.0 / 0.3 instead of the paper's 1.0 / 0.1: at two seeds the E1
            //   CNN's best F1 went 0.567 / 0.453 (1,500, 0.1) -> 0.601 / 0.556 (3,000) ->
            //   0.581 / 0.654 (3,000, 0.3), and the E1 LSTM-CNN from the last, with the
            //   LSTM-CNN recipe below at 0.3, scored 0.610 at seed 0 (0.576 at the preset
            //   before), above its CNN (paired +0.006 .. +0.050). E3's CNN keeps 1,500 and
            //   tracking and E4 the paper's weights, unmeasured otherwise (BENCHMARKS.md,
            //   "What moved held-out F1");
            // - the LSTM-CNNs' LSTM starts at random: fitted to the CNN it starts from
            //   (`lstm_start: distil`, 1 % of the CNN's spread left) it scored the same, 0.577
            //   against 0.576 (paired interval -0.011 .. +0.011), on the dataset of the commit
            //   that added it (BENCHMARKS.md, "What moved held-out F1").
            "standard" => Ok(ExperimentPreset {
                name: "standard".into(),
                dataset: DatasetConfig::preset("standard").map_err(|_| bad())?,
                iterations: 600,
                cnn_iterations: Some(3000),
                tracking_iterations: Some(300),
                tracking_cnn_iterations: Some(1500),
                detection_loss: Some(LossWeights {
                    positive: 1.0,
                    negative: 0.3,
                }),
                init_chain: true,
                tracking_chain: true,
                cnn_batch: 4,
                window: 8,
                unroll: [90, 12],
                bptt: Some(12),
                detection_lstm_iterations: Some(320),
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
    pub fn networks(e: Experiment) -> Vec<(ModelKind, Task)> {
        match e {
            Experiment::E1 => vec![
                (ModelKind::Cnn, Task::Detection),
                (ModelKind::MfCnn, Task::Detection),
                (ModelKind::Lstm, Task::Detection),
            ],
            Experiment::E2 => vec![(ModelKind::Lstm, Task::Detection)],
            Experiment::E3 => vec![
                (ModelKind::Cnn, Task::Tracking),
                (ModelKind::MfCnn, Task::Tracking),
                (ModelKind::Lstm, Task::Tracking),
            ],
            Experiment::E4 => vec![(ModelKind::Lstm, Task::Both)],
        }
    }

    fn train_config(
        &self,
        e: Experiment,
        kind: ModelKind,
        task: Task,
        dataset: &Path,
        out: &Path,
    ) -> TrainConfig {
        let mut c = TrainConfig::paper(kind, task, dataset.to_path_buf(), e);
        c.iterations = self.iterations_of(e, kind);
        if let (Task::Detection, Some(w)) = (task, self.detection_loss) {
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
            self.unroll[0]
        } else {
            self.unroll[1]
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

    /// Training iterations of a network of `kind` in experiment `e`.
    pub fn iterations_of(&self, e: Experiment, kind: ModelKind) -> usize {
        match (kind, self.cnn_iterations, self.tracking_iterations) {
            (ModelKind::Cnn, _, _)
                if e == Experiment::E3 && self.tracking_cnn_iterations.is_some() =>
            {
                self.tracking_cnn_iterations.unwrap_or(self.iterations)
            }
            (ModelKind::Cnn, Some(n), _) => n,
            (_, _, Some(n)) if e == Experiment::E3 => n,
            (ModelKind::Lstm, _, _) if self.unrolls_as_detection(e) => {
                self.detection_lstm_iterations.unwrap_or(self.iterations)
            }
            _ => self.iterations,
        }
    }

    /// Whether the LSTM-CNN of experiment `e` trains on the detection unroll (`unroll[0]`,
    /// `detection_lstm_iterations`): E1's and E2's, and E4's with `e4_detection_unroll`.
    fn unrolls_as_detection(&self, e: Experiment) -> bool {
        matches!(e, Experiment::E1 | Experiment::E2)
            || (e == Experiment::E4 && self.e4_detection_unroll)
    }

    /// Whether experiment `e` starts from weights of E1's runs.
    fn needs_e1(&self, e: Experiment) -> bool {
        e == Experiment::E4 || (e == Experiment::E2 && self.init_chain)
    }
}

/// One row of the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Experiment.
    pub experiment: Experiment,
    /// Network.
    pub model: ModelKind,
    /// Task.
    pub task: Task,
    /// The evaluation summary on the test split.
    pub summary: Summary,
    /// Test sequences.
    pub sequences: usize,
    /// Seconds of training and of evaluation in the run that did them (0 when reused).
    pub seconds: [f64; 2],
    /// 95 % intervals per slack from resampling the test sequences ([`BOOTSTRAP_RESAMPLES`]).
    pub ci95: Vec<Interval>,
    /// Each test sequence's counts, in id order.
    #[serde(skip)]
    pub per_sequence: Vec<(String, Accumulator)>,
}

/// Resamples of the test sequences behind every interval an experiment reports.
pub const BOOTSTRAP_RESAMPLES: usize = 1000;

/// `results.json`: an experiment's figures, for machines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// The preset's name.
    pub preset: String,
    /// One row per network evaluated.
    pub rows: Vec<ResultRow>,
}

/// One row of `results.json`. Maps are keyed by the slack in pixels (`"2"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// `e1` .. `e4`.
    pub experiment: Experiment,
    /// `cnn`, `mfcnn` or `lstm`.
    pub model: ModelKind,
    /// `detection`, `tracking` or `both`.
    pub task: Task,
    /// Best F1 over thresholds, per slack (`null`: undefined).
    pub best_f1: BTreeMap<String, Option<f64>>,
    /// Average precision, per slack.
    pub average_precision: BTreeMap<String, Option<f64>>,
    /// 95 % bootstrap interval of the best F1, per slack.
    pub best_f1_ci95: BTreeMap<String, Option<[f64; 2]>>,
    /// Each test sequence's own best F1, per slack (which sequences the network misses).
    pub per_sequence_best_f1: BTreeMap<String, BTreeMap<String, Option<f64>>>,
    /// Test sequences.
    pub test_sequences: usize,
    /// Test frames.
    pub test_frames: usize,
    /// Training iterations.
    pub iterations: usize,
}

/// The key of slack `s` (pixels) in `results.json`: `"2"`, `"0.5"`.
fn slack_key(s: f64) -> String {
    if s.fract() == 0.0 {
        format!("{}", s as i64)
    } else {
        format!("{s}")
    }
}

impl Results {
    /// The results of `rows` at `preset`.
    pub fn new(preset: &ExperimentPreset, rows: &[Row]) -> Results {
        let rows = rows
            .iter()
            .map(|r| ResultRow {
                experiment: r.experiment,
                model: r.model,
                task: r.task,
                best_f1: r
                    .summary
                    .slacks
                    .iter()
                    .map(|x| (slack_key(x.slack), x.best_f1))
                    .collect(),
                average_precision: r
                    .summary
                    .slacks
                    .iter()
                    .map(|x| (slack_key(x.slack), x.average_precision))
                    .collect(),
                best_f1_ci95: r
                    .ci95
                    .iter()
                    .map(|x| (slack_key(x.slack), x.best_f1))
                    .collect(),
                per_sequence_best_f1: r
                    .per_sequence
                    .iter()
                    .map(|(id, a)| {
                        let by_slack = a
                            .counts
                            .iter()
                            .map(|c| (slack_key(c.slack), c.summary().best_f1))
                            .collect();
                        (id.clone(), by_slack)
                    })
                    .collect(),
                test_sequences: r.sequences,
                test_frames: r.summary.frames,
                iterations: preset.iterations_of(r.experiment, r.model),
            })
            .collect();
        Results {
            preset: preset.name.clone(),
            rows,
        }
    }
}

/// Progress messages.
pub type Progress<'a> = &'a mut dyn FnMut(&str);

/// Runs experiments `which` at `preset` into `out` (training and scoring on `device`),
/// writing `out/REPORT.md`.
pub fn run(
    which: &[Experiment],
    preset: &ExperimentPreset,
    out: &Path,
    device: &burn::tensor::Device,
    progress: Progress,
) -> Result<Vec<Row>> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut stages: Vec<(String, f64)> = Vec::new();
    let mut times = StageTimes::read(out)?;
    let dataset = out.join("dataset");
    progress("dataset");
    let t = Instant::now();
    let made = generate(
        &preset.dataset,
        &dataset,
        Shard::ALL,
        Phase::All,
        &mut |_| {},
    )?;
    let secs = t.elapsed().as_secs_f64();
    if made.sims_done + made.sequences_done > 0 {
        let went_on = made.sims_skipped + made.sequences_skipped > 0;
        times.record(out, "dataset", secs, went_on)?;
    }
    stages.push(("dataset".into(), secs));
    // E4 needs E1's LSTM-CNN, and with the init chain E2 needs E1's CNN.
    let mut order: Vec<Experiment> = which.to_vec();
    if order.iter().any(|&e| preset.needs_e1(e)) && !order.contains(&Experiment::E1) {
        order.insert(0, Experiment::E1);
    }
    order.sort_by_key(|e| Experiment::ALL.iter().position(|x| x == e));
    let device = device.clone();
    let mut rows = Vec::new();
    let mut figures = Vec::new();
    for e in order {
        for (kind, task) in ExperimentPreset::networks(e) {
            let name = format!("{}-{}", e.name(), kind.name());
            let run_dir = out.join("runs").join(&name);
            let cfg = preset.train_config(e, kind, task, &dataset, out);
            if let Some(why) = stale(&run_dir, &cfg)? {
                progress(&format!("{name}: {why}; training it anew"));
                std::fs::remove_dir_all(&run_dir).map_err(io(&run_dir))?;
            }
            // The last checkpoint an earlier invocation left, if any: done when it reached the
            // iterations, else trained on from it (interrupted or shorter).
            let latest = latest_checkpoint(&run_dir).ok();
            let done = latest
                .as_ref()
                .and_then(|c| std::fs::read_to_string(c.join("state.json")).ok())
                .and_then(|s| serde_json::from_str::<liquids_nets::training::TrainState>(&s).ok())
                .is_some_and(|s| s.iteration >= cfg.iterations);
            let resume = !done && latest.is_some() && run_dir.join("config.json").exists();
            let t = Instant::now();
            if !done {
                progress(&format!("training {name}"));
                let held = match cfg.eval_every {
                    Some(_) => Some(HeldOutSubset::new(
                        &dataset,
                        e,
                        task,
                        HELDOUT_SEQUENCES,
                        HELDOUT_FRAMES,
                        cfg.loss,
                    )?),
                    None => None,
                };
                let mut score = held.as_ref().map(HeldOutSubset::hook);
                let hook = score
                    .as_mut()
                    .map(|f| f as liquids_nets::training::HeldOutFn);
                if resume {
                    train_observed(
                        None,
                        &run_dir,
                        true,
                        Some(cfg.iterations),
                        &device,
                        &mut |_| {},
                        hook,
                    )?;
                } else {
                    if run_dir.exists() {
                        std::fs::remove_dir_all(&run_dir).map_err(io(&run_dir))?;
                    }
                    train_observed(
                        Some(&cfg),
                        &run_dir,
                        false,
                        None,
                        &device,
                        &mut |_| {},
                        hook,
                    )?;
                }
            }
            let train_s = if done { 0.0 } else { t.elapsed().as_secs_f64() };
            if !done {
                times.record(out, &format!("train {name}"), train_s, resume)?;
            }
            let eval_dir = out.join("eval").join(&name);
            let summary_path = eval_dir.join("summary.json");
            let t = Instant::now();
            // Reused only when the network was not (re)trained just now and the summary, the
            // per-sequence counts and the grid's selected frames are all there: a stage
            // resumed or lengthened scores its new weights.
            if !done && eval_dir.exists() {
                std::fs::remove_dir_all(&eval_dir).map_err(io(&eval_dir))?;
            }
            let reuse = std::fs::read_to_string(&summary_path)
                .ok()
                .and_then(|s| serde_json::from_str::<Summary>(&s).ok())
                .filter(|_| read_selection(&eval_dir).is_some())
                .zip(read_sequences(&eval_dir));
            let (summary, per_sequence, eval_s) = match reuse {
                Some((s, per)) => (s, per, 0.0),
                None => {
                    progress(&format!("evaluating {name}"));
                    let ckpt = latest_checkpoint(&run_dir)?.join("weights.safetensors");
                    let net = liquids_nets::checkpoint::load(&ckpt, None, None, &device)?;
                    let done = crate::evaluation::evaluate_into(
                        &net,
                        &dataset,
                        e,
                        task,
                        &crate::DEFAULT_SLACKS,
                        &eval_dir,
                        QualitativeOptions::new(Some(0), display_name(kind)),
                        VideoEncoder::default(),
                        &device,
                    )?;
                    let secs = t.elapsed().as_secs_f64();
                    times.record(out, &format!("eval {name}"), secs, false)?;
                    (done.summary, done.per_sequence, secs)
                }
            };
            write_curves(&run_dir, &eval_dir, &format!("{name}: learning curves"))?;
            let groups: Vec<Accumulator> = per_sequence.iter().map(|(_, a)| a.clone()).collect();
            let ci95 = bootstrap(&groups, BOOTSTRAP_RESAMPLES, 0);
            stages.push((format!("train {name}"), train_s));
            stages.push((format!("eval {name}"), eval_s));
            rows.push(Row {
                experiment: e,
                model: kind,
                task,
                summary,
                sequences: per_sequence.len(),
                seconds: [train_s, eval_s],
                ci95,
                per_sequence,
            });
        }
        figures.push(experiment_grid(e, &dataset, out)?);
    }
    write_json(&out.join("results.json"), &Results::new(preset, &rows))?;
    let report = report(preset, &rows, &stages, &times, &figures);
    let p = out.join("REPORT.md");
    write_atomic(&p, report.as_bytes())?;
    Ok(rows)
}

/// Why the run in `run_dir` can be neither kept nor resumed as the stage `cfg` describes, or
/// `None` when there is no run there or it fits: it grew from other weights than its start
/// (`cfg.init`) now holds (see [`start_changed`]), or its recorded `config.json` differs from
/// `cfg` (see [`config_differences`]). A `config.json` that cannot be read is an error, not a
/// reason to delete the run.
fn stale(run_dir: &Path, cfg: &TrainConfig) -> Result<Option<String>> {
    if !run_dir.join("config.json").exists() {
        return Ok(None);
    }
    if let Some(init) = cfg.init.as_deref() {
        if let Some(why) = start_changed(run_dir, init)? {
            let start = init.file_name().unwrap_or_default().to_string_lossy();
            return Ok(Some(format!("its start, runs/{start}, {why}")));
        }
    }
    let diffs = config_differences(&read_config(run_dir)?, cfg);
    Ok((!diffs.is_empty()).then(|| {
        format!(
            "its config.json differs from the preset's ({})",
            diffs.join(", ")
        )
    }))
}

/// Why the run in `run_dir` did not grow from the weights its start `init` holds now, or
/// `None` when it did (or has no checkpoint yet: then it starts again anyway). By the
/// run's `init.json` (the SHA-256 of the weights it read), so a start retrained or lengthened
/// in any invocation, an interrupted one included, is seen, and one retrained to the same
/// bytes (training is deterministic) is not a change. A run from before `init.json` was kept
/// is judged by modification time, as `make` does: stale when the start's weights were
/// written after the run's first checkpoint.
fn start_changed(run_dir: &Path, init: &Path) -> Result<Option<String>> {
    let Some(first) = first_checkpoint(run_dir) else {
        return Ok(None);
    };
    match InitRecord::read(run_dir)? {
        Some(then) => Ok((then.sha256 != InitRecord::of(init)?.sha256)
            .then(|| "holds other weights than it was trained from (init.json)".to_string())),
        None => {
            let written = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
            let (start, own) = (written(&init_file(init)?), written(&first));
            Ok(match (start, own) {
                (Some(s), Some(o)) if s > o => {
                    Some("was written after it (no init.json, judged by modification time)".into())
                }
                _ => None,
            })
        }
    }
}

/// The weights of the first checkpoint in `run_dir`, if any.
fn first_checkpoint(run_dir: &Path) -> Option<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(run_dir.join("checkpoints"))
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path().join("weights.safetensors")))
        .filter(|p| p.is_file())
        .collect();
    dirs.sort();
    dirs.into_iter().next()
}

/// The fields in which two training configurations differ, as `field: old -> new` (nested
/// fields dotted, such as `loss.negative`). Not compared: `iterations` and `checkpoint_every`
/// (a stage lengthened trains on from its checkpoint), `workers` (training's bytes do not
/// depend on it) and the directory of `dataset` and `init` (an experiment directory can be
/// moved; `init` is compared by the run it names).
pub fn config_differences(old: &TrainConfig, new: &TrainConfig) -> Vec<String> {
    fn flat(prefix: &str, v: serde_json::Value, out: &mut BTreeMap<String, serde_json::Value>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let key = if prefix.is_empty() {
                        k
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&key, v, out);
                }
            }
            v => {
                out.insert(prefix.to_string(), v);
            }
        }
    }
    let fields = |c: &TrainConfig| {
        // Through the text `config.json` holds, so an f32 reads as written (0.2, not the
        // f64 nearest to the f32).
        let mut m = BTreeMap::new();
        let text = serde_json::to_string(c).unwrap_or_default();
        if let Ok(v) = serde_json::from_str(&text) {
            flat("", v, &mut m);
        }
        for k in ["iterations", "checkpoint_every", "workers", "dataset"] {
            m.remove(k);
        }
        let run = c
            .init
            .as_deref()
            .and_then(Path::file_name)
            .map(|n| serde_json::Value::from(n.to_string_lossy().into_owned()));
        m.insert("init".into(), run.unwrap_or(serde_json::Value::Null));
        m
    };
    let (a, b) = (fields(old), fields(new));
    let shown = |v: Option<&serde_json::Value>| v.map_or("(absent)".into(), |v| v.to_string());
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {} -> {}", shown(a.get(k)), shown(b.get(k))))
        .collect()
}

/// Composes `DIR/figures/<experiment>-grid.png` from the selected frames of the experiment's
/// evaluations (rows: the first network's selection; columns: input, labels, each network);
/// returns its path relative to `DIR`.
fn experiment_grid(e: Experiment, dataset: &Path, out: &Path) -> Result<String> {
    let nets = ExperimentPreset::networks(e);
    let eval_dir = |kind: ModelKind| {
        out.join("eval")
            .join(format!("{}-{}", e.name(), kind.name()))
    };
    let first = eval_dir(nets[0].0);
    let rows = read_selection(&first).ok_or_else(|| Error::File {
        path: first.join("selected"),
        what: "no selected frames".into(),
    })?;
    let columns: Vec<(String, PathBuf)> = nets
        .iter()
        .map(|(kind, _)| {
            (
                display_name(*kind).to_string(),
                eval_dir(*kind).join("selected"),
            )
        })
        .collect();
    let img = compose_grid(dataset, nets[0].1.truth(), &rows, &columns)?;
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|source| Error::Io {
        path: dir.clone(),
        source,
    })?;
    let name = format!("{}-grid.png", e.name());
    write_png(&image::DynamicImage::ImageRgb8(img), &dir.join(&name))?;
    Ok(format!("figures/{name}"))
}

fn f1_at(r: &Row, slack: f64) -> Option<f64> {
    r.summary
        .slacks
        .iter()
        .find(|s| s.slack == slack)
        .and_then(|s| s.best_f1)
}

/// Whether `a` beats `b` in best F1 at `slack`: "held [lo, hi]", "did not hold [lo, hi]" or
/// "cannot be told apart [lo, hi]" from the 95 % bootstrap interval of the difference (paired
/// when both were scored on the same test sequences), or "not measured".
fn ordering(a: Option<&Row>, b: Option<&Row>, slack: f64) -> String {
    let (Some(a), Some(b)) = (a, b) else {
        return "not measured".into();
    };
    let Some(k) = a
        .per_sequence
        .first()
        .and_then(|(_, acc)| acc.counts.iter().position(|c| c.slack == slack))
    else {
        return "not measured".into();
    };
    let ids = |r: &Row| {
        r.per_sequence
            .iter()
            .map(|(id, _)| id.clone())
            .collect::<Vec<_>>()
    };
    let paired = ids(a) == ids(b);
    let groups = |r: &Row| {
        r.per_sequence
            .iter()
            .map(|(_, x)| x.clone())
            .collect::<Vec<_>>()
    };
    match bootstrap_difference(&groups(a), &groups(b), k, paired, BOOTSTRAP_RESAMPLES, 0) {
        None => "undefined".into(),
        Some([lo, hi]) => format!(
            "{}, difference {lo:+.3} .. {hi:+.3}",
            crate::compare::Verdict::of(lo, hi).words()
        ),
    }
}

fn report(
    preset: &ExperimentPreset,
    rows: &[Row],
    stages: &[(String, f64)],
    times: &StageTimes,
    figures: &[String],
) -> String {
    let mut s = String::new();
    let fmt = |v: Option<f64>| v.map_or("undefined".to_string(), |x| format!("{x:.3}"));
    let _ = writeln!(s, "# Experiments, preset `{}`\n", preset.name);
    let d = &preset.dataset;
    let _ = writeln!(
        s,
        "Setup: {} simulations, {} sequences of {} frames at {}x{} ({} spp); {} training iterations per CNN{} and {} per MF-CNN and LSTM-CNN{} (CNN batch {}, MF-CNN window {}, LSTM-CNN unroll {} / {}{} batch {}), Adam lr {}{}{}; loss weights 1.0 on liquid, 0.1 elsewhere{}; {}; {}. Test sets hold out whole simulations. Metric: pixel precision/recall at slack (Euclidean), micro-averaged over all test frames.\n",
        if d.scenes.iter().any(|x| x == "all") { 81 } else { d.scenes.len() },
        d.sequences,
        d.frames[1] - d.frames[0],
        d.width,
        d.height,
        d.spp,
        preset.iterations_of(Experiment::E1, ModelKind::Cnn),
        match preset.iterations_of(Experiment::E3, ModelKind::Cnn) {
            n if n != preset.iterations_of(Experiment::E1, ModelKind::Cnn) => format!(" ({n} for E3's)"),
            _ => String::new(),
        },
        match preset.tracking_iterations {
            Some(n) if n != preset.iterations => format!("{} ({n} in E3)", preset.iterations),
            _ => preset.iterations.to_string(),
        },
        match (preset.detection_lstm_iterations, preset.e4_detection_unroll) {
            (Some(n), false) if n != preset.iterations => format!(" ({n} per detection LSTM-CNN, E1's and E2's)"),
            (Some(n), true) if n != preset.iterations => format!(" ({n} per LSTM-CNN of E1, E2 and E4)"),
            _ => String::new(),
        },
        preset.cnn_batch,
        preset.window,
        match preset.e4_detection_unroll {
            true => format!("{} (E4's too)", preset.unroll[0]),
            false => preset.unroll[0].to_string(),
        },
        preset.unroll[1],
        match preset.bptt {
            Some(b) => format!(" in truncated chunks of {b}"),
            None => String::new(),
        },
        preset.lstm_batch,
        preset.lr,
        match (preset.init_lr, preset.init_trunk_lr) {
            (Some(lr), None) => format!(" ({lr} for the networks started from another's weights)"),
            (lr, Some(f)) => format!(
                " (the networks started from another's weights{} with {})",
                lr.map_or(String::new(), |lr| format!(" at {lr}")),
                if f == 0.0 { "their trunk frozen".to_string() } else { format!("their trunk at {f} of it") },
            ),
            (None, None) => String::new(),
        },
        match preset.lr_schedule {
            LrSchedule::Constant => "",
            LrSchedule::Cosine => " with a cosine decay to 0",
        },
        match preset.detection_loss {
            Some(w) => format!(" ({} and {} for the detection networks, E1's and E2's)", w.positive, w.negative),
            None => String::new(),
        },
        match (preset.augment.flip, preset.augment.colour) {
            (false, 0.0) => "no augmentation".to_string(),
            (true, 0.0) => "training items mirrored left-right at random".to_string(),
            (false, c) => format!("a colour jitter of {c} on the training items"),
            (true, c) => format!(
                "training items mirrored left-right at random and colour-jittered by {c}"
            ),
        },
        match (preset.init_chain, preset.tracking_chain) {
            (true, false) => "E1's MF-CNN and LSTM-CNN and E2's LSTM-CNN start from E1's CNN, E4 from E1's LSTM-CNN, E3 at random",
            (true, true) => "E1's MF-CNN and LSTM-CNN and E2's LSTM-CNN start from E1's CNN, E3's MF-CNN and LSTM-CNN from E3's CNN, E4 from E1's LSTM-CNN",
            (false, true) => "E3's MF-CNN and LSTM-CNN start from E3's CNN, E4 from E1's LSTM-CNN, the others at random",
            (false, false) => "E4 starts from E1's LSTM-CNN, the others at random",
        }
    );
    let _ = writeln!(s, "| experiment | network | task | test sequences | best F1 slack 0 | 1 | 2 | 95 % CI at 2 | 4 | 8 | AP slack 2 |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let ap = r
            .summary
            .slacks
            .iter()
            .find(|x| x.slack == 2.0)
            .and_then(|x| x.average_precision);
        let ci = r
            .ci95
            .iter()
            .find(|x| x.slack == 2.0)
            .and_then(|x| x.best_f1)
            .map_or("undefined".to_string(), |[lo, hi]| {
                format!("{lo:.3} .. {hi:.3}")
            });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.experiment,
            r.model,
            r.task,
            r.sequences,
            fmt(f1_at(r, 0.0)),
            fmt(f1_at(r, 1.0)),
            fmt(f1_at(r, 2.0)),
            ci,
            fmt(f1_at(r, 4.0)),
            fmt(f1_at(r, 8.0)),
            fmt(ap)
        );
    }
    let _ = writeln!(
        s,
        "\nPrecision-recall curves per slack (also as `pr.svg`; counts in `pr.csv`): {}.\n",
        rows.iter()
            .map(|r| {
                let name = format!("{}-{}", r.experiment, r.model);
                format!("[{name}](eval/{name}/pr.png)")
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "Learning curves (training loss; loss and best F1 at slack 2 on the first {HELDOUT_SEQUENCES} test sequences, the middle {HELDOUT_FRAMES} frames of each, and on the first {HELDOUT_SEQUENCES} training sequences likewise, every {} iterations: the gap between the two is what the network does not generalise):\n",
        preset
            .eval_every
            .map_or("(not scored)".to_string(), |k| k.to_string())
    );
    for r in rows {
        let name = format!("{}-{}", r.experiment, r.model);
        let _ = writeln!(s, "![{name} learning curves](eval/{name}/curves.png)");
    }
    let _ = writeln!(s);
    if !figures.is_empty() {
        let _ = writeln!(
            s,
            "Qualitative grids (rows: test sequences at their frame with the most liquid, the \
             last a negative sequence where the split has one; columns: input, labels, each \
             network's liquid probability):\n"
        );
        for f in figures {
            let alt = f.trim_start_matches("figures/").trim_end_matches(".png");
            let _ = writeln!(s, "![{alt}]({f})\n");
        }
    }
    let _ = writeln!(
        s,
        "## The paper's findings, side by side (best F1 at slack 2)\n"
    );
    let _ = writeln!(
        s,
        "Each ordering is judged by the 95 % bootstrap interval of the difference in best F1 \
         ({BOOTSTRAP_RESAMPLES} resamples of the test sequences; paired where both networks \
         saw the same test set): held when the whole interval is above 0, did not hold when \
         it is below, cannot be told apart when it contains 0.\n"
    );
    let row = |e: Experiment, m: ModelKind| rows.iter().find(|r| r.experiment == e && r.model == m);
    let get = |e: Experiment, m: ModelKind| row(e, m).and_then(|r| f1_at(r, 2.0));
    for (e, label) in [
        (Experiment::E1, "E1 detection"),
        (Experiment::E3, "E3 tracking"),
    ] {
        let (c, m, l) = (
            row(e, ModelKind::Cnn),
            row(e, ModelKind::MfCnn),
            row(e, ModelKind::Lstm),
        );
        let _ = writeln!(
            s,
            "- {label}: MF-CNN > CNN — {} (CNN {}, MF-CNN {}); LSTM-CNN > MF-CNN — {} (LSTM-CNN {}).",
            ordering(m, c, 2.0),
            fmt(get(e, ModelKind::Cnn)),
            fmt(get(e, ModelKind::MfCnn)),
            ordering(l, m, 2.0),
            fmt(get(e, ModelKind::Lstm)),
        );
    }
    let _ = writeln!(
        s,
        "- Multi-view detection (E2) lower than fixed-view (E1), LSTM-CNN: E1 > E2 — {} (E1 {}, E2 {}).",
        ordering(
            row(Experiment::E1, ModelKind::Lstm),
            row(Experiment::E2, ModelKind::Lstm),
            2.0
        ),
        fmt(get(Experiment::E1, ModelKind::Lstm)),
        fmt(get(Experiment::E2, ModelKind::Lstm))
    );
    let _ = writeln!(s, "- E4 (detection + tracking from RGB, LSTM-CNN from E1's weights): best F1 at slack 2 = {}.", fmt(get(Experiment::E4, ModelKind::Lstm)));
    let _ = writeln!(
        s,
        "\n## Wall time per stage\n\nEach stage's wall time as `DIR/stages.json` records it, summed over the invocations that worked on it, and this invocation's share.\n"
    );
    let (mut total, mut missing, mut partial) = (0.0, 0, 0);
    for (name, now) in stages {
        let line = match times.0.get(name) {
            Some(t) => {
                total += t.seconds;
                partial += usize::from(t.resumed);
                let what = match (*now > 0.0, t.resumed) {
                    (_, true) => "; resumed from an interrupted part whose time was not recorded",
                    (true, false) => "",
                    (false, false) => "; reused from an earlier invocation",
                };
                format!("{:.1} s (this invocation {now:.1} s{what})", t.seconds)
            }
            None => {
                missing += 1;
                format!("not recorded (this invocation {now:.1} s; finished before `stages.json` was kept)")
            }
        };
        let _ = writeln!(s, "- {name}: {line}");
    }
    let _ = writeln!(
        s,
        "\nAll stages: {total:.0} s ({:.0} min){}.",
        total / 60.0,
        match (missing, partial) {
            (0, 0) => String::new(),
            (m, 0) => format!("; a lower bound: {m} stage(s) not recorded"),
            (0, p) => format!("; a lower bound: {p} stage(s) resumed from unrecorded parts"),
            (m, p) => format!(
                "; a lower bound: {m} stage(s) not recorded, {p} resumed from unrecorded parts"
            ),
        }
    );
    s
}

/// `DIR/stages.json`: the wall time of each stage (`dataset`, `train <e>-<net>`,
/// `eval <e>-<net>`), summed over the invocations that worked on it, so a run made in several
/// invocations still reports what each stage cost. Owned here; written atomically after each
/// stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes(pub BTreeMap<String, StageTime>);

/// One stage's entry in `stages.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Wall time (s) of the recorded work on the stage.
    pub seconds: f64,
    /// The stage went on from output an interrupted invocation left, whose time was not
    /// recorded: `seconds` is then a lower bound.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub resumed: bool,
}

impl StageTimes {
    /// The file's name in the experiment directory.
    pub const FILE: &'static str = "stages.json";

    /// The times recorded in `dir` (none when the file is absent).
    pub fn read(dir: &Path) -> Result<StageTimes> {
        let p = dir.join(Self::FILE);
        match std::fs::read_to_string(&p) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| Error::File {
                path: p,
                what: e.to_string(),
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(StageTimes::default()),
            Err(source) => Err(Error::Io { path: p, source }),
        }
    }

    /// Records `seconds` of work on `stage` and writes the file: work from scratch replaces
    /// the entry; work that `went_on` from earlier output adds to the entry that output's
    /// invocation recorded, or, with none, starts one marked `resumed`.
    pub fn record(&mut self, dir: &Path, stage: &str, seconds: f64, went_on: bool) -> Result<()> {
        let entry = match (went_on, self.0.get(stage)) {
            (true, Some(t)) => StageTime {
                seconds: t.seconds + seconds,
                resumed: t.resumed,
            },
            (went_on, _) => StageTime {
                seconds,
                resumed: went_on,
            },
        };
        self.0.insert(stage.to_string(), entry);
        write_json(&dir.join(Self::FILE), self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stage_config_differs_in_what_it_trains_not_in_its_length_workers_or_directory() {
        let p = ExperimentPreset::named("standard").unwrap();
        let stage = |o: &str| {
            let o = Path::new(o);
            p.train_config(
                Experiment::E1,
                ModelKind::Lstm,
                Task::Detection,
                &o.join("dataset"),
                o,
            )
        };
        let a = stage("/a");
        let mut b = stage("/moved/b");
        b.iterations *= 2;
        b.checkpoint_every *= 2;
        b.workers += 5;
        assert_eq!(config_differences(&a, &b), Vec::<String>::new());
        b.loss.negative = 0.5;
        b.init = Some("/moved/b/runs/e3-cnn".into());
        assert_eq!(
            config_differences(&a, &b),
            [
                "init: \"e1-cnn\" -> \"e3-cnn\"",
                "loss.negative: 0.3 -> 0.5"
            ]
        );
        // A field left out of the file at its default (negative_repeat at 1) and set.
        b.negative_repeat = 3;
        assert!(config_differences(&a, &b).contains(&"negative_repeat: (absent) -> 3".into()));
    }

    #[test]
    fn standard_trains_the_detection_cnn_longest_at_background_weight_0_3_and_tracking_as_before() {
        let p = ExperimentPreset::named("standard").unwrap();
        let (d, o) = (Path::new("D"), Path::new("O"));
        let paper = LossWeights::default();
        let heavier = LossWeights {
            positive: 1.0,
            negative: 0.3,
        };
        for (e, kind, task, iterations, loss) in [
            (
                Experiment::E1,
                ModelKind::Cnn,
                Task::Detection,
                3000,
                heavier,
            ),
            (
                Experiment::E1,
                ModelKind::MfCnn,
                Task::Detection,
                600,
                heavier,
            ),
            (
                Experiment::E1,
                ModelKind::Lstm,
                Task::Detection,
                320,
                heavier,
            ),
            (
                Experiment::E2,
                ModelKind::Lstm,
                Task::Detection,
                320,
                heavier,
            ),
            (Experiment::E3, ModelKind::Cnn, Task::Tracking, 1500, paper),
            (Experiment::E3, ModelKind::Lstm, Task::Tracking, 300, paper),
            (Experiment::E4, ModelKind::Lstm, Task::Both, 320, paper),
        ] {
            let c = p.train_config(e, kind, task, d, o);
            assert_eq!((c.iterations, c.loss), (iterations, loss), "{e} {kind:?}");
            assert_eq!(p.iterations_of(e, kind), iterations, "{e} {kind:?}");
        }
    }

    #[test]
    fn standard_trains_its_detection_lstms_over_whole_sequences() {
        let p = ExperimentPreset::named("standard").unwrap();
        let frames = (p.dataset.frames[1] - p.dataset.frames[0]) as usize;
        let (d, o) = (Path::new("D"), Path::new("O"));
        let cfg = |e, task| p.train_config(e, ModelKind::Lstm, task, d, o);
        for e in [Experiment::E1, Experiment::E2] {
            let c = cfg(e, Task::Detection);
            assert_eq!((c.unroll, c.bptt, c.iterations), (frames, 12, 320), "{e}");
            // The frames of 2,400 items of 12.
            assert_eq!(c.iterations * c.unroll, 2400 * 12);
        }
        let c = cfg(Experiment::E3, Task::Tracking);
        assert_eq!((c.unroll, c.bptt, c.iterations), (12, 12, 300));
        // E4 as the detection LSTM-CNNs: whole sequences, 320 of them.
        let c = cfg(Experiment::E4, Task::Both);
        assert_eq!((c.unroll, c.bptt, c.iterations), (frames, 12, 320));
        assert_eq!(p.iterations_of(Experiment::E4, ModelKind::Lstm), 320);
        // The paper's E4 is a tracking network: the tracking unroll.
        let paper = ExperimentPreset::named("paper").unwrap();
        let c = paper.train_config(Experiment::E4, ModelKind::Lstm, Task::Both, d, o);
        assert_eq!(
            (c.unroll, c.iterations),
            (paper.unroll[1], paper.iterations)
        );
        // Without `bptt`, an unroll is one chunk of at most 32 frames.
        let c = paper.train_config(Experiment::E3, ModelKind::Lstm, Task::Tracking, d, o);
        assert_eq!((c.unroll, c.bptt), (160, 32));
        assert_eq!(
            paper.iterations_of(Experiment::E1, ModelKind::Lstm),
            paper.iterations
        );
    }
}

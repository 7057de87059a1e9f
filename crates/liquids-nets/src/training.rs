//! Training: Adam on the weighted loss, batches from the dataset readers (decoded ahead in
//! background threads), periodic checkpoints that hold everything needed to continue exactly
//! (weights with their parameter identities, Adam's moments, the iteration, which fixes the
//! reader position and the crops), a JSON-lines metrics log, and initialisation from another
//! run or checkpoint.
//!
//! Layout of a run directory:
//!
//! ```text
//! RUN_DIR/config.json                     the resolved TrainConfig (seed included)
//! RUN_DIR/metrics.jsonl                   {"iteration", "loss", "its_per_s", "seconds"} per iteration,
//!                                          and "heldout_loss", "heldout_f1" where it was scored
//! RUN_DIR/checkpoints/NNNNNNNN/           model.bpk, optimizer.bpk, state.json, weights.safetensors
//! RUN_DIR/latest.json                     {"checkpoint": "checkpoints/NNNNNNNN"}
//! RUN_DIR/init.json                       with `init`: the weights file started from and its SHA-256
//! ```

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Int, Tensor, TensorData};
use liquids_data::reader::{
    shuffled, Dataset, FrameDataset, Input, Loader, RunDataset, Sample, Seq, Target,
};
use liquids_data::{Augment, Experiment, Part};
use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::loss::{weighted_loss, LossWeights};
use crate::model::{ModelKind, Net, NetConfig};
use crate::{io_err, Error, Result};

/// What the network learns: detection (visible liquid from RGB, E1 and E2), tracking (all
/// liquid from the segmented 130x100 visible-object map, E3) or both (all liquid from RGB,
/// E4). The one target enum of every crate.
pub use liquids_data::reader::Target as Task;

/// The reader input and target of `task`: what the network sees, and the truth it learns.
pub fn task_io(task: Task) -> (Input, Target) {
    (Input::of(task), task.truth())
}

/// Everything a training run depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The network.
    pub net: NetConfig,
    /// The task.
    pub task: Task,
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
    /// weights them as that many sequences without drawing new ones.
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
    pub fn paper(kind: ModelKind, task: Task, dataset: PathBuf, split: Experiment) -> TrainConfig {
        let tracking = task == Task::Tracking;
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
            unroll: if task == Task::Detection { 32 } else { 160 },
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

/// `state.json` of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Iterations done.
    pub iteration: usize,
    /// Items consumed from the reader (its position).
    pub items: u64,
    /// The last iteration's loss.
    pub loss: f64,
}

/// Held while a run seeds burn's process-wide generator and draws its initial weights, and
/// while anything else draws from it (a network built only to be overwritten by loaded
/// weights), so no draw lands between a run's seeding and its weights.
pub(crate) static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A network of `cfg` on `device`, its weights drawn from burn's generator (seeded with
/// `seed` first, if given) under [`INIT_LOCK`]. burn's generator is one per process, so two
/// runs in one process (tests run in parallel) would otherwise interleave their draws and get
/// weights that depend on timing.
///
/// The weights are always drawn on the CPU (`flex`) and then moved to `device`: each burn
/// backend has its own generator, and a seed must give the same network on every device.
pub(crate) fn init_locked(cfg: &NetConfig, device: &Device, seed: Option<u64>) -> Net {
    let _held = INIT_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let cpu = Device::flex();
    if device.clone().without_autodiff() == cpu {
        if let Some(s) = seed {
            device.seed(s);
        }
        return cfg.init(device);
    }
    if let Some(s) = seed {
        cpu.seed(s);
    }
    let drawn = checkpoint::weights_of(&cfg.init(&cpu));
    // Re-created on `device` from the values (a module moved across backends would leave
    // autodiff's tracking behind).
    checkpoint::load_weights(cfg.init(device), &drawn, Path::new("(initial weights)"))
        .expect("a network's own weights fit a network of its configuration")
}

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metric {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Mean loss of the iteration.
    pub loss: f64,
    /// Iterations per second so far in this process.
    pub its_per_s: f64,
    /// Seconds since this process started training.
    pub seconds: f64,
    /// Loss on the held-out subset, at the iterations it was scored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heldout_loss: Option<f64>,
    /// Best F1 at slack 2 on the held-out subset (`None` there: undefined, or not scored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heldout_f1: Option<f64>,
    /// Loss on the same-sized subset of the training sequences, scored with the held-out one
    /// (absent in logs from before it was scored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_subset_loss: Option<f64>,
    /// Best F1 at slack 2 on that training subset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_subset_f1: Option<f64>,
}

/// A score on held-out data, from a [`HeldOutFn`], and beside it the same score on a subset of
/// the training data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOut {
    /// The weighted loss (as training's).
    pub loss: f64,
    /// Best F1 at slack 2 (`None`: undefined).
    pub f1: Option<f64>,
    /// The training subset's `(loss, best F1)`, when it was scored.
    pub training: Option<(f64, Option<f64>)>,
}

/// Scores a network (in evaluation mode) on held-out data.
pub type HeldOutFn<'a> = &'a mut dyn FnMut(&Net) -> Result<HeldOut>;

/// The lines of `run/metrics.jsonl` (an empty list when there is none yet).
pub fn read_metrics(run: &Path) -> Result<Vec<Metric>> {
    let path = run.join("metrics.jsonl");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(&path)(e)),
    };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(k, l)| {
            serde_json::from_str(l).map_err(|e| Error::Format {
                path: path.clone(),
                what: format!("line {}: {e}", k + 1),
            })
        })
        .collect()
}

/// Progress of training.
pub type ProgressFn<'a> = &'a mut dyn FnMut(&Metric);

fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    crate::write_atomic(path, text.as_bytes())
}

/// The resolved configuration of the run in `run` (its `config.json`).
pub fn read_config(run: &Path) -> Result<TrainConfig> {
    read_json(&run.join("config.json"))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|e| Error::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })
}

/// The batch source of a run.
enum Items {
    Frames(Arc<FrameDataset>),
    Runs(Arc<RunDataset>),
}

impl Items {
    fn len(&self) -> usize {
        match self {
            Items::Frames(d) => d.len(),
            Items::Runs(d) => d.len(),
        }
    }
}

/// One item's frames (a single frame for the CNN).
type Item = Vec<Sample>;

fn items_for(cfg: &TrainConfig) -> Result<Items> {
    let ds = Dataset::open(&cfg.dataset)?;
    let seqs = with_negatives_repeated(ds.split(cfg.split, Part::Train), cfg.negative_repeat);
    if seqs.is_empty() {
        return Err(Error::Config(format!(
            "{} has no training sequences for {}",
            cfg.dataset.display(),
            cfg.split
        )));
    }
    let (input, target) = task_io(cfg.task);
    let items = match cfg.net.kind {
        ModelKind::Cnn => Items::Frames(Arc::new(FrameDataset::new(
            &ds, &seqs, input, target, cfg.crop, cfg.seed,
        ))),
        ModelKind::MfCnn => Items::Runs(Arc::new(
            RunDataset::windows(&ds, &seqs, cfg.net.window, input, target)
                .with_crop(cfg.crop, cfg.seed),
        )),
        ModelKind::Lstm => Items::Runs(Arc::new(
            RunDataset::sequences(&ds, &seqs, cfg.unroll, cfg.unroll, input, target)
                .with_crop(cfg.crop, cfg.seed),
        )),
    };
    if items.len() == 0 {
        return Err(Error::Config(format!(
            "{}: no training items (sequences shorter than the window or unroll?)",
            cfg.dataset.display()
        )));
    }
    Ok(items)
}

/// The training part with each negative sequence (no liquid rendered) `repeat` times, the
/// copies after the part's own sequences, in its order (`repeat` 1: the part unchanged).
fn with_negatives_repeated(seqs: Vec<&Seq>, repeat: usize) -> Vec<&Seq> {
    let negatives: Vec<&Seq> = seqs.iter().copied().filter(|s| !s.liquid).collect();
    let mut out = seqs;
    for _ in 1..repeat {
        out.extend(negatives.iter().copied());
    }
    out
}

/// About `budget` training frames for [`crate::distil`]: up to 64 items spread evenly over
/// the training part, frames spread evenly over each.
fn distil_frames(items: &Items, budget: usize) -> Result<Vec<Sample>> {
    let Items::Runs(d) = items else {
        return Err(Error::Config(
            "--lstm-start distil is for the LSTM-CNN".into(),
        ));
    };
    let n = d.len();
    let picked = n.min(64);
    let per = (budget / picked.max(1)).max(1);
    let mut out = Vec::with_capacity(picked * per);
    for k in 0..picked {
        let mut item = d.get(k * n / picked)?;
        let len = item.len();
        let take: Vec<usize> = (0..per.min(len)).map(|j| j * len / per.min(len)).collect();
        for (j, s) in item.drain(..).enumerate() {
            if take.contains(&j) {
                out.push(s);
            }
        }
    }
    Ok(out)
}

/// The item consumed at global position `p`: epoch `p / n` is a seeded permutation.
fn item_at(p: u64, n: usize, seed: u64, cache: &mut Option<(u64, Vec<usize>)>) -> usize {
    let epoch = p / n as u64;
    if cache.as_ref().is_none_or(|(e, _)| *e != epoch) {
        *cache = Some((
            epoch,
            shuffled(n, liquids_data::plan::derive_seed(seed, epoch)),
        ));
    }
    cache
        .as_ref()
        .map_or(0, |(_, perm)| perm[(p % n as u64) as usize])
}

pub(crate) fn stack_input(frames: &[&Sample], device: &Device) -> Tensor<4> {
    let s = frames[0];
    let mut v = Vec::with_capacity(frames.len() * s.input.len());
    for f in frames {
        v.extend_from_slice(&f.input);
    }
    Tensor::from_data(
        TensorData::new(
            v,
            [
                frames.len(),
                s.channels,
                s.height as usize,
                s.width as usize,
            ],
        ),
        device,
    )
}

fn stack_target(frames: &[&Sample], device: &Device) -> Tensor<3, Int> {
    let s = frames[0];
    let v: Vec<i64> = frames
        .iter()
        .flat_map(|f| f.target.iter().map(|&t| t as i64))
        .collect();
    Tensor::from_data(
        TensorData::new(v, [frames.len(), s.height as usize, s.width as usize]),
        device,
    )
}

/// One iteration on a batch of items; returns the model and the mean loss.
fn step(
    net: Net,
    optim: &mut ModuleOptimizer,
    batch: &[Item],
    cfg: &TrainConfig,
    lr: f64,
    device: &Device,
) -> Result<(Net, f64)> {
    match freeze_if(net, cfg.trunk_lr) {
        Net::Cnn(m) => {
            let frames: Vec<&Sample> = batch.iter().map(|i| &i[0]).collect();
            let loss = weighted_loss(
                m.forward(stack_input(&frames, device)),
                stack_target(&frames, device),
                cfg.loss,
            );
            let l = loss.clone().into_scalar::<f32>() as f64;
            let grads = loss.backward();
            Ok((
                Net::Cnn(update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads)),
                l,
            ))
        }
        Net::MfCnn(m) => {
            let w = batch[0].len();
            let s = &batch[0][0];
            let mut v = Vec::new();
            for item in batch {
                for f in item {
                    v.extend_from_slice(&f.input);
                }
            }
            let x = Tensor::<5>::from_data(
                TensorData::new(
                    v,
                    [
                        batch.len(),
                        w,
                        s.channels,
                        s.height as usize,
                        s.width as usize,
                    ],
                ),
                device,
            );
            let last: Vec<&Sample> = batch.iter().map(|i| &i[w - 1]).collect();
            let loss = weighted_loss(m.forward(x), stack_target(&last, device), cfg.loss);
            let l = loss.clone().into_scalar::<f32>() as f64;
            let grads = loss.backward();
            Ok((
                Net::MfCnn(update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads)),
                l,
            ))
        }
        Net::Lstm(mut m) => {
            let t_len = batch[0].len();
            let s = &batch[0][0];
            let (h, w) = (s.height as usize, s.width as usize);
            // The first step's recurrent output is the ground truth of frame 0 (one-hot).
            let first: Vec<&Sample> = batch.iter().map(|i| &i[0]).collect();
            let mut state = m.zero_state(batch.len(), h, w, device);
            state.y = stack_target(&first, device)
                .one_hot_fill::<4>(2, 1.0, 0.0, 1)
                .float();
            let (mut total, mut chunks) = (0.0, 0);
            let mut t0 = 0;
            while t0 < t_len {
                let t1 = (t0 + cfg.bptt).min(t_len);
                let mut losses = Vec::new();
                for t in t0..t1 {
                    let frames: Vec<&Sample> = batch.iter().map(|i| &i[t]).collect();
                    let (logits, next) = m.step(stack_input(&frames, device), state);
                    losses.push(weighted_loss(
                        logits,
                        stack_target(&frames, device),
                        cfg.loss,
                    ));
                    state = next;
                }
                let loss = Tensor::cat(losses, 0).mean();
                let l = loss.clone().into_scalar::<f32>() as f64;
                let grads = loss.backward();
                m = update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads);
                total += l;
                chunks += 1;
                // Truncate: carry the state's values, not its history.
                state = crate::model::LstmState {
                    h: state.h.detach(),
                    c: state.c.detach(),
                    y: state.y.detach(),
                };
                t0 = t1;
            }
            Ok((Net::Lstm(m), total / chunks as f64))
        }
    }
}

/// `net`, its trunk's parameters off the autodiff graph when `trunk_lr` is 0: no gradient,
/// and no backward pass through the trunk.
fn freeze_if(net: Net, trunk_lr: f64) -> Net {
    if trunk_lr != 0.0 {
        return net;
    }
    match net {
        Net::Cnn(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::Cnn(m)
        }
        Net::MfCnn(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::MfCnn(m)
        }
        Net::Lstm(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::Lstm(m)
        }
    }
}

/// One Adam step of `m` from `grads`: the trunk's parameters (`trunk(&m)`) at
/// `lr * trunk_lr`, the others at `lr`. With `trunk_lr` 1 it is one step over every
/// parameter, as before the option existed (the same bytes).
fn update<M: burn::module::Module>(
    optim: &mut ModuleOptimizer,
    lr: f64,
    trunk_lr: f64,
    m: M,
    trunk: impl Fn(&M) -> &crate::model::Trunk,
    mut grads: burn::tensor::Gradients,
) -> M {
    if trunk_lr == 1.0 {
        let all = GradientsParams::from_grads(grads, &m);
        return optim.step(lr, m, all);
    }
    let of_trunk = GradientsParams::from_module(&mut grads, trunk(&m));
    let rest = GradientsParams::from_grads(grads, &m);
    let m = if of_trunk.is_empty() {
        m
    } else {
        optim.step(lr * trunk_lr, m, of_trunk)
    };
    optim.step(lr, m, rest)
}

/// Paths of a run directory.
pub fn latest_checkpoint(run: &Path) -> Result<PathBuf> {
    #[derive(Deserialize)]
    struct Latest {
        checkpoint: String,
    }
    let l: Latest = read_json(&run.join("latest.json"))?;
    Ok(run.join(l.checkpoint))
}

/// The weights file `init` names: a `.safetensors` file, a checkpoint directory's, or a run
/// directory's latest checkpoint's.
pub fn init_file(path: &Path) -> Result<PathBuf> {
    Ok(if path.is_file() {
        path.to_path_buf()
    } else if path.join("weights.safetensors").is_file() {
        path.join("weights.safetensors")
    } else {
        latest_checkpoint(path)?.join("weights.safetensors")
    })
}

/// Weights to start from (see [`init_file`]), and the file they were read from.
fn init_weights(path: &Path) -> Result<(crate::weights::Weights, PathBuf)> {
    let file = init_file(path)?;
    let (w, _) = crate::weights::read(&file)?;
    Ok((w, file))
}

/// `RUN_DIR/init.json`, written when a run starts from another's weights (`init`): which
/// weights file it read and the SHA-256 of its bytes, so that whoever trained on from that
/// start (a CNN retrained, a run lengthened) can tell the run no longer grew from what the
/// start now holds. The file name alone cannot tell: a run retrained in place keeps it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InitRecord {
    /// The weights file read, as [`init_file`] resolved `init` when the run began.
    pub weights: PathBuf,
    /// SHA-256 of that file's bytes when it was read, lower-case hex.
    pub sha256: String,
}

impl InitRecord {
    /// The record of starting from `init` now: the file it resolves to and its digest.
    pub fn of(init: &Path) -> Result<InitRecord> {
        InitRecord::of_file(init_file(init)?)
    }

    fn of_file(weights: PathBuf) -> Result<InitRecord> {
        use sha2::Digest as _;
        let bytes = std::fs::read(&weights).map_err(io_err(&weights))?;
        let sha256 = sha2::Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        Ok(InitRecord { weights, sha256 })
    }

    /// The record of the run in `run`, `None` for a run started from scratch or one trained
    /// before runs kept it.
    pub fn read(run: &Path) -> Result<Option<InitRecord>> {
        let p = run.join("init.json");
        if !p.exists() {
            return Ok(None);
        }
        read_json(&p).map(Some)
    }
}

/// Loads into `net` every tensor of `w` whose name and shape it has; the number loaded.
///
/// An MF-CNN started from a CNN also takes the CNN's first 1x1 layer, as the slice of its own
/// (over the window's concatenated features) that reads the last frame, the one it predicts,
/// with zeros for the other frames: it starts as exactly the CNN applied to the last frame
/// (Net2Net's function-preserving initialisation, Chen et al. 2016), and learns from there
/// what the earlier frames add, instead of starting its fusion layer at random below the CNN
/// it came from.
fn init_from(net: Net, w: &crate::weights::Weights, file: &Path) -> Result<(Net, usize)> {
    let have = checkpoint::weights_of(&net);
    let mut usable: crate::weights::Weights = w
        .iter()
        .filter(|(k, t)| have.get(*k).is_some_and(|h| h.shape == t.shape))
        .map(|(k, t)| (k.clone(), t.clone()))
        .collect();
    if let (Net::MfCnn(_), Some(mine), Some(cnn), Some(bias)) = (
        &net,
        have.get("fc1.weight"),
        w.get("fc1.weight"),
        w.get("fc1.bias"),
    ) {
        if let Some(fused) = last_frame_fusion(&mine.shape, cnn) {
            usable.insert("fc1.weight".into(), fused);
            if have.get("fc1.bias").is_some_and(|h| h.shape == bias.shape) {
                usable.insert("fc1.bias".into(), bias.clone());
            }
        }
    }
    if usable.is_empty() {
        return Err(Error::Config(format!(
            "{}: no tensor fits this network",
            file.display()
        )));
    }
    // Fill the rest with the network's own values so that the check passes.
    let mut all = have;
    let n = usable.len();
    all.extend(usable);
    Ok((checkpoint::load_weights(net, &all, file)?, n))
}

/// The MF-CNN's fusion weights `[out, T * c, 1, 1]` (`shape`) that read only the last of `T`
/// frames through a CNN's first 1x1 layer `[out, c, 1, 1]`; `None` when the shapes do not
/// fit that way.
fn last_frame_fusion(
    shape: &[usize],
    cnn: &crate::weights::Named,
) -> Option<crate::weights::Named> {
    let (&[out, tc, 1, 1], &[o, c, 1, 1]) = (shape, cnn.shape.as_slice()) else {
        return None;
    };
    if o != out || c == 0 || tc % c != 0 || tc == c {
        return None;
    }
    let mut values = vec![0.0f32; out * tc];
    for r in 0..out {
        values[r * tc + tc - c..(r + 1) * tc].copy_from_slice(&cnn.values[r * c..(r + 1) * c]);
    }
    Some(crate::weights::Named {
        shape: shape.to_vec(),
        values,
    })
}

fn save_checkpoint(
    run: &Path,
    net: &Net,
    optim: &ModuleOptimizer,
    state: &TrainState,
) -> Result<()> {
    let name = format!("checkpoints/{:08}", state.iteration);
    let dir = run.join(&name);
    let staged = liquids_sim::files::Staged::begin(&dir)?;
    let tmp = staged.path().to_path_buf();
    let fmt = |p: &Path, e: String| Error::Format {
        path: p.to_path_buf(),
        what: e,
    };
    let mp = tmp.join("model.bpk");
    let bytes = net
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| fmt(&mp, format!("{e:?}")))?;
    std::fs::write(&mp, &*bytes).map_err(io_err(&mp))?;
    let op = tmp.join("optimizer.bpk");
    let bytes = optim
        .to_record()
        .into_bytes()
        .map_err(|e| fmt(&op, format!("{e:?}")))?;
    std::fs::write(&op, &*bytes).map_err(io_err(&op))?;
    checkpoint::save(net, &tmp.join("weights.safetensors"))?;
    write_json(&tmp.join("state.json"), state)?;
    staged.commit(liquids_sim::files::Existing::Replace)?;
    write_json(
        &run.join("latest.json"),
        &serde_json::json!({ "checkpoint": name }),
    )
}

fn load_checkpoint(
    dir: &Path,
    cfg: &TrainConfig,
    device: &Device,
) -> Result<(Net, ModuleOptimizer, TrainState)> {
    let fmt = |p: &Path, e: String| Error::Format {
        path: p.to_path_buf(),
        what: e,
    };
    let mp = dir.join("model.bpk");
    let bytes = std::fs::read(&mp).map_err(io_err(&mp))?;
    let rec = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| fmt(&mp, format!("{e:?}")))?;
    let net = init_locked(&cfg.net, device, None).load_record(rec);
    let op = dir.join("optimizer.bpk");
    let bytes = std::fs::read(&op).map_err(io_err(&op))?;
    let optim = adam()
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| fmt(&op, format!("{e:?}")))?;
    let state: TrainState = read_json(&dir.join("state.json"))?;
    Ok((net, optim, state))
}

/// Adam with PyTorch's defaults (betas 0.9, 0.999; epsilon 1e-8).
fn adam() -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .init()
}

/// Trains a new run into `run` (which must not hold another run), or, with `resume`,
/// continues the run in `run` from its latest checkpoint (to `iterations` when given, else
/// to its configured end). Returns the final state.
pub fn train(
    cfg: Option<&TrainConfig>,
    run: &Path,
    resume: bool,
    iterations: Option<usize>,
    device: &Device,
    progress: ProgressFn,
) -> Result<TrainState> {
    train_observed(cfg, run, resume, iterations, device, progress, None)
}

/// [`train`], scoring the network with `heldout` every `eval_every` iterations of the
/// configuration (and at the last), the scores logged in `metrics.jsonl`.
pub fn train_observed(
    cfg: Option<&TrainConfig>,
    run: &Path,
    resume: bool,
    iterations: Option<usize>,
    device: &Device,
    progress: ProgressFn,
    mut heldout: Option<HeldOutFn>,
) -> Result<TrainState> {
    let device = device.clone().autodiff();
    let cfg_path = run.join("config.json");
    let cfg: TrainConfig = if resume {
        let mut c = read_config(run)?;
        if let Some(n) = iterations {
            c.iterations = n;
            write_json(&cfg_path, &c)?;
        }
        c
    } else {
        let cfg = cfg
            .ok_or_else(|| Error::Config("a configuration is needed for a new run".into()))?
            .clone();
        cfg.validate()?;
        if cfg_path.exists() {
            return Err(Error::Config(format!(
                "{} already holds a run; use --resume to continue it, or another --out",
                run.display()
            )));
        }
        std::fs::create_dir_all(run.join("checkpoints")).map_err(io_err(run))?;
        write_json(&cfg_path, &cfg)?;
        cfg
    };
    cfg.validate()?;
    let items = items_for(&cfg)?;
    let (mut net, mut optim, mut state) = if resume {
        load_checkpoint(&latest_checkpoint(run)?, &cfg, &device)?
    } else {
        let mut net = init_locked(&cfg.net, &device, Some(cfg.seed));
        if let Some(init) = &cfg.init {
            let (w, file) = init_weights(init)?;
            write_json(&run.join("init.json"), &InitRecord::of_file(file.clone())?)?;
            net = init_from(net, &w, &file)?.0;
            if cfg.lstm_start == LstmStart::Distil {
                let frames = distil_frames(&items, crate::distil::FRAMES)?;
                let (fitted, report) =
                    crate::distil::lstm_from_cnn(net, &w, &frames, cfg.loss, cfg.seed, &device)
                        .map_err(|e| match e {
                            Error::Config(m) => Error::Config(format!("{}: {m}", file.display())),
                            e => e,
                        })?;
                net = fitted;
                write_json(&run.join("start.json"), &report)?;
            }
        }
        (
            net,
            adam(),
            TrainState {
                iteration: 0,
                items: 0,
                loss: f64::NAN,
            },
        )
    };
    // The metrics log holds exactly the iterations up to the state's.
    let metrics_path = run.join("metrics.jsonl");
    let kept: Vec<String> = std::fs::read_to_string(&metrics_path)
        .unwrap_or_default()
        .lines()
        .filter(|l| serde_json::from_str::<Metric>(l).is_ok_and(|m| m.iteration <= state.iteration))
        .map(String::from)
        .collect();
    let mut log = std::fs::File::create(&metrics_path).map_err(io_err(&metrics_path))?;
    for l in &kept {
        writeln!(log, "{l}").map_err(io_err(&metrics_path))?;
    }
    // The reader: items from the current position on, decoded ahead.
    let n = items.len();
    let todo = cfg.iterations.saturating_sub(state.iteration);
    // Each item with its reader position, which seeds its augmentation.
    let mut cache = None;
    let positions: Arc<Vec<(u64, usize)>> = Arc::new(
        (0..(todo * cfg.batch) as u64)
            .map(|k| {
                let p = state.items + k;
                (p, item_at(p, n, cfg.seed, &mut cache))
            })
            .collect(),
    );
    let order: Vec<usize> = (0..positions.len()).collect();
    let (augment, seed) = (cfg.augment, cfg.seed);
    let mut loader: Box<dyn Iterator<Item = liquids_data::Result<Item>>> = match &items {
        Items::Frames(d) => {
            let d = d.clone();
            Box::new(Loader::new(order, cfg.workers, 4 * cfg.batch, move |k| {
                let (p, i) = positions[k];
                d.get(i).map(|s| {
                    let mut item = vec![s];
                    augment.apply(&mut item, seed, p);
                    item
                })
            }))
        }
        Items::Runs(d) => {
            let d = d.clone();
            Box::new(Loader::new(order, cfg.workers, 2 * cfg.batch, move |k| {
                let (p, i) = positions[k];
                d.get(i).map(|mut item| {
                    augment.apply(&mut item, seed, p);
                    item
                })
            }))
        }
    };
    let started = Instant::now();
    let first = state.iteration;
    while state.iteration < cfg.iterations {
        let batch: Vec<Item> = (0..cfg.batch)
            .map(|_| {
                loader.next().unwrap_or_else(|| {
                    Err(liquids_data::Error::Format {
                        path: cfg.dataset.clone(),
                        what: "reader ended early".into(),
                    })
                })
            })
            .collect::<liquids_data::Result<_>>()?;
        let lr = cfg.lr_at(state.iteration);
        let (next, loss) = step(net, &mut optim, &batch, &cfg, lr, &device)?;
        if !loss.is_finite() {
            return Err(Error::Config(format!(
                "loss is {loss} at iteration {}; stopped, the last good checkpoint is {}",
                state.iteration + 1,
                latest_checkpoint(run)
                    .map(|p| p.display().to_string())
                    .unwrap_or_else(|_| "none".into())
            )));
        }
        net = next;
        state.iteration += 1;
        state.items += cfg.batch as u64;
        state.loss = loss;
        let scored = match (cfg.eval_every, heldout.as_mut()) {
            (Some(k), Some(f)) if state.iteration % k == 0 || state.iteration == cfg.iterations => {
                Some(f(&net.valid())?)
            }
            _ => None,
        };
        let secs = started.elapsed().as_secs_f64();
        let m = Metric {
            iteration: state.iteration,
            loss,
            its_per_s: (state.iteration - first) as f64 / secs.max(1e-9),
            seconds: secs,
            heldout_loss: scored.map(|h| h.loss),
            heldout_f1: scored.and_then(|h| h.f1),
            train_subset_loss: scored.and_then(|h| h.training).map(|t| t.0),
            train_subset_f1: scored.and_then(|h| h.training).and_then(|t| t.1),
        };
        writeln!(log, "{}", serde_json::to_string(&m).unwrap_or_default())
            .map_err(io_err(&metrics_path))?;
        progress(&m);
        if state.iteration % cfg.checkpoint_every == 0 || state.iteration == cfg.iterations {
            log.flush().map_err(io_err(&metrics_path))?;
            save_checkpoint(run, &net, &optim, &state)?;
        }
    }
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::s;

    /// The paper's detection config of `kind` for E1, on a dataset path that is never opened.
    fn detection_e1(kind: ModelKind) -> TrainConfig {
        TrainConfig::paper(kind, Task::Detection, PathBuf::from("d"), Experiment::E1)
    }

    #[test]
    fn repeated_negatives_follow_the_part_and_a_repeat_of_one_leaves_it_unchanged() {
        let seq = |id: &str, liquid: bool| Seq {
            id: id.into(),
            frames: 0..1,
            size: (1, 1),
            liquid,
            splits: Default::default(),
        };
        let part = [
            seq("a", true),
            seq("n1", false),
            seq("b", true),
            seq("n2", false),
        ];
        let ids = |r: usize| -> Vec<String> {
            with_negatives_repeated(part.iter().collect(), r)
                .iter()
                .map(|s| s.id.clone())
                .collect()
        };
        assert_eq!(ids(1), ["a", "n1", "b", "n2"]);
        assert_eq!(ids(3), ["a", "n1", "b", "n2", "n1", "n2", "n1", "n2"]);
        let mut c = detection_e1(ModelKind::Lstm);
        c.negative_repeat = 0;
        assert!(c.validate().is_err());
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

    fn net(kind: ModelKind, window: usize, device: &Device, seed: u64) -> Net {
        let cfg = NetConfig {
            kind,
            channels: 3,
            layers: 5,
            window,
        };
        init_locked(&cfg, device, Some(seed))
    }

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn an_mf_cnn_started_from_a_cnn_is_that_cnn_on_its_last_frame() {
        let dev = Device::flex();
        let Net::Cnn(cnn) = net(ModelKind::Cnn, 1, &dev, 1) else {
            unreachable!()
        };
        let w = checkpoint::weights_of(&Net::Cnn(cnn.clone()));
        let (mf, n) = init_from(net(ModelKind::MfCnn, 3, &dev, 2), &w, Path::new("cnn")).unwrap();
        // The trunk, both 1x1 layers (the first as the last frame's slice) and the deconv.
        assert_eq!(n, w.len());
        let Net::MfCnn(mf) = mf else { unreachable!() };
        let x = Tensor::<5>::random([2, 3, 3, 24, 32], burn::tensor::Distribution::Default, &dev);
        let last = x
            .clone()
            .slice(s![.., 2..3, .., .., ..])
            .reshape([2, 3, 24, 32]);
        let (a, b) = (values(mf.forward(x)), values(cnn.forward(last)));
        let worst = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "MF-CNN differs from its CNN by {worst}");
        // The earlier frames' weights are zero, not left at random.
        let fused = &checkpoint::weights_of(&Net::MfCnn(mf))["fc1.weight"];
        assert_eq!(fused.shape, [64, 96, 1, 1]);
        assert!(fused.values[..64].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn a_trunk_at_a_fraction_of_the_rate_moves_by_that_fraction_and_at_zero_stays() {
        let dev = Device::flex().autodiff();
        let x = Tensor::<4>::random([1, 3, 24, 32], burn::tensor::Distribution::Default, &dev);
        let lr = 1e-3;
        for trunk_lr in [1.0, 0.1, 0.0] {
            let start = freeze_if(net(ModelKind::Cnn, 1, &dev, 3), trunk_lr);
            let before = checkpoint::weights_of(&start);
            let Net::Cnn(m) = start else { unreachable!() };
            let grads = m.forward(x.clone()).powi_scalar(2).mean().backward();
            let mut optim = adam();
            let after = checkpoint::weights_of(&Net::Cnn(update(
                &mut optim,
                lr,
                trunk_lr,
                m,
                |m| &m.trunk,
                grads,
            )));
            // Adam's first step moves a parameter by about the rate, whatever its gradient.
            let moved = |name: &str| {
                let (a, b) = (&before[name].values, &after[name].values);
                a.iter()
                    .zip(b)
                    .map(|(p, q)| (p - q).abs() as f64)
                    .fold(0.0, f64::max)
            };
            let (trunk, head) = (moved("trunk.convs.0.weight"), moved("fc1.weight"));
            assert!((head / lr - 1.0).abs() < 0.01, "head moved {head}");
            assert!(
                (trunk / lr - trunk_lr).abs() < 0.01,
                "trunk at {trunk_lr}: moved {trunk}"
            );
        }
        let mut c = TrainConfig::paper(ModelKind::Cnn, Task::Detection, "d".into(), Experiment::E1);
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

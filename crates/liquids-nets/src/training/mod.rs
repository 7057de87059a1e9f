//! Training: Adam on the weighted loss, batches from the dataset readers (decoded ahead in
//! background threads), periodic checkpoints that hold everything needed to continue exactly
//! (weights with their parameter identities, Adam's moments, the iteration, which fixes the
//! reader position and the crops), a JSON-lines metrics log, and initialisation from another
//! run or checkpoint. The run directory and its files: [`crate::run_dir`].
//!
//! - [`config`]: what a run depends on ([`TrainConfig`]);
//! - `batch`: the items of a run, their seeded order and their tensors;
//! - `step`: one optimisation step and Adam;
//! - `init`: the init chain (a run started from another's weights);
//! - here: the loop ([`train`], [`train_observed`]).

use std::io::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::tensor::Device;
use liquids_data::reader::Loader;

pub(crate) mod batch;
pub mod config;
mod init;
pub(crate) mod step;

pub use config::{task_io, LrSchedule, LstmStart, TrainConfig};

use crate::checkpoint;
use crate::run_dir::{InitRecord, Metric, RunDir, TrainState};
use crate::{io_err, Error, Net, Result};
use batch::{Item, Items};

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

/// Progress of training.
pub type ProgressFn<'a> = &'a mut dyn FnMut(&Metric);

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
    let rd = RunDir::new(run);
    let cfg: TrainConfig = if resume {
        let mut c = rd.config()?;
        if let Some(n) = iterations {
            c.iterations = n;
            rd.write_config(&c)?;
        }
        c
    } else {
        let cfg = cfg
            .ok_or_else(|| Error::Config("a configuration is needed for a new run".into()))?
            .clone();
        cfg.validate()?;
        if rd.file(RunDir::CONFIG).exists() {
            return Err(Error::Config(format!(
                "{} already holds a run; use --resume to continue it, or another --out",
                run.display()
            )));
        }
        std::fs::create_dir_all(rd.file(RunDir::CHECKPOINTS)).map_err(io_err(run))?;
        rd.write_config(&cfg)?;
        cfg
    };
    cfg.validate()?;
    let items = batch::items_for(&cfg)?;
    let (mut net, mut optim, mut state) = if resume {
        RunDir::load_checkpoint(&rd.latest_checkpoint()?, &cfg, &device)?
    } else {
        let mut net = checkpoint::init_locked(&cfg.net, &device, Some(cfg.seed));
        if let Some(init) = &cfg.init {
            let (w, file) = init::init_weights(init)?;
            rd.write_init_record(&InitRecord::of_file(file.clone())?)?;
            net = init::init_from(net, &w, &file)?.0;
            if cfg.lstm_start == LstmStart::Distil {
                let frames = batch::distil_frames(&items, crate::distil::FRAMES)?;
                let (fitted, report) =
                    crate::distil::lstm_from_cnn(net, &w, &frames, cfg.loss, cfg.seed, &device)
                        .map_err(|e| match e {
                            Error::Config(m) => Error::Config(format!("{}: {m}", file.display())),
                            e => e,
                        })?;
                net = fitted;
                rd.write_start_report(&report)?;
            }
        }
        (
            net,
            step::adam(),
            TrainState {
                iteration: 0,
                items: 0,
                loss: f64::NAN,
            },
        )
    };
    // The metrics log holds exactly the iterations up to the state's.
    let metrics_path = rd.file(RunDir::METRICS);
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
                (p, batch::item_at(p, n, cfg.seed, &mut cache))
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
        let (next, loss) = step::step(net, &mut optim, &batch, &cfg, lr, &device)?;
        if !loss.is_finite() {
            return Err(Error::Config(format!(
                "loss is {loss} at iteration {}; stopped, the last good checkpoint is {}",
                state.iteration + 1,
                rd.latest_checkpoint()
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
            rd.save_checkpoint(&net, &optim, &state)?;
        }
    }
    Ok(state)
}

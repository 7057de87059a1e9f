//! `liquids train`: train a network on a dataset split, or resume a run.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Parser;
use liquids_data::Experiment;
use liquids_data::Target;
use liquids_eval::evaluation::HeldOutSubset;
use liquids_nets::training::{train_observed, LrSchedule, LstmStart, TrainConfig};
use liquids_nets::ModelKind;

use crate::names::names;
use crate::progress::bar;

#[derive(Parser)]
pub struct Args {
    /// cnn, mfcnn or lstm.
    #[arg(long, default_value = "cnn", value_parser = names(&ModelKind::ALL, ModelKind::name))]
    model: ModelKind,
    /// detection (visible liquid from RGB), tracking (all liquid from the segmented map) or
    /// both (all liquid from RGB).
    #[arg(long, default_value = "detection", value_parser = names(&Target::ALL, Target::name))]
    task: Target,
    /// The dataset directory.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Experiment whose training part is used: e1, e2, e3, e4.
    #[arg(long, default_value = "e1", value_parser = names(&Experiment::ALL, Experiment::name))]
    split: Experiment,
    /// Train on 160x160 crops around liquid (pre-training).
    #[arg(long)]
    crops: bool,
    /// Start from these weights (a run directory, checkpoint directory or .safetensors, or a
    /// shipped network's name).
    #[arg(long, value_name = "RUN_OR_CKPT", value_parser = crate::names::network)]
    init: Option<PathBuf>,
    /// Iterations (the paper: 61,000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Items per iteration (paper: 32 CNN, 1 MF-CNN, 5 LSTM-CNN).
    #[arg(long)]
    batch: Option<usize>,
    /// MF-CNN window (32).
    #[arg(long)]
    window: Option<usize>,
    /// LSTM unroll (32 detection, 160 tracking).
    #[arg(long)]
    unroll: Option<usize>,
    /// Truncated back-propagation chunk for the LSTM (32).
    #[arg(long)]
    bptt: Option<usize>,
    /// Adam learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Learning-rate schedule: constant (the paper's) or cosine (decay from --lr to 0 over
    /// the run).
    #[arg(long, value_parser = crate::names::names(&LrSchedule::ALL, LrSchedule::name))]
    lr_schedule: Option<LrSchedule>,
    /// The trunk's learning rate as a fraction F of --lr, in [0, 1] (1: one rate, the
    /// paper's; 0: the trunk frozen, e.g. fine-tuning only the layers a network adds to the
    /// trunk it was started from with --init).
    #[arg(long, value_name = "F")]
    trunk_lr: Option<f64>,
    /// How an LSTM-CNN started from a CNN with --init gets its LSTM and the 1x1 layer after
    /// it: random (drawn, seeded; only the trunk and deconvolution come from the CNN) or
    /// distil (fitted to the CNN's 1x1 layers on training frames, the recurrent paths
    /// closed, so it starts as a 20-unit approximation of its CNN; RUN/start.json says how
    /// close).
    #[arg(long, value_parser = crate::names::names(&LstmStart::ALL, LstmStart::name))]
    lstm_start: Option<LstmStart>,
    /// Each training sequence without liquid (a negative) is trained on N times as often
    /// as it is in the split (1: once, the paper's): weights the pours the networks should
    /// call empty.
    #[arg(long, value_name = "N")]
    negative_repeat: Option<usize>,
    /// Mirror each training item left-right with probability 1/2 (input and labels together).
    #[arg(long)]
    flip: bool,
    /// Colour jitter J in [0, 0.5]: each RGB channel of a training item scaled by a factor in
    /// [1-J, 1+J] and shifted by one offset in [-J/2, J/2] (detection and both; 0: off).
    #[arg(long, value_name = "J", default_value_t = 0.0)]
    colour_jitter: f32,
    /// Sensor blur: each RGB training item blurred by a Gaussian of sigma drawn in [0, PX]
    /// pixels (at most 3; 0: off). No preset uses it: with --noise 0.04, added to flip and
    /// colour jitter 0.2, it lowered the quick E1 CNN's F1 at home and on SPlisHSPlasH's pours
    /// and gained nothing on Mitsuba's (docs/results/cross-engine/ab-sensor).
    #[arg(long, value_name = "PX", default_value_t = 0.0)]
    blur: f32,
    /// Sensor noise: additive Gaussian noise on each RGB training item, its standard deviation
    /// drawn in [0, STD] (0..1 intensity, at most 0.2) per item, its values per pixel and frame
    /// (0: off). No preset uses it (see --blur).
    #[arg(long, value_name = "STD", default_value_t = 0.0)]
    noise: f32,
    /// Loss weights of liquid and other pixels, POSITIVE,NEGATIVE (the paper's 1.0,0.1).
    #[arg(long, value_name = "POS,NEG", value_parser = parse_weights)]
    loss_weights: Option<liquids_nets::loss::LossWeights>,
    /// Seed of weights, data order and crops.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Checkpoint every N iterations.
    #[arg(long, default_value_t = 500)]
    checkpoint_every: usize,
    /// Score the network on a fixed subset of the split's test part every K iterations (and
    /// at the end): held-out loss and best F1 at slack 2 in metrics.jsonl, drawn by `liquids
    /// eval --run` as curves.png.
    #[arg(long, value_name = "K")]
    eval_every: Option<usize>,
    /// Test sequences in the held-out subset (the first, in id order).
    #[arg(long, default_value_t = liquids_eval::evaluation::HELDOUT_SEQUENCES, value_name = "N")]
    eval_sequences: usize,
    /// Frames of each held-out sequence scored (from its first).
    #[arg(long, default_value_t = liquids_eval::evaluation::HELDOUT_FRAMES, value_name = "N")]
    eval_frames: usize,
    /// Device: flex or cpu (burn's CPU backend), wgpu (Vulkan, Metal or DX12; Mesa's
    /// lavapipe on a CPU machine) or cuda; the last two need a build with that feature.
    #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
    device: String,
    /// Continue the run in this directory from its latest checkpoint.
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// The run directory.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `POS,NEG`: two finite, non-negative weights, not both 0.
fn parse_weights(s: &str) -> std::result::Result<liquids_nets::loss::LossWeights, String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [p, n] = parts.as_slice() else {
        return Err(format!("{s:?}: expected POSITIVE,NEGATIVE, e.g. 1.0,0.1"));
    };
    let num = |t: &str| {
        t.trim()
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| format!("{t:?}: a weight must be a non-negative number"))
    };
    let (positive, negative) = (num(p)?, num(n)?);
    if positive + negative == 0.0 {
        return Err("the weights cannot both be 0".into());
    }
    Ok(liquids_nets::loss::LossWeights { positive, negative })
}

/// The devices `--device` takes: `flex` and `cpu` (the same, burn's CPU backend), `wgpu`
/// and `cuda` (when the binary is built with that cargo feature).
pub const DEVICES: [&str; 4] = ["flex", "cpu", "wgpu", "cuda"];

#[allow(dead_code)] // unused in a build with every GPU feature
fn without_feature(name: &str) -> String {
    format!(
        "--device {name}: this binary was built without the {name} feature; build it with \
         `cargo build --release -p liquids --features {name}`"
    )
}

/// The device named on the command line (one of [`DEVICES`]).
pub fn device(name: &str) -> Result<burn::tensor::Device> {
    match name {
        "flex" | "cpu" => Ok(burn::tensor::Device::flex()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(burn::tensor::Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(burn::tensor::Device::wgpu(
            burn::tensor::DeviceKind::DefaultDevice,
        )),
        #[cfg(not(feature = "cuda"))]
        "cuda" => bail!(without_feature(name)),
        #[cfg(not(feature = "wgpu"))]
        "wgpu" => bail!(without_feature(name)),
        _ => bail!("--device {name}: the devices are {}", DEVICES.join(", ")),
    }
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    let dev = device(&a.device)?;
    let pb = bar(0, "it", quiet);
    pb.set_prefix("train");
    let mut progress = |m: &liquids_nets::run_dir::Metric| {
        pb.set_position(m.iteration as u64);
        match (m.heldout_loss, m.heldout_f1) {
            (Some(l), f1) => pb.set_message(format!(
                "loss {:.4}  held-out loss {l:.4}, F1 {}  training subset F1 {}  {:.2} it/s",
                m.loss,
                f1.map_or("undefined".into(), |f| format!("{f:.3}")),
                m.train_subset_f1
                    .map_or("undefined".into(), |f| format!("{f:.3}")),
                m.its_per_s
            )),
            _ => pb.set_message(format!("loss {:.4}  {:.2} it/s", m.loss, m.its_per_s)),
        }
    };
    // The held-out subset of a run that scores itself while it trains.
    let subset = |cfg: &TrainConfig| -> Result<Option<HeldOutSubset>> {
        if cfg.eval_every.is_none() {
            return Ok(None);
        }
        HeldOutSubset::new(
            &cfg.dataset,
            cfg.split,
            cfg.task,
            a.eval_sequences,
            a.eval_frames,
            cfg.loss,
        )
        .map(Some)
        .context("--eval-every")
    };
    let (run, state) = if let Some(run) = &a.resume {
        let cfg = liquids_nets::run_dir::RunDir::new(run)
            .config()
            .with_context(|| format!("reading the run {}", run.display()))?;
        pb.set_length(a.iterations.unwrap_or(cfg.iterations) as u64);
        let held = subset(&cfg)?;
        let mut score = held.as_ref().map(HeldOutSubset::hook);
        let hook = score
            .as_mut()
            .map(|f| f as liquids_nets::training::HeldOutFn);
        let s = train_observed(None, run, true, a.iterations, &dev, &mut progress, hook)
            .with_context(|| format!("resuming {}", run.display()))?;
        (run.clone(), s)
    } else {
        let Some(out) = &a.out else {
            bail!("--out RUN_DIR (or --resume RUN_DIR) is required")
        };
        let Some(dataset) = &a.dataset else {
            bail!("--dataset is required")
        };
        let (kind, task, split) = (a.model, a.task, a.split);
        let mut cfg = TrainConfig::paper(kind, task, dataset.clone(), split);
        cfg.crop = a.crops.then_some(160);
        cfg.init = a.init.clone();
        cfg.seed = a.seed;
        cfg.checkpoint_every = a.checkpoint_every;
        if let Some(v) = a.iterations {
            cfg.iterations = v;
        }
        if let Some(v) = a.batch {
            cfg.batch = v;
        }
        if let Some(v) = a.window {
            cfg.net.window = v;
        }
        if let Some(v) = a.unroll {
            cfg.unroll = v;
        }
        if let Some(v) = a.bptt {
            cfg.bptt = v;
        }
        if let Some(v) = a.lr {
            cfg.lr = v;
        }
        if let Some(v) = a.lr_schedule {
            cfg.lr_schedule = v;
        }
        if let Some(v) = a.trunk_lr {
            cfg.trunk_lr = v;
        }
        if let Some(v) = a.lstm_start {
            cfg.lstm_start = v;
        }
        if let Some(v) = a.negative_repeat {
            cfg.negative_repeat = v;
        }
        if let Some(w) = a.loss_weights {
            cfg.loss = w;
        }
        cfg.augment = liquids_data::Augment {
            flip: a.flip,
            colour: a.colour_jitter,
            blur: a.blur,
            noise: a.noise,
        };
        cfg.eval_every = a.eval_every;
        pb.set_length(cfg.iterations as u64);
        let held = subset(&cfg)?;
        let mut score = held.as_ref().map(HeldOutSubset::hook);
        let hook = score
            .as_mut()
            .map(|f| f as liquids_nets::training::HeldOutFn);
        let s = train_observed(Some(&cfg), out, false, None, &dev, &mut progress, hook)
            .with_context(|| format!("training into {}", out.display()))?;
        (out.clone(), s)
    };
    pb.finish_and_clear();
    let start = run.join("start.json");
    if let Ok(text) = std::fs::read_to_string(&start) {
        let r: liquids_nets::distil::DistilReport =
            serde_json::from_str(&text).with_context(|| format!("reading {}", start.display()))?;
        println!(
            "LSTM start fitted to the CNN on {} training frames ({:.1} s): residual {:.4} of \
             the CNN's spread ({:.4} as drawn at random)",
            r.frames, r.seconds, r.residual, r.residual_random
        );
    }
    println!(
        "{}: {} iterations, last loss {:.5}; latest checkpoint {}",
        run.display(),
        state.iteration,
        state.loss,
        liquids_nets::run_dir::RunDir::new(&run)
            .latest_checkpoint()?
            .display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_weights_take_two_non_negative_numbers() {
        let w = parse_weights("1.0, 0.25").unwrap();
        assert_eq!((w.positive, w.negative), (1.0, 0.25));
        assert!(parse_weights("1.0")
            .unwrap_err()
            .contains("POSITIVE,NEGATIVE"));
        assert!(parse_weights("1,-1").unwrap_err().contains("non-negative"));
        assert!(parse_weights("0,0").unwrap_err().contains("both be 0"));
        assert!(parse_weights("nan,1").is_err());
    }
}

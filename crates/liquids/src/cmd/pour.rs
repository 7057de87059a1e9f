//! `liquids pour`: closed-loop pouring trials in simulation, one or a bench of them, and the
//! volume model perception pours with.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::Experiment;
use liquids_nets::Net;
use liquids_pour::estimator::Estimator;
use liquids_pour::fit::FitConfig;
use liquids_pour::network::{open_network, NetworkInfo};
use liquids_pour::perception::{FilterConfig, Perceiver, Watcher};
use liquids_pour::trial::{self, Mode, PerceptionSettings, PourResult, TrialConfig};
use liquids_pour::volume::{FitOn, VolumeModel};
use liquids_render::View;
use liquids_scene::Trajectory;
use liquids_sim::Preset;

use crate::names::names;
use crate::progress::bar;

#[derive(Parser)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    one: One,
}

#[derive(Subcommand)]
enum Command {
    /// Trials over scenes, fills and requests, in oracle mode and (with --checkpoint and
    /// --volume-model) in perception mode on the same trials; DIR/summary.json with the
    /// errors and DIR/errors.png; resumable trial by trial.
    Bench(Bench),
    /// Fit the volume model (ml in the target from a tracking network's liquid probabilities)
    /// on controlled pours of a dataset's training scenes (or its sequences) and score it,
    /// against a pixel-count baseline, on the held-out ones and with each container pair left
    /// out: VOLRUN/volume.json, VOLRUN/frames.csv, VOLRUN/pours/.
    TrainVolume(TrainVolumeArgs),
}

/// Where the estimate comes from, shared by both forms.
#[derive(clap::Args, Clone)]
struct Perception {
    /// Use the true volume in the target instead of perception: the controller alone.
    #[arg(long, conflicts_with_all = ["checkpoint", "volume_model"])]
    oracle: bool,
    /// The tracking network: a training run (its latest checkpoint) or one of its checkpoint
    /// directories; an LSTM-CNN (or CNN) trained with --task both (E4, from RGB) or --task
    /// tracking (E3, from the segmented map); or a shipped one's name (`e4-lstm`, `e3-lstm`).
    #[arg(long, requires = "volume_model", value_parser = crate::names::network)]
    checkpoint: Option<PathBuf>,
    /// The volume model (`liquids pour train-volume --out VOLRUN`).
    #[arg(long, requires = "checkpoint")]
    volume_model: Option<PathBuf>,
    /// The view rendered for the network, AZIMUTH-ELEVATION-DISTANCE (as `liquids render
    /// --view`): the volume model's by default (its data's view).
    #[arg(long, value_parser = parse_view)]
    view: Option<View>,
    /// Device of the network: flex or cpu (burn's CPU backend), wgpu or cuda (builds with that
    /// feature).
    #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
    device: String,
    /// No video of the perception trial (pour.mp4).
    #[arg(long)]
    no_video: bool,
}

/// A network and a volume model, loaded and checked against each other.
struct Watching {
    net: Net,
    info: NetworkInfo,
    model: VolumeModel,
    settings: PerceptionSettings,
    device: burn::tensor::Device,
    video: bool,
}

impl Perception {
    /// The perception side, or `None` in oracle mode; refuses to guess which.
    fn load(&self) -> Result<Option<Watching>> {
        if self.oracle {
            return Ok(None);
        }
        let (Some(ckpt), Some(vol)) = (&self.checkpoint, &self.volume_model) else {
            bail!(
                "perception needs --checkpoint RUN (a tracking network) and --volume-model \
                 VOLRUN (`liquids pour train-volume`); or --oracle for the true volume"
            );
        };
        let device = super::train::device(&self.device)?;
        let (net, info) = open_network(ckpt, &device)
            .with_context(|| format!("--checkpoint {}", ckpt.display()))?;
        let model =
            VolumeModel::read(vol).with_context(|| format!("--volume-model {}", vol.display()))?;
        if model.network.weights != info.weights {
            eprintln!(
                "warning: the volume model {} was fitted on the probabilities of {}, and this \
                 pour runs {}",
                vol.display(),
                model.network.weights.display(),
                info.weights.display()
            );
        }
        let view = self.view.unwrap_or(model.view());
        if view != model.view() {
            eprintln!(
                "warning: the volume model {} was fitted on sequences seen from {}; this pour \
                 renders from {view}, and its estimates may not hold",
                vol.display(),
                model.view()
            );
        }
        let settings = PerceptionSettings {
            checkpoint: info.weights.clone(),
            volume_model: vol.clone(),
            view,
            filter: FilterConfig::default(),
        };
        Ok(Some(Watching {
            net,
            info,
            model,
            settings,
            device,
            video: !self.no_video,
        }))
    }
}

#[derive(clap::Args)]
struct One {
    #[command(flatten)]
    containers: super::simulate::Containers,
    /// The amount to pour into the target (ml).
    #[arg(long, value_name = "ML", allow_negative_numbers = true)]
    target_ml: Option<f64>,
    /// Resolution preset: quick, default or fine.
    #[arg(long, default_value = "quick", value_parser = names(&Preset::ALL, Preset::name))]
    preset: Preset,
    /// Seed of the initial particles.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    perception: Perception,
    /// The trial's directory: sim/, series.csv, pour.json (and pour.mp4 with perception).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct Bench {
    /// Trials in all: trial i pours request (i + i / 3) mod R of --targets, from scene i mod 3
    /// (cup into bowl, bottle into dog dish, mug into fruit bowl) at fill 0.9 or 0.6
    /// (alternating every 3 trials), seed i.
    #[arg(long, default_value_t = 12)]
    trials: usize,
    /// Requests (ml), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "50,100,150")]
    targets: Vec<f64>,
    /// Resolution preset: quick, default or fine.
    #[arg(long, default_value = "quick", value_parser = names(&Preset::ALL, Preset::name))]
    preset: Preset,
    #[command(flatten)]
    perception: Perception,
    /// The bench's directory: trials/NNN/{oracle,perception}/, summary.json, errors.png.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct TrainVolumeArgs {
    /// The dataset (`liquids generate`; `--preset pour` is made for this).
    #[arg(long)]
    dataset: PathBuf,
    /// The tracking network (a training run or one of its checkpoints, or a shipped one's
    /// name: `e4-lstm`, `e3-lstm`).
    #[arg(long, value_parser = crate::names::network)]
    checkpoint: PathBuf,
    /// The split whose training and test parts are used: the network's by default.
    #[arg(long, value_parser = names(&Experiment::ALL, Experiment::name))]
    split: Option<Experiment>,
    /// Only sequences seen from this view (AZIMUTH-ELEVATION-DISTANCE): by default the view
    /// of most training sequences.
    #[arg(long, value_parser = parse_view)]
    view: Option<View>,
    /// Ridge penalty of the regression, per frame, on standardised features.
    #[arg(long, default_value_t = 1e-3)]
    ridge: f64,
    /// Controlled pours (the oracle controller) made for the fit and its scoring, on the
    /// scenes of the dataset's simulations in turn, simulated and rendered into
    /// OUT/pours/NNN/ (resumable): the thin, regulated stream of a closed-loop pour, which the
    /// dataset's fixed trajectories do not show.
    #[arg(long, default_value_t = 12)]
    pours: usize,
    /// What the regression is fitted on (both kinds are scored).
    #[arg(long, default_value = "pours", value_parser = names(&FitOn::ALL, FitOn::name))]
    fit_on: FitOn,
    /// How far the source's silhouette is grown before it is left out of the inflow band
    /// (pixels of the network's map).
    #[arg(long, default_value_t = liquids_pour::volume::SOURCE_GROW_PX)]
    source_grow_px: usize,
    /// Device of the network.
    #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
    device: String,
    /// The volume model's directory.
    #[arg(long)]
    out: PathBuf,
}

fn parse_view(s: &str) -> std::result::Result<View, String> {
    s.parse::<View>().map_err(|e| e.to_string())
}

fn run_trial(
    cfg: &TrialConfig,
    out: &Path,
    watching: Option<&Watching>,
    quiet: bool,
    label: &str,
) -> Result<PourResult> {
    if let Some(done) = trial::finished(cfg, out)? {
        return Ok(done);
    }
    let sim = cfg.sim_config();
    let frames = sim.frames() as u64;
    let pb = bar(frames, "frames", quiet);
    pb.set_prefix(label.to_string());
    struct Shown<'a, E: Estimator> {
        inner: E,
        pb: &'a indicatif::ProgressBar,
    }
    impl<E: Estimator> Estimator for Shown<'_, E> {
        fn estimate(
            &mut self,
            p: &liquids_sim::controlled::ControlledPour,
        ) -> liquids_pour::Result<f64> {
            let e = self.inner.estimate(p)?;
            self.pb.set_position(p.frame() as u64);
            self.pb.set_message(format!(
                "tilt {:.0} deg, {e:.1} ml estimated, {:.1} ml in the target",
                p.tilt().0,
                p.volumes().target_ml
            ));
            Ok(e)
        }
        fn spent(&self) -> (liquids_pour::estimator::PerceptionTiming, f64) {
            self.inner.spent()
        }
        fn finish(&mut self, out: &Path) -> liquids_pour::Result<()> {
            self.inner.finish(out)
        }
    }
    let r = match (cfg.mode, watching) {
        (Mode::Oracle, _) => trial::run(
            cfg,
            out,
            &mut Shown {
                inner: liquids_pour::Oracle,
                pb: &pb,
            },
        ),
        (Mode::Perception, Some(w)) => {
            let scene = liquids_scene::Scene::new(cfg.scene)?;
            let perceiver = Perceiver::new(
                &w.net,
                &w.info,
                &w.model,
                scene,
                Some(w.settings.view),
                w.settings.filter,
                (sim.solver.spacing, sim.fps, sim.frames()),
                &w.device,
            )?;
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            let watcher = Watcher::new(perceiver, out, w.video, cfg.target_ml, sim.fps)?;
            trial::run(
                cfg,
                out,
                &mut Shown {
                    inner: watcher,
                    pb: &pb,
                },
            )
        }
        (Mode::Perception, None) => bail!("perception mode without a network"),
    }
    .with_context(|| format!("trial {}", out.display()))?;
    pb.finish_and_clear();
    Ok(r)
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    match a.command {
        Some(Command::Bench(b)) => bench(b, quiet),
        Some(Command::TrainVolume(t)) => train_volume(t, quiet),
        None => {
            let o = a.one;
            let (Some(target_ml), Some(out)) = (o.target_ml, o.out) else {
                bail!("liquids pour needs --target-ml and --out (or a subcommand)");
            };
            // The trajectory is unused: the controller tilts.
            let scene = o.containers.scene(Trajectory::Slow);
            let watching = o.perception.load()?;
            let mode = if watching.is_some() {
                Mode::Perception
            } else {
                Mode::Oracle
            };
            let mut cfg = TrialConfig::new(scene, o.preset, target_ml, mode);
            cfg.seed = o.seed;
            cfg.perception = watching.as_ref().map(|w| w.settings.clone());
            cfg.validate()?;
            let r = run_trial(&cfg, &out, watching.as_ref(), quiet, "pour")?;
            println!(
                "poured {:.1} ml of {:.1} ({:+.1} ml; estimated {:.1}), spilled {:.1} ml; turned \
                 back at {}; {}",
                r.poured_ml,
                r.target_ml,
                r.error_ml,
                r.estimated_ml,
                r.spilled_ml,
                r.stopped_at_s
                    .map_or("never".into(), |t| format!("{t:.2} s")),
                out.join("pour.json").display()
            );
            Ok(())
        }
    }
}

/// The training simulations of the network's dataset split and of the volume model.
fn training_sims(w: &Watching) -> Result<Vec<String>> {
    let mut sims = w.model.train_sims.clone();
    let ds = liquids_data::reader::Dataset::open(&w.info.dataset)
        .with_context(|| format!("the network's dataset {}", w.info.dataset.display()))?;
    if let Some(json) = ds.synthetic() {
        let train: Vec<String> = ds
            .split(w.info.split, liquids_data::Part::Train)
            .iter()
            .map(|s| s.id.clone())
            .collect();
        sims.extend(
            json.sequences
                .iter()
                .filter(|e| train.contains(&e.id))
                .map(|e| e.sim.clone()),
        );
    }
    sims.sort();
    sims.dedup();
    Ok(sims)
}

fn bench(b: Bench, quiet: bool) -> Result<()> {
    let watching = b.perception.load()?;
    let mut modes = vec![(Mode::Oracle, None)];
    if let Some(w) = &watching {
        modes.push((Mode::Perception, Some(w.settings.clone())));
    }
    let plan = liquids_pour::bench::plan(b.trials, &b.targets, b.preset, &modes, &b.out)?;
    if let Some(w) = &watching {
        let seen = liquids_pour::bench::seen_in_training(&plan, &training_sims(w)?);
        if !seen.is_empty() {
            eprintln!(
                "warning: trials pour scenes and fills that the network or the volume model \
                 trained on: {}; they are not held out",
                seen.join(", ")
            );
        }
    }
    let mut results = Vec::new();
    for (i, (cfg, dir)) in plan.iter().enumerate() {
        let label = format!("trial {}/{}", i + 1, plan.len());
        let r = run_trial(cfg, dir, watching.as_ref(), quiet, &label)?;
        if !quiet {
            eprintln!(
                "{label} ({:?}): {} into {} at {:.0} %: {:.1} of {:.0} ml ({:+.1}), estimated {:.1}",
                cfg.mode,
                cfg.scene.source,
                cfg.scene.target,
                100.0 * cfg.scene.fill,
                r.poured_ml,
                r.target_ml,
                r.error_ml,
                r.estimated_ml
            );
        }
        results.push(r);
    }
    let summary = liquids_pour::bench::summarize(b.preset, &results);
    liquids_pour::bench::write_summary(&b.out, &summary)?;
    for m in &summary.modes {
        println!(
            "{} trials ({:?}): mean |error| {:.2} ml, median {:.2}, max {:.2}; bias {:+.2} ml; mean spill {:.2} ml",
            m.trials,
            m.mode,
            m.mean_abs_error_ml,
            m.median_abs_error_ml,
            m.max_abs_error_ml,
            m.mean_error_ml,
            m.spilled_ml,
        );
    }
    println!(
        "{} and {}",
        b.out.join(liquids_pour::bench::SUMMARY_FILE).display(),
        b.out.join(liquids_pour::bench::ERRORS_PNG).display()
    );
    Ok(())
}

fn train_volume(t: TrainVolumeArgs, quiet: bool) -> Result<()> {
    let device = super::train::device(&t.device)?;
    let (net, info) = open_network(&t.checkpoint, &device)
        .with_context(|| format!("--checkpoint {}", t.checkpoint.display()))?;
    let pb = bar(0, "steps", quiet);
    pb.set_prefix("volume model");
    let cfg = FitConfig {
        split: t.split,
        view: t.view,
        ridge: t.ridge,
        pours: t.pours,
        fit_on: t.fit_on,
        source_grow_px: t.source_grow_px,
        ..FitConfig::new(t.dataset.clone())
    };
    let m = liquids_pour::fit::fit(&cfg, &net, &info, &device, &t.out, &mut |done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .with_context(|| format!("fitting on {}", t.dataset.display()))?;
    pb.finish_and_clear();
    let (held, train) = (&m.sequences.heldout, &m.sequences.train);
    println!(
        "volume model {} (fitted on {}): the dataset's held-out sequences ({}, {} frames, mean \
         truth {:.1} ml): mean |error| {:.2} ml per frame, pixel-count baseline {:.2} ml \
         (training sequences: {:.2} and {:.2})",
        t.out.join("volume.json").display(),
        m.fit_on,
        held.sequences,
        held.frames,
        held.mean_truth_ml,
        held.mean_abs_error_ml,
        held.baseline_mean_abs_error_ml,
        train.mean_abs_error_ml,
        train.baseline_mean_abs_error_ml,
    );
    if let Some(p) = &m.pours {
        let c = p.cross_pair.clone().unwrap_or_default();
        println!(
            "controlled pours: held out ({} pours, mean truth {:.1} ml) {:.2} ml per frame, \
             {:.2} at the end (baseline {:.2}); each pair scored by a fit without it ({} \
             pours): {:.2} ml per frame, {:.2} at the end (baseline {:.2})",
            p.heldout.sequences,
            p.heldout.mean_truth_ml,
            p.heldout.mean_abs_error_ml,
            p.heldout.end_abs_error_ml,
            p.heldout.baseline_mean_abs_error_ml,
            c.sequences,
            c.mean_abs_error_ml,
            c.end_abs_error_ml,
            c.baseline_mean_abs_error_ml,
        );
    }
    Ok(())
}

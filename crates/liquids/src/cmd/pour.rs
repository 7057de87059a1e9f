//! `liquids pour`: closed-loop pouring trials in simulation, one or a bench of them.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use liquids_pour::trial::{self, Mode, PourResult, TrialConfig};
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
    /// Trials over scenes, fills and requests; DIR/summary.json with the errors; resumable
    /// trial by trial.
    Bench(Bench),
}

/// Where the estimate comes from, shared by both forms.
#[derive(clap::Args, Clone)]
struct Perception {
    /// Use the true volume in the target instead of perception: the controller alone.
    #[arg(long)]
    oracle: bool,
}

impl Perception {
    fn mode(&self) -> Result<Mode> {
        if !self.oracle {
            bail!(
                "perception mode needs a volume model (`liquids pour train-volume`), which this \
                 version does not have yet; run with --oracle (the true volume) for now"
            );
        }
        Ok(Mode::Oracle)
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
    /// The trial's directory: sim/, series.csv, pour.json.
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
    /// The bench's directory: trials/NNN/ and summary.json.
    #[arg(long)]
    out: PathBuf,
}

fn run_trial(cfg: &TrialConfig, out: &Path, quiet: bool, label: &str) -> Result<PourResult> {
    let frames = cfg.sim_config().frames() as u64;
    let pb = bar(frames, "frames", quiet);
    pb.set_prefix(label.to_string());
    let mut estimate = |p: &liquids_sim::controlled::ControlledPour| {
        pb.set_position(p.frame() as u64);
        pb.set_message(format!(
            "tilt {:.0} deg, {:.1} ml in the target",
            p.tilt().0,
            p.volumes().target_ml
        ));
        trial::oracle(p)
    };
    let r =
        trial::run(cfg, out, &mut estimate).with_context(|| format!("trial {}", out.display()))?;
    pb.finish_and_clear();
    Ok(r)
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    match a.command {
        Some(Command::Bench(b)) => bench(b, quiet),
        None => {
            let o = a.one;
            let (Some(target_ml), Some(out)) = (o.target_ml, o.out) else {
                bail!("liquids pour needs --target-ml and --out (or the bench subcommand)");
            };
            let mode = o.perception.mode()?;
            // The trajectory is unused: the controller tilts.
            let scene = o.containers.scene(Trajectory::Slow);
            let mut cfg = TrialConfig::new(scene, o.preset, target_ml, mode);
            cfg.seed = o.seed;
            let r = run_trial(&cfg, &out, quiet, "pour")?;
            println!(
                "poured {:.1} ml of {:.1} ({:+.1} ml), spilled {:.1} ml; turned back at {}; {}",
                r.poured_ml,
                r.target_ml,
                r.error_ml,
                r.spilled_ml,
                r.stopped_at_s
                    .map_or("never".into(), |t| format!("{t:.2} s")),
                out.join("pour.json").display()
            );
            Ok(())
        }
    }
}

fn bench(b: Bench, quiet: bool) -> Result<()> {
    let mode = b.perception.mode()?;
    let plan = liquids_pour::bench::plan(b.trials, &b.targets, b.preset, mode, &b.out)?;
    let mut results = Vec::new();
    for (i, (cfg, dir)) in plan.iter().enumerate() {
        let label = format!("trial {}/{}", i + 1, plan.len());
        let r = run_trial(cfg, dir, quiet, &label)?;
        if !quiet {
            eprintln!(
                "{label}: {} into {} at {:.0} %: {:.1} of {:.0} ml ({:+.1})",
                cfg.scene.source,
                cfg.scene.target,
                100.0 * cfg.scene.fill,
                r.poured_ml,
                r.target_ml,
                r.error_ml
            );
        }
        results.push(r);
    }
    let summary = liquids_pour::bench::summarize(b.preset, &results);
    liquids_pour::bench::write_summary(&b.out, &summary)?;
    for m in &summary.modes {
        println!(
            "{} trials ({:?}): mean |error| {:.2} ml, median {:.2}, max {:.2}; bias {:+.2} ml; mean spill {:.2} ml; {}",
            m.trials,
            m.mode,
            m.mean_abs_error_ml,
            m.median_abs_error_ml,
            m.max_abs_error_ml,
            m.mean_error_ml,
            m.spilled_ml,
            b.out.join("summary.json").display()
        );
    }
    Ok(())
}

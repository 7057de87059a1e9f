//! `liquids experiment`: the paper's experiments end to end, resumable stage by stage.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use liquids_data::Experiment;
use liquids_eval::experiment::{self, ExperimentPreset};

#[derive(Parser)]
pub struct Args {
    /// e1, e2, e3, e4 or all.
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(["e1", "e2", "e3", "e4", "all"]))]
    which: String,
    /// quick (minutes on 2 cores), standard (under three hours on 2 cores) or paper (the
    /// paper's dataset and schedule, for a GPU cluster).
    #[arg(long, default_value = "quick",
          value_parser = clap::builder::PossibleValuesParser::new(ExperimentPreset::NAMES))]
    preset: String,
    /// Print the plan (dataset, networks, schedule) and stop.
    #[arg(long)]
    dry_run: bool,
    /// Device of training and scoring: flex or cpu (burn's CPU backend), wgpu or cuda (in a
    /// build with that feature; the paper preset is sized for a GPU).
    #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
    device: String,
    /// Output directory: dataset/, runs/, eval/, figures/, REPORT.md.
    #[arg(long, required_unless_present = "dry_run")]
    out: Option<PathBuf>,
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    let which: Vec<Experiment> = if a.which == "all" {
        Experiment::ALL.to_vec()
    } else {
        vec![a
            .which
            .parse()
            .context("experiment (e1, e2, e3, e4 or all)")?]
    };
    let preset = ExperimentPreset::named(&a.preset).context("--preset")?;
    let plan = liquids_data::plan(&preset.dataset).context("planning the dataset")?;
    if a.dry_run {
        println!(
            "preset {}: dataset {} ({} simulations, {} sequences of {} frames at {}x{}, grid of {} renders per simulation; test simulations: {})",
            preset.name,
            preset.dataset.name,
            plan.sims.len(),
            plan.sequences.len(),
            preset.dataset.frames[1] - preset.dataset.frames[0],
            preset.dataset.width,
            preset.dataset.height,
            plan.grid_size,
            plan.test_sims.join(", ")
        );
        for e in &which {
            for (m, t) in ExperimentPreset::networks(*e) {
                let train = plan
                    .sequences
                    .iter()
                    .filter(|s| s.splits.get(*e) == Some(liquids_data::Part::Train))
                    .count();
                let test = plan
                    .sequences
                    .iter()
                    .filter(|s| s.splits.get(*e) == Some(liquids_data::Part::Test))
                    .count();
                println!("  {e}: train {m} for {t} on {train} sequences ({} iterations), evaluate on {test}", preset.iterations_of(*e, m));
            }
        }
        return Ok(());
    }
    let Some(out) = a.out else {
        anyhow::bail!("--out is required")
    };
    let device = super::train::device(&a.device)?;
    let rows = experiment::run(&which, &preset, &out, &device, &mut |m| {
        if !quiet {
            eprintln!("[experiment] {m}");
        }
    })
    .with_context(|| format!("experiment {} into {}", a.which, out.display()))?;
    for r in &rows {
        let f = r
            .summary
            .slacks
            .iter()
            .find(|s| s.slack == 2.0)
            .and_then(|s| s.best_f1);
        println!(
            "{} {} ({}): best F1 at slack 2 = {}",
            r.experiment,
            r.model,
            r.task,
            f.map_or("undefined".into(), |v| format!("{v:.3}"))
        );
    }
    println!("report: {}", out.join("REPORT.md").display());
    Ok(())
}

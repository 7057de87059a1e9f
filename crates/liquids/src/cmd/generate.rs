//! `liquids generate`: a dataset from a preset or a TOML file, whole or one shard of it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Parser;
use liquids_data::{generate, DatasetConfig, Event, Phase, Shard};

use crate::names::names;
use crate::progress::bar;

#[derive(Parser)]
pub struct Args {
    /// `quick`, `standard`, `pour`, `paper`, or a TOML file (see `--print-preset`).
    #[arg(long, default_value = "quick")]
    preset: String,
    /// Print the preset's TOML (a starting point for your own) and exit.
    #[arg(long, value_name = "PRESET")]
    print_preset: Option<String>,
    /// This process's slice `K/N` (K from 0). Without it: SLURM_ARRAY_TASK_ID /
    /// SLURM_ARRAY_TASK_COUNT, or JOB_COMPLETION_INDEX / LIQUIDS_SHARDS, or the whole dataset.
    #[arg(long)]
    shard: Option<String>,
    /// `sims`, `renders`, or `all` (simulations, then renders).
    #[arg(long, default_value = "all", value_parser = names(&Phase::ALL, Phase::name))]
    phase: Phase,
    /// The dataset directory.
    #[arg(long, required_unless_present = "print_preset")]
    out: Option<PathBuf>,
}

/// Loads a preset by name or a TOML file by path.
pub fn load_config(preset: &str) -> Result<DatasetConfig> {
    if preset.ends_with(".toml") || Path::new(preset).is_file() {
        return DatasetConfig::from_toml(Path::new(preset))
            .with_context(|| format!("reading dataset configuration {preset}"));
    }
    DatasetConfig::preset(preset).context("--preset")
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    if let Some(p) = &a.print_preset {
        print!("{}", load_config(p)?.to_toml_documented());
        return Ok(());
    }
    let Some(out) = a.out.as_deref() else {
        bail!("--out is required");
    };
    let cfg = load_config(&a.preset)?;
    let phase = a.phase;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).context("--shard")?,
        None => Shard::from_env(|k| std::env::var(k).ok())
            .context("shard from the environment")?
            .unwrap_or(Shard::ALL),
    };
    let pb = bar(0, "frames", quiet);
    pb.set_prefix(format!("generate {} shard {shard}", cfg.name));
    let summary = generate(&cfg, out, shard, phase, &mut |e| match e {
        Event::Total(n) => pb.set_length(n),
        Event::Item(s) => pb.set_message(s),
        Event::Frames(n) => pb.inc(n),
    })
    .with_context(|| format!("generating {} into {}", cfg.name, out.display()))?;
    pb.finish_and_clear();
    println!(
        "{} shard {shard} phase {}: {} simulations run ({} already done), {} sequences rendered ({} already done), {} frames in {:.1} s",
        out.display(),
        phase,
        summary.sims_done,
        summary.sims_skipped,
        summary.sequences_done,
        summary.sequences_skipped,
        summary.frames_rendered,
        summary.seconds
    );
    if !summary.sequences_waiting.is_empty() {
        bail!(
            "{} sequences of this shard wait for simulations other shards make ({} ...); run `--phase renders` once every shard's simulations are done",
            summary.sequences_waiting.len(),
            summary.sequences_waiting[0]
        );
    }
    Ok(())
}

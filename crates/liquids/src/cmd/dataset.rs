//! `liquids dataset verify|stats`: check a dataset, repair it, describe it.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::{generate, verify, Phase, Shard};

#[derive(Parser)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check every simulation and sequence; exit non-zero on any problem.
    Verify {
        /// The dataset directory.
        dataset: PathBuf,
        /// Regenerate the broken or missing simulations and sequences (only those).
        #[arg(long)]
        repair: bool,
    },
    /// Sequences per variable value, frames, liquid-pixel fractions, bytes.
    Stats {
        /// The dataset directory.
        dataset: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    match a.command {
        Command::Verify { dataset, repair } => {
            let real = liquids_data::Dataset::open(&dataset).is_ok_and(|d| d.synthetic().is_none());
            if real {
                let (d, problems) = verify::verify_real(&dataset)
                    .with_context(|| format!("verifying {}", dataset.display()))?;
                for p in &problems {
                    println!("{}: {}", p.path.display(), p.what);
                }
                if !problems.is_empty() {
                    bail!(
                        "{} problems in {} (real recordings cannot be repaired: import them again with --replace)",
                        problems.len(),
                        dataset.display()
                    );
                }
                println!(
                    "{}: {} real recordings verified, no problems",
                    dataset.display(),
                    d.recordings.len()
                );
                return Ok(());
            }
            let (d, problems) = verify::verify(&dataset)
                .with_context(|| format!("verifying {}", dataset.display()))?;
            for p in &problems {
                println!("{}: {}", p.path.display(), p.what);
            }
            if problems.is_empty() {
                println!(
                    "{}: {} simulations and {} sequences verified, no problems",
                    dataset.display(),
                    d.sims.len(),
                    d.sequences.len()
                );
                return Ok(());
            }
            if !repair {
                bail!("{} problems in {}", problems.len(), dataset.display());
            }
            let removed = verify::remove_broken(&dataset, &problems)?;
            eprintln!("repairing {} simulations and sequences", removed.len());
            generate(&d.config, &dataset, Shard::ALL, Phase::All, &mut |_| {})
                .with_context(|| format!("regenerating into {}", dataset.display()))?;
            let (_, left) = verify::verify(&dataset)?;
            for p in &left {
                println!("{}: {}", p.path.display(), p.what);
            }
            if !left.is_empty() {
                bail!("{} problems remain after repair", left.len());
            }
            if !quiet {
                eprintln!("repaired");
            }
            println!(
                "{}: repaired {} items; verified, no problems",
                dataset.display(),
                removed.len()
            );
            Ok(())
        }
        Command::Stats { dataset, json } => {
            let st = verify::stats(&dataset)
                .with_context(|| format!("reading {}", dataset.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&st)?);
                return Ok(());
            }
            println!(
                "{}: {} sequences ({} on disk), {} frames, {:.1} MB; liquid pixels: {:.3} % visible, {:.3} % visible or hidden",
                dataset.display(),
                st.sequences,
                st.sequences_present,
                st.frames,
                st.bytes as f64 / 1e6,
                100.0 * st.visible_liquid_fraction,
                100.0 * st.all_liquid_fraction
            );
            for (var, values) in &st.per_variable {
                let list: Vec<String> = values.iter().map(|(v, n)| format!("{v}: {n}")).collect();
                println!("  {var}: {}", list.join(", "));
            }
            Ok(())
        }
    }
}

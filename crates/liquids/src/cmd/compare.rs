//! `liquids compare`: is run B better than run A? The best F1 of two evaluations and the 95 %
//! bootstrap interval of the difference, resampling test sequences (paired when both scored
//! the same ones).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

#[derive(Parser)]
pub struct Args {
    /// Evaluation A: a directory with `sequences.json` (`liquids eval --run/--checkpoint
    /// --out A`, or an experiment's `DIR/eval/NAME`).
    a: PathBuf,
    /// Evaluation B, compared against A (the interval is of B - A).
    b: PathBuf,
    /// Slack (pixels): one of the levels both were scored at.
    #[arg(long, default_value_t = 2.0)]
    slack: f64,
    /// Bootstrap resamples of the test sequences.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    resamples: u64,
    /// Seed of the resampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the comparison as JSON instead of words.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let c = liquids_eval::compare::compare(&a.a, &a.b, a.slack, a.resamples as usize, a.seed)
        .with_context(|| format!("comparing {} with {}", a.b.display(), a.a.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&c)?);
        return Ok(());
    }
    let f = |x: Option<f64>| x.map_or("undefined".into(), |v| format!("{v:.3}"));
    println!(
        "A {}: best F1 {} at slack {} ({} test sequences)",
        a.a.display(),
        f(c.best_f1[0]),
        c.slack,
        c.sequences[0]
    );
    println!(
        "B {}: best F1 {} ({} test sequences)",
        a.b.display(),
        f(c.best_f1[1]),
        c.sequences[1]
    );
    let how = if c.paired {
        "paired, the same test sequences"
    } else {
        "unpaired, different test sequences"
    };
    match (c.difference_ci95, c.verdict) {
        (Some([lo, hi]), Some(v)) => println!(
            "B - A: 95 % interval {lo:+.3} .. {hi:+.3} ({} resamples, {how}): B > A {}",
            c.resamples,
            v.words()
        ),
        _ => println!("B - A: undefined (no resample has a defined F1 on both sides)"),
    }
    Ok(())
}

//! `liquids eval`: pixel precision and recall at slack of liquid-probability maps.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use liquids_eval::score::{pair_files, score_pairs, write_report, Task};

#[derive(Parser)]
pub struct Args {
    /// Folder of predictions: per label X.png, X.png (8/16-bit grey probability) or X.npy.
    #[arg(long)]
    predictions: PathBuf,
    /// Folder of label PNGs (our RGBA convention).
    #[arg(long)]
    labels: PathBuf,
    /// detection (visible liquid, A = 255) or tracking (all liquid, B = 255).
    #[arg(long, default_value = "detection")]
    task: String,
    /// Slack levels in pixels, comma separated.
    #[arg(long, default_value = "0,1,2,4,8", value_delimiter = ',')]
    slack: Vec<f64>,
    /// Output directory (pr.csv, summary.json).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args, _quiet: bool) -> Result<()> {
    let task = match a.task.as_str() {
        "detection" => Task::Detection,
        "tracking" => Task::Tracking,
        t => anyhow::bail!("--task {t}: expected detection or tracking"),
    };
    if a.slack.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
        anyhow::bail!(
            "--slack {:?}: slack levels must be non-negative numbers",
            a.slack
        );
    }
    let t = std::time::Instant::now();
    let pairs = pair_files(&a.predictions, &a.labels).context("pairing predictions with labels")?;
    let acc = score_pairs(&pairs, task, &a.slack).context("scoring")?;
    let s = write_report(&acc, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    let f = |v: Option<f64>| v.map_or("undefined".to_string(), |x| format!("{x:.3}"));
    println!(
        "{} frames in {:.2} s -> {}",
        s.frames,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    for x in &s.slacks {
        println!(
            "  slack {}: best F1 {} at t = {}, AP {}, P/R at 0.5 {} / {}",
            x.slack,
            f(x.best_f1),
            f(x.best_threshold),
            f(x.average_precision),
            f(x.precision_at_half),
            f(x.recall_at_half)
        );
    }
    Ok(())
}

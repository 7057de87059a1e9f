//! `liquids eval`: pixel precision and recall at slack of liquid-probability maps.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use liquids_data::Experiment;
use liquids_data::Target;
use liquids_eval::score::{pair_files, score_pairs, write_report};

use crate::names::names;

#[derive(Parser)]
pub struct Args {
    /// A training run directory (its latest checkpoint) or a shipped network's name (`liquids
    /// models`) to evaluate on --dataset.
    #[arg(long, conflicts_with_all = ["predictions", "checkpoint"], value_parser = crate::names::network)]
    run: Option<PathBuf>,
    /// A checkpoint (.safetensors, ours or PyTorch's; a run; a shipped network's name) to
    /// evaluate on --dataset.
    #[arg(long, conflicts_with = "predictions", value_parser = crate::names::network)]
    checkpoint: Option<PathBuf>,
    /// The dataset whose test split is scored (with --run or --checkpoint).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Experiment whose test part is scored: e1, e2, e3, e4.
    #[arg(long, default_value = "e1", value_parser = names(&Experiment::ALL, Experiment::name))]
    split: Experiment,
    /// Folder of predictions: per label X.png, X.png (8/16-bit grey probability) or X.npy.
    #[arg(long, requires = "labels")]
    predictions: Option<PathBuf>,
    /// Folder of label PNGs (our RGBA convention).
    #[arg(long)]
    labels: Option<PathBuf>,
    /// detection (visible liquid, A = 255), tracking (all liquid from the segmented map; with a
    /// network) or both (all liquid from RGB; with a network); with --predictions, tracking
    /// and both score against all liquid (B = 255). Default: with --run, the run's task (its
    /// config.json); otherwise detection.
    #[arg(long, value_parser = names(&Target::ALL, Target::name))]
    task: Option<Target>,
    /// With --run/--checkpoint: 95 % confidence intervals from this many resamples of the test
    /// sequences (written to bootstrap.json).
    #[arg(long)]
    bootstrap: Option<usize>,
    /// Slack levels in pixels, comma separated.
    #[arg(long, default_value = "0,1,2,4,8", value_delimiter = ',')]
    slack: Vec<f64>,
    /// With --run/--checkpoint: heatmap videos (input | labels | heatmap) of the first N test
    /// sequences in id order, N a number or `all` (0: none) [default: 4]. Written as
    /// videos/<sequence>.mp4 with ffmpeg, else as videos/<sequence>/NNNNNN.png.
    #[arg(long, value_parser = parse_videos)]
    videos: Option<Videos>,
    /// Output directory: pr.csv, pr.svg, pr.png, summary.json; with --run/--checkpoint also
    /// grid.png, selected/ and videos/.
    #[arg(long)]
    out: PathBuf,
}

/// How many sequences get a video.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Videos {
    /// The first this many.
    First(usize),
    /// Every test sequence.
    All,
}

fn parse_videos(s: &str) -> std::result::Result<Videos, String> {
    if s == "all" {
        return Ok(Videos::All);
    }
    s.parse()
        .map(Videos::First)
        .map_err(|_| format!("{s:?}: expected a number of sequences or `all`"))
}

pub fn run(a: Args, _quiet: bool) -> Result<()> {
    let task = match (a.task, &a.run) {
        (Some(t), _) => t,
        (None, Some(run)) => run_task(run)?,
        (None, None) => Target::Detection,
    };
    if a.slack.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
        anyhow::bail!(
            "--slack {:?}: slack levels must be non-negative numbers",
            a.slack
        );
    }
    let t = std::time::Instant::now();
    if a.predictions.is_some() && a.videos.is_some() {
        anyhow::bail!("--videos needs --run or --checkpoint with --dataset");
    }
    let s = if let Some(pred) = &a.predictions {
        let Some(labels) = &a.labels else {
            anyhow::bail!("--labels is required with --predictions")
        };
        // Scored against its truth: visible liquid for detection, all liquid otherwise.
        let task = task.truth();
        let pairs = pair_files(pred, labels).context("pairing predictions with labels")?;
        let acc = score_pairs(&pairs, task, &a.slack).context("scoring")?;
        write_report(&acc, &a.out).with_context(|| format!("writing {}", a.out.display()))?
    } else {
        let ckpt = match (&a.run, &a.checkpoint) {
            (Some(run), _) => liquids_nets::run_dir::RunDir::new(run)
                .latest_weights()
                .with_context(|| format!("{}: no checkpoint", run.display()))?,
            (None, Some(c)) => c.clone(),
            (None, None) => anyhow::bail!(
                "give --predictions and --labels, or --run / --checkpoint with --dataset"
            ),
        };
        let Some(dataset) = &a.dataset else {
            anyhow::bail!("--dataset is required with --run or --checkpoint")
        };
        let dev = super::train::device("flex")?;
        let net = liquids_nets::checkpoint::load(&ckpt, None, None, &dev)
            .with_context(|| format!("loading {}", ckpt.display()))?;
        let split = a.split;
        let videos = match a.videos.unwrap_or(Videos::First(4)) {
            Videos::First(n) => Some(n),
            Videos::All => None,
        };
        let title = liquids_eval::qualitative::display_name(net.config().kind);
        let encoder = liquids_eval::visual::VideoEncoder::default();
        if videos != Some(0) && !encoder.available() {
            eprintln!("ffmpeg not found: videos are kept as PNG frames");
        }
        let done = liquids_eval::evaluation::evaluate_into(
            &net,
            dataset,
            split,
            task,
            &a.slack,
            &a.out,
            liquids_eval::qualitative::QualitativeOptions::new(videos, title),
            encoder,
            &dev,
        )
        .with_context(|| {
            format!(
                "evaluating {} on {} into {}",
                ckpt.display(),
                dataset.display(),
                a.out.display()
            )
        })?;
        println!(
            "{}: {} test sequences of {split}",
            ckpt.display(),
            done.per_sequence.len()
        );
        if let Some(run) = &a.run {
            liquids_eval::evaluation::write_curves(
                run,
                &a.out,
                &format!("{}: learning curves", run.display()),
            )
            .with_context(|| format!("drawing {}/metrics.jsonl", run.display()))?;
            println!(
                "  learning curves -> {}",
                a.out.join("curves.png").display()
            );
        }
        for v in &done.shown.videos {
            println!("  video {}", v.path().display());
        }
        println!(
            "  grid of {} sequences -> {}",
            done.shown.selected.len(),
            done.shown.grid.display()
        );
        if let Some(n) = a.bootstrap {
            let groups: Vec<liquids_eval::Accumulator> =
                done.per_sequence.into_iter().map(|(_, x)| x).collect();
            let iv = liquids_eval::metric::bootstrap(&groups, n, 0);
            liquids_eval::score::write_bootstrap(&a.out, &iv).with_context(|| {
                format!(
                    "writing {}",
                    a.out.join(liquids_eval::score::BOOTSTRAP).display()
                )
            })?;
            for i in &iv {
                let f = |v: Option<[f64; 2]>| {
                    v.map_or("undefined".to_string(), |[l, h]| {
                        format!("[{l:.3}, {h:.3}]")
                    })
                };
                println!(
                    "  slack {}: 95 % interval of best F1 {}, of AP {} ({n} resamples of {} sequences)",
                    i.slack,
                    f(i.best_f1),
                    f(i.average_precision),
                    groups.len()
                );
            }
        }
        done.summary
    };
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

/// The task a training run was trained for (its `config.json`).
fn run_task(run: &std::path::Path) -> Result<Target> {
    let cfg = liquids_nets::run_dir::RunDir::new(run)
        .config()
        .with_context(|| format!("reading the run {}", run.display()))?;
    Ok(cfg.task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn videos_take_a_count_or_all_and_name_anything_else() {
        assert_eq!(parse_videos("0"), Ok(Videos::First(0)));
        assert_eq!(parse_videos("12"), Ok(Videos::First(12)));
        assert_eq!(parse_videos("all"), Ok(Videos::All));
        assert!(parse_videos("some").unwrap_err().contains("\"some\""));
    }

    #[test]
    fn a_run_is_scored_for_the_task_it_was_trained_for() {
        let d = tempfile::tempdir().unwrap();
        let cfg = liquids_nets::training::TrainConfig::paper(
            liquids_nets::ModelKind::Lstm,
            Target::Tracking,
            "dataset".into(),
            Experiment::E3,
        );
        std::fs::write(
            d.path().join("config.json"),
            serde_json::to_string(&cfg).unwrap(),
        )
        .unwrap();
        assert_eq!(run_task(d.path()).unwrap(), Target::Tracking);
        let missing = run_task(&d.path().join("nothing")).unwrap_err();
        assert!(
            format!("{missing:#}").contains("config.json"),
            "{missing:#}"
        );
    }
}

//! `liquids bench`: throughput measurements that are not tests.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::reader::{shuffled, Dataset, FrameDataset, Input, Loader, RunDataset, Target};

#[derive(Parser)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Frames per second the training readers deliver from a dataset.
    Read {
        /// The dataset directory.
        dataset: PathBuf,
        /// Background decoding threads.
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Items to read per reader (at most the dataset's).
        #[arg(long, default_value_t = 200)]
        items: usize,
    },
}

pub fn run(a: Args, _quiet: bool) -> Result<()> {
    match a.command {
        Command::Read {
            dataset,
            workers,
            items,
        } => {
            let ds = Dataset::open(&dataset)
                .with_context(|| format!("opening {}", dataset.display()))?;
            let all: Vec<_> = ds.json().sequences.iter().collect();
            let (w, h) = (ds.json().config.width, ds.json().config.height);
            println!(
                "{}: {} sequences, {w}x{h}, {workers} workers",
                dataset.display(),
                all.len()
            );
            let cases: Vec<(&str, FrameDataset)> = vec![
                (
                    "frames, RGB + detection target",
                    FrameDataset::new(&ds, &all, Input::Rgb, Target::Detection, None, 0),
                ),
                (
                    "160x160 crops near liquid",
                    FrameDataset::new(&ds, &all, Input::Rgb, Target::Detection, Some(160), 0),
                ),
                (
                    "segmented 130x100 + tracking target",
                    FrameDataset::new(
                        &ds,
                        &all,
                        Input::Segmented {
                            width: 130,
                            height: 100,
                        },
                        Target::Tracking,
                        None,
                        0,
                    ),
                ),
            ];
            for (name, d) in cases {
                let n = items.min(d.len());
                let order: Vec<usize> = shuffled(d.len(), 1).into_iter().take(n).collect();
                let t = Instant::now();
                let d = std::sync::Arc::new(d);
                let dd = d.clone();
                let mut count = 0usize;
                for s in Loader::new(order, workers, 2 * workers, move |i| dd.get(i)) {
                    s?;
                    count += 1;
                }
                let secs = t.elapsed().as_secs_f64();
                println!(
                    "  {name}: {count} frames in {secs:.2} s = {:.0} frames/s",
                    count as f64 / secs
                );
            }
            let window = 32.min(ds.frames().len());
            let runs = RunDataset::windows(&ds, &all, window, Input::Rgb, Target::Detection);
            let n = (items / window).max(1).min(runs.len());
            let t = Instant::now();
            let runs = std::sync::Arc::new(runs);
            let rr = runs.clone();
            let mut frames = 0usize;
            for r in Loader::new(
                shuffled(runs.len(), 2).into_iter().take(n).collect(),
                workers,
                2,
                move |i| rr.get(i),
            ) {
                frames += r?.len();
            }
            let secs = t.elapsed().as_secs_f64();
            println!("  windows of {window} (decoded whole): {frames} frames in {secs:.2} s = {:.0} frames/s", frames as f64 / secs);
            Ok(())
        }
    }
}

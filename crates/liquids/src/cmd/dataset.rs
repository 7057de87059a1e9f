//! `liquids dataset verify|stats|dump`: check a dataset, repair it, describe it, write the
//! training readers' items as NumPy files.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::reader::{Dataset, FrameDataset, RunDataset, Sample};
use liquids_data::{generate, verify, Experiment, Part, Phase, Shard, Target};

use crate::names::names;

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
    /// Write the first items of a training reader as float32 `.npy` files (`NNNNNN.input.npy`
    /// C x H x W, or T x C x H x W for windows and sequences; `NNNNNN.target.npy` H x W or
    /// T x H x W, 1 for liquid) and `items.json` with the settings: exactly what `liquids
    /// train` reads, for other frameworks and for checking other readers against ours.
    Dump(DumpArgs),
}

/// The arguments of `liquids dataset dump`.
#[derive(clap::Args)]
struct DumpArgs {
    /// The dataset directory.
    dataset: PathBuf,
    /// frames (CNN), windows of the last --length frames (MF-CNN) or sequences of
    /// --length frames --stride apart (LSTM-CNN).
    #[arg(long, value_enum, default_value_t = ReaderKind::Frames)]
    reader: ReaderKind,
    /// Experiment: e1, e2, e3, e4.
    #[arg(long, default_value = "e1", value_parser = names(&Experiment::ALL, Experiment::name))]
    split: Experiment,
    /// Part of the experiment: train or test.
    #[arg(long, default_value = "train", value_parser = names(&Part::ALL, Part::name))]
    part: Part,
    /// detection (RGB in, visible liquid), tracking (segmented 130x100 in, all liquid) or
    /// both (RGB in, all liquid), as in `liquids train --task`.
    #[arg(long, default_value = "detection", value_parser = names(&Target::ALL, Target::name))]
    task: Target,
    /// Crop size (pixels) of crops around liquid; full frames without it.
    #[arg(long)]
    crop: Option<u32>,
    /// Seed of the crops.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames per window or sequence.
    #[arg(long, default_value_t = 4)]
    length: usize,
    /// Frames between the starts of consecutive sequences (default: --length).
    #[arg(long)]
    stride: Option<usize>,
    /// Items to write (the first; at most the reader's).
    #[arg(long, default_value_t = 20)]
    items: usize,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// The training readers of `liquids dataset dump`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum ReaderKind {
    /// Single frames (`FrameDataset`).
    Frames,
    /// Windows of the last frames (`RunDataset::windows`).
    Windows,
    /// Sequences of frames (`RunDataset::sequences`).
    Sequences,
}

/// The settings of a dump, written as `items.json`.
#[derive(serde::Serialize)]
struct DumpJson {
    dataset: PathBuf,
    reader: ReaderKind,
    split: Experiment,
    part: Part,
    task: Target,
    crop: Option<u32>,
    seed: u64,
    length: usize,
    stride: usize,
    items: usize,
    reader_items: usize,
}

fn write_items(out: &std::path::Path, i: usize, frames: &[Sample]) -> Result<()> {
    let Some(first) = frames.first() else {
        bail!("item {i} has no frames")
    };
    let (c, h, w) = (first.channels, first.height as usize, first.width as usize);
    let input: Vec<f32> = frames
        .iter()
        .flat_map(|s| s.input.iter().copied())
        .collect();
    let target: Vec<f32> = frames
        .iter()
        .flat_map(|s| s.target.iter().map(|&t| t as f32))
        .collect();
    let (ishape, tshape) = if frames.len() == 1 {
        (vec![c, h, w], vec![h, w])
    } else {
        (vec![frames.len(), c, h, w], vec![frames.len(), h, w])
    };
    let stem = format!("{i:06}");
    for (name, shape, v) in [("input", ishape, input), ("target", tshape, target)] {
        let p = out.join(format!("{stem}.{name}.npy"));
        liquids_nets::npy::write(&p, &shape, &v)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

fn dump(a: &DumpArgs) -> Result<()> {
    let (dataset, out, items, crop, seed, length) =
        (&a.dataset, &a.out, a.items, a.crop, a.seed, a.length);
    let (split, part, task) = (a.split, a.part, a.task);
    let ds = Dataset::open(dataset).with_context(|| format!("opening {}", dataset.display()))?;
    let seqs = ds.split(split, part);
    if seqs.is_empty() {
        bail!(
            "{}: no sequences in the {part} part of {split}",
            dataset.display()
        );
    }
    let (input, target) = liquids_nets::training::task_io(task);
    let stride = a.stride.unwrap_or(length).max(1);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let n = match a.reader {
        ReaderKind::Frames => {
            let r = FrameDataset::new(&ds, &seqs, input, target, crop, seed);
            for i in 0..items.min(r.len()) {
                write_items(
                    out,
                    i,
                    &[r.get(i).with_context(|| format!("reading item {i}"))?],
                )?;
            }
            r.len()
        }
        ReaderKind::Windows | ReaderKind::Sequences => {
            let r = match a.reader {
                ReaderKind::Windows => RunDataset::windows(&ds, &seqs, length, input, target),
                _ => RunDataset::sequences(&ds, &seqs, length, stride, input, target),
            }
            .with_crop(crop, seed);
            for i in 0..items.min(r.len()) {
                write_items(
                    out,
                    i,
                    &r.get(i).with_context(|| format!("reading item {i}"))?,
                )?;
            }
            r.len()
        }
    };
    let meta = DumpJson {
        dataset: dataset.to_path_buf(),
        reader: a.reader,
        split,
        part,
        task,
        crop,
        seed,
        length,
        stride,
        items: items.min(n),
        reader_items: n,
    };
    let p = out.join("items.json");
    liquids_eval::write_atomic(&p, serde_json::to_string_pretty(&meta)?.as_bytes())
        .with_context(|| format!("writing {}", p.display()))?;
    println!(
        "{}: {} of the {n} items of the {} reader ({split} {part}, {task}) -> {}",
        dataset.display(),
        items.min(n),
        serde_json::to_string(&a.reader)?.trim_matches('"'),
        out.display()
    );
    Ok(())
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
        Command::Dump(a) => dump(&a),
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

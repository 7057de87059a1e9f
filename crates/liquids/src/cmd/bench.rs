//! `liquids bench`: throughput measurements that are not tests.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::reader::{shuffled, Dataset, FrameDataset, Input, Loader, RunDataset};
use liquids_data::Target;
use liquids_nets::run_dir::RunDir;

#[derive(Parser)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time of the slack precision/recall metric (5 slack levels x 101 thresholds) over
    /// frames in memory, the truth taken from a dataset's label files (repeated as needed).
    Eval {
        /// A folder of label PNGs.
        labels: PathBuf,
        /// Frames to score.
        #[arg(long, default_value_t = 1000)]
        frames: usize,
    },
    /// Forward, training-step and streaming times of the networks, on the shapes that
    /// `torch_nets.py bench` times (run both in the same session and compare).
    Nets {
        /// Device: flex or cpu (burn's CPU backend), wgpu (Vulkan, Metal or DX12; Mesa's
        /// lavapipe on a CPU machine) or cuda; the last two need a build with that feature.
        #[arg(long, default_value = "flex", value_parser = super::train::DEVICES)]
        device: String,
    },
    /// The liquid surface's topology at some frames of a simulation: connected pieces and
    /// genus (Euler characteristic V - E + F per piece, from the mesh the renderer traces and
    /// `--export-scene` writes), and its volume against the particles'.
    Topology {
        /// The simulation directory.
        sim: PathBuf,
        /// Frames, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "110,130,150")]
        frames: Vec<usize>,
        /// Kernel support, in particle radii (the renderer's default 4).
        #[arg(long)]
        support: Option<f32>,
        /// Marching-cubes cell, in particle radii (1).
        #[arg(long)]
        cube_size: Option<f32>,
        /// Iso-surface threshold, a fraction of the rest density (0.6).
        #[arg(long)]
        iso: Option<f32>,
        /// Kernels: anisotropic (the renderer's default) or isotropic (round).
        #[arg(long, value_parser = crate::names::names(&liquids_render::Kernels::ALL, liquids_render::Kernels::name))]
        kernels: Option<liquids_render::Kernels>,
        /// Anisotropic kernels: smoothing of the centres, 0..1 (0.9).
        #[arg(long)]
        smoothing: Option<f32>,
    },
    /// The cross-engine benchmark: held-out pours simulated by SPlisHSPlasH and rendered by
    /// Mitsuba 3 (engines nobody here wrote), labelled exactly in our convention, scored for
    /// every network in a 2x2 of solver x renderer (best F1 at slack 2, 95 % intervals);
    /// DIR/results.json, DIR/REPORT.md, DIR/grid-<task>.png. Resumable. The peers run in the Python
    /// that `bench/peer/cross-engine/setup.sh` makes.
    CrossEngine(CrossEngineArgs),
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

#[derive(Parser)]
struct CrossEngineArgs {
    /// An experiment directory (`liquids experiment --out`): its networks (runs/<name>), their
    /// in-domain evaluations (eval/<name>) and, unless --dataset, its dataset.
    #[arg(long, required_unless_present = "network")]
    experiment: Option<PathBuf>,
    /// A network to score, NAME=RUN_DIR or NAME=SHIPPED (repeatable; with --experiment,
    /// instead of its runs).
    #[arg(long, value_parser = parse_network)]
    network: Vec<(String, PathBuf)>,
    /// The dataset whose held-out (E1 test) sequences are the scenes.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Held-out sequences to take, round-robin over the test simulations.
    #[arg(long, default_value_t = 8)]
    sequences: usize,
    /// Mitsuba's samples per pixel.
    #[arg(long, default_value_t = 16)]
    spp: u32,
    /// The Python with mitsuba and pysplishsplash [default: $LIQUIDS_PEER_PYTHON, else
    /// /var/tmp/liquids-peers/bin/python, where setup.sh puts them].
    #[arg(long)]
    python: Option<PathBuf>,
    /// The peer scripts' folder [default: bench/peer/cross-engine of this source tree].
    #[arg(long)]
    peers: Option<PathBuf>,
    /// Threads of the foreign solver.
    #[arg(long, default_value_t = 2)]
    solver_threads: usize,
    /// Bootstrap resamples of the sequences for the intervals.
    #[arg(long, default_value_t = 1000)]
    resamples: usize,
    /// Seed of the resamples and of Mitsuba's sampler and palette.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

fn parse_network(s: &str) -> std::result::Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((n, p)) if !n.is_empty() && !p.is_empty() => {
            Ok((n.to_string(), crate::names::network(p)?))
        }
        _ => Err(format!("{s:?}: expected NAME=RUN_DIR")),
    }
}

/// The networks of an experiment directory: every run under `runs/` that has a checkpoint,
/// in name order, with its evaluation's summary.
fn experiment_networks(dir: &std::path::Path) -> Result<Vec<liquids_eval::cross_engine::Network>> {
    let exp = liquids_eval::experiment::ExperimentDir::new(dir);
    let runs = exp.runs();
    let mut names: Vec<String> = std::fs::read_dir(&runs)
        .with_context(|| format!("reading {}", runs.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| {
            let run = RunDir::new(e.path());
            run.exists() && run.latest_checkpoint().is_ok()
        })
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    anyhow::ensure!(!names.is_empty(), "{}: no trained runs", runs.display());
    Ok(names
        .into_iter()
        .map(|n| {
            let summary = exp.eval(&n).join(liquids_eval::score::SUMMARY);
            liquids_eval::cross_engine::Network {
                run: runs.join(&n),
                in_domain: summary.is_file().then_some(summary),
                name: n,
            }
        })
        .collect())
}

/// `liquids bench cross-engine`.
fn cross_engine(a: CrossEngineArgs, quiet: bool) -> Result<()> {
    let mut networks = match (&a.experiment, a.network.is_empty()) {
        (Some(e), true) => experiment_networks(e)?,
        _ => Vec::new(),
    };
    for (name, run) in &a.network {
        networks.push(liquids_eval::cross_engine::Network {
            name: name.clone(),
            run: run.clone(),
            in_domain: None,
        });
    }
    let dataset = match (&a.dataset, &a.experiment) {
        (Some(d), _) => d.clone(),
        (None, Some(e)) => liquids_eval::experiment::ExperimentDir::new(e).dataset(),
        (None, None) => anyhow::bail!("give --dataset (or --experiment, whose dataset is used)"),
    };
    let python = a.python.clone().unwrap_or_else(|| {
        std::env::var_os("LIQUIDS_PEER_PYTHON")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("/var/tmp/liquids-peers/bin/python"))
    });
    let peers = a.peers.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/peer/cross-engine")
    });
    let mut cfg =
        liquids_eval::cross_engine::CrossEngineConfig::new(dataset, networks, python, peers);
    cfg.sequences = a.sequences;
    cfg.spp = a.spp;
    cfg.solver_threads = a.solver_threads;
    cfg.resamples = a.resamples;
    cfg.seed = a.seed;
    let dev = super::train::device("flex")?;
    let started = Instant::now();
    let r = liquids_eval::cross_engine::run(&cfg, &a.out, &dev, &mut |p| {
        let liquids_eval::cross_engine::Progress::Stage(s) = p;
        if !quiet {
            eprintln!("[{:>6.0} s] {s}", started.elapsed().as_secs_f64());
        }
    })
    .with_context(|| format!("cross-engine benchmark into {}", a.out.display()))?;
    print!("{}", liquids_eval::cross_engine::report(&r));
    println!("-> {}", a.out.join("results.json").display());
    Ok(())
}

/// `liquids bench topology`.
fn topology(
    sim: &std::path::Path,
    frames: &[usize],
    cfg: &liquids_render::SurfaceConfig,
) -> Result<()> {
    let meta = liquids_sim::sim_dir::read_meta(sim)
        .with_context(|| format!("reading {}", sim.display()))?;
    let path = sim.join(&meta.files.particles);
    let mut reader = liquids_sim::FramesReader::open(&path)
        .with_context(|| format!("reading {}", path.display()))?;
    let spacing = meta.config.solver.spacing;
    println!(
        "{} ({} particles of {:.1} mm; surface: {:?} kernels, support {} r, cells {} r, iso {}, smoothing {})",
        meta.id,
        reader.particles(),
        1e3 * spacing,
        cfg.kernels,
        cfg.support,
        cfg.cube_size,
        cfg.iso,
        cfg.smoothing
    );
    println!("frame  pieces  genus  open  triangles  mesh/particle volume  ms");
    let (mut pieces, mut genera) = (Vec::new(), Vec::new());
    for &k in frames {
        let f = reader
            .frame(k)
            .with_context(|| format!("frame {k} of {}", path.display()))?;
        let t = Instant::now();
        let mesh = liquids_render::surface::reconstruct(&f.positions, spacing, cfg)
            .with_context(|| format!("surface of frame {k}"))?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let p = mesh.pieces();
        let genus: i64 = p.iter().filter_map(|x| x.genus()).sum();
        let open = p.iter().filter(|x| x.genus().is_none()).count();
        let particles = f.positions.len() as f64 * (spacing as f64).powi(3);
        println!(
            "{k:5}  {:6}  {genus:5}  {open:4}  {:9}  {:20.3}  {ms:.0}",
            p.len(),
            mesh.triangles.len(),
            mesh.volume() / particles
        );
        pieces.push(p.len());
        genera.push(genus);
    }
    let median = |v: &mut Vec<i64>| {
        v.sort_unstable();
        v[v.len() / 2]
    };
    if !frames.is_empty() {
        let mut p: Vec<i64> = pieces.iter().map(|&x| x as i64).collect();
        println!(
            "median over the frames: {} pieces, genus {}",
            median(&mut p),
            median(&mut genera)
        );
    }
    Ok(())
}

fn median_ms(warm: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    let mut ts = Vec::new();
    for i in 0..warm + reps {
        let t = Instant::now();
        f();
        if i >= warm {
            ts.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    ts.sort_by(|a, b| a.total_cmp(b));
    ts[ts.len() / 2]
}

fn nets(device: &str) -> Result<()> {
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Distribution, Int, Tensor};
    use liquids_nets::inference::{LstmStream, MfStream};
    use liquids_nets::loss::{weighted_loss, LossWeights};
    use liquids_nets::{ModelKind, Net, NetConfig};
    let dev = super::train::device(device)?;
    let ad = dev.clone().autodiff();
    let sync = |t: Tensor<4>| {
        let _ = t
            .slice(burn::tensor::s![0..1, 0..1, 0..1, 0..1])
            .into_scalar::<f32>();
    };
    let cfg = |kind, window| NetConfig {
        kind,
        channels: 3,
        layers: 5,
        window,
    };
    println!(
        "liquids-nets on {device}, {} threads (median ms; compare with torch_nets.py bench)",
        rayon::current_num_threads()
    );
    dev.seed(0);
    let Net::Cnn(cnn) = cfg(ModelKind::Cnn, 32).init(&dev) else {
        unreachable!()
    };
    let x = Tensor::<4>::random([1, 3, 300, 400], Distribution::Default, &dev);
    let ms = median_ms(2, 5, || sync(cnn.forward(x.clone())));
    println!("cnn forward 1x3x300x400: {ms:.1} ms   [torch_nets.py bench --model cnn --height 300 --width 400: forward_ms]");
    ad.seed(0);
    let Net::Cnn(mut m) = cfg(ModelKind::Cnn, 32).init(&ad) else {
        unreachable!()
    };
    let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
    let x = Tensor::<4>::random([4, 3, 152, 200], Distribution::Default, &ad);
    let t: Tensor<3, Int> = Tensor::<3>::random([4, 152, 200], Distribution::Default, &ad)
        .greater_elem(0.9)
        .int();
    let ms = median_ms(1, 3, || {
        let loss = weighted_loss(m.forward(x.clone()), t.clone(), LossWeights::default());
        let g = GradientsParams::from_grads(loss.backward(), &m);
        m = opt.step(1e-4, m.clone(), g);
        sync(m.fc1.weight.val().reshape([1, 1, 64, 32]));
    });
    println!("cnn train step 4x3x152x200: {ms:.1} ms   [--model cnn --batch 4 --height 152 --width 200: train_step_ms]");
    let Net::MfCnn(mf) = cfg(ModelKind::MfCnn, 8).init(&dev) else {
        unreachable!()
    };
    let x = Tensor::<5>::random([1, 8, 3, 152, 200], Distribution::Default, &dev);
    let ms = median_ms(2, 5, || sync(mf.forward(x.clone())));
    println!("mfcnn forward window 8 at 152x200: {ms:.1} ms   [--model mfcnn --window 8 --height 152 --width 200: forward_ms]");
    let frame = Tensor::<4>::random([1, 3, 152, 200], Distribution::Default, &dev);
    let mut stream = MfStream::new(&mf);
    for _ in 0..8 {
        sync(stream.push(frame.clone()));
    }
    let ms = median_ms(2, 5, || sync(stream.push(frame.clone())));
    println!("mfcnn streaming, per new frame (window 8, 152x200): {ms:.1} ms   [no torch equivalent: torch recomputes the window]");
    ad.seed(0);
    let Net::Lstm(mut lm) = cfg(ModelKind::Lstm, 32).init(&ad) else {
        unreachable!()
    };
    let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
    let x = Tensor::<5>::random([4, 1, 3, 152, 200], Distribution::Default, &ad);
    let t: Tensor<3, Int> = Tensor::<3>::random([4, 152, 200], Distribution::Default, &ad)
        .greater_elem(0.9)
        .int();
    let ms = median_ms(1, 3, || {
        let logits = lm.forward(x.clone(), None).reshape([4, 2, 152, 200]);
        let loss = weighted_loss(logits, t.clone(), LossWeights::default());
        let g = GradientsParams::from_grads(loss.backward(), &lm);
        lm = opt.step(1e-4, lm.clone(), g);
        sync(lm.fc2.weight.val().reshape([1, 1, 64, 20]));
    });
    println!("lstm train step, 4 steps at 152x200: {ms:.1} ms   [--model lstm --steps 4 --height 152 --width 200: train_step_ms]");
    let Net::Lstm(l) = cfg(ModelKind::Lstm, 32).init(&dev) else {
        unreachable!()
    };
    let frame = Tensor::<4>::random([1, 3, 300, 400], Distribution::Default, &dev);
    let mut stream = LstmStream::new(&l);
    sync(stream.push(frame.clone()));
    let ms = median_ms(2, 5, || sync(stream.push(frame.clone())));
    println!("lstm streaming, per frame at 300x400: {ms:.1} ms   [--model lstm --steps 1 --height 300 --width 400: forward_ms]");
    Ok(())
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    match a.command {
        Command::CrossEngine(c) => cross_engine(c, quiet),
        Command::Nets { device } => nets(&device),
        Command::Eval { labels, frames } => {
            use liquids_data::Target;
            use liquids_eval::score::read_truth;
            let mut files: Vec<PathBuf> = std::fs::read_dir(&labels)
                .with_context(|| format!("reading {}", labels.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "png"))
                .collect();
            files.sort();
            anyhow::ensure!(!files.is_empty(), "{}: no label PNGs", labels.display());
            let truths: Vec<(usize, usize, Vec<bool>)> = files
                .iter()
                .map(|f| read_truth(f, Target::Tracking))
                .collect::<liquids_eval::Result<_>>()?;
            let data: Vec<(Vec<f32>, Vec<bool>, usize, usize)> = (0..frames)
                .map(|k| {
                    let (w, h, t) = &truths[k % truths.len()];
                    // A plausible prediction: high on the truth shifted by 2 px, graded noise elsewhere.
                    let p = (0..w * h)
                        .map(|i| {
                            let j = i.saturating_sub(2);
                            let base = if t[j] { 0.8 } else { 0.05 };
                            (base + 0.2 * (((i * 2654435761 + k * 97) % 1000) as f32 / 1000.0))
                                .min(1.0)
                        })
                        .collect();
                    (p, t.clone(), *w, *h)
                })
                .collect();
            let (w, h) = (data[0].2, data[0].3);
            let t = Instant::now();
            let mut acc = liquids_eval::Accumulator::new(&liquids_eval::DEFAULT_SLACKS);
            acc.add_all(&data);
            let secs = t.elapsed().as_secs_f64();
            let liquid: u64 = acc.counts[0].truth;
            println!(
                "{frames} frames of {w}x{h} ({:.2} % liquid), 5 slack levels x 101 thresholds: {secs:.2} s ({:.1} ms/frame, {} threads)",
                100.0 * liquid as f64 / (frames * w * h) as f64,
                1e3 * secs / frames as f64,
                rayon::current_num_threads()
            );
            Ok(())
        }
        Command::Topology {
            sim,
            frames,
            support,
            cube_size,
            iso,
            kernels,
            smoothing,
        } => {
            let mut cfg = liquids_render::SurfaceConfig::default();
            cfg.kernels = kernels.unwrap_or(cfg.kernels);
            cfg.smoothing = smoothing.unwrap_or(cfg.smoothing);
            cfg.support = support.unwrap_or(cfg.support);
            cfg.cube_size = cube_size.unwrap_or(cfg.cube_size);
            cfg.iso = iso.unwrap_or(cfg.iso);
            cfg.validate().context("surface settings")?;
            topology(&sim, &frames, &cfg)
        }
        Command::Read {
            dataset,
            workers,
            items,
        } => {
            let ds = Dataset::open(&dataset)
                .with_context(|| format!("opening {}", dataset.display()))?;
            let all: Vec<_> = ds.sequences().iter().collect();
            let Some(&(w, h)) = all.first().map(|s| &s.size) else {
                anyhow::bail!("{}: no sequences", dataset.display())
            };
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
            let window = 32.min(all[0].frames.len());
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

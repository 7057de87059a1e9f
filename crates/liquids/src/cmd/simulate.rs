//! `liquids simulate`: one pouring scene, or all 81.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::scripted::{self, Progress};
use liquids_sim::{Preset, SimConfig, SimReport};

use crate::names::names;
use crate::progress::bar;

/// Extra per-frame exports.
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum Export {
    /// One binary PLY point cloud per frame in SIM_DIR/ply/.
    Ply,
}

/// The containers and fill of a pouring scene (`liquids simulate`, `liquids pour`).
#[derive(clap::Args)]
pub struct Containers {
    /// Source container: cup, bottle or mug.
    #[arg(long, default_value = "cup", value_parser = names(&ContainerKind::SOURCES, ContainerKind::name))]
    cup: ContainerKind,
    /// Target container: bowl, dog-dish or fruit-bowl.
    #[arg(long, default_value = "bowl", value_parser = names(&ContainerKind::TARGETS, ContainerKind::name))]
    bowl: ContainerKind,
    /// Initial fill of the source, a fraction of its brimful volume in (0, 1).
    #[arg(long, default_value_t = 0.6, allow_negative_numbers = true)]
    fill: f64,
}

impl Containers {
    /// The scene of these containers and fill, tilted by `trajectory`.
    pub fn scene(&self, trajectory: Trajectory) -> SceneConfig {
        SceneConfig {
            source: self.cup,
            target: self.bowl,
            fill: self.fill,
            trajectory,
        }
    }
}

#[derive(Parser)]
pub struct Args {
    #[command(flatten)]
    containers: Containers,
    /// Pouring trajectory: slow, fast or partial.
    #[arg(long, default_value = "slow", value_parser = names(&Trajectory::ALL, Trajectory::name))]
    trajectory: Trajectory,
    /// Resolution preset: quick, default or fine.
    #[arg(long, default_value = "default", value_parser = names(&Preset::ALL, Preset::name))]
    preset: Preset,
    /// Particle spacing (m), overriding the preset's.
    #[arg(long)]
    spacing: Option<f32>,
    /// Surface tension (N/m); water's 0.0728 by default, 0 switches it off.
    #[arg(long, value_name = "N_PER_M", allow_negative_numbers = true)]
    surface_tension: Option<f32>,
    /// Work of adhesion to the containers and table (N/m), sigma (1 + cos theta); 0 (off) by
    /// default, water on glaze is 0.136 (measured to run down the cup's outside).
    #[arg(long, value_name = "N_PER_M", allow_negative_numbers = true)]
    adhesion: Option<f32>,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true)]
    seconds: f64,
    /// Output frame rate (frames/s).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Seed of the initial particle jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also export each frame in this format.
    #[arg(long, value_enum)]
    export: Option<Export>,
    /// Simulate all 81 scenes (3 sources x 3 targets x 3 fills x 3 trajectories) into
    /// OUT/<sim-id>/, skipping finished ones.
    #[arg(long)]
    all: bool,
    /// The simulation directory (with --all: the directory of simulation directories).
    #[arg(long)]
    out: PathBuf,
}

fn config(args: &Args, scene: SceneConfig) -> Result<SimConfig> {
    let mut cfg = SimConfig::new(scene, args.preset);
    if let Some(s) = args.spacing {
        cfg.solver.spacing = s;
    }
    if let Some(s) = args.surface_tension {
        cfg.solver.surface_tension = s;
    }
    if let Some(a) = args.adhesion {
        cfg.solver.adhesion = a;
    }
    cfg.seconds = args.seconds;
    cfg.fps = args.fps;
    cfg.seed = args.seed;
    cfg.export_ply = args.export == Some(Export::Ply);
    cfg.validate().context("invalid simulation settings")?;
    Ok(cfg)
}

fn one(cfg: &SimConfig, out: &Path, label: &str, quiet: bool) -> Result<Option<SimReport>> {
    if liquids_sim::sim_dir::is_done(out, cfg)
        .with_context(|| format!("checking {}", out.display()))?
    {
        if !quiet {
            eprintln!("{label}: {} is finished, skipping", out.display());
        }
        return Ok(None);
    }
    let pb = bar(cfg.frames() as u64, "frames", quiet);
    pb.set_prefix(label.to_string());
    let report = scripted::simulate(cfg, out, &mut |p| match p {
        Progress::Settling => pb.set_message("settling"),
        Progress::Frame { done, .. } => {
            pb.set_message("");
            pb.set_position(done as u64)
        }
    })
    .with_context(|| format!("simulating {} into {}", cfg.scene.id(), out.display()))?;
    pb.finish_and_clear();
    Ok(Some(report))
}

fn summary(id: &str, r: &SimReport) -> String {
    format!(
        "{id}: {} particles, {} substeps, {:.1} s; density error mean {:.3}% max {:.3}%; leaks {}; volume {:.1} ml (nominal {:.1}); in target {:.1}%, source {:.1}%, table {:.1}%, elsewhere {:.1}%",
        r.particles,
        r.substeps,
        r.wall_time_s,
        100.0 * r.density_error_mean,
        100.0 * r.density_error_max,
        r.leaks.particles_ever_inside,
        r.volume.start_m3 * 1e6,
        r.volume.nominal_m3 * 1e6,
        100.0 * r.fractions.in_target,
        100.0 * r.fractions.in_source,
        100.0 * r.fractions.on_table,
        100.0 * r.fractions.elsewhere
    )
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    if args.all {
        let scenes = SceneConfig::all();
        let total = scenes.len();
        let mut leaks = 0;
        for (k, scene) in scenes.into_iter().enumerate() {
            let cfg = config(&args, scene)?;
            let id = scene.id();
            let out = args.out.join(&id);
            let label = format!("[{}/{total}] {id}", k + 1);
            let report = match one(&cfg, &out, &label, quiet)? {
                Some(r) => r,
                None => liquids_sim::sim_dir::read_meta(&out)?.quality,
            };
            leaks += report.leaks.particles_ever_inside;
            println!("{}", summary(&id, &report));
        }
        println!(
            "{total} simulations in {}; particles ever inside a wall or the table: {leaks}",
            args.out.display()
        );
        if leaks > 0 {
            bail!("{leaks} particles leaked into walls");
        }
        return Ok(());
    }
    let scene = args.containers.scene(args.trajectory);
    scene.validate().context("invalid scene")?;
    let cfg = config(&args, scene)?;
    if let Some(r) = one(&cfg, &args.out, &scene.id(), quiet)? {
        println!("{}", summary(&scene.id(), &r));
        println!("wrote {}", args.out.display());
    }
    Ok(())
}

//! `liquids validate dam-break`: the solver against Martin & Moyce (1952);
//! `liquids validate droplet`: its surface tension against Rayleigh's oscillating drop.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use liquids_sim::dam_break::{self, DamBreakConfig, Limits};
use liquids_sim::droplet::{self, DropletConfig};
use liquids_sim::Preset;

use crate::names::names;
use crate::progress::bar;

/// Which validation to run.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Case {
    /// A square column of width a, height 2a, released in a tank (Martin & Moyce 1952).
    DamBreak,
    /// A drop without gravity, given an l = 2 deformation: its oscillation period against
    /// Rayleigh's 2 pi sqrt(rho R^3 / (8 sigma)).
    Droplet,
}

#[derive(Parser)]
pub struct Args {
    /// The validation case.
    case: Case,
    /// Output directory (created).
    #[arg(long)]
    out: PathBuf,
    /// Resolution preset: quick, default or fine.
    #[arg(long, default_value = "default", value_parser = names(&Preset::ALL, Preset::name))]
    preset: Preset,
    /// Experimental surge front table (`T,Z` CSV); defaults to the built-in Martin & Moyce data.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Hold the column behind a gate lifted at this speed (m/s) from t = 0, for experiments
    /// released by a gate; without it the release is instantaneous (Martin & Moyce record no
    /// opening time).
    #[arg(long, value_name = "M_PER_S")]
    gate_speed: Option<f64>,
    /// Dam break: maximum plain mean absolute relative error of the surge front (fraction;
    /// default 0.10). Droplet: maximum |period / Rayleigh's - 1| (fraction; default 0.10).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Droplet: radius of the undeformed drop (m), at least 4 particle spacings.
    #[arg(long, value_name = "M", default_value_t = DropletConfig::default().radius_m)]
    radius: f64,
    /// Droplet: surface tension (N/m); water's by default.
    #[arg(long, value_name = "N_PER_M", default_value_t = liquids_sim::pbf::WATER_SURFACE_TENSION)]
    surface_tension: f32,
    /// Droplet: longest solver substep (s); the preset's (1/480 s) by default.
    #[arg(long, value_name = "S")]
    max_substep: Option<f32>,
    /// Maximum mean absolute relative error of the surge front with the experiment's
    /// unrecorded release delay fitted (fraction).
    #[arg(long, default_value_t = Limits::default().aligned_max)]
    aligned_tolerance: f64,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    match args.case {
        Case::DamBreak => dam(args, quiet),
        Case::Droplet => drop(args, quiet),
    }
}

fn drop(args: Args, quiet: bool) -> Result<()> {
    let mut solver = args.preset.solver();
    solver.surface_tension = args.surface_tension;
    if let Some(dt) = args.max_substep {
        solver.max_substep = dt;
    }
    let cfg = DropletConfig {
        radius_m: args.radius,
        tolerance: args.tolerance.unwrap_or(DropletConfig::default().tolerance),
        solver,
        ..Default::default()
    };
    let pb = bar(0, "samples", quiet);
    pb.set_prefix("droplet");
    let report = droplet::run(&cfg, &mut |done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .context("droplet")?;
    pb.finish_and_clear();
    droplet::write(&report, &args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "droplet: R = {:.4} m ({:.1} spacings, {} particles), sigma {} N/m, rho {} kg/m^3, {} substeps, {:.1} s",
        report.radius_m,
        report.radius_spacings,
        report.particles,
        report.sigma_n_m,
        report.density_kg_m3,
        report.substeps,
        report.wall_time_s
    );
    println!(
        "swing of the deformation at the end / at the start {:.2}; particles escaped {}",
        report.amplitude_ratio, report.particles_escaped
    );
    let (Some(period), Some(error)) = (report.period_s, report.relative_error) else {
        anyhow::bail!(
            "droplet check failed: the drop did not oscillate (its deformation crossed its mean fewer than twice in the same direction; axes in {})",
            args.out.join("axes.csv").display()
        );
    };
    println!(
        "period {:.4} s against Rayleigh's {:.4} s: {:+.1}% (limit {:.0}%), from {} crossings",
        period,
        report.rayleigh_period_s,
        100.0 * error,
        100.0 * cfg.tolerance,
        report.crossings,
    );
    if !report.passed {
        anyhow::bail!(
            "droplet check failed: period off Rayleigh's by {:.1}% > {:.0}% (results in {})",
            100.0 * error.abs(),
            100.0 * cfg.tolerance,
            args.out.display()
        );
    }
    println!("droplet check passed");
    Ok(())
}

fn dam(args: Args, quiet: bool) -> Result<()> {
    let preset = args.preset;
    let text = match &args.reference {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => dam_break::MARTIN_MOYCE_CSV.to_string(),
    };
    let reference = dam_break::parse_reference(&text)
        .map_err(anyhow::Error::msg)
        .with_context(|| {
            format!(
                "parsing {}",
                args.reference
                    .as_ref()
                    .map_or("built-in table".into(), |p| p.display().to_string())
            )
        })?;
    let cfg = DamBreakConfig {
        solver: preset.solver(),
        gate_speed_m_s: args.gate_speed,
        ..Default::default()
    };
    let pb = bar(0, "samples", quiet);
    pb.set_prefix("dam-break");
    let report = dam_break::run(&cfg, &reference, &mut |done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })?;
    pb.finish_and_clear();
    let limits = Limits {
        aligned_max: args.aligned_tolerance,
        plain_max: args.tolerance.unwrap_or(Limits::default().plain_max),
    };
    let mut report = report;
    let verdict = dam_break::judge(&report, limits);
    report.check = Some(verdict.clone());
    dam_break::write(&report, &args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("T      Z(M&M)  Z(sim)  error   error with the delay fitted");
    for (c, a) in report.comparison.iter().zip(&report.aligned.comparison) {
        println!(
            "{:5.2}  {:6.2}  {:6.2}  {:+6.1}%  {:+6.1}%",
            c.t,
            c.z_reference,
            c.z_simulated,
            100.0 * c.relative_error,
            100.0 * a.relative_error
        );
    }
    println!(
        "dam break: a = {:.4} m, {} particles, {} substeps, {:.1} s; leaked particles {}",
        report.a_m, report.particles, report.substeps, report.wall_time_s, report.leaked_particles
    );
    println!(
        "surge front, mean |relative error|: {:.2}% with the experiment's release delayed by the best {:.1} ms (T {:.3}; Martin & Moyce do not record how long their release took), limit {:.0}%; {:.2}% plain, limit {:.0}%",
        100.0 * report.aligned.mean_abs_relative_error,
        1e3 * report.aligned.offset_s,
        report.aligned.offset_t,
        100.0 * limits.aligned_max,
        100.0 * report.mean_abs_relative_error,
        100.0 * limits.plain_max,
    );
    if !verdict.passed {
        anyhow::bail!(
            "dam break check failed: {} (results in {})",
            verdict.failures.join("; "),
            args.out.display()
        );
    }
    println!("dam break check passed: time-aligned front, plain front, no leaks");
    Ok(())
}

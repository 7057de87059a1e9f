//! `liquids validate dam-break`: the solver against Martin & Moyce (1952).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use liquids_sim::dam_break::{self, DamBreakConfig, Limits};
use liquids_sim::Preset;

use crate::names::names;
use crate::progress::bar;

/// Which validation to run.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Case {
    /// A square column of width a, height 2a, released in a tank (Martin & Moyce 1952).
    DamBreak,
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
    /// Maximum plain mean absolute relative error of the surge front (fraction).
    #[arg(long, default_value_t = Limits::default().plain_max)]
    tolerance: f64,
    /// Maximum mean absolute relative error of the surge front with the experiment's
    /// unrecorded release delay fitted (fraction).
    #[arg(long, default_value_t = Limits::default().aligned_max)]
    aligned_tolerance: f64,
}

pub fn run(args: Args, quiet: bool) -> Result<()> {
    match args.case {
        Case::DamBreak => dam(args, quiet),
    }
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
        plain_max: args.tolerance,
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

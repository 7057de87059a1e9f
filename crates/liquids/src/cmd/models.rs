//! `liquids models`: the shipped networks (the standard experiment's eight), their results and
//! where they came from; and, for maintainers, shipping an experiment's networks into
//! `models/`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use liquids_nets::shipped::{self, ShippedModel};

#[derive(Parser)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Print the index as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Write a shipped network out as a run directory (its config, metrics and final
    /// checkpoint) and print its path: into --out, or the cache every `--checkpoint NAME` uses.
    Path(PathArgs),
    /// (Maintainers) Copy an experiment's trained networks into a `models/` directory and write
    /// its index from the experiment's results; the next build ships them.
    Ship(ShipArgs),
}

#[derive(clap::Args)]
struct PathArgs {
    /// The network's name (`liquids models` lists them).
    name: String,
    /// Write it here instead of the cache.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ShipArgs {
    /// The experiment directory (`liquids experiment all --preset standard --out DIR`).
    #[arg(long)]
    experiment: PathBuf,
    /// The commit of the code that trained it.
    #[arg(long)]
    commit: String,
    /// The date to record (YYYY-MM-DD): today (UTC) by default.
    #[arg(long)]
    date: Option<String>,
    /// The models directory.
    #[arg(long, default_value = "models")]
    out: PathBuf,
}

fn f3(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.3}"))
}

fn row(m: &ShippedModel) -> String {
    let ci = m
        .results
        .best_f1_ci95
        .map_or_else(String::new, |[lo, hi]| format!(" ({lo:.3} .. {hi:.3})"));
    format!(
        "{:<10} {:<3} {:<6} {:<10} {:>6} {:>6}{:<17} {:>5}  {} {}",
        m.name,
        m.experiment.name(),
        m.kind.name(),
        m.task.name(),
        m.iterations,
        f3(m.results.best_f1),
        ci,
        m.results.test_sequences,
        &m.trained.commit[..m.trained.commit.len().min(12)],
        m.trained.date,
    )
}

/// Today's date (UTC), YYYY-MM-DD, from the system clock.
fn today() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    civil(days)
}

/// The date `days` after 1970-01-01, YYYY-MM-DD (Howard Hinnant's `civil_from_days`).
fn civil(days: i64) -> String {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

pub fn run(a: Args, _quiet: bool) -> Result<()> {
    match a.command {
        None => {
            let index = shipped::index().context("the built-in models/index.json")?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&index)?);
                return Ok(());
            }
            if index.models.is_empty() {
                println!("this build ships no networks (its models/ was empty)");
                return Ok(());
            }
            println!(
                "{:<10} {:<3} {:<6} {:<10} {:>6} {:>6}{:<17} {:>5}  trained by",
                "name", "exp", "net", "task", "iters", "F1@2", " (95 % interval)", "tests"
            );
            for m in &index.models {
                println!("{}", row(m));
            }
            println!(
                "\nF1@2: best F1 at slack 2 px on the experiment's test split (tests: its \
                 sequences), as `{}` measured it.\nUse a name wherever a checkpoint is taken: \
                 `liquids predict --checkpoint e1-lstm --input VIDEO --out DIR`.",
                index.models[0].trained.command
            );
            Ok(())
        }
        Some(Command::Path(p)) => {
            let run = match &p.out {
                Some(out) => shipped::materialize_in(out, &p.name),
                None => shipped::materialize(&p.name),
            }
            .with_context(|| format!("writing out {}", p.name))?;
            println!("{}", run.path().display());
            Ok(())
        }
        Some(Command::Ship(s)) => {
            let date = s.date.unwrap_or_else(today);
            let index = liquids_eval::experiment::ship::ship(
                &liquids_eval::experiment::ExperimentDir::new(&s.experiment),
                &s.out,
                &s.commit,
                &date,
            )
            .with_context(|| {
                format!(
                    "shipping {} into {}",
                    s.experiment.display(),
                    s.out.display()
                )
            })?;
            for m in &index.models {
                println!("{}", row(m));
            }
            println!("-> {}", s.out.join(shipped::INDEX).display());
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn days_since_1970_become_the_civil_date() {
        assert_eq!(civil(0), "1970-01-01");
        assert_eq!(civil(11_016), "2000-02-29");
        assert_eq!(civil(20_811), "2026-12-24");
        assert_eq!(today().len(), 10);
    }
}

//! `liquids`: simulate, render and learn pouring liquids.

use clap::{Parser, Subcommand};

mod cmd;
mod names;
mod progress;

/// Teach machines to see liquids: simulate pouring, render it, make datasets, train and run the networks.
#[derive(Parser)]
#[command(name = "liquids", version, about)]
struct Cli {
    /// No progress bars.
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one pouring scene, or all 81 with --all.
    Simulate(cmd::simulate::Args),
    /// Render a simulation as RGB, label and depth images.
    Render(cmd::render::Args),
    /// Generate a dataset (simulations and renders), whole or one shard of it.
    Generate(cmd::generate::Args),
    /// Verify, repair or describe a dataset.
    Dataset(cmd::dataset::Args),
    /// Train a network on a dataset split, or resume a run.
    Train(cmd::train::Args),
    /// Run a trained network on images, frames or a video.
    Predict(cmd::predict::Args),
    /// The shipped networks (the standard experiment's eight): their results and provenance;
    /// use a name wherever a checkpoint is taken.
    Models(cmd::models::Args),
    /// Real video: calibrate a thermal camera to the RGB one, import labelled recordings, or
    /// test the path on the synthetic rig.
    Real(cmd::real::Args),
    /// Score liquid-probability maps against labels: precision and recall at slack.
    Eval(cmd::eval::Args),
    /// Compare two evaluations: each one's best F1 and the 95 % bootstrap interval of B - A.
    Compare(cmd::compare::Args),
    /// Run the paper's experiments end to end (dataset, training, evaluation, REPORT.md).
    Experiment(cmd::experiment::Args),
    /// Throughput measurements (not tests).
    Bench(cmd::bench::Args),
    /// Validate the liquid solver against experiments.
    Validate(cmd::validate::Args),
    /// Pour a requested amount in simulation, closing the loop on a volume estimate; or a
    /// bench of such trials.
    Pour(cmd::pour::Args),
}

fn main() {
    // Denormal floats slow training several-fold once activations decay (measured: LSTM-CNN
    // 1.25 -> 0.83 it/s by iteration 60); flush them, on every thread. And keep freed tensor
    // memory in the heap rather than returning it to the kernel after every step.
    liquids_nets::cpu::flush_denormals_everywhere();
    liquids_nets::cpu::keep_freed_memory();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a, cli.quiet),
        Command::Render(a) => cmd::render::run(a, cli.quiet),
        Command::Generate(a) => cmd::generate::run(a, cli.quiet),
        Command::Dataset(a) => cmd::dataset::run(a, cli.quiet),
        Command::Train(a) => cmd::train::run(a, cli.quiet),
        Command::Predict(a) => cmd::predict::run(a, cli.quiet),
        Command::Models(a) => cmd::models::run(a, cli.quiet),
        Command::Eval(a) => cmd::eval::run(a, cli.quiet),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Real(a) => cmd::real::run(a, cli.quiet),
        Command::Experiment(a) => cmd::experiment::run(a, cli.quiet),
        Command::Bench(a) => cmd::bench::run(a, cli.quiet),
        Command::Validate(a) => cmd::validate::run(a, cli.quiet),
        Command::Pour(a) => cmd::pour::run(a, cli.quiet),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        for cause in e.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(1);
    }
}

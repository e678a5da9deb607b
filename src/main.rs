//! `obm`: the command line of the OBM project. Each subcommand lives in `commands/`.

mod commands;

use clap::{Parser, Subcommand};

/// OBM: a live object-based memory for household robots (OBM-Net).
#[derive(Parser)]
#[command(name = "obm", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate episodes of a task as JSON Lines (and optionally a Rerun recording of one).
    Simulate(commands::simulate::SimulateArgs),
    /// Train OBM-Net on episodes generated on the fly; checkpoints under models/weights/.
    Train(commands::train::TrainArgs),
    /// Evaluate an estimator with the paper's metrics on test episodes (unseen meshes).
    Eval(commands::eval::EvalArgs),
    /// Run one household episode through an estimator (or two) into a Rerun recording of the memory.
    Replay(commands::replay::ReplayArgs),
    /// Serve live memories over HTTP (sessions, observations, objects, fetch plans, recordings).
    Serve(commands::serve::ServeArgs),
    /// The whole product in one go: a server in-process, one simulated household streamed to it over HTTP.
    Demo(commands::demo::DemoArgs),
    /// A bounded load generator for a running `obm serve` (loopback only): throughput and latency.
    Load(commands::load::LoadArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Train(args) => commands::train::run(&args),
        Command::Eval(args) => commands::eval::run(&args),
        Command::Replay(args) => commands::replay::run(&args),
        Command::Serve(args) => commands::serve::run(&args),
        Command::Demo(args) => commands::demo::run(&args),
        Command::Load(args) => commands::load::run(&args),
    }
}

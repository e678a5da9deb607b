//! `obm`: the command line of the OBM project. Each subcommand lives in `commands/`.

mod commands;

use clap::{Parser, Subcommand};

/// mimalloc rather than glibc's malloc: every candle op and every arrow array of a recording is a fresh
/// allocation, and under the server's load glibc's malloc/free took about a third of the CPU
/// (`perf`, docs/BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    /// Train the shape head of a learned filter (a second stage on the frozen filter).
    TrainShape(commands::train_shape::TrainShapeArgs),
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

/// candle 0.11 asks for its thread count on every matrix product, and when `RAYON_NUM_THREADS` is
/// unset that means reading /proc/cpuinfo each time (`num_cpus::get_physical`): 3.6x the time of a
/// whole OBM-Net step (measured: 50.6 ms vs 14.0 ms per 50-step episode, docs/BENCHMARKS.md). Setting
/// the variable makes it an environment lookup. The commands that step one session at a time gain
/// nothing from parallel matrix products this small, so they get 1; the others the machine's cores
/// (rayon's own default for its pool).
fn set_thread_count(command: &Command) {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let threads = match command {
        Command::Serve(_) | Command::Demo(_) | Command::Replay(_) => 1,
        _ => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    // SAFETY: called first thing in main, before any thread exists that could read the environment.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", threads.to_string()) };
}

/// The library crates log with `tracing` (the server's warnings and errors); they go to stderr, at the
/// level `RUST_LOG` asks for (default: warnings and errors).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).init();
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    set_thread_count(&cli.command);
    init_logging();
    match cli.command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Train(args) => commands::train::run(&args),
        Command::TrainShape(args) => commands::train_shape::run(&args),
        Command::Eval(args) => commands::eval::run(&args),
        Command::Replay(args) => commands::replay::run(&args),
        Command::Serve(args) => commands::serve::run(&args),
        Command::Demo(args) => commands::demo::run(&args),
        Command::Load(args) => commands::load::run(&args),
    }
}

//! The subcommands of `obm`, one module each: argument parsing and console output only; the work is
//! done by the library crates.

pub mod eval;
pub mod simulate;
pub mod train;

use clap::Args;
use obm_world::episode::Task;
use obm_world::sim::{ClusteringVariant, Configuration};

/// The task a command works on, shared by simulate, train and eval.
#[derive(Args, Debug, Clone, Copy)]
pub struct TaskArgs {
    /// household, kitchen, clustering or tracking.
    #[arg(long, default_value = "household")]
    pub task: Task,
    /// Household class configuration: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// Clustering variant: normal, mixed, elongated, angular or noise.
    #[arg(long, default_value = "normal")]
    pub variant: ClusteringVariant,
}

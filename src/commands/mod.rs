//! The subcommands of `obm`, one module each: argument parsing and console output only; the work is
//! done by the library crates.

pub mod demo;
pub mod eval;
pub mod load;
pub mod replay;
pub mod serve;
pub mod simulate;
pub mod train;

use clap::{Args, ValueEnum};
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

/// The estimators the commands can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModelName {
    /// OBM-Net from a checkpoint.
    Obm,
    /// The upper bound: true identities and dynamics (simulated episodes only).
    Oracle,
}

impl ModelName {
    pub fn name(self) -> &'static str {
        match self {
            ModelName::Obm => "obm",
            ModelName::Oracle => "oracle",
        }
    }
}

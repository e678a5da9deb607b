//! `obm eval`: every task's metrics for the methods named, printed as tables and optionally written
//! as JSON. One module a task ([`household`], [`vector`] for clustering and tracking, [`fetch`],
//! [`kitchen`], [`known_answer`], [`shape`], [`grasp`]), each with its own options; [`common`] holds
//! what they share (which methods and weights, the JSON files).

mod common;
mod fetch;
mod grasp;
mod household;
mod kitchen;
mod known_answer;
mod shape;
mod vector;

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use obm_models::learned::TrainTask;
use obm_world::sim::{ClusteringVariant, Configuration};

/// What `obm eval` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalTask {
    /// The paper's household table: table accuracy, position error, GOSPA, object recovery.
    Household,
    /// The real-robot style kitchen: object accuracy and position error per look and per table.
    Kitchen,
    /// The illustrative clustering task (error to the nearest confident slot).
    Clustering,
    /// The illustrative tracking task (matched MSE).
    Tracking,
    /// The paper's fetch task after household episodes: success within 10 visits, slots visited.
    Fetch,
    /// Parallel-gripper grasps planned on reconstructed meshes, checked on the true test shapes.
    Grasp,
    /// The shape head: voxel accuracy and IoU of each true object's matched slot (unseen meshes).
    Shape,
    /// Hand-made episodes whose answer is known (a jump, a repeat, two objects on one table, a move
    /// seen, three tables): whether the J most confident slots hold the J objects.
    KnownAnswer,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[arg(long, value_enum, default_value = "household")]
    pub task: EvalTask,
    /// Household class configuration: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// Clustering variant: normal, mixed, elongated, angular or noise.
    #[arg(long, default_value = "normal")]
    pub variant: ClusteringVariant,
    /// The methods to evaluate on the same episodes (comma-separated, or `all`: every method, the
    /// learned ones that have weights). Household: obm, lstm, set-transformer, oracle, clustering,
    /// strands, ds-slam, daf, jpda; clustering task: obm, lstm, set-transformer, kmeans, gmm; tracking
    /// task: obm, lstm, set-transformer, daf, jpda; fetch task: obm, lstm, set-transformer, oracle (the
    /// methods that predict classes); kitchen: obm, lstm, set-transformer, clustering, strands, ds-slam.
    #[arg(long, value_delimiter = ',', default_value = "obm")]
    pub model: Vec<String>,
    /// Checkpoint of the learned method evaluated (only with one learned method; default: the shipped
    /// weights of each learned method for the task and configuration).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Test episodes (the fetch task asks one query after each).
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub household: household::HouseholdArgs,
    #[command(flatten)]
    pub shape: shape::ShapeArgs,
    #[command(flatten)]
    pub grasp: grasp::GraspArgs,
}

impl EvalArgs {
    /// Refuses an option of one task given to another: it would be ignored without a word.
    fn check_options(&self) -> Result<()> {
        let household_only = [
            ("--teleport-probability", self.household.teleport_probability.is_some()),
            ("--report", self.household.report.is_some()),
        ];
        for (flag, given) in household_only {
            if given && self.task != EvalTask::Household {
                bail!("{flag} applies to the household task only");
            }
        }
        if self.shape.shape_weights.is_some() && !matches!(self.task, EvalTask::Shape | EvalTask::Grasp) {
            bail!("--shape-weights applies to the shape and grasp tasks only");
        }
        Ok(())
    }
}

pub fn run(args: &EvalArgs) -> Result<()> {
    args.check_options()?;
    match args.task {
        EvalTask::Household => household::run(args),
        EvalTask::Clustering => vector::run(args, TrainTask::Clustering(args.variant)),
        EvalTask::Tracking => vector::run(args, TrainTask::Tracking),
        EvalTask::Fetch => fetch::run(args),
        EvalTask::Grasp => grasp::run(args),
        EvalTask::Shape => shape::run(args),
        EvalTask::Kitchen => kitchen::run(args),
        EvalTask::KnownAnswer => known_answer::run(args),
    }
}

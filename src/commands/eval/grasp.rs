//! `obm eval --task grasp`: the grasp pipeline of `obm_models::grasp::eval` on the unseen test
//! meshes, on the true grids (`oracle`) or a learned model's shape head (obm, lstm, set-transformer),
//! printed as a table per class and optionally written as JSON.

use std::collections::BTreeMap;

use anyhow::{Result, bail};
use clap::Args;
use obm_models::grasp::eval::{ClassTally, Reconstructed, true_grid_tallies};
use obm_models::grasp::{Candidates, Gripper, PlacementRule};
use obm_models::learned::{LearnedKind, LearnedNet, TrainTask};
use obm_models::shape;
use obm_world::episode::Split;
use obm_world::sim::{HouseholdConfig, TaskSpec};

use super::EvalArgs;
use super::common::{Run, write_runs};
use crate::commands::episode_bar;

/// What a grasp run's JSON holds beside what ran: the grids planned on, the gripper and grasp
/// settings, and the tallies by class.
#[derive(serde::Serialize)]
struct GraspFigures<'a> {
    source: String,
    command: String,
    gripper: Gripper,
    meshes: usize,
    success_rate: f64,
    grasp_levels: &'a [f32],
    grasp_placement: PlacementRule,
    grasp_candidates: Candidates,
    by_class: &'a BTreeMap<String, ClassTally>,
}

/// The grasp task's own options.
#[derive(Args, Debug)]
#[command(next_help_heading = "Grasp task")]
pub struct GraspArgs {
    /// Learned models: also draw the head's grid at these occupancy levels, plan on them too
    /// (`--grasp-candidates`) and rank the grasps by how many of the readings each holds on
    /// (`grasp::rank_by_agreement`); `none` plans on the head's threshold alone.
    #[arg(long = "grasp-levels", default_value_t = GraspLevels(obm_models::grasp::AGREEMENT_LEVELS.to_vec()))]
    pub levels: GraspLevels,
    /// Which grasp of the top agreement goes first: `by-class` (plants lowest, every other class the
    /// most robust; a reconstruction goes by its slot's class), `robust` (every class the most
    /// robust) or `low` (every class the lowest).
    #[arg(long = "grasp-placement", default_value_t = PlacementRule::ByClass)]
    pub placement: PlacementRule,
    /// Learned models: which of the head's readings grasps are planned on: `every-reading` (the
    /// threshold's and every `--grasp-levels` one, pooled), `nearest-with-grasps` (the threshold's;
    /// where it offers none, the nearest level that does) or `threshold` (the threshold's alone).
    #[arg(long = "grasp-candidates", default_value_t = Candidates::EveryReading)]
    pub candidates: Candidates,
}

/// Occupancy levels strictly between 0 and 1, comma-separated, or `none`.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspLevels(pub Vec<f32>);

/// As parsed: the levels comma-separated, or `none` (the default shown by `--help`).
impl std::fmt::Display for GraspLevels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return f.write_str("none");
        }
        let levels: Vec<String> = self.0.iter().map(f32::to_string).collect();
        f.write_str(&levels.join(","))
    }
}

impl std::str::FromStr for GraspLevels {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "none" {
            return Ok(GraspLevels(Vec::new()));
        }
        s.split(',')
            .map(|level| match level.trim().parse::<f32>() {
                Ok(p) if p > 0.0 && p < 1.0 => Ok(p),
                _ => Err(format!("{level:?} is not an occupancy level strictly between 0 and 1 (or say none)")),
            })
            .collect::<std::result::Result<_, _>>()
            .map(GraspLevels)
    }
}

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let gripper = Gripper::default();
    let (model, tallies, source) = match args.model.as_slice() {
        [m] if m == "oracle" => (
            "oracle".to_string(),
            true_grid_tallies(&gripper, args.grasp.placement),
            "true occupancy grids (the pipeline's upper bound)".to_string(),
        ),
        [m] => {
            let kind: LearnedKind = m.parse().map_err(|e: String| {
                anyhow::anyhow!("{e}: the grasp task runs on the true grids (oracle) or a learned model's shape head")
            })?;
            let task = TrainTask::Household(args.config);
            let filter = args.weights.clone().unwrap_or_else(|| task.shipped_weights_of(kind));
            let head = args.shape.shape_weights.clone().unwrap_or_else(|| shape::head_beside(&filter));
            if !head.exists() {
                bail!("no shape head at {} (train one: obm train-shape --model {kind})", head.display());
            }
            let episodes = TaskSpec::Household(HouseholdConfig::new(args.config)).generate_range(
                Split::Test,
                args.seed,
                0..args.episodes,
            );
            let steps = task.report_steps().into_iter().max().unwrap_or(1);
            let bar = episode_bar(episodes.len() as u64, &format!("grasp, {}", kind.name()));
            let job = Reconstructed {
                head: &head,
                episodes: &episodes,
                steps,
                gripper,
                levels: &args.grasp.levels.0,
                placements: args.grasp.placement,
                candidates: args.grasp.candidates,
                on_progress: &|done| bar.set_position(done as u64),
            };
            let tallies = LearnedNet::load(kind, &filter)?.with(job)?;
            bar.finish_and_clear();
            let source = format!(
                "{}'s shape head on the slot matched to each true object after {steps} observations, {} household test episodes (configuration {})",
                kind.title(),
                args.episodes,
                args.config
            );
            (kind.name().to_string(), tallies, source)
        }
        _ => bail!("the grasp task evaluates one method at a time: oracle, obm, lstm or set-transformer"),
    };
    let total = |f: fn(&ClassTally) -> usize| tallies.values().map(f).sum::<usize>();
    let learned = model != "oracle";
    let (meshes, held) = (total(|t| t.meshes), total(|t| t.held));
    println!(
        "grasp, {meshes} unseen test objects, {source}; gripper: {:.0} cm opening, {:.1} cm pads, {:.0} degree \
         friction cone",
        gripper.max_opening * 100.0,
        gripper.pad * 100.0,
        gripper.friction_angle.to_degrees()
    );
    let rate =
        |held: usize, of: usize| if of == 0 { "-".to_string() } else { format!("{:.2}", held as f64 / of as f64) };
    println!(
        "| class | meshes | top grasp holds | where the slot's class is right | on the class template, true pose | no grasp found | failures |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (class, t) in &tallies {
        let failures: Vec<String> = t.failures.iter().map(|(f, n)| format!("{f} {n}")).collect();
        println!(
            "| {class} | {} | {} | {} | {} | {} | {} |",
            t.meshes,
            rate(t.held, t.meshes),
            rate(t.held_where_the_slot_class_is_right, t.slot_class_right),
            rate(t.held_on_the_class_template, if learned { t.meshes } else { 0 }),
            t.no_grasp,
            failures.join(", ")
        );
    }
    println!(
        "| all | {meshes} | {} | {} | {} | {} | |",
        rate(held, meshes),
        rate(total(|t| t.held_where_the_slot_class_is_right), total(|t| t.slot_class_right)),
        rate(total(|t| t.held_on_the_class_template), if learned { meshes } else { 0 }),
        total(|t| t.no_grasp)
    );
    if let Some(path) = &args.json {
        let figures = GraspFigures {
            source,
            command: crate::commands::command_line(),
            gripper,
            meshes,
            success_rate: held as f64 / meshes.max(1) as f64,
            // The true grids are planned on alone: they have no other levels.
            grasp_levels: if learned { args.grasp.levels.0.as_slice() } else { &[] },
            grasp_placement: args.grasp.placement,
            // The true grids have no other readings.
            grasp_candidates: if learned { args.grasp.candidates } else { Candidates::Threshold },
            by_class: &tallies,
        };
        write_runs(path, &[Run::of(model, None, figures).task("grasp")])?;
    }
    Ok(())
}

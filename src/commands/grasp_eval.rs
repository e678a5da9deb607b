//! `obm eval --task grasp`: the grasp pipeline of `obm_models::grasp::eval` on the unseen test
//! meshes, on the true grids (`oracle`) or a learned model's shape head (obm, lstm, set-transformer),
//! printed as a table per class and optionally written as JSON.

use anyhow::{Context, Result, bail};
use obm_models::grasp::eval::{ClassTally, Reconstructed, true_grid_tallies};
use obm_models::grasp::{Candidates, Gripper};
use obm_models::learned::{LearnedKind, LearnedNet, TrainTask};
use obm_models::shape;
use obm_world::episode::Split;
use obm_world::sim::{HouseholdConfig, TaskSpec};

use super::episode_bar;
use super::eval::EvalArgs;

pub fn run(args: &EvalArgs) -> Result<()> {
    let gripper = Gripper::default();
    let (model, tallies, source) = match args.model.as_slice() {
        [m] if m == "oracle" => (
            "oracle".to_string(),
            true_grid_tallies(&gripper, args.grasp_placement),
            "true occupancy grids (the pipeline's upper bound)".to_string(),
        ),
        [m] => {
            let kind: LearnedKind = m.parse().map_err(|e: String| {
                anyhow::anyhow!("{e}: the grasp task runs on the true grids (oracle) or a learned model's shape head")
            })?;
            let task = TrainTask::Household(args.config);
            let filter = args.weights.clone().unwrap_or_else(|| task.shipped_weights_of(kind));
            let head = args.shape_weights.clone().unwrap_or_else(|| shape::head_beside(&filter));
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
                levels: &args.grasp_levels.0,
                placements: args.grasp_placement,
                candidates: args.grasp_candidates,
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
        let json = serde_json::json!({
            "task": "grasp",
            "model": model,
            "source": source,
            "command": super::eval::command_line(),
            "gripper": gripper,
            "meshes": meshes,
            "success_rate": held as f64 / meshes.max(1) as f64,
            // The true grids are planned on alone: they have no other levels.
            "grasp_levels": if learned { args.grasp_levels.0.as_slice() } else { &[] },
            "grasp_placement": args.grasp_placement,
            // The true grids have no other readings.
            "grasp_candidates": if learned { args.grasp_candidates } else { Candidates::Threshold },
            "by_class": tallies,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

//! `obm eval --task grasp`: the grasp pipeline on the unseen test meshes of every class: occupancy
//! grid -> mesh (`obm_models::mesh`) -> ranked parallel-gripper grasps (`obm_models::grasp`) -> the
//! top-ranked grasp checked against the true shape by ray casting.
//!
//! The grid comes from the method: `oracle` uses each test shape's true 32^3 grid, the upper bound of
//! the pipeline; a learned model (obm, lstm, set-transformer) its shape head's grid of the slot matched
//! to each true object after the last of `--episodes` household test episodes, in the table-aligned
//! frame, checked against the true mesh turned by the object's yaw. A learned model's grasps are
//! planned on the grid's isosurfaces at the head's threshold and at other occupancy levels
//! (`--grasp-levels`) and pooled (`--grasp-candidates`), ranked by how many of those readings they
//! hold on ([`grasp::rank_by_agreement`]), then placed by the class its slot holds
//! (`--grasp-placement`: plants low, the rest by robustness, [`grasp::PlacementRule`]); beside its
//! rate the report gives the rate on objects whose slot has their class, and on the true class's
//! template in the true pose.

use std::collections::BTreeMap;

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, bail};
use obm_models::grasp::{
    self, Candidates, Grasp, GraspFailure, GridReading, Gripper, PlacementRule, Solid, TurnedShape,
};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::obm::train::TrainTask;
use obm_models::shape::eval::map_matched;
use obm_models::shape::target::{class_template, turn};
use obm_models::shape::{self, FilterFn};
use obm_world::ObjectClass;
use obm_world::episode::{Episode, Split};
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::sim::shapes::ShapeLibrary;
use obm_world::sim::{HouseholdConfig, TaskSpec};

use super::episode_bar;
use super::eval::EvalArgs;

/// How the top-ranked grasps of one class did.
#[derive(Debug, Clone, Default, serde::Serialize)]
struct ClassTally {
    meshes: usize,
    held: usize,
    /// Of the reconstructions, those from a slot whose most likely class is the object's (learned
    /// models), and how many of their top grasps held: the grasps the association did not spoil.
    slot_class_right: usize,
    held_where_the_slot_class_is_right: usize,
    /// Top grasps planned on the true class's template turned by the true yaw (learned models' runs):
    /// what knowing the class and the pose, and no more of the instance, gives the planner.
    held_on_the_class_template: usize,
    no_grasp: usize,
    failures: BTreeMap<String, usize>,
}

/// How the top-ranked grasp of one reconstruction did on the true shape.
#[derive(Debug, Clone, Copy)]
enum Outcome {
    NoGrasp,
    Held,
    Failed(GraspFailure),
}

impl Outcome {
    /// Checks the top of `ranked` (grasps planned on a reconstruction, best first) on `truth` (in the
    /// reconstruction's frame).
    fn of(ranked: Vec<Grasp>, gripper: &Gripper, truth: &impl Solid) -> Self {
        match ranked.into_iter().next() {
            None => Outcome::NoGrasp,
            Some(best) => grasp::check(&best, gripper, truth).map_or_else(Outcome::Failed, |()| Outcome::Held),
        }
    }
}

impl ClassTally {
    /// Counts one top grasp's outcome; returns whether it held.
    fn add(&mut self, outcome: Outcome) -> bool {
        self.meshes += 1;
        match outcome {
            Outcome::NoGrasp => self.no_grasp += 1,
            Outcome::Held => self.held += 1,
            Outcome::Failed(failure) => *self.failures.entry(failure_name(failure).into()).or_default() += 1,
        }
        matches!(outcome, Outcome::Held)
    }
}

/// The top grasps of a learned model's reconstructions of every true object after the episodes.
struct Reconstructed<'a> {
    head: &'a Path,
    episodes: &'a [Episode],
    steps: usize,
    gripper: Gripper,
    /// The grid's other occupancy levels grasps are ranked by agreement on.
    levels: &'a [f32],
    placements: PlacementRule,
    candidates: Candidates,
    bar: indicatif::ProgressBar,
}

impl FilterFn<BTreeMap<String, ClassTally>> for Reconstructed<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> Result<BTreeMap<String, ClassTally>> {
        let head = shape::load_for(self.head, M::KIND, net.slot_feature_dim())?;
        let threshold = head.config().threshold;
        let lib = ShapeLibrary::standard();
        // Each class's template, made the first time the class is met.
        let templates: [OnceLock<Vec<f32>>; ObjectClass::ALL.len()] = Default::default();
        let device = candle_core::Device::Cpu;
        // Planned in parallel, one object at a time; counted below in episode order.
        let outcomes = map_matched(
            net,
            &head,
            self.episodes,
            &[self.steps],
            &device,
            |m, grid| {
                // Placed by the class the slot holds: the robot does not know the true one.
                let reading = GridReading {
                    threshold,
                    levels: self.levels,
                    placement: self.placements.of(m.slot_class),
                    candidates: self.candidates,
                };
                let (_, ranked) = grasp::plan_on_grid(grid, GRID_RESOLUTION, &reading, &self.gripper);
                let truth = TurnedShape { shape: lib.get(m.mesh), yaw: m.yaw as f32 };
                let outcome = Outcome::of(ranked, &self.gripper, &truth);
                let template = templates[m.class.index()].get_or_init(|| class_template(m.class));
                let on_true_class = GridReading {
                    threshold: 0.5,
                    levels: &[],
                    placement: self.placements.of(Some(m.class)),
                    candidates: Candidates::Threshold,
                };
                let (_, on_template) =
                    grasp::plan_on_grid(&turn(template, m.yaw, 0.0), GRID_RESOLUTION, &on_true_class, &self.gripper);
                let template_held = on_template.first().is_some_and(|g| grasp::check(g, &self.gripper, &truth).is_ok());
                (m.class, m.slot_class == Some(m.class), outcome, template_held)
            },
            |done| self.bar.set_position(done as u64),
        )?;
        self.bar.finish_and_clear();
        let mut tallies: BTreeMap<String, ClassTally> = BTreeMap::new();
        for (class, slot_class_right, outcome, template_held) in outcomes {
            let tally = tallies.entry(class.to_string()).or_default();
            let held = tally.add(outcome);
            if slot_class_right {
                tally.slot_class_right += 1;
                tally.held_where_the_slot_class_is_right += usize::from(held);
            }
            tally.held_on_the_class_template += usize::from(template_held);
        }
        Ok(tallies)
    }
}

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
            let job = Reconstructed {
                head: &head,
                episodes: &episodes,
                steps,
                gripper,
                levels: &args.grasp_levels.0,
                placements: args.grasp_placement,
                candidates: args.grasp_candidates,
                bar: episode_bar(episodes.len() as u64, &format!("grasp, {}", kind.name())),
            };
            let tallies = shape::with_filter(kind, &filter, job)?;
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

/// The top grasps on the true grids of every class's unseen test meshes.
fn true_grid_tallies(gripper: &Gripper, placements: PlacementRule) -> BTreeMap<String, ClassTally> {
    let lib = ShapeLibrary::standard();
    let mut tallies: BTreeMap<String, ClassTally> = BTreeMap::new();
    for class in ObjectClass::ALL {
        let tally = tallies.entry(class.to_string()).or_default();
        for shape in lib.split(class, true) {
            let grid = shape.occupancy();
            let cells: Vec<f32> = grid.cells().iter().map(|&c| f32::from(u8::from(c))).collect();
            let reading = GridReading {
                threshold: 0.5,
                levels: &[],
                placement: placements.of(Some(class)),
                candidates: Candidates::Threshold,
            };
            let (_, ranked) = grasp::plan_on_grid(&cells, grid.resolution, &reading, gripper);
            tally.add(Outcome::of(ranked, gripper, &TurnedShape { shape, yaw: 0.0 }));
        }
    }
    tallies
}

fn failure_name(f: GraspFailure) -> &'static str {
    match f {
        GraspFailure::NoContact => "no contact",
        GraspFailure::TooWide => "too wide",
        GraspFailure::NotFlat => "not flat",
        GraspFailure::HitsTable => "hits the table",
    }
}

//! The shape IoU a *perfect* shape head would reach under the household matching, on memories that
//! know which object every detection shows: how much of issue 5's IoU bar (.6 after 50
//! observations) is left to a learned memory once the matching itself is accounted for.
//!
//! The shape metrics (lab/NOTEBOOK.md, Shapes) decode the slot the paper's matching gives each true
//! object: the slot nearest its *current* table and offset. An object that moved while unseen (a
//! jumper that teleported, a mover that slid past a neighbour) is matched to whichever slot sits
//! where it is now, which may stand for another object, and then even a head that draws each slot's
//! object exactly draws the wrong shape. Two memories that never confuse identities:
//! - `oracle`: the project's oracle (`obm_models::oracle`): true identities and true dynamics, the
//!   most likely number of teleports since each sighting;
//! - `last seen`: true identities, no dynamics: each object where it was last seen.
//!
//! The perfect head draws a slot's object as it is (its mesh's true occupancy in its true yaw), so
//! an object matched to its own slot scores IoU 1 and one matched to another object's slot scores
//! the IoU of the two true shapes. Printed after 10, 25 and 50 observations: the share of objects
//! matched to their own slot, the share whose matched slot has their class, the mean IoU of the
//! others (another object's shape drawn), the perfect head's IoU, and the IoU a real head would need
//! on the objects matched to their own slot for the whole to reach .6 (if it drew the others as the
//! perfect head does), with the same by class after the last count.
//!
//! The same for grasps, after the last count: the top grasp planned by the shipped planner
//! (`obm_models::grasp`, placed by the slot's class) on the perfect head's grid of the matched slot,
//! checked on the true object, beside the top grasp planned on the object's own true grid, which no
//! matching spoils (the planner's ceiling on these objects in their poses). Issue 5's grasp bar is .8.
//!
//! `cargo run --release -p obm-lab --example matching_ceiling -- [CONFIG] [EPISODES] [SEED]`
//! (A, 200 and 1 by default: the episodes of the shape table).

mod common;

use std::collections::{BTreeMap, HashMap};

use obm_models::Estimator;
use obm_models::grasp::{self, Candidates, GridReading, Gripper, PlacementRule, TurnedShape};
use obm_models::metrics::score;
use obm_models::oracle::Oracle;
use obm_models::shape::eval::grid_scores;
use obm_models::shape::target::aligned_occupancy;
use obm_world::episode::{Split, TruthEntry};
use obm_world::object::MeshId;
use obm_world::sim::Configuration;
use obm_world::sim::dynamics::{DynamicsParams, TeleportSchedule};
use obm_world::sim::household::{self, HouseholdConfig};
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::sim::shapes::ShapeLibrary;
use obm_world::{MAX_OBJECTS_SEEN, ObjectClass};
use rayon::prelude::*;

const COUNTS: [usize; 3] = [10, 25, 50];

/// Issue 5's IoU bar.
const BAR: f64 = 0.6;

/// Sums over matched objects.
#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    objects: usize,
    own_slot: usize,
    class_right: usize,
    iou_sum: f64,
    /// After the last count: top grasps that held, planned on the matched slot's perfect grid and on
    /// the object's own true grid.
    grasp_held: usize,
    own_grid_grasp_held: usize,
}

/// The IoU a head on the memory's slots must reach on the objects matched to their own slot for the
/// whole to reach `bar`, if it drew the other matches' slots as the perfect head does.
fn needed_own_iou(t: &Tally, bar: f64) -> f64 {
    let n = t.objects.max(1) as f64;
    let others = t.iou_sum - t.own_slot as f64;
    (bar * n - others) / (t.own_slot.max(1) as f64)
}

impl Tally {
    fn add(&mut self, other: &Tally) {
        self.objects += other.objects;
        self.own_slot += other.own_slot;
        self.class_right += other.class_right;
        self.iou_sum += other.iou_sum;
        self.grasp_held += other.grasp_held;
        self.own_grid_grasp_held += other.own_grid_grasp_held;
    }

    fn row(&self, what: &str) -> String {
        let n = self.objects.max(1) as f64;
        let others = (self.objects - self.own_slot).max(1) as f64;
        format!(
            "| {what} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            self.objects,
            self.own_slot as f64 / n,
            self.class_right as f64 / n,
            (self.iou_sum - self.own_slot as f64) / others,
            self.iou_sum / n,
            needed_own_iou(self, BAR),
        )
    }

    fn grasp_row(&self, what: &str) -> String {
        let n = self.objects.max(1) as f64;
        format!(
            "| {what} | {} | {:.3} | {:.3} | {:.3} |",
            self.objects,
            self.own_slot as f64 / n,
            self.grasp_held as f64 / n,
            self.own_grid_grasp_held as f64 / n
        )
    }
}

/// Whether the top grasp planned on `drawn`'s true grid (placed by its class: the class the slot
/// holds) holds on `object`, both in the table-aligned frame; `grids` caches true occupancies.
fn grasp_holds(grids: &mut HashMap<u32, Vec<bool>>, drawn: &Known, object: &Known) -> bool {
    let gripper = Gripper::default();
    let grid: Vec<f32> = grids
        .entry(drawn.object)
        .or_insert_with(|| aligned_occupancy(drawn.mesh, drawn.yaw))
        .iter()
        .map(|&occupied| f32::from(u8::from(occupied)))
        .collect();
    let reading = GridReading {
        threshold: 0.5,
        levels: &[],
        placement: PlacementRule::ByClass.of(Some(drawn.class)),
        candidates: Candidates::Threshold,
    };
    let (_, ranked) = grasp::plan_on_grid(&grid, GRID_RESOLUTION, &reading, &gripper);
    let truth = TurnedShape { shape: ShapeLibrary::standard().get(object.mesh), yaw: object.yaw as f32 };
    ranked.first().is_some_and(|g| grasp::check(g, &gripper, &truth).is_ok())
}

/// What a slot of an identity-keeping memory stands for: the object, its class and its true shape.
#[derive(Debug, Clone, Copy)]
struct Known {
    object: u32,
    class: ObjectClass,
    mesh: MeshId,
    yaw: f64,
}

/// The IoU of the perfect head drawing `drawn`'s true shape for `object`, scored as the shape
/// metrics score a head's grid ([`grid_scores`]); `grids` caches each object's true occupancy.
fn drawn_iou(grids: &mut HashMap<u32, Vec<bool>>, drawn: &Known, object: &Known) -> f64 {
    for k in [drawn, object] {
        grids.entry(k.object).or_insert_with(|| aligned_occupancy(k.mesh, k.yaw));
    }
    let probabilities: Vec<f32> = grids[&drawn.object].iter().map(|&occupied| f32::from(u8::from(occupied))).collect();
    grid_scores(&probabilities, &grids[&object.object], 0.5).1
}

/// The tallies of one episode: per observation count, and per class at the last count.
type EpisodeTallies = (BTreeMap<usize, Tally>, BTreeMap<&'static str, Tally>);

fn run_episode(config: &HouseholdConfig, dynamics: DynamicsParams, seed: u64, index: u64) -> EpisodeTallies {
    let sim = household::generate(config, Split::Test, seed, index);
    let mut memory = Oracle::new(&sim.episode, &sim.frames, dynamics, MAX_OBJECTS_SEEN);
    // The oracle's slots follow the order in which objects were first seen.
    let mut slots: Vec<u32> = Vec::new();
    let mut grids: HashMap<u32, Vec<bool>> = HashMap::new();
    let (mut at, mut per_class) = (BTreeMap::new(), BTreeMap::new());
    let last = *COUNTS.iter().max().expect("counts");
    for (t, step) in sim.episode.steps.iter().enumerate().take(last) {
        let out = memory.observe(&step.obs).expect("a simulated observation fits the model");
        if let (Some(_), Some(object)) = (step.obs.detection(), step.observed)
            && !slots.contains(&object)
        {
            slots.push(object);
        }
        let observations = t + 1;
        if !COUNTS.contains(&observations) {
            continue;
        }
        let truth: HashMap<u32, Known> = step
            .truth
            .iter()
            .filter_map(|e| match *e {
                TruthEntry::Object { object, class, mesh, yaw, .. } => {
                    Some((object, Known { object, class, mesh, yaw }))
                }
                TruthEntry::Vector { .. } => None,
            })
            .collect();
        let mut tally = Tally::default();
        for s in score(&out.hypotheses, &step.truth) {
            let object = truth[&s.object];
            let drawn = slots.get(s.slot).and_then(|o| truth.get(o)).copied();
            let mut one = match drawn {
                Some(d) if d.object == object.object => {
                    Tally { objects: 1, own_slot: 1, class_right: 1, iou_sum: 1.0, ..Tally::default() }
                }
                Some(d) => Tally {
                    objects: 1,
                    own_slot: 0,
                    class_right: usize::from(d.class == object.class),
                    iou_sum: drawn_iou(&mut grids, &d, &object),
                    ..Tally::default()
                },
                // A slot that stands for no object: the perfect head draws nothing.
                None => Tally { objects: 1, ..Tally::default() },
            };
            if observations == last {
                let own = grasp_holds(&mut grids, &object, &object);
                one.own_grid_grasp_held = usize::from(own);
                one.grasp_held = match drawn {
                    Some(d) if d.object == object.object => usize::from(own),
                    Some(d) => usize::from(grasp_holds(&mut grids, &d, &object)),
                    None => 0,
                };
            }
            tally.add(&one);
            if observations == last {
                per_class.entry(object.class.name()).or_insert_with(Tally::default).add(&one);
            }
        }
        at.insert(observations, tally);
    }
    (at, per_class)
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let episodes: u64 = args.next_or("episodes", 200)?;
    let seed: u64 = args.next_or("seed", 1)?;
    let config = HouseholdConfig::new(configuration);
    let true_dynamics = config.dynamics;
    let no_dynamics = DynamicsParams { speed_scale: 0.0, teleport: TeleportSchedule::Never, ..true_dynamics };
    println!(
        "the perfect shape head under the household matching, {episodes} test episodes of {configuration} (seed {seed})"
    );
    for (name, dynamics) in [("oracle", true_dynamics), ("last seen", no_dynamics)] {
        let results: Vec<EpisodeTallies> =
            (0..episodes).into_par_iter().map(|i| run_episode(&config, dynamics, seed, i)).collect();
        let (mut at, mut per_class) = (BTreeMap::<usize, Tally>::new(), BTreeMap::<&str, Tally>::new());
        for (a, c) in &results {
            for (k, v) in a {
                at.entry(*k).or_default().add(v);
            }
            for (k, v) in c {
                per_class.entry(*k).or_default().add(v);
            }
        }
        println!(
            "\n{name}\n| after | objects | matched to its own slot | the slot's class right | IoU on another object's slot | perfect head's IoU | own-slot IoU a head needs for .6 |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (k, v) in &at {
            println!("{}", v.row(&k.to_string()));
        }
        for (k, v) in &per_class {
            println!("{}", v.row(&format!("{k}, after {}", COUNTS[COUNTS.len() - 1])));
        }
        println!(
            "\n{name}, grasps after {}\n| class | objects | matched to its own slot | top grasp on the matched slot's perfect grid holds | on the object's own true grid |",
            COUNTS[COUNTS.len() - 1]
        );
        println!("|---|---|---|---|---|");
        for (k, v) in &per_class {
            println!("{}", v.grasp_row(k));
        }
        let all = per_class.values().fold(Tally::default(), |mut sum, v| {
            sum.add(v);
            sum
        });
        println!("{}", all.grasp_row("all"));
    }
    Ok(())
}

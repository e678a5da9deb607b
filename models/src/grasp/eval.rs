//! The grasp pipeline, evaluated on the unseen test meshes of every class: occupancy grid -> mesh
//! ([`crate::mesh`]) -> ranked parallel-gripper grasps ([`super`]) -> the top-ranked grasp checked
//! against the true shape by ray casting.
//!
//! The grid comes from the method: [`true_grid_tallies`] uses each test shape's true 32^3 grid, the
//! upper bound of the pipeline; a learned filter ([`Reconstructed`]) its shape head's grid of the slot
//! matched to each true object after the episodes, in the table-aligned frame, checked against the
//! true mesh turned by the object's yaw. A learned filter's grasps are planned on the grid's
//! isosurfaces at the head's threshold and at other occupancy levels and pooled ([`Candidates`]),
//! ranked by how many of those readings they hold on ([`super::rank_by_agreement`]), then placed by
//! the class its slot holds ([`PlacementRule`]); beside its rate the tally gives the rate on objects
//! whose slot has their class, and on the true class's template in the true pose.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

use crate::Result;
use obm_world::ObjectClass;
use obm_world::episode::Episode;
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::sim::shapes::ShapeLibrary;

use super::{Candidates, Grasp, GraspFailure, GridReading, Gripper, PlacementRule, Solid, TurnedShape};
use crate::learned::{FilterFn, SlotFilter};
use crate::shape;
use crate::shape::eval::map_matched;
use crate::shape::target::{class_template, turn};

/// How the top-ranked grasps of one class did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ClassTally {
    pub meshes: usize,
    pub held: usize,
    /// Of the reconstructions, those from a slot whose most likely class is the object's (learned
    /// models), and how many of their top grasps held: the grasps the association did not spoil.
    pub slot_class_right: usize,
    pub held_where_the_slot_class_is_right: usize,
    /// Top grasps planned on the true class's template turned by the true yaw (learned models' runs):
    /// what knowing the class and the pose, and no more of the instance, gives the planner.
    pub held_on_the_class_template: usize,
    pub no_grasp: usize,
    pub failures: BTreeMap<String, usize>,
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
            Some(best) => super::check(&best, gripper, truth).map_or_else(Outcome::Failed, |()| Outcome::Held),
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

/// The top grasps of a learned model's reconstructions of every true object after `steps`
/// observations of each episode: hand it to [`crate::learned::LearnedNet::with`].
pub struct Reconstructed<'a> {
    /// The shape head's checkpoint.
    pub head: &'a Path,
    pub episodes: &'a [Episode],
    pub steps: usize,
    pub gripper: Gripper,
    /// The grid's other occupancy levels grasps are ranked by agreement on.
    pub levels: &'a [f32],
    pub placements: PlacementRule,
    pub candidates: Candidates,
    /// Called with the number of episodes done.
    pub on_progress: &'a (dyn Fn(usize) + Sync),
}

impl FilterFn<Result<BTreeMap<String, ClassTally>>> for Reconstructed<'_> {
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
                let (_, ranked) = super::plan_on_grid(grid, GRID_RESOLUTION, &reading, &self.gripper);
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
                    super::plan_on_grid(&turn(template, m.yaw, 0.0), GRID_RESOLUTION, &on_true_class, &self.gripper);
                let template_held = on_template.first().is_some_and(|g| super::check(g, &self.gripper, &truth).is_ok());
                (m.class, m.slot_class == Some(m.class), outcome, template_held)
            },
            |done| (self.on_progress)(done),
        )?;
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

/// The top grasps on the true grids of every class's unseen test meshes.
pub fn true_grid_tallies(gripper: &Gripper, placements: PlacementRule) -> BTreeMap<String, ClassTally> {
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
            let (_, ranked) = super::plan_on_grid(&cells, grid.resolution, &reading, gripper);
            tally.add(Outcome::of(ranked, gripper, &TurnedShape { shape, yaw: 0.0 }));
        }
    }
    tallies
}

pub fn failure_name(f: GraspFailure) -> &'static str {
    match f {
        GraspFailure::NoContact => "no contact",
        GraspFailure::TooWide => "too wide",
        GraspFailure::NotFlat => "not flat",
        GraspFailure::HitsTable => "hits the table",
    }
}

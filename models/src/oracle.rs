//! The oracle: the upper bound of the paper's table. It knows which object every observation shows and
//! each object's true dynamics (its class's motion, its direction, the teleport law) and class, but
//! ignores collisions, as in the paper.
//!
//! After observing an object it believes the observed table and offset; later it predicts the motion
//! along the object's axis with bounces at the table edge, and the most likely number of teleports
//! since it last saw it (the mode of the binomial law; exact for deterministic schedules).

use obm_world::episode::Episode;
use obm_world::sim::dynamics::{DynamicsParams, TeleportSchedule};
use obm_world::sim::household::Frame;
use obm_world::{House, ObjectClass, ObjectId, Observation, TableId};

use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, pad_slots};
use crate::tracker::predictor::bounce;

/// What the oracle remembers of one object.
#[derive(Debug, Clone, Copy)]
struct Belief {
    object: ObjectId,
    class: ObjectClass,
    table: TableId,
    offset: [f64; 2],
    velocity: [f64; 2],
    radius: f64,
    teleports: bool,
    seen_at: u64,
}

/// What the oracle is told about the object an observation shows: its id, its velocity in its table's
/// frame, its footprint radius, whether its class teleports, and its class.
type Identity = (ObjectId, [f64; 2], f64, bool, ObjectClass);

#[derive(Clone)]
pub struct Oracle {
    house: House,
    dynamics: DynamicsParams,
    /// Per step: the observed object's id, velocity, footprint radius and whether it teleports.
    identities: Vec<Option<Identity>>,
    beliefs: Vec<Belief>,
    step: u64,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl Oracle {
    /// The oracle of a simulated episode: identities and dynamics come from its simulation trace.
    pub fn new(episode: &Episode, frames: &[Frame], dynamics: DynamicsParams, slots: usize) -> Oracle {
        let lib = obm_world::sim::shapes::ShapeLibrary::standard();
        let config = episode.config.expect("household episodes name their configuration");
        let identities = episode
            .steps
            .iter()
            .zip(frames)
            .map(|(step, frame)| {
                step.observed.map(|id| {
                    let o = &frame.objects[id as usize];
                    let teleports = config.dynamics_of(o.class).is_some_and(|d| d.teleports);
                    let radius = f64::from(lib.get(o.mesh).footprint_radius);
                    (id, frame.velocities[id as usize], radius, teleports, o.class)
                })
            })
            .collect();
        Oracle {
            house: episode.house.clone().expect("household episodes have a house"),
            dynamics,
            identities,
            beliefs: Vec::new(),
            step: 0,
            slots,
            last: Vec::new(),
        }
    }

    /// The belief about an object `steps` observations after it was seen.
    fn predict(&self, b: &Belief, steps: u64) -> (TableId, [f64; 2]) {
        let n = steps * u64::from(self.dynamics.substeps);
        let table = self.house.table(b.table).expect("known table");
        let mut offset = b.offset;
        for (a, x) in offset.iter_mut().enumerate() {
            let lim = (table.half_size()[a] - b.radius).max(0.0);
            let travel = b.velocity[a] * self.dynamics.speed_scale * self.dynamics.dt * n as f64;
            *x = bounce(b.offset[a] + travel, lim).0;
        }
        let jumps = if b.teleports {
            match self.dynamics.teleport {
                TeleportSchedule::Random { probability } => ((n + 1) as f64 * probability).floor() as u64,
                TeleportSchedule::Every { period } if period > 0 => {
                    let start = b.seen_at * u64::from(self.dynamics.substeps);
                    (start + n) / period - start / period
                }
                _ => 0,
            }
        } else {
            0
        };
        let tables = self.house.tables.len() as u64;
        let index = self.house.table_index(b.table).expect("known table") as u64;
        (self.house.tables[((index + jumps) % tables) as usize].id, offset)
    }
}

impl Estimator for Oracle {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        let t = self.step;
        if let (Some(d), Some(Some((id, velocity, radius, teleports, class)))) =
            (obs.detection(), self.identities.get(t as usize).copied())
        {
            let belief =
                Belief { object: id, class, table: d.table, offset: d.offset, velocity, radius, teleports, seen_at: t };
            match self.beliefs.iter_mut().find(|b| b.object == id) {
                Some(b) => *b = belief,
                None => self.beliefs.push(belief),
            }
        }
        self.step += 1;
        let known = self.beliefs.len().max(1) as f64;
        let mut hypotheses: Vec<Hypothesis> = self
            .beliefs
            .iter()
            .take(self.slots)
            .enumerate()
            .map(|(slot, b)| {
                let (table, offset) = self.predict(b, t - b.seen_at);
                let mut h = Hypothesis::on_table(slot, 1.0 / known, table, &self.house, offset);
                h.class_probs = ObjectClass::ALL.iter().map(|&c| if c == b.class { 1.0 } else { 0.0 }).collect();
                h
            })
            .collect();
        pad_slots(&mut hypotheses, self.slots, Some(&self.house));
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        "oracle"
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

//! Class dynamics: how objects move between observations, seen or not.
//!
//! Following the paper, each class in a configuration has a characteristic motion on its table at the
//! velocities (0.6, 0), (0, 0.6) or (0.3, 0.3) units/s with one dynamics step = 1/60 s, and one class also
//! teleports sequentially to the next table (table `i` to `i + 1`, wrapping). The paper leaves the rest
//! open; our choices, all configurable in [`DynamicsParams`]:
//! - the direction along the class's axis is drawn per object at random when it is placed (the
//!   stochastic part of each habit); an object that reaches the edge of its table bounces back;
//! - an object whose next move would make it touch another object on the same table stops (does not
//!   move that step; it goes on once the way is free);
//! - the teleporting class jumps with a fixed probability per step ([`TeleportSchedule::Random`]) or,
//!   for deterministic test worlds, every `period` steps; it lands at the same offset on the next table
//!   when that spot is free, else at a random free spot, else the jump is skipped;
//! - `substeps` dynamics steps pass between two observations.
//!
//! Every object moves at every step, whether the robot sees it or not.

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::shapes::ShapeLibrary;
use crate::house::{Table, TableId};
use crate::object::{ObjectClass, ObjectState};

/// One of the paper's three assignments of classes to motions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Configuration {
    A,
    B,
    C,
}

/// The motion of a class on its table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Along the table's x axis at 0.6 units/s.
    Horizontal,
    /// Along the table's y axis at 0.6 units/s.
    Vertical,
    /// Along both axes at 0.3 units/s each.
    Diagonal,
}

impl Motion {
    /// The velocity magnitude per table axis (units/s); the sign is per object.
    pub fn speed(self) -> [f64; 2] {
        match self {
            Motion::Horizontal => [0.6, 0.0],
            Motion::Vertical => [0.0, 0.6],
            Motion::Diagonal => [0.3, 0.3],
        }
    }
}

/// A class's habits in one configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassDynamics {
    pub class: ObjectClass,
    pub motion: Motion,
    /// Whether the class also teleports sequentially from table to table.
    pub teleports: bool,
}

impl Configuration {
    pub const ALL: [Configuration; 3] = [Configuration::A, Configuration::B, Configuration::C];

    /// The three classes of the configuration and their habits, exactly as the paper lists them.
    pub fn classes(self) -> [ClassDynamics; 3] {
        use ObjectClass::*;
        let d = |class, motion, teleports| ClassDynamics { class, motion, teleports };
        match self {
            Configuration::A => [
                d(Plant, Motion::Horizontal, false),
                d(Cushion, Motion::Vertical, false),
                d(Basket, Motion::Diagonal, true),
            ],
            Configuration::B => [
                d(TableLamp, Motion::Horizontal, false),
                d(TrashCan, Motion::Vertical, false),
                d(Cushion, Motion::Diagonal, true),
            ],
            Configuration::C => [
                d(Cushion, Motion::Horizontal, false),
                d(TableLamp, Motion::Vertical, false),
                d(Plant, Motion::Diagonal, true),
            ],
        }
    }

    /// The habits of `class` in this configuration, if the class takes part.
    pub fn dynamics_of(self, class: ObjectClass) -> Option<ClassDynamics> {
        self.classes().into_iter().find(|d| d.class == class)
    }
}

impl fmt::Display for Configuration {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self:?}")
    }
}

impl FromStr for Configuration {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "A" | "a" => Ok(Configuration::A),
            "B" | "b" => Ok(Configuration::B),
            "C" | "c" => Ok(Configuration::C),
            _ => Err(format!("unknown configuration {s:?} (known: A, B, C)")),
        }
    }
}

/// When the teleporting class jumps to the next table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TeleportSchedule {
    /// With this probability at every dynamics step (independently per object).
    Random { probability: f64 },
    /// Exactly every `period` dynamics steps (deterministic worlds for tests and the oracle's bound).
    Every { period: u64 },
    /// Never (the class only moves on its table).
    Never,
}

impl TeleportSchedule {
    /// [`TeleportSchedule::Random`] with `probability`, refused outside [0, 1] (the check of every
    /// `--teleport-probability` flag).
    pub fn random(probability: f64) -> Result<Self, String> {
        if (0.0..=1.0).contains(&probability) {
            Ok(TeleportSchedule::Random { probability })
        } else {
            Err(format!("--teleport-probability must be in [0, 1] (got {probability})"))
        }
    }
}

/// The knobs of the class dynamics; the defaults are the paper's velocities and our documented choices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicsParams {
    /// Duration of one dynamics step (seconds); the paper: 1/60.
    pub dt: f64,
    /// Dynamics steps between two observations.
    pub substeps: u32,
    /// Multiplies the paper's velocities (1.0: the paper's).
    pub speed_scale: f64,
    pub teleport: TeleportSchedule,
}

impl DynamicsParams {
    /// Simulated seconds between two observations (the clock `t` counts observations).
    pub fn seconds_per_observation(&self) -> f64 {
        self.dt * f64::from(self.substeps)
    }
}

impl Default for DynamicsParams {
    fn default() -> Self {
        DynamicsParams {
            dt: 1.0 / 60.0,
            substeps: 1,
            speed_scale: 1.0,
            teleport: TeleportSchedule::Random { probability: 0.05 },
        }
    }
}

/// An object in the simulated world: its state, its habits and its collision footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimObject {
    pub state: ObjectState,
    pub dynamics: ClassDynamics,
    /// Signed velocity in the table frame (units/s).
    pub velocity: [f64; 2],
    pub radius: f64,
}

/// What happened to an object during one dynamics step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEvent {
    Moved,
    /// Stopped by a collision with another object.
    Blocked,
    /// Jumped from one table to the next.
    Teleported {
        from: TableId,
        to: TableId,
    },
}

/// The true world: tables and every object on them, advanced one dynamics step at a time.
#[derive(Debug, Clone)]
pub struct World {
    pub tables: Vec<Table>,
    pub objects: Vec<SimObject>,
    /// Dynamics steps taken so far.
    pub steps: u64,
}

/// How far inside the edge an object's centre must stay: its footprint must remain on the table.
fn limits(table: &Table, radius: f64) -> [f64; 2] {
    let h = table.half_size();
    [(h[0] - radius).max(0.0), (h[1] - radius).max(0.0)]
}

impl World {
    pub fn new(tables: Vec<Table>) -> World {
        World { tables, objects: Vec::new(), steps: 0 }
    }

    pub fn table(&self, id: TableId) -> &Table {
        self.tables.iter().find(|t| t.id == id).expect("objects only rest on the world's tables")
    }

    /// True when an object of `radius` at `offset` on `table` touches no other object (`except` aside).
    pub fn is_free(&self, table: TableId, offset: [f64; 2], radius: f64, except: Option<usize>) -> bool {
        self.objects.iter().enumerate().all(|(i, o)| {
            Some(i) == except
                || o.state.table != table
                || (o.state.offset[0] - offset[0]).hypot(o.state.offset[1] - offset[1]) >= o.radius + radius
        })
    }

    /// A uniformly drawn free offset on `table` for an object of `radius`, if one is found in 100 tries.
    pub fn free_offset(
        &self,
        table: TableId,
        radius: f64,
        except: Option<usize>,
        rng: &mut impl Rng,
    ) -> Option<[f64; 2]> {
        let lim = limits(self.table(table), radius);
        (0..100).find_map(|_| {
            let offset = [rng.random_range(-lim[0]..=lim[0]), rng.random_range(-lim[1]..=lim[1])];
            self.is_free(table, offset, radius, except).then_some(offset)
        })
    }

    /// Places an object of the given mesh and habits at a random free spot of `table`, with a random
    /// heading and direction of motion; returns its index, or `None` when the table is full.
    pub fn spawn(
        &mut self,
        table: TableId,
        mesh: crate::object::MeshId,
        dynamics: ClassDynamics,
        rng: &mut impl Rng,
    ) -> Option<usize> {
        let radius = f64::from(ShapeLibrary::standard().get(mesh).footprint_radius);
        let offset = self.free_offset(table, radius, None, rng)?;
        let speed = dynamics.motion.speed();
        let mut sign = || if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let velocity = [speed[0] * sign(), speed[1] * sign()];
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let id = self.objects.len() as u32;
        let state = ObjectState { id, class: dynamics.class, mesh, table, offset, yaw };
        self.objects.push(SimObject { state, dynamics, velocity, radius });
        Some(self.objects.len() - 1)
    }

    /// Advances every object by the `substeps` dynamics steps between two observations.
    pub fn advance(&mut self, params: &DynamicsParams, rng: &mut impl Rng) -> Vec<StepEvent> {
        let mut events = vec![StepEvent::Moved; self.objects.len()];
        for _ in 0..params.substeps {
            for (i, e) in self.step_once(params, rng).into_iter().enumerate() {
                if e != StepEvent::Moved {
                    events[i] = e;
                }
            }
        }
        events
    }

    /// One dynamics step: objects move in id order, each seeing the others' updated positions.
    fn step_once(&mut self, params: &DynamicsParams, rng: &mut impl Rng) -> Vec<StepEvent> {
        self.steps += 1;
        let mut events = Vec::with_capacity(self.objects.len());
        for i in 0..self.objects.len() {
            let o = self.objects[i];
            let lim = limits(self.table(o.state.table), o.radius);
            let mut offset = o.state.offset;
            let mut velocity = o.velocity;
            for a in 0..2 {
                offset[a] += velocity[a] * params.speed_scale * params.dt;
                // Bounce off the table's edge (reflect the overshoot).
                if offset[a] > lim[a] {
                    offset[a] = 2.0 * lim[a] - offset[a];
                    velocity[a] = -velocity[a];
                } else if offset[a] < -lim[a] {
                    offset[a] = -2.0 * lim[a] - offset[a];
                    velocity[a] = -velocity[a];
                }
                offset[a] = offset[a].clamp(-lim[a], lim[a]);
            }
            let mut event = StepEvent::Moved;
            if self.is_free(o.state.table, offset, o.radius, Some(i)) {
                self.objects[i].state.offset = offset;
                self.objects[i].velocity = velocity;
            } else {
                event = StepEvent::Blocked;
            }
            if o.dynamics.teleports && self.teleport_due(params, rng) {
                let from = o.state.table;
                let to = self.next_table(from);
                let here = self.objects[i].state.offset;
                let landing = if self.is_free(to, here, o.radius, Some(i)) {
                    Some(here)
                } else {
                    self.free_offset(to, o.radius, Some(i), rng)
                };
                if let Some(landing) = landing {
                    self.objects[i].state.table = to;
                    self.objects[i].state.offset = landing;
                    event = StepEvent::Teleported { from, to };
                }
            }
            events.push(event);
        }
        events
    }

    fn teleport_due(&self, params: &DynamicsParams, rng: &mut impl Rng) -> bool {
        match params.teleport {
            TeleportSchedule::Random { probability } => rng.random_bool(probability),
            TeleportSchedule::Every { period } => period > 0 && self.steps.is_multiple_of(period),
            TeleportSchedule::Never => false,
        }
    }

    /// The table after `id` in the world's table order (wrapping): where teleports go.
    pub fn next_table(&self, id: TableId) -> TableId {
        let i = self.tables.iter().position(|t| t.id == id).expect("known table");
        self.tables[(i + 1) % self.tables.len()].id
    }

    /// The objects currently on a table, by index.
    pub fn objects_on(&self, table: TableId) -> Vec<usize> {
        (0..self.objects.len()).filter(|&i| self.objects[i].state.table == table).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_random_teleport_schedule_takes_a_probability_and_refuses_anything_else() {
        assert_eq!(TeleportSchedule::random(0.2), Ok(TeleportSchedule::Random { probability: 0.2 }));
        assert_eq!(TeleportSchedule::random(1.0), Ok(TeleportSchedule::Random { probability: 1.0 }));
        for bad in [-0.1, 1.5, f64::NAN] {
            let err = TeleportSchedule::random(bad).unwrap_err();
            assert!(err.contains("must be in [0, 1]"), "{err}");
        }
    }
}

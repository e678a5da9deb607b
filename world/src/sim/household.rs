//! The simulated household: the paper's main task.
//!
//! A problem draws 8 of the floor plan's 16 candidate table locations and puts 2 objects on each table,
//! with classes drawn from the configuration's three and meshes from the split's half of each class.
//! The robot follows a 50-location trajectory: a random walk over the rooms (it stays in its room with
//! probability `stay_in_room`, else goes through a door), stopping at a candidate location of the room it
//! is in, so locations are revisited. When a table stands there (8 of 16 locations: about half the time)
//! it observes one object on it, chosen at random among the visible ones; otherwise the look is empty.
//! Between two observations every object moves (see [`super::dynamics`]).
//!
//! The ground truth never holds more than K = 10 objects: once 10 distinct objects have been seen, the
//! robot only reports objects it has seen before (a table holding only unseen objects gives an empty
//! observation).

use rand::Rng;
use rand::seq::{IndexedRandom, SliceRandom};
use rand_distr::{Distribution, Normal};

use super::camera::{self, CameraParams, View};
use super::dynamics::{Configuration, DynamicsParams, StepEvent, World};
use super::floorplan::FloorPlan;
use super::rng::{self, quantize};
use super::shapes::ShapeLibrary;
use crate::MAX_OBJECTS_SEEN;
use crate::episode::{Episode, EpisodeStep, RobotView, Split, Task, TruthEntry};
use crate::house::{House, Table};
use crate::object::ObjectState;
use crate::observation::{Detection, Observation};

/// Settings of the household generator; the defaults are the paper's where it gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HouseholdConfig {
    pub configuration: Configuration,
    /// Trajectory locations, one observation each (the paper: 50).
    pub steps: usize,
    /// Tables drawn per problem (the paper: 8).
    pub tables: usize,
    /// Objects placed on each table (the paper: 2).
    pub objects_per_table: usize,
    /// The most distinct objects one episode shows (K).
    pub max_objects_seen: usize,
    /// Points per observed cloud; `None` leaves the clouds out of the observations (the simulation,
    /// ray casting included, is the same, so an episode differs from its cloud-carrying twin only there).
    pub points: Option<usize>,
    /// Extent of the (square) table tops (the paper: about 0.3).
    pub table_size: f64,
    pub table_height: f64,
    /// Standard deviation of the reported 2D offset around the true one.
    pub offset_noise: f64,
    /// Probability that the robot's next location is in the room it is in.
    pub stay_in_room: f64,
    pub dynamics: DynamicsParams,
    pub camera: CameraParams,
    /// Training episodes also draw from the extra training meshes
    /// ([`super::shapes::EXTRA_TRAIN_INSTANCES`] per class beside the standard ten); test episodes are
    /// unchanged. Off by default: only the shape head's training turns it on (`obm train-shape
    /// --extra-meshes`).
    pub extra_training_meshes: bool,
}

impl HouseholdConfig {
    pub fn new(configuration: Configuration) -> Self {
        HouseholdConfig {
            configuration,
            steps: 50,
            tables: 8,
            objects_per_table: 2,
            max_objects_seen: MAX_OBJECTS_SEEN,
            points: Some(128),
            table_size: 0.3,
            table_height: 0.5,
            offset_noise: 0.005,
            stay_in_room: 0.4,
            dynamics: DynamicsParams::default(),
            camera: CameraParams::default(),
            extra_training_meshes: false,
        }
    }
}

/// Everything that happened at one step, beyond what the dataset records (for recordings and tests).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Every object in the world when the observation was made (seen or not).
    pub objects: Vec<ObjectState>,
    /// Each object's signed velocity in its table's frame at that time (units/s).
    pub velocities: Vec<[f64; 2]>,
    /// The index (= object id) of the observed object, if any.
    pub observed: Option<usize>,
    pub view: View,
    /// What the dynamics did to each object right after this observation.
    pub events: Vec<StepEvent>,
}

/// A generated episode with its full simulation trace.
#[derive(Debug, Clone)]
pub struct SimulatedEpisode {
    pub episode: Episode,
    pub frames: Vec<Frame>,
}

/// The house a session gets when it brings none: the standard floor plan's six rooms with the eight
/// tables of test episode 0 of seed 0 (configuration A), so that simulated demos fit it.
pub fn default_house() -> crate::House {
    generate(&HouseholdConfig::new(Configuration::A), Split::Test, 0, 0).episode.house.expect("households have a house")
}

/// Generates household episode `index` of the run with `seed`.
pub fn generate(config: &HouseholdConfig, split: Split, seed: u64, index: u64) -> SimulatedEpisode {
    let label = format!("household/{}/{}", config.configuration, split);
    let mut rng = rng::stream(seed, &label, index);
    let plan = FloorPlan::standard();
    let lib = ShapeLibrary::standard();

    // Tables at 8 of the candidate locations; ids follow the drawn order (the teleport order).
    let mut world = World::new(draw_tables(&plan, config, &mut rng));
    let classes = config.configuration.classes();
    for table in world.tables.clone() {
        let group: Vec<_> = (0..config.objects_per_table)
            .map(|_| {
                let dynamics = *classes.choose(&mut rng).expect("three classes");
                let mesh = if config.extra_training_meshes && split == Split::Train {
                    let meshes = lib.split(dynamics.class, false).iter().chain(lib.extra_training(dynamics.class));
                    meshes.collect::<Vec<_>>().choose(&mut rng).expect("meshes").id
                } else {
                    lib.split(dynamics.class, split == Split::Test).choose(&mut rng).expect("meshes").id
                };
                (mesh, dynamics)
            })
            .collect();
        // Place the table's objects together, starting over when a large first object leaves no room.
        let before = world.objects.len();
        let placed = (0..100).any(|_| {
            world.objects.truncate(before);
            group.iter().all(|&(mesh, dynamics)| world.spawn(table.id, mesh, dynamics, &mut rng).is_some())
        });
        assert!(placed, "no room for {} objects on a {} m table", group.len(), config.table_size);
    }
    let house = House { rooms: plan.rooms.clone(), tables: world.tables.clone() };

    let offset_noise = Normal::new(0.0, config.offset_noise).expect("finite noise");
    let mut seen: Vec<bool> = vec![false; world.objects.len()];
    let mut room = rng.random_range(0..plan.rooms.len() as u32);
    let mut steps = Vec::with_capacity(config.steps);
    let mut frames = Vec::with_capacity(config.steps);
    for t in 0..config.steps {
        if t > 0 && !rng.random_bool(config.stay_in_room) {
            room = *plan.rooms[room as usize].neighbors.choose(&mut rng).expect("every room has a door");
        }
        let locations: Vec<usize> = plan.locations_in(room).collect();
        let location = *locations.choose(&mut rng).expect("every room has table locations");
        let spot = plan.locations[location];
        // Where the robot stands: on the approach side, 0.6-0.9 m away, camera 0.85-1.05 m high.
        let bearing = spot.approach + rng.random_range(-0.6..0.6);
        let distance = rng.random_range(0.6..0.9);
        // Rounded to the millimetre: the pose a robot would report.
        let eye = [
            spot.pose.x + distance * bearing.cos(),
            spot.pose.y + distance * bearing.sin(),
            rng.random_range(0.85..1.05),
        ]
        .map(|v| quantize(v, 1e-3));
        let mut view = View { eye, target: [spot.pose.x, spot.pose.y, config.table_height] };
        let mut observed = None;
        let mut obs = Observation::Empty { t: t as u64 };

        if let Some(table) = world.tables.iter().find(|tb| tb.location == Some(location as u32)).cloned() {
            let seen_count = seen.iter().filter(|&&s| s).count();
            let mut candidates: Vec<usize> = world
                .objects_on(table.id)
                .into_iter()
                .filter(|&i| seen[i] || seen_count < config.max_objects_seen)
                .collect();
            candidates.shuffle(&mut rng);
            let n_points = config.points.unwrap_or(128);
            for i in candidates {
                let Some(points) = camera::observe(&world, i, eye, n_points, &config.camera, &mut rng) else {
                    continue;
                };
                let o = world.objects[i].state;
                let offset = [
                    quantize(o.offset[0] + offset_noise.sample(&mut rng), config.camera.quantum),
                    quantize(o.offset[1] + offset_noise.sample(&mut rng), config.camera.quantum),
                ];
                let points = config.points.map(|_| points);
                obs = Observation::Detection {
                    t: t as u64,
                    detection: Detection { table: table.id, offset, class: None, points },
                };
                view.target = camera::aim_point(&world, &world.objects[i]).map(|v| quantize(v, 1e-3));
                observed = Some(i);
                seen[i] = true;
                break;
            }
        }

        let objects: Vec<ObjectState> = world.objects.iter().map(|o| o.state).collect();
        let velocities = world.objects.iter().map(|o| o.velocity).collect();
        let truth = truth_of(&objects, &seen);
        steps.push(EpisodeStep {
            obs,
            observed: observed.map(|i| i as u32),
            robot: Some(RobotView { room, position: eye, look_at: view.target }),
            truth,
        });
        let events = world.advance(&config.dynamics, &mut rng);
        frames.push(Frame { objects, velocities, observed, view, events });
    }

    let episode = Episode {
        task: Task::Household,
        config: Some(config.configuration),
        variant: None,
        split,
        seed,
        episode: index,
        house: Some(house),
        steps,
    };
    SimulatedEpisode { episode, frames }
}

fn draw_tables(plan: &FloorPlan, config: &HouseholdConfig, rng: &mut impl Rng) -> Vec<Table> {
    let n = config.tables.min(plan.locations.len());
    rand::seq::index::sample(rng, plan.locations.len(), n)
        .into_iter()
        .enumerate()
        .map(|(id, location)| {
            let spot = plan.locations[location];
            Table {
                id: id as u32,
                pose: spot.pose,
                size: [config.table_size, config.table_size],
                height: config.table_height,
                room: Some(spot.room),
                location: Some(location as u32),
            }
        })
        .collect()
}

/// The ground truth: the seen objects in their current state, offsets rounded to a micrometre.
pub fn truth_of(objects: &[ObjectState], seen: &[bool]) -> Vec<TruthEntry> {
    objects
        .iter()
        .zip(seen)
        .filter(|(_, s)| **s)
        .map(|(o, _)| TruthEntry::Object {
            object: o.id,
            class: o.class,
            table: o.table,
            offset: o.offset.map(|v| quantize(v, 1e-6)),
            mesh: o.mesh,
            yaw: quantize(o.yaw, 1e-6),
        })
        .collect()
}

//! The real-robot style kitchen scenario of the paper: 3 tables, 5 time steps, bowls and mugs.
//!
//! The robot looks at table 1, 2, 3, 2, 1 (ids 0, 1, 2, 1, 0), one table per time step, and reports every
//! object it detects there: table, 2D offset (the centroid of the partial cloud, as the paper computes
//! it), class (a detector gives it) and the partial cloud fused from three viewpoints. Observations of
//! one time step share their `t`; a table with nothing detected gives one empty observation.
//! Between time steps bowls shift along the table's y axis by 3-8 cm (bouncing at the edge) and each mug
//! moves to an adjacent table with probability 1/2. The paper does not give these amounts; they are
//! configurable in [`KitchenConfig`].

use rand::Rng;
use rand::seq::IndexedRandom;

use super::camera::{self, CameraParams};
use super::dynamics::{ClassDynamics, Motion, World};
use super::household::truth_of;
use super::rng::{self, quantize};
use super::shapes::ShapeLibrary;
use crate::episode::{Episode, EpisodeStep, RobotView, Split, Task};
use crate::house::{House, Pose2, Room, Table};
use crate::object::{ObjectClass, ObjectState};
use crate::observation::{Detection, Observation};

#[derive(Debug, Clone, PartialEq)]
pub struct KitchenConfig {
    pub bowls: usize,
    pub mugs: usize,
    /// The table looked at in each time step (the paper: 1, 2, 3, 2, 1).
    pub look_order: Vec<u32>,
    pub points: Option<usize>,
    pub table_size: f64,
    /// Range of a bowl's shift per time step (metres).
    pub bowl_shift: (f64, f64),
    pub mug_move_probability: f64,
    /// Viewpoints fused into one detection.
    pub views: usize,
    pub camera: CameraParams,
}

impl Default for KitchenConfig {
    fn default() -> Self {
        KitchenConfig {
            bowls: 2,
            mugs: 2,
            look_order: vec![0, 1, 2, 1, 0],
            points: Some(128),
            table_size: 0.5,
            bowl_shift: (0.03, 0.08),
            mug_move_probability: 0.5,
            views: 3,
            camera: CameraParams::default(),
        }
    }
}

/// The kitchen: one room, three tables in a row, 0.9 m apart.
pub fn kitchen_house(table_size: f64) -> House {
    let tables = (0..3)
        .map(|i| Table {
            id: i,
            pose: Pose2::new(-0.9 + 0.9 * f64::from(i), 0.3, 0.0),
            size: [table_size, table_size],
            height: 0.75,
            room: Some(0),
            location: None,
        })
        .collect();
    let room = Room { id: 0, name: "kitchen".into(), min: [-1.6, -1.2], max: [1.6, 1.0], neighbors: vec![] };
    House { rooms: vec![room], tables }
}

pub fn generate(config: &KitchenConfig, split: Split, seed: u64, index: u64) -> Episode {
    let mut rng = rng::stream(seed, &format!("kitchen/{split}"), index);
    let lib = ShapeLibrary::standard();
    let house = kitchen_house(config.table_size);
    let mut world = World::new(house.tables.clone());
    let habits = [
        (ObjectClass::Bowl, config.bowls, Motion::Vertical, false),
        (ObjectClass::Mug, config.mugs, Motion::Horizontal, true),
    ];
    for (class, count, motion, teleports) in habits {
        for _ in 0..count {
            let mesh = lib.split(class, split == Split::Test).choose(&mut rng).expect("meshes").id;
            let dynamics = ClassDynamics { class, motion, teleports };
            // A table with no room left gets skipped for the next one.
            let mut tables: Vec<u32> = (0..3).collect();
            tables.rotate_left(rng.random_range(0..3));
            tables.into_iter().find_map(|t| world.spawn(t, mesh, dynamics, &mut rng));
        }
    }

    let mut seen = vec![false; world.objects.len()];
    let mut steps = Vec::new();
    for (time, &look) in config.look_order.iter().enumerate() {
        let t = time as u64;
        let table = world.table(look).clone();
        let eyes: Vec<[f64; 3]> = (0..config.views.max(1))
            .map(|v| {
                let bearing = -std::f64::consts::FRAC_PI_2 + 0.5 * (v as f64 - (config.views as f64 - 1.0) / 2.0);
                let d = rng.random_range(0.7..0.9);
                [table.pose.x + d * bearing.cos(), table.pose.y + d * bearing.sin(), rng.random_range(1.1..1.3)]
            })
            .collect();
        let robot = RobotView { room: 0, position: eyes[0], look_at: table.to_world([0.0, 0.0, 0.0]) };
        let mut any = false;
        for i in world.objects_on(look) {
            let pixels: Vec<_> = eyes.iter().flat_map(|&eye| camera::segment(&world, i, eye, &config.camera)).collect();
            if pixels.len() < config.camera.min_pixels {
                continue;
            }
            let cloud = camera::cloud(&pixels, config.points.unwrap_or(128), &table, &config.camera, &mut rng);
            let n = cloud.len() as f64;
            let centroid =
                [0, 1].map(|a| quantize(cloud.iter().map(|p| f64::from(p[a])).sum::<f64>() / n, config.camera.quantum));
            seen[i] = true;
            any = true;
            let detection = Detection {
                table: look,
                offset: centroid,
                class: Some(world.objects[i].state.class),
                points: config.points.map(|_| cloud),
            };
            let objects: Vec<ObjectState> = world.objects.iter().map(|o| o.state).collect();
            steps.push(EpisodeStep {
                obs: Observation::Detection { t, detection },
                observed: Some(i as u32),
                robot: Some(robot),
                truth: truth_of(&objects, &seen),
            });
        }
        if !any {
            let objects: Vec<ObjectState> = world.objects.iter().map(|o| o.state).collect();
            steps.push(EpisodeStep {
                obs: Observation::Empty { t },
                observed: None,
                robot: Some(robot),
                truth: truth_of(&objects, &seen),
            });
        }
        advance(&mut world, config, &mut rng);
    }
    Episode { task: Task::Kitchen, config: None, variant: None, split, seed, episode: index, house: Some(house), steps }
}

/// The kitchen's habits between two time steps: bowls shift along y, mugs hop to an adjacent table.
fn advance(world: &mut World, config: &KitchenConfig, rng: &mut impl Rng) {
    for i in 0..world.objects.len() {
        let o = world.objects[i];
        let table = world.table(o.state.table).clone();
        match o.state.class {
            ObjectClass::Mug => {
                if rng.random_bool(config.mug_move_probability) {
                    let neighbours: Vec<u32> =
                        [o.state.table.checked_sub(1), Some(o.state.table + 1).filter(|&t| t < 3)]
                            .into_iter()
                            .flatten()
                            .collect();
                    let to = *neighbours.choose(rng).expect("every table has a neighbour");
                    if let Some(offset) = world.free_offset(to, o.radius, Some(i), rng) {
                        world.objects[i].state.table = to;
                        world.objects[i].state.offset = offset;
                    }
                }
            }
            _ => {
                let lim = table.half_size()[1] - o.radius;
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let mut y = o.state.offset[1] + sign * rng.random_range(config.bowl_shift.0..config.bowl_shift.1);
                if y.abs() > lim {
                    y = (2.0 * lim * y.signum() - y).clamp(-lim, lim);
                }
                let offset = [o.state.offset[0], y];
                if world.is_free(o.state.table, offset, o.radius, Some(i)) {
                    world.objects[i].state.offset = offset;
                }
            }
        }
    }
}

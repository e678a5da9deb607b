//! The robot's depth camera: a segmented depth map of one object, ray cast with parry3d and
//! back-projected into a point cloud in the table frame.
//!
//! The camera looks at the target object and casts a `grid` x `grid` bundle of rays covering the
//! object's bounding sphere (a foveated view: the same pixels a wide camera would put on the object,
//! without casting the rays that miss it). A pixel belongs to the segment when its ray's first hit is the
//! target, not another object on the table in front of it. Depth noise is Gaussian along the ray; the
//! cloud is then downsampled (or, for small segments, resampled) to a fixed number of points and
//! quantised to the sensor's resolution.

use parry3d::math::Vector;
use rand::Rng;
use rand::seq::index;
use rand_distr::{Distribution, Normal};

use super::dynamics::{SimObject, World};
use super::rng::quantize;
use super::shapes::ShapeLibrary;
use crate::house::Table;
use crate::observation::Point3;

/// Depth camera settings (defaults documented in docs/dataset.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    /// Rays per side of the square bundle cast at the object.
    pub grid: usize,
    /// Standard deviation of the depth noise along each ray (metres).
    pub depth_noise: f64,
    /// Fewer segment pixels than this and the object counts as not visible.
    pub min_pixels: usize,
    /// Resolution points are rounded to (metres).
    pub quantum: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        CameraParams { grid: 16, depth_noise: 0.002, min_pixels: 12, quantum: 1e-4 }
    }
}

/// A world-frame camera position and the object it looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub eye: [f64; 3],
    pub target: [f64; 3],
}

/// The pose of an object in the world: origin at its footprint centre, heading `yaw` about z.
struct ObjectFrame {
    origin: [f64; 3],
    yaw: f64,
}

impl ObjectFrame {
    fn of(world: &World, o: &SimObject) -> ObjectFrame {
        let table = world.table(o.state.table);
        ObjectFrame {
            origin: table.to_world([o.state.offset[0], o.state.offset[1], 0.0]),
            yaw: table.pose.yaw + o.state.yaw,
        }
    }

    /// A world-frame point or direction in the object frame (`w` = 1 for points, 0 for directions).
    fn to_local(&self, p: [f64; 3], w: f64) -> Vector {
        let (dx, dy, dz) = (p[0] - w * self.origin[0], p[1] - w * self.origin[1], p[2] - w * self.origin[2]);
        let (s, c) = self.yaw.sin_cos();
        Vector::new((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32, dz as f32)
    }
}

/// The world-frame centre of an object's bounding box, where the camera aims.
pub fn aim_point(world: &World, o: &SimObject) -> [f64; 3] {
    let shape = ShapeLibrary::standard().get(o.state.mesh);
    let table = world.table(o.state.table);
    table.to_world([o.state.offset[0], o.state.offset[1], f64::from(shape.height) / 2.0])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

/// One pixel of a segment: the ray (world frame) and the distance to its first hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pixel {
    pub eye: [f64; 3],
    pub dir: [f64; 3],
    pub depth: f64,
}

/// The segment of object `target` seen from `eye`: every pixel whose ray's first hit is the target.
/// Only the other objects on the target's table can occlude it (the camera is above every table top).
pub fn segment(world: &World, target: usize, eye: [f64; 3], params: &CameraParams) -> Vec<Pixel> {
    let lib = ShapeLibrary::standard();
    let o = &world.objects[target];
    let shape = lib.get(o.state.mesh);
    let aim = aim_point(world, o);
    let forward = normalize(sub(aim, eye));
    let right = normalize(cross(forward, [0.0, 0.0, 1.0]));
    let up = cross(right, forward);
    let distance = sub(aim, eye).iter().map(|v| v * v).sum::<f64>().sqrt();
    let bounding = f64::from(shape.footprint_radius).hypot(f64::from(shape.height) / 2.0) * 1.05;
    let half_angle_tan = (bounding / distance).min(0.99).asin().tan();

    let frame = ObjectFrame::of(world, o);
    let occluders: Vec<(ObjectFrame, &super::shapes::ShapeInstance)> = world
        .objects_on(o.state.table)
        .into_iter()
        .filter(|&i| i != target)
        .map(|i| (ObjectFrame::of(world, &world.objects[i]), lib.get(world.objects[i].state.mesh)))
        .collect();

    let g = params.grid;
    let max = ((distance + bounding) * 2.0) as f32;
    let mut pixels = Vec::with_capacity(g * g);
    for row in 0..g {
        for col in 0..g {
            let sx = ((col as f64 + 0.5) / g as f64 * 2.0 - 1.0) * half_angle_tan;
            let sy = ((row as f64 + 0.5) / g as f64 * 2.0 - 1.0) * half_angle_tan;
            let dir = normalize([
                forward[0] + sx * right[0] + sy * up[0],
                forward[1] + sx * right[1] + sy * up[1],
                forward[2] + sx * right[2] + sy * up[2],
            ]);
            let Some(toi) = shape.cast_local_ray(frame.to_local(eye, 1.0), frame.to_local(dir, 0.0), max) else {
                continue;
            };
            let occluded = occluders.iter().any(|(f, s)| {
                s.cast_local_ray(f.to_local(eye, 1.0), f.to_local(dir, 0.0), toi).is_some_and(|t| t < toi)
            });
            if !occluded {
                pixels.push(Pixel { eye, dir, depth: f64::from(toi) });
            }
        }
    }
    pixels
}

/// Back-projects segment pixels into a cloud of exactly `points` points in `table`'s frame: a random
/// subset of the pixels, or for small segments every pixel and then random repeats, each with its own
/// depth noise, quantised to the sensor's resolution.
pub fn cloud(pixels: &[Pixel], points: usize, table: &Table, params: &CameraParams, rng: &mut impl Rng) -> Vec<Point3> {
    let picks: Vec<usize> = if pixels.len() >= points {
        index::sample(rng, pixels.len(), points).into_vec()
    } else {
        (0..pixels.len()).chain((pixels.len()..points).map(|_| rng.random_range(0..pixels.len()))).collect()
    };
    let noise = Normal::new(0.0, params.depth_noise.max(0.0)).expect("finite noise");
    picks
        .into_iter()
        .map(|i| {
            let Pixel { eye, dir, depth } = pixels[i];
            let d = depth + noise.sample(rng);
            let p = table.to_local([eye[0] + dir[0] * d, eye[1] + dir[1] * d, eye[2] + dir[2] * d]);
            p.map(|v| quantize(v, params.quantum) as f32)
        })
        .collect()
}

/// Observes object `target` from `eye`: its partial point cloud in its table's frame with `points`
/// points, or `None` when fewer than `min_pixels` pixels of it are visible.
pub fn observe(
    world: &World,
    target: usize,
    eye: [f64; 3],
    points: usize,
    params: &CameraParams,
    rng: &mut impl Rng,
) -> Option<Vec<Point3>> {
    let pixels = segment(world, target, eye, params);
    if pixels.len() < params.min_pixels.max(1) {
        return None;
    }
    let table = world.table(world.objects[target].state.table);
    Some(cloud(&pixels, points, table, params, rng))
}

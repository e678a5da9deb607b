//! Parallel-gripper grasps on a mesh, the way the paper tests its reconstructions: look for pairs of
//! parallel, opposed planar patches wide enough for the fingers and close enough for the opening, rank
//! them, and check the best one against the true shape by ray casting (both fingers reach a flat
//! contact, the object fits the opening, the fingers stay above the table).
//!
//! Planar patches: triangles grouped by the direction of their normal (binned on a fixed set of
//! directions; a triangle's direction is the mean of its vertex normals when the mesh has them) and
//! the offset of their plane (binned at [`PLANE_BIN`]), keeping groups of at least the finger pad's
//! area.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::mesh::Mesh;

/// A parallel-jaw gripper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gripper {
    /// Largest distance between the fingers (metres).
    pub max_opening: f32,
    /// Side of the square finger pad (metres).
    pub pad: f32,
    /// Largest angle between a contact's normal and the closing axis (radians).
    pub friction_angle: f32,
}

impl Default for Gripper {
    /// A parallel gripper for these 6-12 cm objects: 10 cm opening, 1.5 cm pads, a friction cone of 15
    /// degrees.
    fn default() -> Self {
        Gripper { max_opening: 0.10, pad: 0.015, friction_angle: 15f32.to_radians() }
    }
}

/// Plane offsets closer than this fall into one patch (metres).
pub const PLANE_BIN: f32 = 0.005;

/// A triangle joins the patch of its nearest normal bin when within about 20 degrees of it.
const MIN_BIN_COSINE: f32 = 0.94;

/// A grasp in the object frame: the fingers close along `axis` towards `center`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    pub center: [f32; 3],
    /// Unit closing direction (from one finger to the other).
    pub axis: [f32; 3],
    /// Distance between the two contact planes.
    pub width: f32,
    /// The smaller of the two patches' areas (square metres): larger contacts hold better.
    pub score: f32,
}

/// A group of near-coplanar triangles with the same outward direction.
#[derive(Debug, Clone)]
struct Patch {
    normal: [f32; 3],
    offset: f32,
    area: f32,
    centroid: [f32; 3],
    triangles: Vec<[[f32; 3]; 3]>,
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    a.map(|x| x * s)
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}

/// Unit directions spread over the sphere (a Fibonacci lattice), the bins of patch normals.
fn directions(n: usize) -> Vec<[f32; 3]> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f32;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

/// Bins of normals: 26 axis and diagonal directions catch the faces of boxes and of axis-aligned
/// voxel surfaces exactly; 200 lattice directions catch the rest.
fn normal_bins() -> Vec<[f32; 3]> {
    let mut bins: Vec<[f32; 3]> = Vec::new();
    for x in -1..=1 {
        for y in -1..=1 {
            for z in -1..=1 {
                if (x, y, z) != (0, 0, 0) {
                    bins.push(normalize([x as f32, y as f32, z as f32]));
                }
            }
        }
    }
    bins.extend(directions(200));
    bins
}

fn patches(mesh: &Mesh, min_area: f32) -> Vec<Patch> {
    let bins = normal_bins();
    // Ordered, so that plans (and ties between equal patches) are the same on every run.
    let mut groups: BTreeMap<(usize, i32), Patch> = BTreeMap::new();
    let smooth = mesh.normals.len() == mesh.vertices.len();
    for (t, (face_normal, area)) in mesh.triangles.iter().zip(mesh.triangle_normals_and_areas()) {
        if area <= 0.0 {
            continue;
        }
        let corners = t.map(|i| mesh.vertices[i as usize]);
        // A voxel surface's faces zigzag around curves; its vertex normals (the field's gradient) do not.
        let n = if smooth {
            let mean = t.iter().fold([0.0; 3], |acc, &i| add(acc, mesh.normals[i as usize]));
            if dot(mean, face_normal) > 0.0 { normalize(mean) } else { face_normal }
        } else {
            face_normal
        };
        let (bin, cos) =
            bins.iter().enumerate().map(|(i, d)| (i, dot(*d, n))).max_by(|a, b| a.1.total_cmp(&b.1)).expect("bins");
        if cos < MIN_BIN_COSINE {
            continue; // Between bins: a curved part of the surface.
        }
        let c = scale(add(add(corners[0], corners[1]), corners[2]), 1.0 / 3.0);
        let key = (bin, (dot(bins[bin], c) / PLANE_BIN).round() as i32);
        let p = groups.entry(key).or_insert_with(|| Patch {
            normal: [0.0; 3],
            offset: 0.0,
            area: 0.0,
            centroid: [0.0; 3],
            triangles: Vec::new(),
        });
        p.normal = add(p.normal, scale(n, area));
        p.centroid = add(p.centroid, scale(c, area));
        p.area += area;
        p.triangles.push(corners);
    }
    groups
        .into_values()
        .filter(|p| p.area >= min_area)
        .map(|mut p| {
            p.normal = normalize(p.normal);
            p.centroid = scale(p.centroid, 1.0 / p.area);
            p.offset = dot(p.normal, p.centroid);
            p
        })
        .collect()
}

/// True when the line through `point` along `axis` crosses one of the patch's triangles.
fn line_hits(patch: &Patch, point: [f32; 3], axis: [f32; 3]) -> bool {
    patch.triangles.iter().any(|[a, b, c]| {
        // Same side of the three edges, seen along the axis.
        let side = |p: [f32; 3], q: [f32; 3]| dot(cross(sub(q, p), sub(point, p)), axis);
        let (s1, s2, s3) = (side(*a, *b), side(*b, *c), side(*c, *a));
        (s1 >= 0.0 && s2 >= 0.0 && s3 >= 0.0) || (s1 <= 0.0 && s2 <= 0.0 && s3 <= 0.0)
    })
}

/// Grasps across opposed planar patches of `mesh`, best first.
pub fn plan(mesh: &Mesh, gripper: &Gripper) -> Vec<Grasp> {
    let patches = patches(mesh, gripper.pad * gripper.pad);
    let parallel = gripper.friction_angle.cos();
    let mut grasps = Vec::new();
    for (i, a) in patches.iter().enumerate() {
        for b in &patches[i + 1..] {
            if dot(a.normal, b.normal) > -parallel {
                continue; // Not opposed.
            }
            // Outward normals facing away from each other: the object lies between the planes.
            let width = dot(a.normal, sub(a.centroid, b.centroid));
            if width <= 0.0 || width > gripper.max_opening {
                continue;
            }
            // Close along a's normal, through the middle of the two patch centroids.
            let axis = scale(a.normal, -1.0);
            let center = scale(add(a.centroid, b.centroid), 0.5);
            if !line_hits(a, center, axis) || !line_hits(b, center, axis) {
                continue; // The patches do not face each other.
            }
            if lowest_pad_point(center, axis, gripper) < 0.0 {
                continue; // A finger would come from under the table (a top and bottom pair).
            }
            grasps.push(Grasp { center, axis, width, score: a.area.min(b.area) });
        }
    }
    grasps.sort_by(|x, y| y.score.total_cmp(&x.score));
    grasps
}

/// How far from the centre each finger starts, open.
fn open_distance(gripper: &Gripper) -> f32 {
    gripper.max_opening / 2.0 + gripper.pad
}

/// Two unit directions across a finger pad closing along `axis`.
fn pad_directions(axis: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let helper = if axis[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let u = normalize(cross(axis, helper));
    (u, cross(axis, u))
}

/// The lowest point either finger pad reaches on its way from open to the centre (the table top is
/// z = 0).
fn lowest_pad_point(center: [f32; 3], axis: [f32; 3], gripper: &Gripper) -> f32 {
    let (u, v) = pad_directions(axis);
    let half = gripper.pad / 2.0;
    let spread = half * (u[2].abs() + v[2].abs());
    let reach = open_distance(gripper) * axis[2].abs();
    center[2] - reach - spread
}

/// Why a grasp fails on the true shape, if it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspFailure {
    /// A finger closing from the open gripper meets nothing.
    NoContact,
    /// The object is wider than the opening along the axis.
    TooWide,
    /// The pad does not lie flat: its corners meet the surface at different depths.
    NotFlat,
    /// A finger pad would go below the table top (z = 0).
    HitsTable,
}

/// Checks `grasp` against the true shape: `cast(origin, direction, max_distance)` is the distance along
/// a ray (object frame) to the true surface, if any. Each finger closes from the open gripper towards
/// the centre; its pad's centre and corners must all meet the surface, at depths within a pad-size
/// tolerance of each other (a flat contact within the friction cone), and the two contacts must fit the
/// opening.
pub fn check(
    grasp: &Grasp,
    gripper: &Gripper,
    cast: impl Fn([f32; 3], [f32; 3], f32) -> Option<f32>,
) -> Result<(), GraspFailure> {
    let axis = normalize(grasp.axis);
    let (u, v) = pad_directions(axis);
    let half = gripper.pad / 2.0;
    if lowest_pad_point(grasp.center, axis, gripper) < 0.0 {
        return Err(GraspFailure::HitsTable);
    }
    let open = open_distance(gripper);
    let tolerance = half * gripper.friction_angle.tan() * 2.0 + 0.002;
    let mut contact = [0.0f32; 2];
    for (f, direction) in [axis, scale(axis, -1.0)].into_iter().enumerate() {
        // The finger starts open, on the far side, and closes along `direction`.
        let start = sub(grasp.center, scale(direction, open));
        let depth = |offset: [f32; 3]| cast(add(start, offset), direction, 2.0 * open);
        let centre = depth([0.0; 3]).ok_or(GraspFailure::NoContact)?;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let corner = depth(add(scale(u, su * half), scale(v, sv * half))).ok_or(GraspFailure::NotFlat)?;
            if (corner - centre).abs() > tolerance {
                return Err(GraspFailure::NotFlat);
            }
        }
        contact[f] = centre;
    }
    // Distance between the two contacts along the axis.
    let width = 2.0 * open - contact[0] - contact[1];
    if width > gripper.max_opening {
        return Err(GraspFailure::TooWide);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::math::{Pose, Vector};
    use parry3d::query::{Ray, RayCast};
    use parry3d::shape::{Ball, Cuboid};

    /// A closed box mesh with half-extents `h`, resting on the table (z from 0 to 2 h_z).
    fn box_mesh(h: [f32; 3]) -> Mesh {
        let corners: Vec<[f32; 3]> = (0..8)
            .map(|i| {
                [
                    if i & 1 == 0 { -h[0] } else { h[0] },
                    if i & 2 == 0 { -h[1] } else { h[1] },
                    if i & 4 == 0 { 0.0 } else { 2.0 * h[2] },
                ]
            })
            .collect();
        // Two outward triangles per face.
        let faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = faces.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).collect();
        Mesh { vertices: corners, triangles, normals: vec![] }
    }

    fn caster(shape: &impl RayCast, pose: Pose) -> impl Fn([f32; 3], [f32; 3], f32) -> Option<f32> + '_ {
        move |o, d, max| {
            let ray = Ray::new(Vector::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]));
            shape.cast_ray(&pose, &ray, max, true)
        }
    }

    #[test]
    fn a_box_is_grasped_across_its_parallel_faces() {
        let mesh = box_mesh([0.025, 0.05, 0.04]);
        assert!(mesh.is_closed() && mesh.volume() > 0.0, "the test box is a proper mesh");
        let gripper = Gripper::default();
        let grasps = plan(&mesh, &gripper);
        let best = grasps.first().expect("a box has grasps");
        // Across the 5 cm side: the largest pair of faces that fits the 10 cm opening (the top and bottom
        // pair would need a finger under the table).
        assert!((best.width - 0.05).abs() < 1e-4, "{best:?}");
        assert!(best.axis[0].abs() > 0.99, "closing along x: {best:?}");
        assert!(grasps.iter().all(|g| g.width <= gripper.max_opening));
        // And it holds on the true box.
        let cuboid = Cuboid::new(Vector::new(0.025, 0.05, 0.04));
        let on_table = Pose::translation(0.0, 0.0, 0.04);
        assert_eq!(check(best, &gripper, caster(&cuboid, on_table)), Ok(()));
        // The same grasp on a box too wide for the opening fails.
        let wide = Cuboid::new(Vector::new(0.06, 0.05, 0.04));
        assert_eq!(check(best, &gripper, caster(&wide, on_table)), Err(GraspFailure::TooWide));
        // Aimed beside the box, a finger meets nothing.
        let mut beside = *best;
        beside.center[1] += 0.2;
        assert_eq!(check(&beside, &gripper, caster(&cuboid, on_table)), Err(GraspFailure::NoContact));
        // Below the table top.
        let mut low = *best;
        low.center[2] = 0.002;
        assert_eq!(check(&low, &gripper, caster(&cuboid, on_table)), Err(GraspFailure::HitsTable));
    }

    #[test]
    fn a_sphere_too_large_for_the_gripper_gives_no_grasp_and_a_forced_one_fails() {
        let grid = crate::mesh::tests::ball(0.075, [0.0, 0.0, 0.078], 32);
        let mesh = crate::mesh::extract(&grid, 32, 0.5);
        let gripper = Gripper::default();
        assert!(plan(&mesh, &gripper).is_empty(), "a 15 cm ball offers no pair of faces within 10 cm");
        let ball = Ball::new(0.075);
        let forced = Grasp { center: [0.0, 0.0, 0.078], axis: [1.0, 0.0, 0.0], width: 0.15, score: 0.0 };
        assert!(check(&forced, &gripper, caster(&ball, Pose::translation(0.0, 0.0, 0.078))).is_err());
    }

    #[test]
    fn a_voxel_box_reconstruction_is_grasped_and_holds_on_the_true_box() {
        // A box as an occupancy grid (what a shape head would predict), meshed, planned, checked.
        let voxel = 0.005;
        let grid: Vec<f32> = (0..32 * 32 * 32)
            .map(|n| {
                let (i, j, k) = (n % 32, (n / 32) % 32, n / 1024);
                let x = -0.08 + (i as f32 + 0.5) * voxel;
                let y = -0.08 + (j as f32 + 0.5) * voxel;
                let z = (k as f32 + 0.5) * voxel;
                f32::from(u8::from(x.abs() < 0.025 && y.abs() < 0.04 && z < 0.06))
            })
            .collect();
        let mesh = crate::mesh::extract(&grid, 32, 0.5);
        let gripper = Gripper::default();
        let best = *plan(&mesh, &gripper).first().expect("a voxel box has flat faces");
        assert!(best.width < 0.06 && best.axis[0].abs() > 0.95, "{best:?}");
        let cuboid = Cuboid::new(Vector::new(0.025, 0.04, 0.03));
        assert_eq!(check(&best, &gripper, caster(&cuboid, Pose::translation(0.0, 0.0, 0.03))), Ok(()));
    }
}

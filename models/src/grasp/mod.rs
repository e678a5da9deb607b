//! Parallel-gripper grasps on a mesh, the way the paper tests its reconstructions: pairs of parallel,
//! opposed planar contacts wide enough for the fingers and close enough for the opening, ranked, and the
//! best one checked against the true shape by ray casting ([`check`]: both fingers reach a flat contact
//! within the friction cone, the object fits the opening, the fingers stay above the table).
//!
//! Planning ([`plan`]) proposes, from every triangle of the mesh (a stride of them on large meshes), to
//! close along its inward normal through the mesh to the far side, and keeps the grasps that pass
//! [`check`] on the mesh itself: a pad-sized planar contact on both sides, opposed within the friction
//! cone. A plane of a pad's size is what a finger needs, so curved shapes (a pot, a can) offer
//! grasps as long as they are flat at that scale. Grasps are ranked by robustness: how many of the
//! nearby grasps of [`perturbations`] (the centre a voxel off, the axis tilted) also hold on the mesh,
//! since a reconstruction is a voxel off here and there; then the narrower (more of the opening to
//! spare), then the one nearest the mesh's centre. [`rank_by_agreement`] re-ranks them by how many
//! other isosurfaces of the same occupancy grid they hold on, for grids of probabilities, and within an
//! agreement by the object's class ([`Placement`]: a plant's lowest grasp first, on its pot).
//! [`plan_on_grid`] reads a grid this way, planning on its isosurface at the threshold and at each
//! level and pooling the grasps ([`Candidates`]).

pub mod eval;

use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector;
use parry3d::query::{PointQuery, Ray, RayCast};
use parry3d::shape::{TriMesh, TriMeshFlags};
use serde::{Deserialize, Serialize};

use obm_world::ObjectClass;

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
    /// How much wider than the planned width the fingers open before closing, on each side (metres),
    /// within `max_opening`: room for the reconstruction's error (1, 2 and 5 cm did alike on the
    /// reconstructions: lab/NOTEBOOK.md, Grasps).
    #[serde(default = "default_clearance")]
    pub clearance: f32,
}

fn default_clearance() -> f32 {
    0.01
}

impl Default for Gripper {
    /// A parallel gripper for these 6-12 cm objects: 10 cm opening, 1.5 cm pads, a friction cone of 15
    /// degrees, fingers opened 1 cm beyond the planned contacts.
    fn default() -> Self {
        Gripper { max_opening: 0.10, pad: 0.015, friction_angle: 15f32.to_radians(), clearance: default_clearance() }
    }
}

/// What [`check`] asks of a shape, in its object frame: the true shape in simulation, or the
/// reconstruction itself when [`plan`] checks its candidates.
pub trait Solid {
    /// Distance along a ray (unit `direction`) to the first surface, if within `max`.
    fn cast(&self, origin: [f32; 3], direction: [f32; 3], max: f32) -> Option<f32>;
    /// True when `point` lies inside the solid.
    fn contains(&self, point: [f32; 3]) -> bool;
}

/// A closed, outward-oriented mesh as a [`Solid`] (parry3d's triangle mesh with pseudo-normals).
pub struct MeshSolid {
    mesh: TriMesh,
    /// The mesh's bounding box: a point outside it is outside the solid, which spares the
    /// pseudo-normal projection (half of the grasp planning's time went to it, docs/BENCHMARKS.md).
    bounds: Aabb,
}

impl MeshSolid {
    /// `None` for an empty mesh, or one parry3d cannot orient.
    pub fn new(mesh: &Mesh) -> Option<Self> {
        if mesh.triangles.is_empty() {
            return None;
        }
        let vertices = mesh.vertices.iter().map(|v| Vector::new(v[0], v[1], v[2])).collect();
        let mesh = TriMesh::with_flags(vertices, mesh.triangles.clone(), TriMeshFlags::ORIENTED).ok()?;
        Some(MeshSolid { bounds: mesh.local_aabb(), mesh })
    }
}

impl Solid for MeshSolid {
    fn cast(&self, o: [f32; 3], d: [f32; 3], max: f32) -> Option<f32> {
        self.mesh.cast_local_ray(&Ray::new(Vector::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2])), max, false)
    }

    fn contains(&self, p: [f32; 3]) -> bool {
        let p = Vector::new(p[0], p[1], p[2]);
        self.bounds.contains_local_point(p) && self.mesh.contains_local_point(p)
    }
}

/// A simulated object's true shape turned by `yaw` about z, the table-aligned frame reconstructions
/// are in: what grasps planned on a reconstruction are checked on.
pub struct TurnedShape<'a> {
    pub shape: &'a obm_world::sim::shapes::ShapeInstance,
    pub yaw: f32,
}

impl TurnedShape<'_> {
    /// A point or direction of the reconstruction's frame in the shape's own frame: turned by -yaw.
    fn back(&self, v: [f32; 3]) -> Vector {
        let (s, c) = self.yaw.sin_cos();
        Vector::new(c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])
    }
}

impl Solid for TurnedShape<'_> {
    fn cast(&self, o: [f32; 3], d: [f32; 3], max: f32) -> Option<f32> {
        self.shape.cast_local_ray(self.back(o), self.back(d), max)
    }

    fn contains(&self, p: [f32; 3]) -> bool {
        self.shape.contains_local_point(self.back(p))
    }
}

/// Candidate contacts examined on one mesh at most (a stride of its triangles beyond that).
pub const MAX_CANDIDATES: usize = 300;

/// How far the perturbed grasps move the centre (metres): one voxel of the 32^3 grids.
pub const ROBUSTNESS_SHIFT: f32 = 0.005;

/// How far the perturbed grasps tilt the closing axis (radians).
pub const ROBUSTNESS_TILT: f32 = 10.0 * std::f32::consts::PI / 180.0;

/// The thinnest object a grasp closes on (metres): thinner "far sides" are the near side's own
/// surface seen again.
const MIN_WIDTH: f32 = 0.005;

/// A grasp in the object frame: the fingers close along `axis` towards `center`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    pub center: [f32; 3],
    /// Unit closing direction (from one finger to the other).
    pub axis: [f32; 3],
    /// Distance between the two contacts, along the axis.
    pub width: f32,
    /// Robustness: the share of [`perturbations`] of the grasp that also hold on the planning mesh.
    pub score: f32,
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

/// The grasps near `grasp` that [`plan`] asks to hold as well: the centre a [`ROBUSTNESS_SHIFT`] off
/// in the four directions across the pads, and the axis tilted by [`ROBUSTNESS_TILT`] four ways.
pub fn perturbations(grasp: &Grasp) -> Vec<Grasp> {
    let axis = normalize(grasp.axis);
    let (u, v) = pad_directions(axis);
    let mut near = Vec::with_capacity(8);
    for d in [u, v, scale(u, -1.0), scale(v, -1.0)] {
        near.push(Grasp { center: add(grasp.center, scale(d, ROBUSTNESS_SHIFT)), ..*grasp });
        let tilted = normalize(add(scale(axis, ROBUSTNESS_TILT.cos()), scale(d, ROBUSTNESS_TILT.sin())));
        near.push(Grasp { axis: tilted, ..*grasp });
    }
    near
}

/// Grasps on `mesh`, best first (see the module's docs).
pub fn plan(mesh: &Mesh, gripper: &Gripper) -> Vec<Grasp> {
    let Some(solid) = MeshSolid::new(mesh) else {
        return Vec::new();
    };
    let centre = scale(mesh.vertices.iter().fold([0.0; 3], |acc, &v| add(acc, v)), 1.0 / mesh.vertices.len() as f32);
    let smooth = mesh.normals.len() == mesh.vertices.len();
    let stride = mesh.triangles.len().div_ceil(MAX_CANDIDATES).max(1);
    // The far side is looked for from beyond the widest opening, looking back.
    let reach = gripper.max_opening + 2.0 * gripper.pad;
    let mut ranked: Vec<(Grasp, i32, f32)> = Vec::new();
    for (t, (face_normal, area)) in mesh.triangles.iter().zip(mesh.triangle_normals_and_areas()).step_by(stride) {
        if area <= 0.0 {
            continue;
        }
        // A voxel surface's faces zigzag around curves; its vertex normals (the field's gradient) do not.
        let n = if smooth {
            let mean = t.iter().fold([0.0; 3], |acc, &i| add(acc, mesh.normals[i as usize]));
            if dot(mean, face_normal) > 0.0 { normalize(mean) } else { face_normal }
        } else {
            face_normal
        };
        let corners = t.map(|i| mesh.vertices[i as usize]);
        let near = scale(add(add(corners[0], corners[1]), corners[2]), 1.0 / 3.0);
        let axis = scale(n, -1.0);
        let Some(back) = solid.cast(add(near, scale(axis, reach)), n, reach) else {
            continue;
        };
        let width = reach - back;
        if !(MIN_WIDTH..=gripper.max_opening).contains(&width) {
            continue;
        }
        let center = add(near, scale(axis, width / 2.0));
        let mut grasp = Grasp { center, axis, width, score: 0.0 };
        if check(&grasp, gripper, &solid).is_err() {
            continue;
        }
        let near_grasps = perturbations(&grasp);
        let holding = near_grasps.iter().filter(|g| check(g, gripper, &solid).is_ok()).count();
        grasp.score = holding as f32 / near_grasps.len() as f32;
        let from_centre = sub(center, centre);
        let off_centre = dot(from_centre, from_centre).sqrt();
        // Widths within a voxel of each other rank as equal, and the more central grasp goes first.
        ranked.push((grasp, (width / ROBUSTNESS_SHIFT).round() as i32, off_centre));
    }
    ranked.sort_by(|a, b| b.0.score.total_cmp(&a.0.score).then(a.1.cmp(&b.1)).then(a.2.total_cmp(&b.2)));
    ranked.into_iter().map(|(g, ..)| g).collect()
}

/// Which of the grasps that hold on the most readings of a grid goes first, by the object's class
/// (for a reconstruction, the class its slot holds most likely: what the robot knows).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// The planning order: the most robust, then the narrowest, then the most central.
    #[default]
    Robust,
    /// The lowest centre first, robustness breaking ties: a plant is taken by its pot, the regular part
    /// under the irregular foliage.
    Low,
}

impl Placement {
    /// Plants low, every other class by robustness. Chosen on the selection seed (50 episodes of seed 2,
    /// the shipped heads, lab/NOTEBOOK.md, Grasps): the lowest grasp of the top agreement held on plants
    /// .88 against .54 (A) and .71 against .55 (C), and lost on every other class (cushions .33-.37
    /// against .43-.46, lamps and trash cans .00-.03 lower), baskets level (.58 against .56).
    pub fn for_class(class: ObjectClass) -> Placement {
        match class {
            ObjectClass::Plant => Placement::Low,
            _ => Placement::Robust,
        }
    }
}

/// Which [`Placement`] each object gets (`obm eval --grasp-placement`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlacementRule {
    /// By the class ([`Placement::for_class`]): plants low, the rest by robustness; an object of no
    /// known class (a slot without one) by robustness.
    #[default]
    ByClass,
    /// Every class by robustness.
    Robust,
    /// Every class low (what `by-class` was chosen against, class by class).
    Low,
}

obm_world::named_enum!(PlacementRule, "placement", { ByClass => "by-class", Robust => "robust", Low => "low" });

impl PlacementRule {
    /// The placement for an object of `class` (for a reconstruction, the class its slot holds).
    pub fn of(self, class: Option<ObjectClass>) -> Placement {
        match (self, class) {
            (PlacementRule::ByClass, Some(class)) => Placement::for_class(class),
            (PlacementRule::ByClass, None) | (PlacementRule::Robust, _) => Placement::Robust,
            (PlacementRule::Low, _) => Placement::Low,
        }
    }
}

/// Re-ranks `grasps` (planned on one isosurface of an occupancy grid, best first) by how many of
/// `others`, the same grid's isosurfaces at other levels, each also holds on; within an agreement,
/// `placement` orders them (the planning order for [`Placement::Robust`], and breaking ties for
/// [`Placement::Low`]). A head's probabilities say how sure it is of each voxel: a grasp that holds on
/// the grid's fatter and thinner readings alike does not depend on where the uncertain surface is drawn.
pub fn rank_by_agreement(
    grasps: Vec<Grasp>,
    gripper: &Gripper,
    others: &[MeshSolid],
    placement: Placement,
) -> Vec<Grasp> {
    let mut agreed: Vec<(usize, Grasp)> = grasps
        .into_iter()
        .map(|g| (others.iter().filter(|solid| check(&g, gripper, *solid).is_ok()).count(), g))
        .collect();
    // Stable: the planning order breaks the remaining ties.
    agreed.sort_by(|(a, g), (b, h)| {
        let by_agreement = b.cmp(a);
        match placement {
            Placement::Robust => by_agreement,
            Placement::Low => by_agreement.then(g.center[2].total_cmp(&h.center[2])),
        }
    });
    agreed.into_iter().map(|(_, g)| g).collect()
}

/// The occupancy levels besides the head's threshold that `obm eval --task grasp` ranks a predicted
/// grid's grasps by agreement on, by default (chosen on seed 2: lab/NOTEBOOK.md, Grasps).
pub const AGREEMENT_LEVELS: [f32; 4] = [0.15, 0.25, 0.5, 0.7];

/// Which of a grid's readings (its isosurfaces at the threshold and at the agreement levels)
/// [`plan_on_grid`] plans grasps on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Candidates {
    /// Every reading, the grasps pooled and ranked by how many of all the readings they hold on. A
    /// head draws thin parts (a lamp's stem, a basket's wall) near its threshold, and the grasps of a
    /// fatter or a thinner reading are often the ones that hold on the rest (lab/NOTEBOOK.md, Grasps).
    #[default]
    EveryReading,
    /// The threshold's reading; where it offers no grasp, the nearest other level that does.
    NearestWithGrasps,
    /// The threshold's reading alone.
    Threshold,
}

obm_world::named_enum!(Candidates, "grasp candidates", {
    EveryReading => "every-reading",
    NearestWithGrasps => "nearest-with-grasps",
    Threshold => "threshold",
});

/// How [`plan_on_grid`] reads a grid: the isosurface planned on, the others grasps are ranked by
/// agreement on, the order within an agreement, and which readings grasps are planned on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridReading<'a> {
    /// The occupancy level planned on (a head's threshold; 1/2 for a 0/1 grid).
    pub threshold: f32,
    /// The other levels ([`rank_by_agreement`]; none: every grasp agrees on none).
    pub levels: &'a [f32],
    pub placement: Placement,
    pub candidates: Candidates,
}

/// Grasps on an occupancy grid (`resolution`^3 probabilities or 0/1), best first, with the mesh of
/// its threshold's reading (or, for [`Candidates::NearestWithGrasps`], of the reading planned on).
/// The grid is closed by a voxel (thin walls sample porous, [`crate::mesh::close`]) and read at the
/// threshold and at the levels. The grasps are planned on the readings the candidates name, ranked
/// by agreement (for [`Candidates::EveryReading`] on all the readings, otherwise on the levels'), and
/// ordered within an agreement by the placement ([`rank_by_agreement`]).
pub fn plan_on_grid(grid: &[f32], resolution: usize, reading: &GridReading, gripper: &Gripper) -> (Mesh, Vec<Grasp>) {
    let closed = crate::mesh::close(grid, resolution);
    let at_threshold = crate::mesh::extract(&closed, resolution, reading.threshold);
    let others: Vec<(f32, Mesh)> = reading
        .levels
        .iter()
        .filter(|&&level| level != reading.threshold)
        .map(|&level| (level, crate::mesh::extract(&closed, resolution, level)))
        .collect();
    let solids = |meshes: Vec<&Mesh>| -> Vec<MeshSolid> { meshes.into_iter().filter_map(MeshSolid::new).collect() };
    let planned = plan(&at_threshold, gripper);
    match reading.candidates {
        Candidates::EveryReading => {
            let every = solids(std::iter::once(&at_threshold).chain(others.iter().map(|(_, mesh)| mesh)).collect());
            let mut pooled = planned;
            for (_, mesh) in &others {
                pooled.extend(plan(mesh, gripper));
            }
            // Stable: within a robustness, the threshold's grasps and each reading's planning order first.
            pooled.sort_by(|a, b| b.score.total_cmp(&a.score));
            (at_threshold, rank_by_agreement(pooled, gripper, &every, reading.placement))
        }
        Candidates::NearestWithGrasps | Candidates::Threshold => {
            let levels = solids(others.iter().map(|(_, mesh)| mesh).collect());
            if planned.is_empty() && reading.candidates == Candidates::NearestWithGrasps {
                let mut nearest_first: Vec<&(f32, Mesh)> = others.iter().collect();
                nearest_first
                    .sort_by(|a, b| (a.0 - reading.threshold).abs().total_cmp(&(b.0 - reading.threshold).abs()));
                for (_, mesh) in nearest_first {
                    let grasps = plan(mesh, gripper);
                    if !grasps.is_empty() {
                        return (mesh.clone(), rank_by_agreement(grasps, gripper, &levels, reading.placement));
                    }
                }
            }
            (at_threshold, rank_by_agreement(planned, gripper, &levels, reading.placement))
        }
    }
}

/// How far from the centre each finger's pad starts before closing: the planned contact plus the
/// gripper's clearance, within its opening.
fn start_distance(grasp: &Grasp, gripper: &Gripper) -> f32 {
    (grasp.width / 2.0 + gripper.clearance).min(gripper.max_opening / 2.0)
}

/// Two unit directions across a finger pad closing along `axis`.
fn pad_directions(axis: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let helper = if axis[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let u = normalize(cross(axis, helper));
    (u, cross(axis, u))
}

/// The lowest point either finger pad reaches on its way from open to the centre (the table top is
/// z = 0).
fn lowest_pad_point(grasp: &Grasp, axis: [f32; 3], gripper: &Gripper) -> f32 {
    let (u, v) = pad_directions(axis);
    let half = gripper.pad / 2.0;
    let spread = half * (u[2].abs() + v[2].abs());
    let reach = start_distance(grasp, gripper) * axis[2].abs();
    grasp.center[2] - reach - spread
}

/// Why a grasp fails on the true shape, if it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspFailure {
    /// A finger closing from the open gripper meets nothing.
    NoContact,
    /// The object is wider than the fingers' opening along the axis: a finger would start inside it.
    TooWide,
    /// The pad does not lie flat: its corners meet the surface at different depths.
    NotFlat,
    /// A finger pad would go below the table top (z = 0).
    HitsTable,
}

/// Checks `grasp` against a shape (the true one in simulation). The fingers open to the planned width
/// plus the clearance; neither pad may start inside the shape. Each then closes towards the centre:
/// its pad's centre and corners must all meet the surface, at depths within a pad-size tolerance of
/// each other (a flat contact within the friction cone).
pub fn check(grasp: &Grasp, gripper: &Gripper, shape: &impl Solid) -> Result<(), GraspFailure> {
    let axis = normalize(grasp.axis);
    let (u, v) = pad_directions(axis);
    let half = gripper.pad / 2.0;
    if lowest_pad_point(grasp, axis, gripper) < 0.0 {
        return Err(GraspFailure::HitsTable);
    }
    let open = start_distance(grasp, gripper);
    let tolerance = half * gripper.friction_angle.tan() * 2.0 + 0.002;
    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .map(|(su, sv)| add(scale(u, su * half), scale(v, sv * half)));
    for direction in [axis, scale(axis, -1.0)] {
        // The finger starts open, on the far side, and closes along `direction`.
        let start = sub(grasp.center, scale(direction, open));
        if std::iter::once([0.0; 3]).chain(corners).any(|offset| shape.contains(add(start, offset))) {
            return Err(GraspFailure::TooWide);
        }
        let depth = |offset: [f32; 3]| shape.cast(add(start, offset), direction, 2.0 * open);
        let centre = depth([0.0; 3]).ok_or(GraspFailure::NoContact)?;
        for corner in corners {
            let corner = depth(corner).ok_or(GraspFailure::NotFlat)?;
            if (corner - centre).abs() > tolerance {
                return Err(GraspFailure::NotFlat);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;

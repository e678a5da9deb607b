//! Shape families: seeded, visibly different instances of every object class, built as parry3d meshes.
//!
//! Each instance is a union of closed, outward-oriented triangle meshes ("parts": a pot and its foliage,
//! a lamp's base, stem and shade, a mug and its handle). Parts are generated from profiles of revolution
//! (round or polygonal), superellipsoids and tubes along arcs, with sizes drawn from a fixed library seed,
//! so every build of the project has the same 20 instances per class: indices 0..10 for training,
//! 10..20 for testing. The merged mesh is what the depth camera ray-casts; the parts answer the
//! inside/outside queries behind the occupancy grids.
//!
//! Object frame: origin at the centre of the footprint on the table top, z up, all geometry at z >= 0.

use std::f32::consts::{FRAC_PI_2, PI, TAU};
use std::sync::OnceLock;

use parry3d::math::Vector;
use parry3d::query::{PointQuery, Ray, RayCast};
use parry3d::shape::{TriMesh, TriMeshFlags};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::occupancy::OccupancyGrid;
use crate::object::{MeshId, ObjectClass};

/// Instances per class: the first half trains, the second half tests.
pub const INSTANCES_PER_CLASS: u32 = 20;
/// Instances `0..TRAIN_INSTANCES` are the training meshes.
pub const TRAIN_INSTANCES: u32 = 10;
/// Further training instances per class, indices `INSTANCES_PER_CLASS..` (20..110), drawn after the
/// first 20 from the class's stream so that those stay what they were. Nothing uses them unless asked
/// ([`super::household::HouseholdConfig::extra_training_meshes`]): ten training meshes per class are
/// the task's definition, and a shape head learns those ten by heart (lab/NOTEBOOK.md, Shapes).
pub const EXTRA_TRAIN_INSTANCES: u32 = 90;
/// The seed of the shape library (fixed: the meshes are part of the task's definition).
pub const LIBRARY_SEED: u64 = 0x0B3_2022;

/// Segments around the axis of a round surface of revolution.
const ROUND_SEGMENTS: usize = 24;

/// A triangle surface under construction: plain vertex and index buffers.
#[derive(Debug, Clone, Default)]
pub struct Surface {
    pub vertices: Vec<Vector>,
    pub triangles: Vec<[u32; 3]>,
}

impl Surface {
    /// A closed surface swept from rings of points: `rings[i][j]` is the j-th point (around) of the i-th
    /// ring (along). Consecutive rings are stitched; `start`/`end` poles close the ends with fans, or
    /// `wrap` stitches the last ring back to the first (a torus-like loop). The orientation is fixed
    /// afterwards from the signed volume, so callers need not care about winding.
    fn swept(rings: &[Vec<Vector>], start: Option<Vector>, end: Option<Vector>, wrap: bool) -> Surface {
        let segments = rings[0].len();
        assert!(rings.iter().all(|r| r.len() == segments), "all rings need the same number of points");
        let mut s = Surface::default();
        let ring_base = |i: usize| (i * segments) as u32;
        for ring in rings {
            s.vertices.extend_from_slice(ring);
        }
        let n = rings.len();
        let stitched = if wrap { n } else { n - 1 };
        for i in 0..stitched {
            let (a0, b0) = (ring_base(i), ring_base((i + 1) % n));
            for j in 0..segments {
                let j1 = (j + 1) % segments;
                let (a, b, c, d) = (a0 + j as u32, a0 + j1 as u32, b0 + j as u32, b0 + j1 as u32);
                s.triangles.push([a, b, c]);
                s.triangles.push([b, d, c]);
            }
        }
        if let Some(p) = start {
            let pole = s.vertices.len() as u32;
            s.vertices.push(p);
            for j in 0..segments {
                let j1 = (j + 1) % segments;
                s.triangles.push([pole, j1 as u32, j as u32]);
            }
        }
        if let Some(p) = end {
            let pole = s.vertices.len() as u32;
            s.vertices.push(p);
            let last = ring_base(n - 1);
            for j in 0..segments {
                let j1 = (j + 1) % segments;
                s.triangles.push([last + j as u32, last + j1 as u32, pole]);
            }
        }
        s.orient_outwards();
        s
    }

    /// A solid of revolution about z. `profile` lists (radius, height) points; an open profile must start
    /// and end on the axis (radius 0), a `closed` one is a loop off the axis (a shell open at both ends).
    /// `segments` around the axis: `ROUND_SEGMENTS` for round objects, 4-8 for polygonal ones.
    pub fn revolve(profile: &[[f32; 2]], segments: usize, phase: f32, closed: bool) -> Surface {
        let ring = |[r, z]: [f32; 2]| -> Vec<Vector> {
            (0..segments)
                .map(|j| {
                    let a = phase + TAU * j as f32 / segments as f32;
                    Vector::new(r * a.cos(), r * a.sin(), z)
                })
                .collect()
        };
        if closed {
            let rings: Vec<_> = profile.iter().map(|&p| ring(p)).collect();
            Surface::swept(&rings, None, None, true)
        } else {
            let (first, last) = (profile[0], profile[profile.len() - 1]);
            assert!(first[0] == 0.0 && last[0] == 0.0, "an open profile starts and ends on the axis");
            let rings: Vec<_> = profile[1..profile.len() - 1].iter().map(|&p| ring(p)).collect();
            Surface::swept(&rings, Some(Vector::new(0.0, 0.0, first[1])), Some(Vector::new(0.0, 0.0, last[1])), false)
        }
    }

    /// A superellipsoid with semi-axes `radii` centred at `center`; exponents below 1 square it off
    /// (`e_vertical` shapes the profile, `e_around` the footprint).
    pub fn superellipsoid(center: Vector, radii: Vector, e_vertical: f32, e_around: f32) -> Surface {
        let spow = |x: f32, e: f32| x.signum() * x.abs().powf(e);
        let (lat, lon) = (12, ROUND_SEGMENTS);
        let rings: Vec<Vec<Vector>> = (1..lat)
            .map(|i| {
                let u = -FRAC_PI_2 + PI * i as f32 / lat as f32;
                (0..lon)
                    .map(|j| {
                        let v = TAU * j as f32 / lon as f32;
                        let cu = spow(u.cos(), e_vertical);
                        center
                            + Vector::new(
                                radii.x * cu * spow(v.cos(), e_around),
                                radii.y * cu * spow(v.sin(), e_around),
                                radii.z * spow(u.sin(), e_vertical),
                            )
                    })
                    .collect()
            })
            .collect();
        Surface::swept(&rings, Some(center - Vector::Z * radii.z), Some(center + Vector::Z * radii.z), false)
    }

    /// A tube of radius `thickness` along a circular arc in the plane spanned by `u` and `v` (unit,
    /// orthogonal) around `center`, from angle `from` to `to`, capped flat at both ends (a handle).
    pub fn arc_tube(center: Vector, u: Vector, v: Vector, radius: f32, thickness: f32, from: f32, to: f32) -> Surface {
        let steps = 12;
        let normal = u.cross(v);
        let mut rings = Vec::new();
        let mut spine = Vec::new();
        for i in 0..=steps {
            let a = from + (to - from) * i as f32 / steps as f32;
            let radial = u * a.cos() + v * a.sin();
            let p = center + radial * radius;
            spine.push(p);
            rings.push(
                (0..12)
                    .map(|j| {
                        let b = TAU * j as f32 / 12.0;
                        p + (radial * b.cos() + normal * b.sin()) * thickness
                    })
                    .collect(),
            );
        }
        Surface::swept(&rings, Some(spine[0]), Some(spine[steps]), false)
    }

    /// Twice the signed volume enclosed (positive when the triangles face outwards) times three.
    fn signed_volume6(&self) -> f32 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                a.dot(b.cross(c))
            })
            .sum()
    }

    /// The enclosed volume (the surface must be closed).
    pub fn volume(&self) -> f32 {
        self.signed_volume6().abs() / 6.0
    }

    fn orient_outwards(&mut self) {
        if self.signed_volume6() < 0.0 {
            for t in &mut self.triangles {
                t.swap(1, 2);
            }
        }
    }

    fn append(&mut self, other: &Surface) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    /// Area-weighted vertex normals, for display.
    pub fn vertex_normals(&self) -> Vec<Vector> {
        let mut normals = vec![Vector::ZERO; self.vertices.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(c - a);
            for &i in t {
                normals[i as usize] += n;
            }
        }
        normals.into_iter().map(|n| n.normalize_or_zero()).collect()
    }
}

/// One shape instance: its parts, the merged mesh the camera sees, and summary dimensions.
pub struct ShapeInstance {
    pub id: MeshId,
    /// The union of all parts, as one surface (for display and ray casting).
    pub surface: Surface,
    mesh: TriMesh,
    parts: Vec<TriMesh>,
    /// Largest distance of the geometry from the z axis: objects closer than the sum of their
    /// footprint radii collide.
    pub footprint_radius: f32,
    pub height: f32,
    occupancy: OnceLock<OccupancyGrid>,
}

impl std::fmt::Debug for ShapeInstance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShapeInstance")
            .field("id", &self.id)
            .field("triangles", &self.surface.triangles.len())
            .field("footprint_radius", &self.footprint_radius)
            .field("height", &self.height)
            .finish()
    }
}

impl ShapeInstance {
    fn new(id: MeshId, parts: Vec<Surface>) -> ShapeInstance {
        let mut surface = Surface::default();
        for p in &parts {
            surface.append(p);
        }
        let to_mesh = |s: &Surface, flags| {
            TriMesh::with_flags(s.vertices.clone(), s.triangles.clone(), flags)
                .unwrap_or_else(|e| panic!("shape {id}: invalid mesh: {e:?}"))
        };
        let parts = parts.iter().map(|p| to_mesh(p, TriMeshFlags::ORIENTED)).collect();
        let mesh = to_mesh(&surface, TriMeshFlags::empty());
        let footprint_radius = surface.vertices.iter().map(|v| v.x.hypot(v.y)).fold(0.0, f32::max);
        let height = surface.vertices.iter().map(|v| v.z).fold(0.0, f32::max);
        ShapeInstance { id, surface, mesh, parts, footprint_radius, height, occupancy: OnceLock::new() }
    }

    /// Distance along a ray given in the object frame to the first surface hit, if any within `max_toi`.
    pub fn cast_local_ray(&self, origin: Vector, dir: Vector, max_toi: f32) -> Option<f32> {
        self.mesh.cast_local_ray(&Ray::new(origin, dir), max_toi, true)
    }

    /// True when a point (object frame) lies inside the solid.
    pub fn contains_local_point(&self, p: Vector) -> bool {
        self.parts.iter().any(|part| {
            let aabb = part.local_aabb();
            p.cmpge(aabb.mins).all() && p.cmple(aabb.maxs).all() && part.contains_local_point(p)
        })
    }

    /// Distance from a point (object frame) to the surface.
    pub fn distance_to_surface(&self, p: Vector) -> f32 {
        let proj = self.mesh.project_local_point(p, false);
        (proj.point - p).length()
    }

    /// The 32^3 occupancy grid of this instance (see [`OccupancyGrid`] for its extent); computed once.
    pub fn occupancy(&self) -> &OccupancyGrid {
        self.occupancy.get_or_init(|| OccupancyGrid::of_shape(self, super::occupancy::GRID_RESOLUTION))
    }

    /// True for the test half of the class's standard instances (the extra training ones are not).
    pub fn is_test(&self) -> bool {
        (TRAIN_INSTANCES..INSTANCES_PER_CLASS).contains(&self.id.index)
    }
}

/// All instances of all classes, built once per process; the extra training instances on first use.
pub struct ShapeLibrary {
    seed: u64,
    instances: Vec<ShapeInstance>,
    /// [`EXTRA_TRAIN_INSTANCES`] per class, class by class.
    extras: OnceLock<Vec<ShapeInstance>>,
}

/// The stream a class's instances are drawn from, one after another.
fn class_stream(seed: u64, class: ObjectClass) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (class.index() as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

impl ShapeLibrary {
    /// The library every part of the project uses (built on first use, about a millisecond per instance).
    pub fn standard() -> &'static ShapeLibrary {
        static LIBRARY: OnceLock<ShapeLibrary> = OnceLock::new();
        LIBRARY.get_or_init(|| ShapeLibrary::build(LIBRARY_SEED))
    }

    /// Builds every class's instances from `seed` (each class from its own stream, so adding a class
    /// never changes the others).
    pub fn build(seed: u64) -> ShapeLibrary {
        let mut instances = Vec::new();
        for class in ObjectClass::ALL {
            let mut rng = class_stream(seed, class);
            for index in 0..INSTANCES_PER_CLASS {
                let id = MeshId { class, index };
                instances.push(ShapeInstance::new(id, build_parts(class, &mut rng)));
            }
        }
        ShapeLibrary { seed, instances, extras: OnceLock::new() }
    }

    /// The extra training instances of every class, built on first use (the class streams replayed
    /// past the standard instances).
    fn extras(&self) -> &[ShapeInstance] {
        self.extras.get_or_init(|| {
            let mut extras = Vec::new();
            for class in ObjectClass::ALL {
                let mut rng = class_stream(self.seed, class);
                for _ in 0..INSTANCES_PER_CLASS {
                    build_parts(class, &mut rng);
                }
                for index in INSTANCES_PER_CLASS..INSTANCES_PER_CLASS + EXTRA_TRAIN_INSTANCES {
                    extras.push(ShapeInstance::new(MeshId { class, index }, build_parts(class, &mut rng)));
                }
            }
            extras
        })
    }

    /// The instance `id` names; a panic for an index past the extra training instances.
    pub fn get(&self, id: MeshId) -> &ShapeInstance {
        match id.index.checked_sub(INSTANCES_PER_CLASS) {
            None => &self.instances[id.class.index() * INSTANCES_PER_CLASS as usize + id.index as usize],
            Some(extra) => &self.extras()[id.class.index() * EXTRA_TRAIN_INSTANCES as usize + extra as usize],
        }
    }

    /// A class's extra training instances ([`EXTRA_TRAIN_INSTANCES`] of them).
    pub fn extra_training(&self, class: ObjectClass) -> &[ShapeInstance] {
        let start = class.index() * EXTRA_TRAIN_INSTANCES as usize;
        &self.extras()[start..start + EXTRA_TRAIN_INSTANCES as usize]
    }

    /// The instances of a class for one split (training: 0..10, test: 10..20).
    pub fn split(&self, class: ObjectClass, test: bool) -> &[ShapeInstance] {
        let start = class.index() * INSTANCES_PER_CLASS as usize + if test { TRAIN_INSTANCES as usize } else { 0 };
        let len = if test { INSTANCES_PER_CLASS - TRAIN_INSTANCES } else { TRAIN_INSTANCES } as usize;
        &self.instances[start..start + len]
    }

    /// Every standard instance (training and test; not the extra training ones).
    pub fn all(&self) -> &[ShapeInstance] {
        &self.instances
    }
}

/// A vessel's (r, z) profile from the axis at the bottom, up the outer wall, over the rim and down the
/// inner wall back to the axis: a hollow, open-topped solid when revolved. `curve` < 1 rounds the wall
/// outwards (bowls), 1 keeps it straight.
fn vessel_profile(r_bottom: f32, r_top: f32, height: f32, wall: f32, base: f32, curve: f32) -> Vec<[f32; 2]> {
    let steps = if curve == 1.0 { 1 } else { 6 };
    let radius_at = |s: f32| r_bottom + (r_top - r_bottom) * s.powf(curve);
    let mut p = vec![[0.0, 0.0]];
    for i in 0..=steps {
        let s = i as f32 / steps as f32;
        p.push([radius_at(s), height * s]);
    }
    for i in (0..=steps).rev() {
        let s = i as f32 / steps as f32;
        let z = base + (height - base) * s;
        p.push([(radius_at(z / height) - wall).max(wall), z]);
    }
    p.push([0.0, base]);
    p
}

/// A solid cylinder (or frustum) profile between heights `z0` and `z1`.
fn frustum_profile(r0: f32, r1: f32, z0: f32, z1: f32) -> Vec<[f32; 2]> {
    vec![[0.0, z0], [r0, z0], [r1, z1], [0.0, z1]]
}

fn build_parts(class: ObjectClass, rng: &mut ChaCha8Rng) -> Vec<Surface> {
    let round = |rng: &mut ChaCha8Rng, polygon_chance: f64| -> (usize, f32) {
        if rng.random_bool(polygon_chance) {
            let n = [4usize, 5, 6, 8][rng.random_range(0..4)];
            (n, PI / n as f32)
        } else {
            (ROUND_SEGMENTS, 0.0)
        }
    };
    match class {
        ObjectClass::Plant => {
            let rb = rng.random_range(0.018..0.028);
            let rt = rb + rng.random_range(0.004..0.012);
            let hp = rng.random_range(0.025..0.05);
            let (segments, phase) = round(rng, 0.3);
            let mut parts = vec![Surface::revolve(
                &[[0.0, 0.0], [rb, 0.0], [rt, hp], [rt + 0.003, hp], [rt + 0.003, hp + 0.006], [0.0, hp + 0.006]],
                segments,
                phase,
                false,
            )];
            if rng.random_bool(0.3) {
                // A conifer: a tall cone of foliage.
                let r = rng.random_range(0.025..0.045);
                let h = rng.random_range(0.05..0.09);
                parts.push(Surface::revolve(
                    &frustum_profile(r, 0.002, hp + 0.004, hp + 0.004 + h),
                    ROUND_SEGMENTS,
                    0.0,
                    false,
                ));
            } else {
                for _ in 0..rng.random_range(1..=4) {
                    let r: f32 = rng.random_range(0.016..0.032);
                    let spread: f32 = 0.045 - r;
                    let (a, d) = (rng.random_range(0.0..TAU), rng.random_range(0.0..spread.max(0.001)));
                    let c = Vector::new(d * a.cos(), d * a.sin(), hp + r * rng.random_range(0.6..1.4));
                    let stretch = rng.random_range(0.8..1.3);
                    parts.push(Surface::superellipsoid(c, Vector::new(r, r, r * stretch), 1.0, 1.0));
                }
            }
            parts
        }
        ObjectClass::Cushion => {
            let (a, b) = (rng.random_range(0.032..0.05), rng.random_range(0.032..0.05));
            let c = rng.random_range(0.012..0.026);
            let e_vertical = rng.random_range(0.3..0.8);
            let e_around = rng.random_range(0.15..0.9);
            vec![Surface::superellipsoid(Vector::new(0.0, 0.0, c), Vector::new(a, b, c), e_vertical, e_around)]
        }
        ObjectClass::Basket => {
            let rb = rng.random_range(0.032..0.045);
            let rt = rb * rng.random_range(1.0..1.25);
            let h = rng.random_range(0.03..0.06);
            let (segments, phase) = round(rng, 0.6);
            let mut parts =
                vec![Surface::revolve(&vessel_profile(rb, rt, h, 0.004, 0.004, 1.0), segments, phase, false)];
            if rng.random_bool(0.5) {
                let inset = rt * phase.cos().max(0.7) - 0.003;
                parts.push(Surface::arc_tube(
                    Vector::new(0.0, 0.0, h - 0.004),
                    Vector::X,
                    Vector::Z,
                    inset,
                    0.0035,
                    0.0,
                    PI,
                ));
            }
            parts
        }
        ObjectClass::TableLamp => {
            let rb = rng.random_range(0.022..0.035);
            let hb = rng.random_range(0.005..0.012);
            let rs = rng.random_range(0.003..0.006);
            let hs = rng.random_range(0.05..0.09);
            let r_bot = rng.random_range(0.035..0.052);
            let r_top = r_bot * rng.random_range(0.45..0.85);
            let h_shade = rng.random_range(0.03..0.05);
            let z0 = hb + hs - h_shade * rng.random_range(0.5..0.9);
            let (segments, phase) = round(rng, 0.3);
            let t = 0.003;
            vec![
                Surface::revolve(&frustum_profile(rb, rb * 0.8, 0.0, hb), segments, phase, false),
                Surface::revolve(&frustum_profile(rs, rs, hb - 0.001, hb + hs), 12, 0.0, false),
                Surface::revolve(
                    &[[r_bot, z0], [r_top, z0 + h_shade], [r_top - t, z0 + h_shade], [r_bot - t, z0]],
                    segments,
                    phase,
                    true,
                ),
            ]
        }
        ObjectClass::TrashCan => {
            let rb = rng.random_range(0.026..0.04);
            let rt = rb * rng.random_range(1.0..1.18);
            let h = rng.random_range(0.055..0.1);
            let (segments, phase) = round(rng, 0.4);
            vec![Surface::revolve(&vessel_profile(rb, rt, h, 0.003, 0.004, 1.0), segments, phase, false)]
        }
        ObjectClass::Bowl => {
            let r_rim = rng.random_range(0.035..0.058);
            let h = rng.random_range(0.018..0.038);
            let r_foot = r_rim * rng.random_range(0.35..0.6);
            let curve = rng.random_range(0.35..0.7);
            vec![Surface::revolve(&vessel_profile(r_foot, r_rim, h, 0.003, 0.004, curve), ROUND_SEGMENTS, 0.0, false)]
        }
        ObjectClass::Mug => {
            let r = rng.random_range(0.02..0.03);
            let taper = rng.random_range(0.9..1.12);
            let h = rng.random_range(0.04..0.07);
            let handle = h * rng.random_range(0.25..0.38);
            vec![
                Surface::revolve(&vessel_profile(r, r * taper, h, 0.003, 0.004, 1.0), ROUND_SEGMENTS, 0.0, false),
                Surface::arc_tube(
                    Vector::new(r.max(r * taper) - 0.002, 0.0, h * 0.52),
                    Vector::X,
                    Vector::Z,
                    handle,
                    0.0035,
                    -FRAC_PI_2,
                    FRAC_PI_2,
                ),
            ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn revolved_cylinder_has_the_right_volume() {
        let s = Surface::revolve(&frustum_profile(0.05, 0.05, 0.0, 0.1), 64, 0.0, false);
        let exact = PI * 0.05 * 0.05 * 0.1;
        assert!((s.volume() - exact).abs() / exact < 0.01, "{} vs {exact}", s.volume());
    }

    #[test]
    fn every_instance_fits_a_table_and_is_closed() {
        let lib = ShapeLibrary::standard();
        assert_eq!(lib.all().len(), 7 * INSTANCES_PER_CLASS as usize);
        for inst in lib.all() {
            assert!(inst.footprint_radius > 0.015 && inst.footprint_radius < 0.075, "{inst:?}");
            assert!(inst.height > 0.01 && inst.height < 0.16, "{inst:?}");
            assert!(inst.surface.volume() > 1e-6, "{inst:?}");
            assert!(inst.surface.vertices.iter().all(|v| v.z >= -1e-6), "{inst:?} reaches below the table");
        }
    }

    #[test]
    fn a_ray_down_the_axis_hits_the_top() {
        let lib = ShapeLibrary::standard();
        let cushion = lib.get(MeshId { class: ObjectClass::Cushion, index: 0 });
        let toi = cushion.cast_local_ray(Vector::new(0.0, 0.0, 1.0), -Vector::Z, 10.0).unwrap();
        assert!((1.0 - toi - cushion.height).abs() < 1e-3);
    }
}

//! The planner on shapes whose grasps are known: boxes, cylinders, a table under them.

use super::*;
use parry3d::math::{Pose, Vector};
use parry3d::query::{PointQuery, Ray, RayCast};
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

/// A parry3d shape at a pose, as the true shape of a test.
struct Posed<'a, S>(&'a S, Pose);

impl<S: RayCast + PointQuery> Solid for Posed<'_, S> {
    fn cast(&self, o: [f32; 3], d: [f32; 3], max: f32) -> Option<f32> {
        let ray = Ray::new(Vector::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]));
        self.0.cast_ray(&self.1, &ray, max, true)
    }

    fn contains(&self, p: [f32; 3]) -> bool {
        self.0.contains_point(&self.1, Vector::new(p[0], p[1], p[2]))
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
    assert_eq!(check(best, &gripper, &Posed(&cuboid, on_table)), Ok(()));
    // The same grasp on a box too wide for the opening fails.
    let wide = Cuboid::new(Vector::new(0.06, 0.05, 0.04));
    assert_eq!(check(best, &gripper, &Posed(&wide, on_table)), Err(GraspFailure::TooWide));
    // Aimed beside the box, a finger meets nothing.
    let mut beside = *best;
    beside.center[1] += 0.2;
    assert_eq!(check(&beside, &gripper, &Posed(&cuboid, on_table)), Err(GraspFailure::NoContact));
    // Below the table top.
    let mut low = *best;
    low.center[2] = 0.002;
    assert_eq!(check(&low, &gripper, &Posed(&cuboid, on_table)), Err(GraspFailure::HitsTable));
}

#[test]
fn grasps_that_also_hold_on_the_other_readings_of_the_grid_go_first() {
    // Planned on a 5 x 9 cm box: across x first (the narrower), across y as well.
    let gripper = Gripper::default();
    let planned = plan(&box_mesh([0.025, 0.045, 0.04]), &gripper);
    assert!(planned[0].axis[0].abs() > 0.99, "{:?}", planned[0]);
    assert!(planned.iter().any(|g| g.axis[1].abs() > 0.99), "the box has grasps across y too");
    // Another reading of the same grid 12 cm across x: only the grasps across y hold on it too.
    let wider = MeshSolid::new(&box_mesh([0.06, 0.045, 0.04])).unwrap();
    let ranked = rank_by_agreement(planned.clone(), &gripper, &[wider], Placement::Robust);
    assert_eq!(ranked.len(), planned.len(), "re-ranked, none dropped");
    assert!(ranked[0].axis[1].abs() > 0.99, "{:?}", ranked[0]);
    // With no other reading, the planning order stands.
    assert_eq!(rank_by_agreement(planned.clone(), &gripper, &[], Placement::Robust), planned);
}

#[test]
fn placed_low_the_lowest_grasp_of_the_top_agreement_goes_first() {
    // A tall voxel box: grasps across it at many heights, the most central first.
    let gripper = Gripper::default();
    let voxel_box = |bottom: f32| {
        let grid = crate::mesh::tests::grid_of(32, |[x, y, z]| {
            x.abs() < 0.025 && y.abs() < 0.025 && (bottom..bottom + 0.09).contains(&z)
        });
        crate::mesh::extract(&grid, 32, 0.5)
    };
    let planned = plan(&voxel_box(0.0), &gripper);
    let lowest = planned.iter().map(|g| g.center[2]).fold(f32::INFINITY, f32::min);
    assert!(planned[0].center[2] > lowest + 0.01, "robustness alone does not pick the lowest: {:?}", planned[0]);
    let low = rank_by_agreement(planned.clone(), &gripper, &[], Placement::Low);
    assert_eq!(low[0].center[2], lowest, "{:?}", low[0]);
    assert!(low.windows(2).all(|w| w[0].center[2] <= w[1].center[2]), "then upwards");
    // Agreement still comes first: on another reading of the box raised by 3 cm, only the grasps
    // above its bottom hold, and the lowest of those goes first.
    let raised = MeshSolid::new(&voxel_box(0.03)).unwrap();
    let agreed = rank_by_agreement(planned.clone(), &gripper, std::slice::from_ref(&raised), Placement::Low);
    assert!(agreed[0].center[2] > 0.03 && check(&agreed[0], &gripper, &raised).is_ok(), "{:?}", agreed[0]);
    let lowest_agreeing = planned
        .iter()
        .filter(|g| check(g, &gripper, &raised).is_ok())
        .map(|g| g.center[2])
        .fold(f32::INFINITY, f32::min);
    assert_eq!(agreed[0].center[2], lowest_agreeing);
    // Plants are placed low, the rest by robustness.
    assert_eq!(Placement::for_class(ObjectClass::Plant), Placement::Low);
    assert_eq!(Placement::for_class(ObjectClass::Cushion), Placement::Robust);
    assert_eq!(PlacementRule::ByClass.of(Some(ObjectClass::Plant)), Placement::Low);
    assert_eq!(PlacementRule::ByClass.of(None), Placement::Robust, "no class, no exception");
    assert_eq!(PlacementRule::Robust.of(Some(ObjectClass::Plant)), Placement::Robust);
    assert_eq!(PlacementRule::Low.of(Some(ObjectClass::Cushion)), Placement::Low);
    for rule in PlacementRule::ALL {
        assert_eq!(rule.name().parse(), Ok(rule));
    }
}

#[test]
fn a_grid_whose_threshold_offers_no_grasp_is_grasped_on_its_other_readings() {
    // A head's grid: a 5 cm box drawn at .3 around a 1 cm stem drawn at .6. At the threshold (.5) only
    // the stem is there, too thin for a pad; at .25 and .1 the box is.
    let grid: Vec<f32> = crate::mesh::tests::grid_of(32, |[x, y, z]| x.abs() < 0.025 && y.abs() < 0.025 && z < 0.06)
        .iter()
        .zip(crate::mesh::tests::grid_of(32, |[x, y, _]| x.abs() < 0.006 && y.abs() < 0.006))
        .map(|(&b, s)| if s > 0.5 { 0.6 } else { 0.3 * b })
        .collect();
    let gripper = Gripper::default();
    let reading = GridReading {
        threshold: 0.5,
        levels: &[0.7, 0.25, 0.1],
        placement: Placement::Robust,
        candidates: Candidates::Threshold,
    };
    let (stem, none) = plan_on_grid(&grid, 32, &reading, &gripper);
    assert!(none.is_empty() && !stem.triangles.is_empty(), "the stem alone offers no grasp");
    let closed = crate::mesh::close(&grid, 32);
    let box_at = |level| crate::mesh::extract(&closed, 32, level);

    // The nearest reading with grasps: .25 (.7 is nearer and empty; .1 is farther).
    let nearest = GridReading { candidates: Candidates::NearestWithGrasps, ..reading };
    let (planned_on, grasps) = plan_on_grid(&grid, 32, &nearest, &gripper);
    let best = grasps.first().expect("the box's reading offers grasps");
    assert!((best.width - 0.05).abs() < 0.006, "across the box: {best:?}");
    assert_eq!(planned_on.vertices, box_at(0.25).vertices, "planned on .25, not on the fatter .1");

    // Every reading: the box's grasps from .25 and .1 pooled, the top one holding on both.
    let every = GridReading { candidates: Candidates::EveryReading, ..reading };
    let (mesh, pooled) = plan_on_grid(&grid, 32, &every, &gripper);
    assert_eq!(mesh.vertices, stem.vertices, "the threshold's mesh is returned");
    assert!(pooled.len() > grasps.len(), "both readings' grasps: {} against {}", pooled.len(), grasps.len());
    for level in [0.25, 0.1] {
        assert_eq!(check(&pooled[0], &gripper, &MeshSolid::new(&box_at(level)).unwrap()), Ok(()), "{level}");
    }
    for candidates in Candidates::ALL {
        assert_eq!(candidates.name().parse(), Ok(candidates));
    }
}

#[test]
fn a_sphere_too_large_for_the_gripper_gives_no_grasp_and_a_forced_one_fails() {
    let grid = crate::mesh::tests::ball(0.075, [0.0, 0.0, 0.078], 32);
    let mesh = crate::mesh::extract(&grid, 32, 0.5);
    let gripper = Gripper::default();
    assert!(plan(&mesh, &gripper).is_empty(), "a 15 cm ball offers no pair of faces within 10 cm");
    let ball = Ball::new(0.075);
    let forced = Grasp { center: [0.0, 0.0, 0.078], axis: [1.0, 0.0, 0.0], width: 0.15, score: 0.0 };
    assert!(check(&forced, &gripper, &Posed(&ball, Pose::translation(0.0, 0.0, 0.078))).is_err());
}

#[test]
fn a_voxel_box_reconstruction_is_grasped_and_holds_on_the_true_box() {
    // A box as an occupancy grid (what a shape head would predict), meshed, planned, checked.
    let grid = crate::mesh::tests::grid_of(32, |[x, y, z]| x.abs() < 0.025 && y.abs() < 0.04 && z < 0.06);
    let mesh = crate::mesh::extract(&grid, 32, 0.5);
    let gripper = Gripper::default();
    let best = *plan(&mesh, &gripper).first().expect("a voxel box has flat faces");
    assert!(best.width < 0.06 && best.axis[0].abs() > 0.95, "{best:?}");
    let cuboid = Cuboid::new(Vector::new(0.025, 0.04, 0.03));
    assert_eq!(check(&best, &gripper, &Posed(&cuboid, Pose::translation(0.0, 0.0, 0.03))), Ok(()));
}

/// A closed cylinder mesh standing on the table (64 sides, outward triangles).
fn cylinder_mesh(radius: f32, height: f32) -> Mesh {
    let sides = 64u32;
    let mut vertices = vec![[0.0, 0.0, 0.0], [0.0, 0.0, height]];
    for i in 0..sides {
        let a = i as f32 / sides as f32 * std::f32::consts::TAU;
        vertices.push([radius * a.cos(), radius * a.sin(), 0.0]);
        vertices.push([radius * a.cos(), radius * a.sin(), height]);
    }
    let mut triangles = Vec::new();
    for i in 0..sides {
        let (b0, t0) = (2 + 2 * i, 3 + 2 * i);
        let (b1, t1) = (2 + 2 * ((i + 1) % sides), 3 + 2 * ((i + 1) % sides));
        triangles.extend([[0, b1, b0], [1, t0, t1], [b0, b1, t1], [b0, t1, t0]]);
    }
    Mesh { vertices, triangles, normals: vec![] }
}

#[test]
fn a_voxel_cylinder_is_grasped_across_its_diameter_and_holds_on_the_true_one() {
    // Curved, but flat at a pad's scale: the pair of opposed planar contacts is found by the rays.
    let (radius, height) = (0.03, 0.07);
    let grid = crate::mesh::tests::grid_of(32, |[x, y, z]| x.hypot(y) < radius && z < height);
    let gripper = Gripper::default();
    let grasps = plan(&crate::mesh::extract(&grid, 32, 0.5), &gripper);
    let best = grasps.first().expect("a cylinder has grasps");
    assert!((best.width - 2.0 * radius).abs() < 0.006, "across the diameter: {best:?}");
    assert!(best.axis[2].abs() < 0.2, "closing sideways: {best:?}");
    assert!(best.score >= grasps.last().unwrap().score, "ranked by robustness");
    let truth = cylinder_mesh(radius, height);
    assert!(truth.is_closed() && truth.volume() > 0.0);
    assert_eq!(check(best, &gripper, &MeshSolid::new(&truth).unwrap()), Ok(()));
    // Every perturbation of a grasp is near it: shifted by a voxel or tilted by ROBUSTNESS_TILT.
    for near in perturbations(best) {
        let shift = sub(near.center, best.center);
        let tilt = dot(normalize(near.axis), normalize(best.axis)).clamp(-1.0, 1.0).acos();
        assert!(dot(shift, shift).sqrt() <= ROBUSTNESS_SHIFT + 1e-6 && tilt <= ROBUSTNESS_TILT + 1e-4);
    }
}

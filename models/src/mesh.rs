//! Meshes from occupancy grids: the isosurface at probability 1/2 by naive surface nets
//! (`fast-surface-nets`), in the object frame of the world's grids (`obm_world::sim::occupancy`:
//! x and y in [-0.08, 0.08], z in [0, 0.16], 32 voxels a side), with outward normals.
//!
//! The grid is padded with empty space (one voxel below, two above: surface nets makes no faces on the
//! last lattice layer), so the surface is closed even where the shape touches the grid's border (the
//! table top at z = 0 included).

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};
use obm_world::sim::occupancy::GRID_HALF_EXTENT;
use serde::{Deserialize, Serialize};

/// A triangle mesh in the object frame (metres).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Unit outward normals, one per vertex.
    pub normals: Vec<[f32; 3]>,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Mesh {
    /// The enclosed volume (cubic metres), positive when the triangles face outwards.
    pub fn volume(&self) -> f32 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                dot(a, cross(b, c))
            })
            .sum::<f32>()
            / 6.0
    }

    /// True when every edge is shared by exactly two triangles, in opposite directions (a closed,
    /// consistently oriented surface).
    pub fn is_closed(&self) -> bool {
        let mut edges = std::collections::HashMap::<(u32, u32), i32>::new();
        for t in &self.triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                let key = (a.min(b), a.max(b));
                *edges.entry(key).or_default() += if a < b { 1 } else { -1 };
            }
        }
        !self.triangles.is_empty()
            && edges.values().all(|&balance| balance == 0)
            && self.triangles.iter().all(|t| t.iter().all(|&i| (i as usize) < self.vertices.len()))
    }

    /// Each triangle's unit normal (from its winding) and area.
    pub fn triangle_normals_and_areas(&self) -> Vec<([f32; 3], f32)> {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                let n = cross(sub(b, a), sub(c, a));
                let len = dot(n, n).sqrt();
                if len > 0.0 { (n.map(|x| x / len), 0.5 * len) } else { ([0.0; 3], 0.0) }
            })
            .collect()
    }
}

/// The isosurface at `level` of a `resolution`^3 grid of occupancy probabilities stored x fastest,
/// then y, then z (the world's `OccupancyGrid` order).
pub fn extract(occupancy: &[f32], resolution: usize, level: f32) -> Mesh {
    assert_eq!(occupancy.len(), resolution.pow(3), "a {resolution}^3 grid");
    let padded = resolution as u32 + 3;
    let shape = RuntimeShape::<u32, 3>::new([padded; 3]);
    // Signed field: negative inside (probability above the level), positive outside and in the padding.
    let mut field = vec![level; shape.size() as usize];
    for k in 0..resolution {
        for j in 0..resolution {
            for i in 0..resolution {
                let p = occupancy[(k * resolution + j) * resolution + i];
                let at = shape.linearize([i as u32 + 1, j as u32 + 1, k as u32 + 1]) as usize;
                field[at] = level - p;
            }
        }
    }
    let mut buffer = SurfaceNetsBuffer::default();
    surface_nets(&field, &shape, [0; 3], [padded - 1; 3], &mut buffer);
    let voxel = 2.0 * GRID_HALF_EXTENT / resolution as f32;
    // Padded lattice point (1, 1, 1) is the centre of voxel (0, 0, 0).
    let to_object = |p: [f32; 3]| {
        [-GRID_HALF_EXTENT + (p[0] - 0.5) * voxel, -GRID_HALF_EXTENT + (p[1] - 0.5) * voxel, (p[2] - 0.5) * voxel]
    };
    let normals = buffer
        .normals
        .iter()
        .map(|n| {
            let len = dot(*n, *n).sqrt();
            if len > 0.0 { n.map(|x| x / len) } else { [0.0, 0.0, 1.0] }
        })
        .collect();
    Mesh {
        vertices: buffer.positions.iter().map(|&p| to_object(p)).collect(),
        triangles: buffer.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        normals,
    }
}

/// Grey-level closing of a `resolution`^3 grid (x fastest): the largest value over each cell's 3x3x3
/// block, then the smallest over the same, on the grid padded with a layer of empty space (so a
/// shape standing on the grid's floor keeps its floor, and nothing grows against the sides). It fills
/// holes a voxel wide and leaves boxes as they are. The grids sample a solid at voxel centres, so
/// walls thinner than a voxel (a 3 mm trash can against 5 mm voxels) come out porous; grasping closes
/// them first, or rays pass through the holes.
pub fn close(grid: &[f32], resolution: usize) -> Vec<f32> {
    assert_eq!(grid.len(), resolution.pow(3), "a {resolution}^3 grid");
    let (r, p) = (resolution as isize, resolution as isize + 2);
    let index = |i: isize, j: isize, k: isize| ((k * p + j) * p + i) as usize;
    // Cell n of the grid in the padded one.
    let inner = |n: usize| {
        let n = n as isize;
        index(n % r + 1, (n / r) % r + 1, n / (r * r) + 1)
    };
    let mut padded = vec![0.0f32; (p * p * p) as usize];
    for (n, &v) in grid.iter().enumerate() {
        padded[inner(n)] = v;
    }
    let filter = |values: &[f32], pick: fn(f32, f32) -> f32| -> Vec<f32> {
        let mut out = Vec::with_capacity(values.len());
        for k in 0..p {
            for j in 0..p {
                for i in 0..p {
                    let mut v = values[index(i, j, k)];
                    for c in (k - 1).max(0)..(k + 2).min(p) {
                        for b in (j - 1).max(0)..(j + 2).min(p) {
                            for a in (i - 1).max(0)..(i + 2).min(p) {
                                v = pick(v, values[index(a, b, c)]);
                            }
                        }
                    }
                    out.push(v);
                }
            }
        }
        out
    };
    let closed = filter(&filter(&padded, f32::max), f32::min);
    (0..grid.len()).map(|n| closed[inner(n)]).collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A `resolution`^3 occupancy grid of the world's frame (x, y in [-0.08, 0.08], z from 0), 1 where
    /// `inside` holds at the voxel's centre.
    pub(crate) fn grid_of(resolution: usize, inside: impl Fn([f32; 3]) -> bool) -> Vec<f32> {
        let voxel = 2.0 * GRID_HALF_EXTENT / resolution as f32;
        let at = |i: usize| -GRID_HALF_EXTENT + (i as f32 + 0.5) * voxel;
        (0..resolution.pow(3))
            .map(|n| {
                let (i, j, k) = (n % resolution, (n / resolution) % resolution, n / (resolution * resolution));
                f32::from(u8::from(inside([at(i), at(j), (k as f32 + 0.5) * voxel])))
            })
            .collect()
    }

    /// Occupancy of a ball of `radius` around `center` (object frame), sampled at voxel centres.
    pub(crate) fn ball(radius: f32, center: [f32; 3], resolution: usize) -> Vec<f32> {
        grid_of(resolution, |p| {
            let d = sub(p, center);
            dot(d, d).sqrt() <= radius
        })
    }

    #[test]
    fn a_sphere_grid_gives_a_closed_mesh_of_the_right_volume() {
        let (r, c) = (0.05, [0.0, 0.0, 0.07]);
        let mesh = extract(&ball(r, c, 32), 32, 0.5);
        assert!(mesh.is_closed(), "the surface is closed and consistently oriented");
        let expected = 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
        let v = mesh.volume();
        assert!((v - expected).abs() / expected < 0.1, "volume {v} vs {expected}");
        // Every vertex lies within a voxel of the sphere, with its normal pointing away from the centre.
        let voxel = 2.0 * GRID_HALF_EXTENT / 32.0;
        for (p, n) in mesh.vertices.iter().zip(&mesh.normals) {
            let d = sub(*p, c);
            let dist = dot(d, d).sqrt();
            assert!((dist - r).abs() < voxel, "vertex {p:?} at {dist} from the centre");
            assert!(dot(d, *n) > 0.0, "normal {n:?} at {p:?} points outwards");
        }
    }

    #[test]
    fn a_shape_touching_the_grid_border_is_still_closed() {
        // A ball cut by the table top (z = 0) and the grid's side.
        let mesh = extract(&ball(0.06, [0.05, 0.0, 0.0], 32), 32, 0.5);
        assert!(mesh.is_closed());
        assert!(mesh.volume() > 0.0);
        // A library shape's own grid: its mesh encloses about the shape's volume (5 mm voxels).
        let lib = obm_world::sim::shapes::ShapeLibrary::standard();
        let cushion = &lib.split(obm_world::ObjectClass::Cushion, true)[0];
        let grid = cushion.occupancy();
        let cells: Vec<f32> = grid.cells().iter().map(|&c| f32::from(u8::from(c))).collect();
        let mesh = extract(&cells, grid.resolution, 0.5);
        let (v, expected) = (mesh.volume(), cushion.surface.volume());
        assert!(mesh.is_closed() && (v - expected).abs() / expected < 0.25, "cushion: {v} vs {expected}");
        let empty = extract(&vec![0.0; 32 * 32 * 32], 32, 0.5);
        assert!(empty.triangles.is_empty() && !empty.is_closed());
    }

    #[test]
    fn closing_fills_a_hole_in_a_thin_wall_and_keeps_a_box() {
        let n = 8;
        let index = |i: usize, j: usize, k: usize| (k * n + j) * n + i;
        // A wall one voxel thick at x = 3, with a one-voxel hole.
        let mut wall = vec![0.0; n * n * n];
        for k in 0..n {
            for j in 0..n {
                wall[index(3, j, k)] = 1.0;
            }
        }
        wall[index(3, 4, 4)] = 0.0;
        let closed = close(&wall, n);
        assert_eq!(closed[index(3, 4, 4)], 1.0, "the hole is filled");
        assert_eq!(closed.iter().sum::<f32>(), (n * n) as f32, "and nothing else changes");
        // A box (touching the grid's floor) is its own closing.
        let solid: Vec<f32> = (0..n * n * n)
            .map(|c| {
                let (i, j, k) = (c % n, (c / n) % n, c / (n * n));
                f32::from(u8::from((2..6).contains(&i) && (1..5).contains(&j) && k < 4))
            })
            .collect();
        assert_eq!(close(&solid, n), solid);
    }
}

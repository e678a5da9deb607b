//! Occupancy grids: the ground truth of the shape head (the paper predicts 32^3 voxels per object).
//!
//! Every grid covers the same cube in the object frame, [-0.08, 0.08]^2 x [0, 0.16] metres, so sizes
//! stay comparable across instances (a voxel is 5 mm at 32^3). A voxel is occupied when its centre is
//! inside the solid.

use parry3d::math::Vector;

use super::shapes::ShapeInstance;

/// The resolution the paper uses.
pub const GRID_RESOLUTION: usize = 32;
/// Half the horizontal extent of the grid cube (metres); the cube is twice this on every side.
pub const GRID_HALF_EXTENT: f32 = 0.08;

/// A cubic occupancy grid in the object frame; cells are stored x fastest, then y, then z.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub resolution: usize,
    cells: Vec<bool>,
}

impl OccupancyGrid {
    /// Samples a shape at every voxel centre.
    pub fn of_shape(shape: &ShapeInstance, resolution: usize) -> OccupancyGrid {
        let mut cells = Vec::with_capacity(resolution.pow(3));
        for k in 0..resolution {
            for j in 0..resolution {
                for i in 0..resolution {
                    cells.push(shape.contains_local_point(Self::center_of(resolution, i, j, k)));
                }
            }
        }
        OccupancyGrid { resolution, cells }
    }

    /// The object-frame centre of voxel (i, j, k).
    pub fn center_of(resolution: usize, i: usize, j: usize, k: usize) -> Vector {
        let voxel = 2.0 * GRID_HALF_EXTENT / resolution as f32;
        Vector::new(
            -GRID_HALF_EXTENT + (i as f32 + 0.5) * voxel,
            -GRID_HALF_EXTENT + (j as f32 + 0.5) * voxel,
            (k as f32 + 0.5) * voxel,
        )
    }

    /// The index (x fastest) of the voxel of a `resolution`^3 grid that holds an object-frame point, if
    /// the point is inside the cube: the inverse of [`Self::center_of`].
    pub fn cell_at(resolution: usize, x: f32, y: f32, z: f32) -> Option<usize> {
        let voxel = 2.0 * GRID_HALF_EXTENT / resolution as f32;
        let index = |v: f32| {
            let i = (v / voxel).floor();
            (i >= 0.0 && i < resolution as f32).then_some(i as usize)
        };
        let (i, j, k) = (index(x + GRID_HALF_EXTENT)?, index(y + GRID_HALF_EXTENT)?, index(z)?);
        Some((k * resolution + j) * resolution + i)
    }

    /// Edge length of one voxel (metres).
    pub fn voxel_size(&self) -> f32 {
        2.0 * GRID_HALF_EXTENT / self.resolution as f32
    }

    pub fn get(&self, i: usize, j: usize, k: usize) -> bool {
        self.cells[(k * self.resolution + j) * self.resolution + i]
    }

    /// The cells in storage order (x fastest).
    pub fn cells(&self) -> &[bool] {
        &self.cells
    }

    pub fn occupied_count(&self) -> usize {
        self.cells.iter().filter(|&&c| c).count()
    }

    /// The volume the occupied voxels cover (cubic metres).
    pub fn occupied_volume(&self) -> f32 {
        self.occupied_count() as f32 * self.voxel_size().powi(3)
    }
}

#[cfg(test)]
mod tests {
    use super::{GRID_HALF_EXTENT, OccupancyGrid};
    use crate::object::{MeshId, ObjectClass};
    use crate::sim::shapes::ShapeLibrary;

    #[test]
    fn every_voxel_centre_falls_back_into_its_voxel_and_points_outside_the_cube_in_none() {
        for r in [8, 32] {
            for cell in 0..r * r * r {
                let c = OccupancyGrid::center_of(r, cell % r, (cell / r) % r, cell / (r * r));
                assert_eq!(OccupancyGrid::cell_at(r, c.x, c.y, c.z), Some(cell));
            }
        }
        assert_eq!(OccupancyGrid::cell_at(32, 0.0, 0.0, -0.001), None, "below the table top");
        assert_eq!(OccupancyGrid::cell_at(32, GRID_HALF_EXTENT, 0.0, 0.01), None, "beyond the side");
    }

    #[test]
    fn grids_agree_with_mesh_volumes() {
        let lib = ShapeLibrary::standard();
        // Solid shapes: the voxel volume approaches the mesh volume (5 mm voxels, so allow 25%).
        for class in [ObjectClass::Cushion, ObjectClass::Plant] {
            let shape = lib.get(MeshId { class, index: 3 });
            let grid = shape.occupancy();
            let (voxels, mesh) = (grid.occupied_volume(), shape.surface.volume());
            assert!((voxels - mesh).abs() / mesh < 0.25, "{class}: voxels {voxels} vs mesh {mesh}");
        }
    }

    #[test]
    fn a_bowl_is_hollow() {
        let lib = ShapeLibrary::standard();
        let bowl = lib.get(MeshId { class: ObjectClass::Bowl, index: 0 });
        // Just under the rim on the axis is air; the bottom centre is solid.
        assert!(!bowl.contains_local_point(parry3d::math::Vector::new(0.0, 0.0, bowl.height - 0.005)));
        assert!(bowl.contains_local_point(parry3d::math::Vector::new(0.0, 0.0, 0.002)));
    }
}

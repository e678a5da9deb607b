//! The shape head's ground truth: an object's occupancy as it stands on its table.
//!
//! The world's grids are in the mesh's own frame; an object stands on its table turned by its yaw, and
//! the robot's clouds are in the table frame. The head predicts the table-aligned shape (what a grasp on
//! the table needs), so the truth is the mesh's grid turned by the yaw: each table-aligned voxel centre,
//! turned back by -yaw, reads the mesh-frame cell it falls in (empty outside the grid).

use obm_world::object::MeshId;
use obm_world::sim::occupancy::{GRID_RESOLUTION, OccupancyGrid};
use obm_world::sim::shapes::ShapeLibrary;

/// Cells of one grid (32^3).
pub const CELLS: usize = GRID_RESOLUTION * GRID_RESOLUTION * GRID_RESOLUTION;

/// Resamples a mesh-frame grid of any cell type onto the table-aligned grid of an object turned by
/// `yaw` (nearest cell; `empty` outside).
pub fn turn<T: Copy>(cells: &[T], yaw: f64, empty: T) -> Vec<T> {
    let r = GRID_RESOLUTION;
    let (s, c) = (yaw as f32).sin_cos();
    let mut out = Vec::with_capacity(CELLS);
    for k in 0..r {
        for j in 0..r {
            for i in 0..r {
                let p = OccupancyGrid::center_of(r, i, j, k);
                // Rotate by -yaw: table-aligned -> mesh frame.
                let (x, y) = (c * p.x + s * p.y, -s * p.x + c * p.y);
                out.push(OccupancyGrid::cell_at(r, x, y, p.z).map_or(empty, |cell| cells[cell]));
            }
        }
    }
    out
}

/// The true table-aligned occupancy of `mesh` turned by `yaw`.
pub fn aligned_occupancy(mesh: MeshId, yaw: f64) -> Vec<bool> {
    turn(ShapeLibrary::standard().get(mesh).occupancy().cells(), yaw, false)
}

/// The class template: the share of a class's training instances occupying each mesh-frame cell.
pub fn class_template(class: obm_world::object::ObjectClass) -> Vec<f32> {
    let instances = ShapeLibrary::standard().split(class, false);
    let mut share = vec![0f32; CELLS];
    for instance in instances {
        for (s, &occupied) in share.iter_mut().zip(instance.occupancy().cells()) {
            *s += f32::from(u8::from(occupied));
        }
    }
    share.iter_mut().for_each(|s| *s /= instances.len() as f32);
    share
}

#[cfg(test)]
mod tests {
    use super::*;
    use obm_world::object::ObjectClass;

    #[test]
    fn zero_yaw_is_the_mesh_grid_and_a_quarter_turn_permutes_it() {
        let mesh = MeshId { class: ObjectClass::Mug, index: 3 };
        let grid = ShapeLibrary::standard().get(mesh).occupancy();
        assert_eq!(aligned_occupancy(mesh, 0.0), grid.cells());
        // A quarter turn: the aligned cell (i, j) shows the mesh cell (j, r-1-i) (exact: centres lie mid-cell).
        let turned = aligned_occupancy(mesh, std::f64::consts::FRAC_PI_2);
        let r = GRID_RESOLUTION;
        for k in 0..r {
            for j in 0..r {
                for i in 0..r {
                    assert_eq!(turned[(k * r + j) * r + i], grid.get(j, r - 1 - i, k), "cell {i} {j} {k}");
                }
            }
        }
        assert_eq!(turned.iter().filter(|&&c| c).count(), grid.occupied_count());
    }
}

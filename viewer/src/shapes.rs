//! Each slot's reconstructed shape in a memory recording, at `{root}/world/slots/{k}/mesh`: the
//! changes [`obm_models::shape::reconstruction::SlotShapes`] hands out each step, drawn. A mesh is
//! placed on its slot's table by a [`rerun::Transform3D`]; a cleared slot's mesh is removed. For a
//! head that reads the slots' cloud memory, the memory it decoded from is drawn at
//! `{root}/world/slots/{k}/mesh/clouds`, beside the mesh and placed with it: one point per 2 cm cell
//! holding at least [`CLOUD_SHOWN`], sized by its value, so that a wrong shape can be traced to the
//! clouds the attention gave the slot.

use crate::error::Result;
use obm_models::estimator::Step;
pub use obm_models::shape::reconstruction::CLOUD_SHOWN;
use obm_models::shape::reconstruction::{ShapeChange, SlotShapes};
use obm_models::shape::{ShapeHead, SlotReadings};
use obm_world::House;
use rerun::RecordingStream;

/// The meshes of one estimator's slots.
pub struct SlotMeshes {
    shapes: SlotShapes,
    /// Meshes logged so far (for tests and size budgets).
    pub meshes_logged: usize,
}

impl SlotMeshes {
    pub fn new(head: ShapeHead) -> Self {
        SlotMeshes { shapes: SlotShapes::new(head), meshes_logged: 0 }
    }

    /// Logs the meshes and placements that changed at this step (the recording's time must be set).
    pub fn log(
        &mut self,
        rec: &RecordingStream,
        house: &House,
        root_path: impl Fn(&str) -> String,
        step: &Step,
        slots: SlotReadings,
    ) -> Result<()> {
        for change in self.shapes.update(house, step, slots)? {
            match change {
                ShapeChange::Clear { slot } => {
                    rec.log(root_path(&format!("world/slots/{slot}/mesh")), &rerun::Clear::recursive())?;
                }
                ShapeChange::Place { slot, table, offset } => {
                    // By id, not position (a served house's ids need not be 0..n); a slot that
                    // believes in a table the house lacks keeps its mesh where it was.
                    let Some(table) = house.table(table) else { continue };
                    let origin = table.to_world([offset[0], offset[1], 0.0]).map(|v| v as f32);
                    let turn = rerun::RotationAxisAngle::new(
                        [0.0, 0.0, 1.0],
                        rerun::Angle::from_radians(table.pose.yaw as f32),
                    );
                    rec.log(
                        root_path(&format!("world/slots/{slot}/mesh")),
                        &rerun::Transform3D::from_translation_rotation(origin, turn),
                    )?;
                }
                ShapeChange::Clouds { slot, points, radii } => {
                    rec.log(
                        root_path(&format!("world/slots/{slot}/mesh/clouds")),
                        &rerun::Points3D::new(points)
                            .with_radii(radii)
                            .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
                    )?;
                }
                ShapeChange::Mesh { slot, mesh, class } => {
                    let path = root_path(&format!("world/slots/{slot}/mesh"));
                    if mesh.triangles.is_empty() {
                        // Nothing above the threshold: an empty mesh replaces the last one (its placement stays).
                        rec.log(path, &rerun::Mesh3D::new(Vec::<[f32; 3]>::new()))?;
                    } else {
                        let [r, g, b] = class.map(|c| c.color()).unwrap_or([120, 144, 156]);
                        rec.log(
                            path,
                            &rerun::Mesh3D::new(mesh.vertices.iter().copied())
                                .with_triangle_indices(mesh.triangles.iter().copied())
                                .with_vertex_normals(mesh.normals.iter().copied())
                                .with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(r, g, b, 200)),
                        )?;
                        self.meshes_logged += 1;
                    }
                }
            }
        }
        Ok(())
    }
}

//! Each slot's reconstructed shape in a memory recording: the shape head's 32^3 grid of the slot,
//! meshed at the head's threshold (`obm_models::mesh`), at `{root}/world/slots/{k}/mesh`.
//!
//! A mesh costs tens of kilobytes and its grid tens of milliseconds, so a slot's grid is decoded again
//! only when its feature moved by more than [`SHAPE_CHANGE`] (relative L2) since it was last decoded,
//! and its mesh logged again only when that grid differs from the last logged one (IoU of the
//! occupied voxels below [`SAME_SHAPE_IOU`]); between, a [`rerun::Transform3D`] places the mesh on the
//! slot's table at its offset, logged when the slot moved by more than [`MOVE_THRESHOLD`]. A slot that
//! falls out of use is cleared.
//!
//! For a head that reads the slots' cloud memory (`obm_models::shape::clouds`), each decode also logs
//! that memory at `{root}/world/slots/{k}/mesh/clouds`, beside the mesh and placed with it: one point
//! per 2 cm cell holding at least [`CLOUD_SHOWN`], sized by its value, so that a wrong shape can be
//! traced to the clouds the attention gave the slot.

use std::collections::BTreeMap;

use anyhow::Result;
use candle_core::{Device, Tensor};
use obm_models::estimator::Step;
use obm_models::mesh;
use obm_models::shape::clouds::cell_centre;
use obm_models::shape::{ShapeHead, SlotReadings};
use obm_world::House;
use obm_world::sim::occupancy::GRID_RESOLUTION;
use rerun::RecordingStream;

/// Relative change of a slot's feature that makes its shape decoded again.
pub const SHAPE_CHANGE: f32 = 0.1;
/// A decoded grid this close to the logged one (IoU) is not logged again.
pub const SAME_SHAPE_IOU: f64 = 0.8;
/// Movement of a slot (metres) that makes its mesh placed again.
pub const MOVE_THRESHOLD: f64 = 0.005;
/// Cloud-memory cells below this value are not drawn.
pub const CLOUD_SHOWN: f32 = 0.25;
/// Slots below this confidence have no mesh (as [`crate::memory`] draws them grey).
const MIN_CONFIDENCE: f64 = 0.02;

/// What was last logged for one slot.
#[derive(Debug, Clone)]
struct Logged {
    /// The feature last decoded.
    feature: Vec<f32>,
    /// The occupied voxels of the mesh last logged.
    occupied: Vec<bool>,
    /// Table and offset the mesh was placed at.
    place: (u32, [f64; 2]),
}

/// The meshes of one estimator's slots.
pub struct SlotMeshes {
    head: ShapeHead,
    logged: BTreeMap<usize, Logged>,
    /// Meshes logged so far (for tests and size budgets).
    pub meshes_logged: usize,
}

fn relative_change(now: &[f32], before: &[f32]) -> f32 {
    let diff: f32 = now.iter().zip(before).map(|(a, b)| (a - b).powi(2)).sum::<f32>().sqrt();
    let norm: f32 = before.iter().map(|b| b * b).sum::<f32>().sqrt();
    diff / norm.max(1e-6)
}

impl SlotMeshes {
    pub fn new(head: ShapeHead) -> Self {
        SlotMeshes { head, logged: BTreeMap::new(), meshes_logged: 0 }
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
        let features = self.head.inputs(slots.features, slots.clouds)?;
        let hits = slots.hits;
        if self.head.config().local && hits.is_none_or(|h| h.len() != features.len()) {
            anyhow::bail!("this shape head reads the slots' fine hits, which only OBM-Net keeps");
        }
        let mut decode = Vec::new();
        for h in &step.hypotheses {
            let path = root_path(&format!("world/slots/{}/mesh", h.slot));
            let used = h.confidence >= MIN_CONFIDENCE && house.tables.get(h.table() as usize).is_some();
            if !used {
                if self.logged.remove(&h.slot).is_some() {
                    rec.log(path, &rerun::Clear::recursive())?;
                }
                continue;
            }
            let Some(feature) = features.get(h.slot) else { continue };
            let stale = self.logged.get(&h.slot).is_none_or(|l| relative_change(feature, &l.feature) > SHAPE_CHANGE);
            if stale {
                decode.push(h.slot);
            }
            let place = (h.table(), h.offset);
            let moved = self.logged.get(&h.slot).is_none_or(|l| {
                l.place.0 != place.0 || (l.place.1[0] - place.1[0]).hypot(l.place.1[1] - place.1[1]) > MOVE_THRESHOLD
            });
            if moved || stale {
                let table = &house.tables[place.0 as usize];
                let origin = table.to_world([place.1[0], place.1[1], 0.0]).map(|v| v as f32);
                let turn =
                    rerun::RotationAxisAngle::new([0.0, 0.0, 1.0], rerun::Angle::from_radians(table.pose.yaw as f32));
                rec.log(path.as_str(), &rerun::Transform3D::from_translation_rotation(origin, turn))?;
                let logged = self.logged.entry(h.slot).or_insert_with(|| Logged {
                    feature: feature.clone(),
                    occupied: Vec::new(),
                    place,
                });
                logged.place = place;
            }
        }
        if decode.is_empty() {
            return Ok(());
        }
        let width = self.head.config().input_dim();
        let rows: Vec<f32> = decode.iter().flat_map(|&k| features[k].iter().copied()).collect();
        let evidence: Option<Vec<Vec<f32>>> = hits
            .filter(|_| self.head.config().local)
            .map(|hits| decode.iter().map(|&k| obm_models::shape::local::features(&hits[k])).collect());
        let features_of_decoded = Tensor::from_vec(rows, (decode.len(), width), &Device::Cpu)?;
        let grids = self.head.grids_with_local(&features_of_decoded, evidence.as_deref())?;
        let threshold = self.head.config().threshold;
        for (&k, grid) in decode.iter().zip(&grids) {
            let logged = self.logged.get_mut(&k).expect("a decoded slot is placed");
            logged.feature = features[k].clone();
            if self.head.config().clouds {
                let memory = &features[k][self.head.config().feature_dim..];
                let (points, radii): (Vec<[f32; 3]>, Vec<f32>) = memory
                    .iter()
                    .enumerate()
                    .filter(|&(_, &v)| v >= CLOUD_SHOWN)
                    .map(|(cell, &v)| (cell_centre(cell), 0.006 * v))
                    .unzip();
                rec.log(
                    root_path(&format!("world/slots/{k}/mesh/clouds")),
                    &rerun::Points3D::new(points).with_radii(radii).with_colors([rerun::Color::from_rgb(90, 90, 90)]),
                )?;
            }
            let occupied: Vec<bool> = grid.iter().map(|&p| p >= threshold).collect();
            let (both, either) = occupied
                .iter()
                .zip(&logged.occupied)
                .fold((0, 0), |(b, e), (&x, &y)| (b + usize::from(x && y), e + usize::from(x || y)));
            let similar = logged.occupied.len() == occupied.len() && both as f64 >= SAME_SHAPE_IOU * either as f64;
            if similar {
                continue;
            }
            logged.occupied = occupied;
            let path = root_path(&format!("world/slots/{k}/mesh"));
            let shape = mesh::extract(grid, GRID_RESOLUTION, threshold);
            if shape.triangles.is_empty() {
                // Nothing above the threshold: an empty mesh replaces the last one (its placement stays).
                rec.log(path, &rerun::Mesh3D::new(Vec::<[f32; 3]>::new()))?;
            } else {
                let class = step.hypotheses.iter().find(|h| h.slot == k).and_then(|h| h.class());
                let [r, g, b] = class.map(|c| c.color()).unwrap_or([120, 144, 156]);
                rec.log(
                    path,
                    &rerun::Mesh3D::new(shape.vertices.iter().copied())
                        .with_triangle_indices(shape.triangles.iter().copied())
                        .with_vertex_normals(shape.normals.iter().copied())
                        .with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(r, g, b, 200)),
                )?;
                self.meshes_logged += 1;
            }
        }
        Ok(())
    }
}

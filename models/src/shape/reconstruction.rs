//! Each slot's reconstructed shape, kept up to date step by step: which slots to decode again, the
//! head's grid of each, its mesh, and where it sits. What a debugger draws, without the drawing (the
//! viewer turns each [`ShapeChange`] into a log call).
//!
//! A mesh costs tens of kilobytes and its grid tens of milliseconds, so a slot's grid is decoded again
//! only when its feature moved by more than [`SHAPE_CHANGE`] (relative L2) since it was last decoded,
//! and its mesh replaced only when that grid differs from the last one (IoU of the occupied voxels
//! below [`SAME_SHAPE_IOU`]); between, the slot is placed again when it moved by more than
//! [`MOVE_THRESHOLD`]. A slot that falls out of use is cleared.

use std::collections::BTreeMap;

use crate::Result;
use candle_core::{Device, Tensor};
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::{House, ObjectClass, TableId};

use super::clouds::cell_centre;
use super::{ShapeHead, SlotReadings, local};
use crate::estimator::Step;
use crate::mesh::{self, Mesh};

/// Relative change of a slot's feature that makes its shape decoded again.
pub const SHAPE_CHANGE: f32 = 0.1;
/// A decoded grid this close to the last one (IoU) does not replace its mesh.
pub const SAME_SHAPE_IOU: f64 = 0.8;
/// Movement of a slot (metres) that makes its mesh placed again.
pub const MOVE_THRESHOLD: f64 = 0.005;
/// Cloud-memory cells below this value are not shown.
pub const CLOUD_SHOWN: f32 = 0.25;
/// Slots below this confidence have no shape (the debugger draws them grey).
pub const MIN_CONFIDENCE: f64 = 0.02;

/// One change of one slot's shape at a step, in the order a debugger should apply them.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeChange {
    /// The slot fell out of use: its shape is gone.
    Clear { slot: usize },
    /// The slot's shape sits on `table` at `offset` (table frame), turned with the table.
    Place { slot: usize, table: TableId, offset: [f64; 2] },
    /// The cloud memory the slot's shape was decoded from: cell centres (grid frame) and sizes.
    Clouds { slot: usize, points: Vec<[f32; 3]>, radii: Vec<f32> },
    /// A new mesh for the slot (empty when nothing is above the head's threshold), of its most likely
    /// class.
    Mesh { slot: usize, mesh: Mesh, class: Option<ObjectClass> },
}

/// What was last handed out for one slot.
#[derive(Debug, Clone)]
struct Shown {
    /// The feature last decoded.
    feature: Vec<f32>,
    /// The occupied voxels of the last mesh.
    occupied: Vec<bool>,
    /// Table and offset the mesh was placed at.
    place: (TableId, [f64; 2]),
}

/// The shapes of one estimator's slots, decoded by a shape head as the memory changes.
pub struct SlotShapes {
    head: ShapeHead,
    shown: BTreeMap<usize, Shown>,
}

fn relative_change(now: &[f32], before: &[f32]) -> f32 {
    let diff: f32 = now.iter().zip(before).map(|(a, b)| (a - b).powi(2)).sum::<f32>().sqrt();
    let norm: f32 = before.iter().map(|b| b * b).sum::<f32>().sqrt();
    diff / norm.max(1e-6)
}

impl SlotShapes {
    pub fn new(head: ShapeHead) -> Self {
        SlotShapes { head, shown: BTreeMap::new() }
    }

    pub fn head(&self) -> &ShapeHead {
        &self.head
    }

    /// What changed in the slots' shapes with `step`, whose slots read `slots`.
    pub fn update(&mut self, house: &House, step: &Step, slots: SlotReadings) -> Result<Vec<ShapeChange>> {
        let features = self.head.inputs(slots.features, slots.clouds)?;
        let hits = slots.hits;
        if self.head.config().local && hits.is_none_or(|h| h.len() != features.len()) {
            crate::error::fail!(Unsupported, "this shape head reads the slots' fine hits, which only OBM-Net keeps");
        }
        let mut changes = Vec::new();
        let mut decode = Vec::new();
        for h in &step.hypotheses {
            let used = h.confidence >= MIN_CONFIDENCE && house.tables.get(h.table() as usize).is_some();
            if !used {
                if self.shown.remove(&h.slot).is_some() {
                    changes.push(ShapeChange::Clear { slot: h.slot });
                }
                continue;
            }
            let Some(feature) = features.get(h.slot) else { continue };
            let stale = self.shown.get(&h.slot).is_none_or(|l| relative_change(feature, &l.feature) > SHAPE_CHANGE);
            if stale {
                decode.push(h.slot);
            }
            let place = (h.table(), h.offset);
            let moved = self.shown.get(&h.slot).is_none_or(|l| {
                l.place.0 != place.0 || (l.place.1[0] - place.1[0]).hypot(l.place.1[1] - place.1[1]) > MOVE_THRESHOLD
            });
            if moved || stale {
                changes.push(ShapeChange::Place { slot: h.slot, table: place.0, offset: place.1 });
                let shown = self.shown.entry(h.slot).or_insert_with(|| Shown {
                    feature: feature.clone(),
                    occupied: Vec::new(),
                    place,
                });
                shown.place = place;
            }
        }
        if decode.is_empty() {
            return Ok(changes);
        }
        let width = self.head.config().input_dim();
        let rows: Vec<f32> = decode.iter().flat_map(|&k| features[k].iter().copied()).collect();
        let evidence: Option<Vec<Vec<f32>>> = hits
            .filter(|_| self.head.config().local)
            .map(|hits| decode.iter().map(|&k| local::features(&hits[k])).collect());
        let features_of_decoded = Tensor::from_vec(rows, (decode.len(), width), &Device::Cpu)?;
        let grids = self.head.grids(&features_of_decoded, evidence.as_deref())?;
        let threshold = self.head.config().threshold;
        for (&k, grid) in decode.iter().zip(&grids) {
            let shown = self.shown.get_mut(&k).expect("a decoded slot is placed");
            shown.feature = features[k].clone();
            if self.head.config().clouds {
                let memory = &features[k][self.head.config().feature_dim..];
                let (points, radii): (Vec<[f32; 3]>, Vec<f32>) = memory
                    .iter()
                    .enumerate()
                    .filter(|&(_, &v)| v >= CLOUD_SHOWN)
                    .map(|(cell, &v)| (cell_centre(cell), 0.006 * v))
                    .unzip();
                changes.push(ShapeChange::Clouds { slot: k, points, radii });
            }
            let occupied: Vec<bool> = grid.iter().map(|&p| p >= threshold).collect();
            let (both, either) = occupied
                .iter()
                .zip(&shown.occupied)
                .fold((0, 0), |(b, e), (&x, &y)| (b + usize::from(x && y), e + usize::from(x || y)));
            let similar = shown.occupied.len() == occupied.len() && both as f64 >= SAME_SHAPE_IOU * either as f64;
            if similar {
                continue;
            }
            shown.occupied = occupied;
            let class = step.hypotheses.iter().find(|h| h.slot == k).and_then(|h| h.class());
            changes.push(ShapeChange::Mesh { slot: k, mesh: mesh::extract(grid, GRID_RESOLUTION, threshold), class });
        }
        Ok(changes)
    }
}

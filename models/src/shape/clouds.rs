//! Per-slot cloud memory: what each slot has seen of its object's point clouds, gathered by the
//! filter's own attention, for the shape head to read beside the slot's state.
//!
//! Why: OBM-Net's slot state is learnt for tables, offsets and classes, and a head on it alone reaches
//! IoU .456 on household A, while the same head reading the object's own clouds reaches .604
//! (`cargo run --release -p obm-lab --example shape_ceiling`, lab/NOTEBOOK.md, Shapes). This memory
//! keeps the clouds as the filter assigns them, with no learnt parameters: the filter's weights and
//! every other report stay as they are. It is an addition to the paper, whose head reads the slot
//! state only.
//!
//! Each detection's cloud is centred on its reported offset and voxelised onto a coarse
//! [`CLOUD_CELLS`]^3 grid over the head's cube (1 where a point falls). Slot k then moves towards it
//! by the weight the filter's gated update gave the observation, its attention times the relevance
//! a_k = w_k r: c_k <- c_k + a_k (v - c_k), the rule of the slot state (s_k <- s_k + a_k (u_k - s_k)).
//! So a slot that is handed a new object forgets the old one as fast as its state does, and an empty
//! look or a detection the filter ignores changes nothing.
//!
//! Beside the coarse grid each slot keeps, by the same rule, the voxels of the head's 32^3 grid that
//! its clouds hit, with a belief for each ([`super::local`]: what heads reading local evidence read):
//! b <- b + a (1 - b) for the voxels the new cloud hits and b <- (1 - a) b for the others, which is
//! c <- c + a (v - c) on that fine grid kept sparse (beliefs below [`FORGOTTEN`] are dropped).

use std::cmp::Ordering;

use obm_world::Observation;
use obm_world::observation::Detection;
use obm_world::sim::occupancy::OccupancyGrid;

use super::local::{self, Hit};

/// Cells per axis of a slot's cloud memory.
pub const CLOUD_CELLS: usize = 8;
/// Width of a slot's cloud memory, [`CLOUD_CELLS`]^3 (x fastest, then y, then z).
pub const CLOUD_WIDTH: usize = CLOUD_CELLS * CLOUD_CELLS * CLOUD_CELLS;

/// The centre of a cloud cell in the object's frame (the shape head's grid frame, metres), the inverse
/// of the voxelisation: for drawing a slot's cloud memory where its mesh stands.
pub fn cell_centre(cell: usize) -> [f32; 3] {
    let n = CLOUD_CELLS;
    let c = OccupancyGrid::center_of(n, cell % n, (cell / n) % n, cell / (n * n));
    [c.x, c.y, c.z]
}

/// A detection's cloud, centred on its reported offset, as a [`CLOUD_WIDTH`] grid of 0 and 1 (`None`
/// when it carries no cloud).
pub fn voxelise(detection: &Detection) -> Option<Vec<f32>> {
    voxelise_onto(detection, CLOUD_CELLS)
}

/// [`voxelise`] onto `cells`^3 cells instead (to measure what a finer memory would hold).
pub fn voxelise_onto(detection: &Detection, cells: usize) -> Option<Vec<f32>> {
    let points = detection.points.as_ref()?;
    let mut grid = vec![0f32; cells * cells * cells];
    let (x, y) = (detection.offset[0] as f32, detection.offset[1] as f32);
    for p in points {
        if let Some(cell) = OccupancyGrid::cell_at(cells, p[0] - x, p[1] - y, p[2]) {
            grid[cell] = 1.0;
        }
    }
    Some(grid)
}

/// A fine hit's belief below which the slot has forgotten it.
pub const FORGOTTEN: f32 = 0.01;

/// The most fine hits a slot keeps (the most believed): a session's memory and snapshots stay bounded
/// however long it runs. After 50 observations a slot of the shipped A filter holds 471 on average,
/// 1,394 at most (20 test episodes of seed 1: `cargo run --release -p obm-lab --example memory_size --
/// models/weights/household-a.safetensors 20 1`).
pub const MAX_HITS: usize = 2048;

/// The cloud memory of one session's K slots.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudMemory {
    slots: Vec<Vec<f32>>,
    /// Each slot's fine hits, sorted by voxel.
    hits: Vec<Vec<Hit>>,
}

/// `memory` moved towards a cloud's `hits` by `a`: b <- b + a (v - b) voxel by voxel, v 1 on the
/// cloud's hits and 0 elsewhere (both lists sorted by voxel; so is the result).
fn blend(memory: &[Hit], hits: &[Hit], a: f32) -> Vec<Hit> {
    let mut out = Vec::with_capacity(memory.len() + hits.len());
    let (mut i, mut j) = (0, 0);
    while i < memory.len() || j < hits.len() {
        // Which list's next voxel comes first (a list that has run out comes last).
        let order = match (memory.get(i), hits.get(j)) {
            (Some(m), Some(h)) => m.0.cmp(&h.0),
            (Some(_), None) => Ordering::Less,
            (None, _) => Ordering::Greater,
        };
        let (voxel, before, hit) = match order {
            Ordering::Equal => {
                (i, j) = (i + 1, j + 1);
                (memory[i - 1].0, memory[i - 1].1, true)
            }
            Ordering::Less => {
                i += 1;
                (memory[i - 1].0, memory[i - 1].1, false)
            }
            Ordering::Greater => {
                j += 1;
                (hits[j - 1].0, 0.0, true)
            }
        };
        let belief = before + a * (f32::from(u8::from(hit)) - before);
        if belief >= FORGOTTEN {
            out.push((voxel, belief));
        }
    }
    if out.len() > MAX_HITS {
        out.sort_by(|(p, u), (q, v)| v.total_cmp(u).then(p.cmp(q)));
        out.truncate(MAX_HITS);
        out.sort_by_key(|h| h.0);
    }
    out
}

impl CloudMemory {
    /// An empty memory (nothing seen) for `slots` slots.
    pub fn new(slots: usize) -> Self {
        CloudMemory { slots: vec![vec![0.0; CLOUD_WIDTH]; slots], hits: vec![Vec::new(); slots] }
    }

    /// Takes the observation the filter just stepped on, with that step's attention over the slots
    /// ([`crate::estimator::Step::attention`]) and relevance. An empty attention (a filter without one) and observations
    /// without a cloud change nothing.
    pub fn update(&mut self, obs: &Observation, attention: &[f64], relevance: f64) {
        let Some(detection) = obs.detection() else { return };
        let Some(cloud) = voxelise(detection) else { return };
        let fine = local::hits(detection);
        for ((slot, hits), &w) in self.slots.iter_mut().zip(&mut self.hits).zip(attention) {
            let a = (w * relevance).clamp(0.0, 1.0) as f32;
            if a > 0.0 {
                for (c, v) in slot.iter_mut().zip(&cloud) {
                    *c += a * (v - *c);
                }
                *hits = blend(hits, &fine, a);
            }
        }
    }

    /// Each slot's fine hits ([`super::local`]), sorted by voxel.
    pub fn hits(&self) -> &[Vec<Hit>] {
        &self.hits
    }

    /// Each slot's memory, [`CLOUD_WIDTH`] values in [0, 1].
    pub fn slots(&self) -> &[Vec<f32>] {
        &self.slots
    }

    /// The memory as one row-major K x [`CLOUD_WIDTH`] list (for snapshots).
    pub fn to_flat(&self) -> Vec<f32> {
        self.slots.concat()
    }

    /// A memory saved by [`CloudMemory::to_flat`] and [`CloudMemory::hits`]; `None` if it does not
    /// hold `slots` slots. Without hits (snapshots from before them) the fine memory starts empty.
    pub fn from_flat(flat: &[f32], hits: &[Vec<Hit>], slots: usize) -> Option<Self> {
        let hits = if hits.is_empty() { vec![Vec::new(); slots] } else { hits.to_vec() };
        (flat.len() == slots * CLOUD_WIDTH && hits.len() == slots)
            .then(|| CloudMemory { slots: flat.chunks(CLOUD_WIDTH).map(<[f32]>::to_vec).collect(), hits })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detection(points: Vec<[f32; 3]>) -> Observation {
        Observation::Detection {
            t: 0,
            detection: Detection { table: 0, offset: [0.3, -0.1], class: None, points: Some(points) },
        }
    }

    #[test]
    fn a_cloud_is_centred_on_its_offset_before_it_is_voxelised() {
        // 1 cm above the table at the offset: the cell at the cube's centre column, lowest layer.
        let Observation::Detection { detection, .. } = detection(vec![[0.301, -0.099, 0.01], [5.0, 5.0, 0.01]]) else {
            unreachable!()
        };
        let cells = voxelise(&detection).unwrap();
        let centre = CLOUD_CELLS / 2;
        assert_eq!(cells.iter().filter(|&&c| c == 1.0).count(), 1, "the far point is outside the cube");
        assert_eq!(cells[centre * CLOUD_CELLS + centre], 1.0);
    }

    #[test]
    fn every_cell_centre_voxelises_back_into_its_cell() {
        for cell in 0..CLOUD_WIDTH {
            let [x, y, z] = cell_centre(cell);
            assert_eq!(OccupancyGrid::cell_at(CLOUD_CELLS, x, y, z), Some(cell));
        }
    }

    #[test]
    fn slots_move_towards_the_cloud_by_attention_times_relevance() {
        let mut memory = CloudMemory::new(3);
        let obs = detection(vec![[0.3, -0.1, 0.01]]);
        let cell = (CLOUD_CELLS / 2) * CLOUD_CELLS + CLOUD_CELLS / 2;
        memory.update(&obs, &[0.75, 0.25, 0.0], 0.8);
        assert!((memory.slots()[0][cell] - 0.6).abs() < 1e-6);
        assert!((memory.slots()[1][cell] - 0.2).abs() < 1e-6);
        assert_eq!(memory.slots()[2], vec![0.0; CLOUD_WIDTH], "a slot with no attention is unchanged");
        // A second, empty cloud pulls slot 0 back by the same rule.
        memory.update(&detection(vec![]), &[1.0, 0.0, 0.0], 0.5);
        assert!((memory.slots()[0][cell] - 0.3).abs() < 1e-6);
    }

    #[test]
    fn fine_hits_follow_the_same_rule_and_are_forgotten_below_the_floor() {
        let mut memory = CloudMemory::new(2);
        let (a, b) = ([0.3, -0.1, 0.01], [0.32, -0.1, 0.01]);
        memory.update(&detection(vec![a]), &[0.75, 0.25], 0.8);
        let voxel_a =
            local::hits(&Detection { table: 0, offset: [0.3, -0.1], class: None, points: Some(vec![a]) })[0].0;
        assert_eq!(memory.hits()[0], vec![(voxel_a, 0.6)]);
        assert_eq!(memory.hits()[1], vec![(voxel_a, 0.2)]);
        // A cloud hitting another voxel, written whole into slot 0: a is forgotten, b believed.
        memory.update(&detection(vec![b]), &[1.0, 0.0], 1.0);
        assert_eq!(memory.hits()[0].len(), 1);
        assert_ne!(memory.hits()[0][0].0, voxel_a);
        assert_eq!(memory.hits()[0][0].1, 1.0);
        // Half of it: both are kept, sorted by voxel.
        memory.update(&detection(vec![a]), &[0.5, 0.0], 1.0);
        let beliefs: Vec<f32> = memory.hits()[0].iter().map(|h| h.1).collect();
        assert!(memory.hits()[0].windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(beliefs.iter().sum::<f32>(), 1.0);
        assert_eq!(memory.hits()[1], vec![(voxel_a, 0.2)], "a slot with no attention is unchanged");
    }

    #[test]
    fn a_slot_keeps_its_most_believed_hits_up_to_the_cap() {
        // Clouds of 128 points, each in voxels of its own, written into slot 0 by 0.05: a hit stays above
        // the floor for about 30 writes, so 40 clouds hold more than the cap.
        let centre = |i: usize| -0.08 + 0.005 * (i as f32 + 0.5);
        let cloud = |i: usize| -> Vec<[f32; 3]> {
            (0..128)
                .map(|j| [0.3 + centre(j % 32), -0.1 + centre((4 * i + j / 32) % 32), 0.08 + centre(i / 8)])
                .collect()
        };
        let mut memory = CloudMemory::new(1);
        for i in 0..40 {
            memory.update(&detection(cloud(i)), &[0.05], 1.0);
        }
        let hits = &memory.hits()[0];
        assert_eq!(hits.len(), MAX_HITS);
        assert!(hits.windows(2).all(|w| w[0].0 < w[1].0), "sorted by voxel, each once");
        // The newest clouds are the most believed: the last one is kept whole.
        let Observation::Detection { detection: last, .. } = detection(cloud(39)) else { unreachable!() };
        let newest = local::hits(&last);
        assert_eq!(newest.len(), 128);
        assert!(newest.iter().all(|(v, _)| hits.binary_search_by_key(v, |h| h.0).is_ok()));
    }

    #[test]
    fn empty_looks_irrelevant_detections_and_filters_without_attention_change_nothing() {
        let mut memory = CloudMemory::new(2);
        let before = memory.clone();
        memory.update(&Observation::Empty { t: 0 }, &[1.0, 0.0], 1.0);
        memory.update(&detection(vec![[0.3, -0.1, 0.01]]), &[1.0, 0.0], 0.0);
        memory.update(&detection(vec![[0.3, -0.1, 0.01]]), &[], 1.0);
        assert_eq!(memory, before);
    }

    #[test]
    fn the_flat_form_round_trips_and_rejects_the_wrong_slot_count() {
        let mut memory = CloudMemory::new(2);
        memory.update(&detection(vec![[0.3, -0.1, 0.01], [0.32, -0.1, 0.1]]), &[0.5, 0.5], 0.9);
        let flat = memory.to_flat();
        assert!(memory.hits().iter().all(|h| !h.is_empty()));
        assert_eq!(CloudMemory::from_flat(&flat, memory.hits(), 2), Some(memory.clone()));
        assert_eq!(CloudMemory::from_flat(&flat, memory.hits(), 3), None);
        assert_eq!(CloudMemory::from_flat(&flat, &memory.hits()[..1], 2), None);
        let without_hits = CloudMemory::from_flat(&flat, &[], 2).unwrap();
        assert_eq!((without_hits.slots(), without_hits.hits()), (memory.slots(), &[vec![], vec![]][..]));
    }
}

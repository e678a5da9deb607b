//! What the hand-built baselines take from a detection: a segment with its table, its offset and a
//! small shape descriptor of its point cloud.
//!
//! Every method, OBM-Net included, gets the offset the detector reports. (The paper's baselines had to
//! compute it as the mean of the segment's points; from a partial view that mean leans towards the
//! camera, so taking the detector's offset keeps the baselines from being handicapped.)

use obm_world::{House, Observation};

/// One detection as the classical baselines see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Index of the table in the house's table order.
    pub table: usize,
    pub offset: [f64; 2],
    /// Height and horizontal extent of the cloud (metres), when the detection carries points.
    pub descriptor: Option<[f64; 2]>,
}

impl Segment {
    /// The segment of a detection on a table of `house` (`None` for empty looks or unknown tables).
    pub fn of(obs: &Observation, house: &House) -> Option<Segment> {
        let d = obs.detection()?;
        let table = house.table_index(d.table)?;
        let descriptor = d.points.as_ref().filter(|p| !p.is_empty()).map(|points| {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in points {
                for a in 0..3 {
                    lo[a] = lo[a].min(f64::from(p[a]));
                    hi[a] = hi[a].max(f64::from(p[a]));
                }
            }
            [hi[2] - lo[2].min(0.0), (hi[0] - lo[0]).max(hi[1] - lo[1])]
        });
        Some(Segment { table, offset: d.offset, descriptor })
    }

    /// How different two shapes look (metres; 0 when either has no cloud).
    pub fn shape_distance(&self, other: &Segment) -> f64 {
        match (self.descriptor, other.descriptor) {
            (Some(a), Some(b)) => (a[0] - b[0]).hypot(a[1] - b[1]),
            _ => 0.0,
        }
    }
}

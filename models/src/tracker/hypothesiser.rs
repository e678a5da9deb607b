//! The hypothesiser: how well each track, or an object never seen before, explains a detection.
//!
//! Likelihoods are densities of the detected offset on the detected table under the true observation
//! model (Gaussian offset noise of the simulator). A track explains a detection through its modes on
//! that table; tracks whose every mode there lies outside the gate are not hypotheses at all. An
//! unseen object is uniform over the table top, weighted by how many objects of that table no track
//! accounts for yet (the household puts a known number on each table); once the memory holds as many
//! objects as the simulator ever shows, every detection is of a known one.

use obm_world::House;
use obm_world::sim::HouseholdConfig;

use super::associator::Target;
use super::{Measurement, Track, TrackerParams};

/// One way of explaining a detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingleHypothesis {
    pub target: Target,
    /// Density of the detection under this explanation (not normalised over explanations).
    pub likelihood: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesiser {
    /// Variance of each reported offset coordinate.
    obs_var: f64,
    gate: f64,
    objects_per_table: f64,
    /// The most distinct objects the robot ever sees (no births beyond).
    max_objects: usize,
    /// Area of every table top, in house order.
    areas: Vec<f64>,
    /// Floor of the expected number of unseen objects on a table (teleports move counts around).
    min_unseen: f64,
}

impl Hypothesiser {
    pub fn household(house: &House, config: &HouseholdConfig, params: TrackerParams, slots: usize) -> Self {
        Hypothesiser {
            obs_var: config.offset_noise.powi(2) + config.camera.quantum.powi(2) / 12.0,
            gate: params.gate,
            objects_per_table: config.objects_per_table as f64,
            max_objects: config.max_objects_seen.min(slots),
            areas: house.tables.iter().map(|t| t.size[0] * t.size[1]).collect(),
            min_unseen: 0.05,
        }
    }

    pub fn obs_var(&self) -> f64 {
        self.obs_var
    }

    /// Every admissible explanation of `m`: the gated tracks, then (when allowed) a new object.
    pub fn hypothesise(&self, tracks: &[Track], m: &Measurement) -> Vec<SingleHypothesis> {
        let births = tracks.len() < self.max_objects;
        let mut out = self.tracks(tracks, m, self.gate);
        if births {
            let accounted: f64 = tracks.iter().map(|t| t.on_table(m.table)).sum();
            let unseen = (self.objects_per_table - accounted).max(self.min_unseen);
            out.push(SingleHypothesis { target: Target::New, likelihood: unseen / self.areas[m.table] });
        } else if out.is_empty() {
            // Every object is known, so the detection is one of them even if it fell outside every gate.
            out = self.tracks(tracks, m, f64::INFINITY);
        }
        out
    }

    fn tracks(&self, tracks: &[Track], m: &Measurement, gate: f64) -> Vec<SingleHypothesis> {
        let mut out = Vec::new();
        for (i, track) in tracks.iter().enumerate() {
            let mut likelihood = 0.0;
            let mut gated = false;
            for mode in track.modes.iter().filter(|mode| mode.table == m.table) {
                let s = mode.var + self.obs_var;
                let d2 = ((m.offset[0] - mode.mean[0]).powi(2) + (m.offset[1] - mode.mean[1]).powi(2)) / s;
                gated |= d2 <= gate;
                likelihood += mode.weight * (-0.5 * d2).exp() / (2.0 * std::f64::consts::PI * s);
            }
            if gated && likelihood > 0.0 {
                out.push(SingleHypothesis { target: Target::Track(i), likelihood });
            }
        }
        out
    }
}

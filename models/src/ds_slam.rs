//! A DS-SLAM-style semantic memory (Yu et al. 2018): landmarks per table and appearance, kept by
//! log-odds evidence, replaced when new evidence says they moved.
//!
//! DS-SLAM keeps a semantic map whose objects are confirmed by repeated, consistent detections (a
//! log-odds threshold) and checks moving consistency to drop what moved. The household detector gives
//! no class, so the appearance (the cloud's shape descriptor) plays the role of the semantic label. A
//! detection that matches a landmark of its table (near enough, same appearance) is a hit: the
//! landmark's evidence rises and it moves to the detection; one that matches none starts a new
//! landmark. Either way it contradicts the other landmarks of its table with the same appearance (that
//! object may no longer be where the map says): their evidence falls, below the threshold they are
//! mere candidates again, and below a floor they are removed.
//! There is no dynamics model and no reasoning across tables.

use obm_world::{House, Observation};

use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, pad_slots, shares};
use crate::segment::Segment;

/// The tuning. The defaults won a grid search on 200 training episodes of configuration A
/// (`cargo run --release -p obm-lab --example tune_baselines`, docs/results/tuning-A.txt); the
/// threshold only orders slots, so it does not change the paper's metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DsSlamParams {
    /// Largest distance for a detection to confirm a landmark (metres).
    pub gate: f64,
    pub shape_tolerance: f64,
    /// Log-odds added by a confirming detection and by a new one.
    pub hit: f64,
    /// Log-odds removed from a same-looking landmark of the table by a detection that does not confirm
    /// it (smaller than `hit`, so two look-alikes on one table both survive).
    pub miss: f64,
    /// Landmarks at or above this evidence are confirmed objects; below it, candidates.
    pub threshold: f64,
    /// Landmarks that fall below this are removed.
    pub floor: f64,
    pub ceiling: f64,
}

impl Default for DsSlamParams {
    fn default() -> Self {
        DsSlamParams {
            gate: 0.06,
            shape_tolerance: 0.02,
            hit: 0.85,
            miss: 0.4,
            threshold: 1.5,
            floor: 0.0,
            ceiling: 4.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Landmark {
    segment: Segment,
    log_odds: f64,
}

#[derive(Clone)]
pub struct DsSlam {
    house: House,
    params: DsSlamParams,
    landmarks: Vec<Landmark>,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl DsSlam {
    pub fn new(house: &House, params: DsSlamParams, slots: usize) -> DsSlam {
        DsSlam { house: house.clone(), params, landmarks: Vec::new(), slots, last: Vec::new() }
    }

    fn integrate(&mut self, s: Segment) {
        let p = self.params;
        let same_look = |l: &Landmark| l.segment.table == s.table && s.shape_distance(&l.segment) <= p.shape_tolerance;
        let distance = |l: &Landmark| (s.offset[0] - l.segment.offset[0]).hypot(s.offset[1] - l.segment.offset[1]);
        let hit = (0..self.landmarks.len())
            .filter(|&i| same_look(&self.landmarks[i]) && distance(&self.landmarks[i]) <= p.gate)
            .min_by(|&a, &b| distance(&self.landmarks[a]).total_cmp(&distance(&self.landmarks[b])));
        // Every same-looking landmark of the table the detection did not confirm is contradicted.
        for (i, l) in self.landmarks.iter_mut().enumerate() {
            if Some(i) != hit && same_look(l) {
                l.log_odds -= p.miss;
            }
        }
        if let Some(i) = hit {
            let l = &mut self.landmarks[i];
            l.log_odds = (l.log_odds + p.hit).min(p.ceiling);
            l.segment = Segment { descriptor: s.descriptor.or(l.segment.descriptor), ..s };
            self.landmarks.retain(|l| l.log_odds >= p.floor);
            return;
        }
        self.landmarks.retain(|l| l.log_odds >= p.floor);
        if self.landmarks.len() >= self.slots {
            // Full: the least supported landmark makes room.
            let weakest = (0..self.landmarks.len())
                .min_by(|&a, &b| self.landmarks[a].log_odds.total_cmp(&self.landmarks[b].log_odds))
                .expect("a full memory has landmarks");
            self.landmarks.remove(weakest);
        }
        self.landmarks.push(Landmark { segment: s, log_odds: p.hit });
    }
}

impl Estimator for DsSlam {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        if let Some(s) = Segment::of(obs, &self.house) {
            self.integrate(s);
        }
        let p = self.params;
        // Confirmed landmarks outrank every candidate; within each group, evidence orders them.
        let weights: Vec<f64> = self
            .landmarks
            .iter()
            .map(|l| {
                let belief = 1.0 / (1.0 + (-l.log_odds).exp());
                if l.log_odds >= p.threshold { 1.0 + belief } else { belief * 1e-3 }
            })
            .collect();
        let mut hypotheses: Vec<Hypothesis> = self
            .landmarks
            .iter()
            .zip(shares(&weights))
            .enumerate()
            .map(|(slot, (l, conf))| {
                Hypothesis::on_table(slot, conf, self.house.tables[l.segment.table].id, &self.house, l.segment.offset)
            })
            .collect();
        pad_slots(&mut hypotheses, self.slots, Some(&self.house));
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        "ds-slam"
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

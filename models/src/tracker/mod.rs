//! The classical data-association filters of the comparison, given the true household models.
//!
//! The split is Stone Soup's: a [`predictor`] moves every track's belief forward with the true class
//! dynamics, a [`hypothesiser`] scores each detection against each track (and against "an object not
//! seen before"), an [`associator`] decides which detection goes where, an [`updater`] folds the
//! detection into a track (a Kalman update per motion mode) and an [`initiator`] starts tracks. Tracks
//! are never deleted: this is a memory, not a short-lived tracker. [`Tracker`] puts them together; its
//! [`Association`] picks the filter: the maximum-likelihood data-association filter (`daf`, one
//! Hungarian assignment per scan) or the joint probabilistic one (`jpda`, every track updated by its
//! marginal association probability).
//!
//! A track is a mixture of [`Mode`]s: which of the configuration's three class motions the object
//! follows, its direction along each axis, its table and its offset with an isotropic variance. The
//! household never says which class it saw, so a new track starts with every class motion and
//! direction at its prior, and its detections tell them apart.
//!
//! [`constant_velocity`] holds the same two filters for the illustrative tracking task (linear-Gaussian
//! constant-velocity targets), built on the same associators.

pub mod associator;
pub mod constant_velocity;
pub mod hypothesiser;
pub mod initiator;
pub mod predictor;
pub mod updater;

use obm_world::sim::HouseholdConfig;
use obm_world::{House, Observation};

use crate::estimator::{
    Estimator, EstimatorError, Hypothesis, Step, by_table_id, most_likely_position, pad_slots, shares,
};
use associator::{Assignment, Target};
use hypothesiser::Hypothesiser;
use predictor::MotionModel;

/// A detection in the tracker's terms: the table's index in the house order and the offset on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub table: usize,
    pub offset: [f64; 2],
}

/// One motion hypothesis of a track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Probability of this mode within its track.
    pub weight: f64,
    /// Which of the configuration's classes (and so motion, radius and teleport habit) it assumes.
    pub class: usize,
    /// Table index in the house order.
    pub table: usize,
    pub mean: [f64; 2],
    /// Variance of each offset coordinate.
    pub var: f64,
    /// Signed velocity in the table frame (units/s), after every bounce so far.
    pub velocity: [f64; 2],
}

/// One remembered object.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub modes: Vec<Mode>,
    /// Detections associated so far (expected count under JPDA): the track's confidence.
    pub detections: f64,
}

impl Track {
    /// The probability of each table, in house order.
    pub fn table_probs(&self, tables: usize) -> Vec<f64> {
        let mut p = vec![0.0; tables];
        for m in &self.modes {
            p[m.table] += m.weight;
        }
        shares(&p)
    }

    /// The mean offset of the modes on `table`.
    pub fn offset_on(&self, table: usize) -> [f64; 2] {
        let (mut w, mut x, mut y) = (0.0, 0.0, 0.0);
        for m in self.modes.iter().filter(|m| m.table == table) {
            w += m.weight;
            x += m.weight * m.mean[0];
            y += m.weight * m.mean[1];
        }
        if w > 0.0 { [x / w, y / w] } else { [0.0; 2] }
    }

    /// The probability that the object is on `table`.
    pub fn on_table(&self, table: usize) -> f64 {
        self.modes.iter().filter(|m| m.table == table).map(|m| m.weight).sum()
    }
}

/// How detections are assigned to tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Association {
    /// Maximum-likelihood data-association filter: the single best assignment of the scan.
    MaximumLikelihood,
    /// Joint probabilistic data association: every plausible assignment, weighted.
    JointProbabilistic,
}

/// The parameters the paper leaves to the implementer. The defaults won a grid search on 200 training
/// episodes of configuration A (`cargo run --release -p obm-lab --example tune_baselines`,
/// docs/results/tuning-A.txt); the gate barely matters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerParams {
    /// Growth of each offset coordinate's variance per dynamics step: what collisions (objects stop)
    /// and an unknown footprint radius add to the deterministic class motion.
    pub process_noise: f64,
    /// Largest squared Mahalanobis distance at which a track may explain a detection.
    pub gate: f64,
    /// Modes below this weight (relative to the track's heaviest) are dropped after each step.
    pub prune: f64,
}

impl Default for TrackerParams {
    fn default() -> Self {
        TrackerParams { process_noise: 1e-4, gate: 16.0, prune: 1e-4 }
    }
}

/// A data-association filter over one household: the `daf` and `jpda` estimators.
#[derive(Clone)]
pub struct Tracker {
    name: &'static str,
    association: Association,
    model: MotionModel,
    hypothesiser: Hypothesiser,
    tracks: Vec<Track>,
    /// Time of the tracks' belief (the last observation's `t`).
    time: Option<u64>,
    house: House,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl Tracker {
    /// A tracker with the true models of the simulated household `config` over `house`.
    pub fn household(
        association: Association,
        house: &House,
        config: &HouseholdConfig,
        params: TrackerParams,
        slots: usize,
    ) -> Tracker {
        let model = MotionModel::household(house, config, params);
        let hypothesiser = Hypothesiser::household(house, config, params, slots);
        let name = match association {
            Association::MaximumLikelihood => "daf",
            Association::JointProbabilistic => "jpda",
        };
        Tracker {
            name,
            association,
            model,
            hypothesiser,
            tracks: Vec::new(),
            time: None,
            house: house.clone(),
            slots,
            last: Vec::new(),
        }
    }

    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    fn measurement(&self, obs: &Observation) -> Option<Measurement> {
        let d = obs.detection()?;
        Some(Measurement { table: self.house.table_index(d.table)?, offset: d.offset })
    }

    /// Folds one scan of detections into the tracks.
    fn update(&mut self, scan: &[Measurement]) {
        let hypotheses: Vec<_> = scan.iter().map(|m| self.hypothesiser.hypothesise(&self.tracks, m)).collect();
        match self.association {
            Association::MaximumLikelihood => {
                for (m, assignment) in scan.iter().zip(associator::most_likely(&hypotheses, self.tracks.len())) {
                    match assignment {
                        Assignment { target: Target::Track(i), .. } => {
                            let track = &mut self.tracks[i];
                            track.modes = updater::update(&track.modes, m, self.hypothesiser.obs_var());
                            track.detections += 1.0;
                        }
                        Assignment { target: Target::New, probability } if probability > 0.0 => self.initiate(m),
                        // Nothing can explain the detection: it is left out (see `most_likely`).
                        Assignment { target: Target::New, .. } => {}
                    }
                }
            }
            Association::JointProbabilistic => {
                let marginals = associator::joint_probabilities(&hypotheses, self.tracks.len());
                for (m, weights) in scan.iter().zip(marginals) {
                    let mut births = 0.0;
                    for a in weights {
                        match a.target {
                            Target::Track(i) => {
                                let track = &mut self.tracks[i];
                                track.modes = updater::mix(
                                    &track.modes,
                                    &updater::update(&track.modes, m, self.hypothesiser.obs_var()),
                                    a.probability,
                                );
                                track.detections += a.probability;
                            }
                            Target::New => births = a.probability,
                        }
                    }
                    // A track exists or not: the new object is believed in when that is the most
                    // probable reading of the detection.
                    if births > 0.5 {
                        self.initiate(m);
                    }
                }
            }
        }
        for track in &mut self.tracks {
            predictor::prune(&mut track.modes, self.model.params().prune);
        }
    }

    fn initiate(&mut self, m: &Measurement) {
        if self.tracks.len() < self.slots {
            self.tracks.push(initiator::initiate(&self.model, m, self.hypothesiser.obs_var()));
        }
    }

    fn current_hypotheses(&self) -> Vec<Hypothesis> {
        let tables = self.house.tables.len();
        let confidence = shares(&self.tracks.iter().map(|t| t.detections).collect::<Vec<_>>());
        let mut out: Vec<Hypothesis> = self
            .tracks
            .iter()
            .zip(confidence)
            .enumerate()
            .map(|(slot, (track, confidence))| {
                let table_probs = by_table_id(&self.house, &track.table_probs(tables));
                // (A track whose modes carry no weight has no most likely table: the first one.)
                let table = most_likely_position(&self.house, &table_probs).unwrap_or(0);
                let offset = track.offset_on(table);
                Hypothesis { slot, confidence, offset, table_probs, class_probs: vec![] }
            })
            .collect();
        pad_slots(&mut out, self.slots, Some(&self.house));
        out
    }
}

impl Estimator for Tracker {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        let t = obs.t();
        let elapsed = self.time.map_or(0, |last| t.saturating_sub(last));
        for track in &mut self.tracks {
            track.modes = self.model.predict(&track.modes, elapsed);
        }
        self.time = Some(t);
        if let Some(m) = self.measurement(obs) {
            self.update(&[m]);
        }
        self.last = self.current_hypotheses();
        Ok(Step::unattended(self.last.clone()))
    }

    fn name(&self) -> &str {
        self.name
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

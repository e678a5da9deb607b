//! The tracking task's filters with the true models: constant-velocity Kalman tracks with Stone Soup's
//! process noise, position observations with the task's noise, and the same associators as the
//! household filters (Hungarian maximum likelihood, or JPDA).
//!
//! The true observation model says each step shows one of the task's objects, uniformly at random: a
//! detection is track i with weight (1 / objects) N(z; prediction_i, S_i), or one of the objects not yet
//! tracked with weight (untracked / objects) N(z; 0, prior + R). The two axes are independent under the
//! model, so each track is two 2x2 Kalman filters.

use obm_world::Observation;
use obm_world::sim::TrackingConfig;

use super::Association;
use super::associator::{self, Target};
use super::hypothesiser::SingleHypothesis;
use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, pad_slots, shares};

/// One axis of a track: mean [position, velocity] and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    mean: [f64; 2],
    cov: [[f64; 2]; 2],
}

impl Axis {
    fn predict(&mut self, q: f64) {
        let [x, v] = self.mean;
        self.mean = [x + v, v];
        let [[a, b], [_, d]] = self.cov;
        // F P F^T + Q with F = [[1, 1], [0, 1]] and Stone Soup's Q = q [[1/3, 1/2], [1/2, 1]].
        let p00 = a + 2.0 * b + d + q / 3.0;
        let p01 = b + d + q / 2.0;
        let p11 = d + q;
        self.cov = [[p00, p01], [p01, p11]];
    }

    /// Innovation variance of a position observation with noise variance `r`.
    fn innovation(&self, r: f64) -> f64 {
        self.cov[0][0] + r
    }

    fn update(&mut self, z: f64, r: f64) {
        let s = self.innovation(r);
        let k = [self.cov[0][0] / s, self.cov[1][0] / s];
        let y = z - self.mean[0];
        self.mean = [self.mean[0] + k[0] * y, self.mean[1] + k[1] * y];
        let [[a, b], [_, d]] = self.cov;
        self.cov = [[(1.0 - k[0]) * a, (1.0 - k[0]) * b], [(1.0 - k[0]) * b, d - k[1] * b]];
    }

    /// The mixture of `self` (weight `w`) and `other` (weight 1 - w), moment-matched.
    fn mix(&self, other: &Axis, w: f64) -> Axis {
        let mean = [0, 1].map(|i| w * self.mean[i] + (1.0 - w) * other.mean[i]);
        let spread = |a: &Axis, i: usize, j: usize| a.cov[i][j] + (a.mean[i] - mean[i]) * (a.mean[j] - mean[j]);
        let cov = [0, 1].map(|i| [0, 1].map(|j| w * spread(self, i, j) + (1.0 - w) * spread(other, i, j)));
        Axis { mean, cov }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct CvTrack {
    axes: [Axis; 2],
    detections: f64,
}

fn gaussian2(d: [f64; 2], var: [f64; 2]) -> f64 {
    (-0.5 * (d[0] * d[0] / var[0] + d[1] * d[1] / var[1])).exp()
        / (2.0 * std::f64::consts::PI * (var[0] * var[1]).sqrt())
}

/// A tracker of the tracking task: `daf` or `jpda` with the true models.
#[derive(Clone)]
pub struct ConstantVelocityTracker {
    association: Association,
    config: TrackingConfig,
    tracks: Vec<CvTrack>,
    time: Option<u64>,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl ConstantVelocityTracker {
    pub fn new(association: Association, config: TrackingConfig, slots: usize) -> Self {
        ConstantVelocityTracker { association, config, tracks: Vec::new(), time: None, slots, last: Vec::new() }
    }

    fn r(&self) -> f64 {
        self.config.observation_sigma.powi(2)
    }

    fn association_hypotheses(&self, z: [f64; 2]) -> Vec<SingleHypothesis> {
        let objects = self.config.objects as f64;
        let r = self.r();
        let mut out: Vec<SingleHypothesis> = self
            .tracks
            .iter()
            .enumerate()
            .map(|(i, t)| SingleHypothesis {
                target: Target::Track(i),
                likelihood: gaussian2(
                    [z[0] - t.axes[0].mean[0], z[1] - t.axes[1].mean[0]],
                    [t.axes[0].innovation(r), t.axes[1].innovation(r)],
                ) / objects,
            })
            .collect();
        let untracked = self.config.objects.saturating_sub(self.tracks.len()) as f64;
        if untracked > 0.0 && self.tracks.len() < self.slots {
            // An object never seen has drifted too, but its velocity prior is tiny next to its position's.
            let prior = self.config.position_sigma.powi(2) + r;
            out.push(SingleHypothesis {
                target: Target::New,
                likelihood: untracked / objects * gaussian2(z, [prior; 2]),
            });
        }
        out
    }

    fn birth(&mut self, z: [f64; 2]) {
        let r = self.r();
        let v = self.config.velocity_sigma.powi(2);
        let axis = |x: f64| Axis { mean: [x, 0.0], cov: [[r, 0.0], [0.0, v]] };
        self.tracks.push(CvTrack { axes: [axis(z[0]), axis(z[1])], detections: 1.0 });
    }

    fn updated(&self, i: usize, z: [f64; 2]) -> [Axis; 2] {
        let mut axes = self.tracks[i].axes;
        for (a, zi) in axes.iter_mut().zip(z) {
            a.update(zi, self.r());
        }
        axes
    }
}

impl Estimator for ConstantVelocityTracker {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        let t = obs.t();
        let elapsed = self.time.map_or(0, |last| t.saturating_sub(last));
        for _ in 0..elapsed {
            for track in &mut self.tracks {
                for a in &mut track.axes {
                    a.predict(self.config.process_noise);
                }
            }
        }
        self.time = Some(t);
        if let Observation::Vector { value, .. } = obs
            && value.len() >= 2
        {
            let z = [value[0], value[1]];
            let hyps = vec![self.association_hypotheses(z)];
            match self.association {
                Association::MaximumLikelihood => match associator::most_likely(&hyps, self.tracks.len())[0] {
                    a if a.probability == 0.0 => {}
                    a => match a.target {
                        Target::Track(i) => {
                            self.tracks[i].axes = self.updated(i, z);
                            self.tracks[i].detections += 1.0;
                        }
                        Target::New => self.birth(z),
                    },
                },
                Association::JointProbabilistic => {
                    let marginals = associator::joint_probabilities(&hyps, self.tracks.len());
                    let mut new = 0.0;
                    for a in &marginals[0] {
                        match a.target {
                            Target::Track(i) => {
                                let up = self.updated(i, z);
                                let track = &mut self.tracks[i];
                                for (axis, u) in track.axes.iter_mut().zip(up) {
                                    *axis = u.mix(axis, a.probability);
                                }
                                track.detections += a.probability;
                            }
                            Target::New => new = a.probability,
                        }
                    }
                    if new > 0.5 {
                        self.birth(z);
                    }
                }
            }
        }
        let confidence = shares(&self.tracks.iter().map(|t| t.detections).collect::<Vec<_>>());
        let mut hypotheses: Vec<Hypothesis> = self
            .tracks
            .iter()
            .zip(confidence)
            .enumerate()
            .map(|(slot, (t, confidence))| Hypothesis::point(slot, confidence, [t.axes[0].mean[0], t.axes[1].mean[0]]))
            .collect();
        pad_slots(&mut hypotheses, self.slots, None);
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        match self.association {
            Association::MaximumLikelihood => "daf",
            Association::JointProbabilistic => "jpda",
        }
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kalman_track_learns_a_constant_velocity() {
        let config = TrackingConfig { observation_sigma: 0.01, ..TrackingConfig::default() };
        let mut tracker = ConstantVelocityTracker::new(Association::MaximumLikelihood, config, 10);
        for t in 0..20u64 {
            tracker.observe(&Observation::Vector { t, value: vec![0.05 * t as f64, -0.02 * t as f64] }).unwrap();
        }
        assert_eq!(tracker.tracks.len(), 1);
        let v = [tracker.tracks[0].axes[0].mean[1], tracker.tracks[0].axes[1].mean[1]];
        assert!((v[0] - 0.05).abs() < 0.005 && (v[1] + 0.02).abs() < 0.005, "{v:?}");
    }

    #[test]
    fn mixing_keeps_the_spread_of_both_components() {
        let a = Axis { mean: [0.0, 0.0], cov: [[1.0, 0.0], [0.0, 1.0]] };
        let b = Axis { mean: [2.0, 0.0], cov: [[1.0, 0.0], [0.0, 1.0]] };
        let m = a.mix(&b, 0.5);
        assert!((m.mean[0] - 1.0).abs() < 1e-12);
        assert!((m.cov[0][0] - 2.0).abs() < 1e-12);
        assert!((m.cov[1][1] - 1.0).abs() < 1e-12);
    }
}

//! The illustrative vector tasks (clustering, tracking): the error to the nearest confident slot
//! and the matched errors.

use obm_world::episode::{Episode, TruthEntry};
use serde::{Deserialize, Serialize};

use super::matching::*;
use crate::estimator::{Estimator, EstimatorError, Hypothesis};

/// Runs `estimator` (fresh per episode) over vector-task episodes and reports the errors at `steps`.
pub fn evaluate_vector<E: Estimator>(
    episodes: &[Episode],
    steps: &[usize],
    mut make: impl FnMut(&Episode) -> E,
) -> Result<VectorReport, EstimatorError> {
    let mut report = VectorReport::new(steps);
    for ep in episodes {
        let mut est = make(ep);
        for (t, step) in ep.steps.iter().enumerate() {
            let out = est.observe(&step.obs)?;
            report.add(t + 1, &out.hypotheses, &step.truth);
        }
        report.episodes += 1;
    }
    Ok(report)
}

/// The errors of one step of a vector task (clustering, tracking), over the J most confident slots
/// (J = the number of true points so far).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VectorScore {
    pub points: usize,
    /// Sum over true points of the distance to the nearest used slot (the paper's clustering error).
    pub nearest_sum: f64,
    /// Sum of distances under the best one-to-one assignment (Hungarian).
    pub matched_sum: f64,
    /// Sum of squared distances under the same assignment (tracking MSE).
    pub matched_sq_sum: f64,
}

pub fn vector_score(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> VectorScore {
    let points: Vec<[f64; 2]> = truth
        .iter()
        .filter_map(|t| match t {
            TruthEntry::Vector { value, .. } if value.len() >= 2 => Some([value[0], value[1]]),
            _ => None,
        })
        .collect();
    let used = most_confident(hypotheses, points.len());
    let dist = |p: &[f64; 2], h: &Hypothesis| offset_distance(*p, h.offset);
    let mut score = VectorScore { points: points.len(), nearest_sum: 0.0, matched_sum: 0.0, matched_sq_sum: 0.0 };
    if points.is_empty() || used.is_empty() {
        return score;
    }
    for p in &points {
        score.nearest_sum += used.iter().map(|h| dist(p, h)).fold(f64::INFINITY, f64::min);
    }
    let (_, assignment) = assign_min(points.len(), used.len(), |i, j| dist(&points[i], used[j]));
    for (i, k) in assignment.iter().enumerate().filter_map(|(i, k)| Some((i, (*k)?))) {
        let d = dist(&points[i], used[k]);
        score.matched_sum += d;
        score.matched_sq_sum += d * d;
    }
    score
}

/// A mean per point over episodes, with its standard error across episodes.
///
/// Each episode adds the sum of its points' errors and its point count; the mean is the ratio of the
/// totals. The points of one episode share its hard moments (two tracks crossing, a component the
/// memory missed), so they are not independent: the standard error treats episodes as the samples
/// (the linearised standard error of a ratio estimator). Tracking's matched MSE is heavy-tailed in
/// this way: on 256 episodes its value at 40 observations ranged over .16-.33 between seeds for the
/// same weights.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMean {
    episodes: usize,
    points: f64,
    sum: f64,
    /// Sums of squares and cross products of the per-episode (sum, points) pairs.
    sum_sq: f64,
    sum_points: f64,
    points_sq: f64,
}

impl EpisodeMean {
    /// Adds one episode: the sum of its errors over `points` points.
    pub fn add(&mut self, sum: f64, points: usize) {
        let n = points as f64;
        self.episodes += 1;
        self.points += n;
        self.sum += sum;
        self.sum_sq += sum * sum;
        self.sum_points += sum * n;
        self.points_sq += n * n;
    }

    pub fn merge(&mut self, other: &EpisodeMean) {
        self.episodes += other.episodes;
        self.points += other.points;
        self.sum += other.sum;
        self.sum_sq += other.sum_sq;
        self.sum_points += other.sum_points;
        self.points_sq += other.points_sq;
    }

    /// The mean per point (0 without points).
    pub fn mean(&self) -> f64 {
        if self.points > 0.0 { self.sum / self.points } else { 0.0 }
    }

    /// The standard error of [`Self::mean`] across episodes (0 with fewer than two episodes).
    pub fn standard_error(&self) -> f64 {
        if self.episodes < 2 || self.points <= 0.0 {
            return 0.0;
        }
        let r = self.mean();
        // The sum over episodes of (sum_i - r points_i)^2, expanded.
        let residual = (self.sum_sq - 2.0 * r * self.sum_points + r * r * self.points_sq).max(0.0);
        let m = self.episodes as f64;
        (residual * m / (m - 1.0)).sqrt() / self.points
    }
}

/// The three error measures of a vector task at one observation count.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct VectorRow {
    pub observations: usize,
    /// The paper's clustering error: distance to the nearest of the most confident slots.
    pub nearest: EpisodeMean,
    /// Distance under the one-to-one (Hungarian) assignment.
    pub matched: EpisodeMean,
    /// Squared distance under the same assignment (tracking's MSE).
    pub matched_sq: EpisodeMean,
}

/// Vector-task errors at chosen observation counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VectorReport {
    pub episodes: usize,
    pub at: Vec<VectorRow>,
}

impl VectorReport {
    pub fn new(steps: &[usize]) -> Self {
        VectorReport {
            episodes: 0,
            at: steps.iter().map(|&observations| VectorRow { observations, ..VectorRow::default() }).collect(),
        }
    }

    /// Scores one episode after `count` observations (call once per episode and count).
    pub fn add(&mut self, count: usize, hypotheses: &[Hypothesis], truth: &[TruthEntry]) {
        if let Some(row) = self.at.iter_mut().find(|r| r.observations == count) {
            let s = vector_score(hypotheses, truth);
            row.nearest.add(s.nearest_sum, s.points);
            row.matched.add(s.matched_sum, s.points);
            row.matched_sq.add(s.matched_sq_sum, s.points);
        }
    }

    pub fn merge(mut self, other: &VectorReport) -> VectorReport {
        self.episodes += other.episodes;
        for (a, b) in self.at.iter_mut().zip(&other.at) {
            a.nearest.merge(&b.nearest);
            a.matched.merge(&b.matched);
            a.matched_sq.merge(&b.matched_sq);
        }
        self
    }

    /// (nearest-slot error, Hungarian-matched error, matched MSE) at `steps` observations.
    pub fn errors(&self, steps: usize) -> Option<(f64, f64, f64)> {
        let r = self.at.iter().find(|r| r.observations == steps)?;
        Some((r.nearest.mean(), r.matched.mean(), r.matched_sq.mean()))
    }

    /// The figures a run's JSON holds at each of `steps` observation counts (0 where the report has
    /// no row: a count past every episode's end).
    pub fn figures(&self, steps: &[usize]) -> VectorFigures {
        let by = |measure: &dyn Fn(usize) -> Option<(f64, f64, f64)>, pick: fn((f64, f64, f64)) -> f64| {
            steps.iter().map(|&s| (s, pick(measure(s).unwrap_or_default()))).collect()
        };
        let (mean, se) = (|s| self.errors(s), |s| self.standard_errors(s));
        VectorFigures {
            episodes: self.episodes,
            error: by(&mean, |e| e.0),
            matched_error: by(&mean, |e| e.1),
            matched_mse: by(&mean, |e| e.2),
            standard_error: VectorErrors {
                error: by(&se, |e| e.0),
                matched_error: by(&se, |e| e.1),
                matched_mse: by(&se, |e| e.2),
            },
        }
    }

    /// The standard errors across episodes of [`Self::errors`].
    pub fn standard_errors(&self, steps: usize) -> Option<(f64, f64, f64)> {
        let r = self.at.iter().find(|r| r.observations == steps)?;
        Some((r.nearest.standard_error(), r.matched.standard_error(), r.matched_sq.standard_error()))
    }
}

/// What `obm eval --task clustering|tracking --json` writes for one method (beside what ran): each
/// error by observation count, and their standard errors across episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VectorFigures {
    pub episodes: usize,
    pub error: super::ByStep,
    pub matched_error: super::ByStep,
    pub matched_mse: super::ByStep,
    pub standard_error: VectorErrors,
}

/// The three vector errors by observation count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VectorErrors {
    pub error: super::ByStep,
    pub matched_error: super::ByStep,
    pub matched_mse: super::ByStep,
}

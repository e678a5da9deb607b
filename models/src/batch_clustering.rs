//! The clustering task's batch references: k-means++ and a Gaussian mixture over every point so far.
//!
//! Not online filters: after each observation they recluster all points seen so far from scratch, with
//! the true number of components seen so far as k (the paper's K-means++ and GMM rows). Both come from
//! `linfa-clustering` (k-means++ initialisation, ten restarts; a full-covariance mixture initialised by
//! k-means, three restarts). A mixture that cannot be fitted (too few points for its covariances) falls
//! back to the k-means answer for that step. Each component is a slot: its mean's first two coordinates
//! (the Noise variant's distractor dimensions are clustered but not scored), its weight the confidence.

use linfa::DatasetBase;
use linfa::traits::{Fit, Predict};
use linfa_clustering::{GaussianMixtureModel, KMeans};
use ndarray::{Array2, Axis};
use obm_world::Observation;

use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, pad_slots};

/// Which batch method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BatchKind {
    KMeans,
    GaussianMixture,
}

#[derive(Clone)]
pub struct BatchClustering {
    kind: BatchKind,
    /// The true number of components seen after each observation.
    counts: Vec<usize>,
    points: Vec<Vec<f64>>,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl BatchClustering {
    pub fn new(kind: BatchKind, counts: Vec<usize>, slots: usize) -> Self {
        BatchClustering { kind, counts, points: Vec::new(), slots, last: Vec::new() }
    }

    /// (mean, weight) of each cluster of the points so far.
    fn clusters(&self, k: usize) -> Vec<(Vec<f64>, f64)> {
        let n = self.points.len();
        let d = self.points[0].len();
        let data = Array2::from_shape_fn((n, d), |(i, j)| self.points[i][j]);
        if k >= n {
            return self.points.iter().map(|p| (p.clone(), 1.0 / n as f64)).collect();
        }
        let kmeans = || -> Vec<(Vec<f64>, f64)> {
            let dataset = DatasetBase::from(data.clone());
            let Ok(model) = KMeans::params(k).n_runs(10).tolerance(1e-6).fit(&dataset) else {
                return self.points.iter().take(k).map(|p| (p.clone(), 1.0 / k as f64)).collect();
            };
            let labels = model.predict(&data);
            model
                .centroids()
                .axis_iter(Axis(0))
                .enumerate()
                .map(|(c, mean)| (mean.to_vec(), labels.iter().filter(|&&l| l == c).count() as f64 / n as f64))
                .collect()
        };
        match self.kind {
            BatchKind::KMeans => kmeans(),
            BatchKind::GaussianMixture => {
                let dataset = DatasetBase::from(data.clone());
                match GaussianMixtureModel::params(k).n_runs(3).tolerance(1e-4).reg_covariance(1e-4).fit(&dataset) {
                    Ok(gmm) => gmm
                        .means()
                        .axis_iter(Axis(0))
                        .zip(gmm.weights().iter())
                        .map(|(mean, &w)| (mean.to_vec(), w))
                        .collect(),
                    Err(_) => kmeans(),
                }
            }
        }
    }
}

impl Estimator for BatchClustering {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        if let Observation::Vector { value, .. } = obs {
            self.points.push(value.clone());
        }
        let step = self.points.len().saturating_sub(1);
        let k = self.counts.get(step).copied().unwrap_or(1).clamp(1, self.slots);
        let clusters = if self.points.is_empty() { Vec::new() } else { self.clusters(k) };
        let mut hypotheses: Vec<Hypothesis> = clusters
            .into_iter()
            .take(self.slots)
            .enumerate()
            .map(|(slot, (mean, weight))| {
                Hypothesis::point(slot, weight, [mean[0], mean.get(1).copied().unwrap_or(0.0)])
            })
            .collect();
        pad_slots(&mut hypotheses, self.slots, None);
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        match self.kind {
            BatchKind::KMeans => "k-means++",
            BatchKind::GaussianMixture => "gmm",
        }
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::vector_score;
    use obm_world::episode::{Split, TruthEntry};
    use obm_world::sim::{ClusteringConfig, ClusteringVariant};

    #[test]
    fn both_references_find_well_separated_components() {
        let mut config = ClusteringConfig::new(ClusteringVariant::Normal);
        config.steps = 60;
        for kind in [BatchKind::KMeans, BatchKind::GaussianMixture] {
            let mut error = 0.0;
            for i in 0..6 {
                let ep = obm_world::sim::clustering::generate(&config, Split::Test, 4, i);
                let counts = ep
                    .steps
                    .iter()
                    .map(|s| s.truth.iter().filter(|t| matches!(t, TruthEntry::Vector { .. })).count())
                    .collect();
                let mut est = BatchClustering::new(kind, counts, 10);
                let last = ep.steps.iter().map(|s| est.observe(&s.obs).unwrap()).last().unwrap();
                let truth = &ep.steps.last().unwrap().truth;
                error += vector_score(&last.hypotheses, truth).nearest_sum / truth.len() as f64;
            }
            // The paper's K-means++ and GMM: about .10 after 30 observations; 60 points here.
            assert!(error / 6.0 < 0.2, "{kind:?}: mean error {}", error / 6.0);
        }
    }
}

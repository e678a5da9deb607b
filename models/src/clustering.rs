//! The clustering baseline of the paper: batch k-means over every detection so far, on (table, offset),
//! with the true number of objects seen so far as k.
//!
//! A detection becomes the point (one-hot table, offset); tables are a unit apart in that space while
//! offsets span 0.3, so clusters never straddle tables unless k forces it. k-means (k-means++
//! initialisation, ten restarts, `linfa-clustering`) is rerun from scratch after every detection: the
//! method has no notion of time, which is exactly what the comparison shows. Each cluster is a slot:
//! its table distribution is the share of its members on each table, its offset the mean of its
//! members on the most common table, its confidence its share of the detections.

use linfa::DatasetBase;
use linfa::traits::{Fit, Predict};
use linfa_clustering::KMeans;
use ndarray::Array2;
use obm_world::{House, Observation};

use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, by_table_id, most_likely_position, pad_slots};
use crate::segment::Segment;

#[derive(Clone)]
pub struct Clustering {
    house: House,
    slots: usize,
    /// The true number of objects seen after each observation (the baseline's privileged input).
    object_counts: Vec<usize>,
    segments: Vec<Segment>,
    step: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl Clustering {
    /// `object_counts[t]`: how many distinct objects the episode has shown after observation t.
    pub fn new(house: &House, object_counts: Vec<usize>, slots: usize) -> Clustering {
        Clustering { house: house.clone(), slots, object_counts, segments: Vec::new(), step: 0, last: Vec::new() }
    }

    fn clusters(&self, k: usize) -> Vec<Hypothesis> {
        let tables = self.house.tables.len();
        let n = self.segments.len();
        let mut features = Array2::<f64>::zeros((n, tables + 2));
        for (i, s) in self.segments.iter().enumerate() {
            features[(i, s.table)] = 1.0;
            features[(i, tables)] = s.offset[0];
            features[(i, tables + 1)] = s.offset[1];
        }
        let labels: Vec<usize> = if k >= n {
            (0..n).collect()
        } else {
            let data = DatasetBase::from(features.clone());
            match KMeans::params(k).n_runs(10).max_n_iterations(100).tolerance(1e-6).fit(&data) {
                Ok(model) => model.predict(&features).to_vec(),
                // k-means only fails on degenerate input (fewer distinct points than k): one per point.
                Err(_) => (0..n).collect(),
            }
        };
        let k = labels.iter().copied().max().map_or(0, |m| m + 1);
        (0..k)
            .filter_map(|c| {
                let members: Vec<&Segment> =
                    self.segments.iter().zip(&labels).filter(|(_, l)| **l == c).map(|(s, _)| s).collect();
                if members.is_empty() {
                    return None;
                }
                let mut by_position = vec![0.0; tables];
                for s in &members {
                    by_position[s.table] += 1.0 / members.len() as f64;
                }
                let table_probs = by_table_id(&self.house, &by_position);
                let table = most_likely_position(&self.house, &table_probs).expect("members lie on the house's tables");
                let on: Vec<_> = members.iter().filter(|s| s.table == table).collect();
                let offset = [
                    on.iter().map(|s| s.offset[0]).sum::<f64>() / on.len() as f64,
                    on.iter().map(|s| s.offset[1]).sum::<f64>() / on.len() as f64,
                ];
                Some(Hypothesis {
                    slot: 0,
                    confidence: members.len() as f64 / n as f64,
                    table_probs,
                    offset,
                    class_probs: vec![],
                })
            })
            .collect()
    }
}

impl Estimator for Clustering {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        if let Some(s) = Segment::of(obs, &self.house) {
            self.segments.push(s);
        }
        let k = self.object_counts.get(self.step).copied().unwrap_or(0).min(self.slots);
        self.step += 1;
        let mut hypotheses = if k == 0 || self.segments.is_empty() { Vec::new() } else { self.clusters(k) };
        hypotheses.truncate(self.slots);
        for (slot, h) in hypotheses.iter_mut().enumerate() {
            h.slot = slot;
        }
        pad_slots(&mut hypotheses, self.slots, Some(&self.house));
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        "clustering"
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

//! STRANDS-style spatio-temporal clustering (Hawes et al. 2017; Ambrus et al. 2015), per table.
//!
//! The STRANDS robots segment each observation of a place and cluster the segments over time into
//! static and dynamic objects; dynamic clusters may vanish from one place and reappear at another. Here
//! each table is a place. A detection joins the cluster on its table that is near enough, where "near"
//! widens with the time since the cluster was last seen (objects drift between visits) up to the whole
//! table; failing that, it is a cluster that has disappeared from its own table (its table was looked
//! at since and showed something else, or it has not been seen for a while) and whose shape matches:
//! the object moved; failing that, it starts a new cluster. There is no motion model: a cluster sits
//! where it was last seen.

use obm_world::{House, Observation};

use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step, pad_slots, shares};
use crate::segment::Segment;

/// The tuning of the clustering. The defaults won a grid search on 200 training episodes of
/// configuration A (`cargo run --release -p obm-lab --example tune_baselines`,
/// docs/results/tuning-A.txt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrandsParams {
    /// Association radius for a cluster seen at the previous observation (metres).
    pub radius: f64,
    /// How much the radius widens per observation since the cluster was last seen.
    pub widening: f64,
    pub max_radius: f64,
    /// Largest shape-descriptor distance for the same object (metres).
    pub shape_tolerance: f64,
    /// A cluster unseen for this many observations counts as disappeared even if its table was not
    /// looked at.
    pub window: u64,
}

impl Default for StrandsParams {
    fn default() -> Self {
        StrandsParams { radius: 0.03, widening: 0.012, max_radius: 0.3, shape_tolerance: 0.01, window: 20 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Cluster {
    segment: Segment,
    last_seen: u64,
    observations: usize,
    /// Looks at its table since it was last seen that found another object there.
    missed: usize,
}

#[derive(Clone)]
pub struct Strands {
    house: House,
    params: StrandsParams,
    clusters: Vec<Cluster>,
    slots: usize,
    /// The hypotheses after the last observation ([`Estimator::hypotheses`]).
    last: Vec<Hypothesis>,
}

impl Strands {
    pub fn new(house: &House, params: StrandsParams, slots: usize) -> Strands {
        Strands { house: house.clone(), params, clusters: Vec::new(), slots, last: Vec::new() }
    }

    /// The cluster a segment seen at `t` belongs to, if any.
    fn associate(&self, s: &Segment, t: u64) -> Option<usize> {
        let p = &self.params;
        let score = |c: &Cluster| -> Option<f64> {
            let shape = s.shape_distance(&c.segment);
            if shape > p.shape_tolerance {
                return None;
            }
            let age = t.saturating_sub(c.last_seen) as f64;
            let radius = (p.radius + p.widening * age).min(p.max_radius);
            let d = (s.offset[0] - c.segment.offset[0]).hypot(s.offset[1] - c.segment.offset[1]);
            (d <= radius).then_some(d / radius + shape / p.shape_tolerance)
        };
        let best = |candidates: &mut dyn Iterator<Item = (usize, f64)>| {
            candidates.min_by(|a, b| a.1.total_cmp(&b.1)).map(|(i, _)| i)
        };
        let on_table = best(
            &mut self
                .clusters
                .iter()
                .enumerate()
                .filter(|(_, c)| c.segment.table == s.table)
                .filter_map(|(i, c)| score(c).map(|v| (i, v))),
        );
        on_table.or_else(|| {
            // A dynamic cluster reappearing: gone from its own table, same shape.
            best(&mut self.clusters.iter().enumerate().filter_map(|(i, c)| {
                let gone = c.missed > 0 || t.saturating_sub(c.last_seen) >= p.window;
                let shape = s.shape_distance(&c.segment);
                (c.segment.table != s.table && gone && shape <= p.shape_tolerance).then_some((i, shape))
            }))
        })
    }
}

impl Estimator for Strands {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        let t = obs.t();
        if let Some(s) = Segment::of(obs, &self.house) {
            let chosen = self.associate(&s, t).or_else(|| {
                (self.clusters.len() >= self.slots).then(|| {
                    // The memory is full: the most similar cluster, wherever it is.
                    let key = |c: &Cluster| s.shape_distance(&c.segment) + 0.1 * f64::from(c.segment.table != s.table);
                    (0..self.clusters.len()).min_by(|&a, &b| key(&self.clusters[a]).total_cmp(&key(&self.clusters[b])))
                })?
            });
            for (i, c) in self.clusters.iter_mut().enumerate() {
                if c.segment.table == s.table && Some(i) != chosen {
                    c.missed += 1;
                }
            }
            match chosen {
                Some(i) => {
                    let c = &mut self.clusters[i];
                    c.segment = Segment { descriptor: s.descriptor.or(c.segment.descriptor), ..s };
                    c.last_seen = t;
                    c.observations += 1;
                    c.missed = 0;
                }
                None => self.clusters.push(Cluster { segment: s, last_seen: t, observations: 1, missed: 0 }),
            }
        }
        let confidence = shares(&self.clusters.iter().map(|c| c.observations as f64).collect::<Vec<_>>());
        let mut hypotheses: Vec<Hypothesis> = self
            .clusters
            .iter()
            .zip(confidence)
            .enumerate()
            .map(|(slot, (c, conf))| {
                Hypothesis::on_table(slot, conf, self.house.tables[c.segment.table].id, &self.house, c.segment.offset)
            })
            .collect();
        pad_slots(&mut hypotheses, self.slots, Some(&self.house));
        self.last = hypotheses.clone();
        Ok(Step::unattended(hypotheses))
    }

    fn name(&self) -> &str {
        "strands"
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        &self.last
    }
}

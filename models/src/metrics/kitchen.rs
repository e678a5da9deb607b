//! The kitchen report: object accuracy and position error per look and per table.

use obm_world::episode::Episode;
use serde::{Deserialize, Serialize};

use super::matching::*;
use super::*;
use crate::estimator::{Estimator, EstimatorError, Hypothesis};

/// The kitchen scenario's measures (the paper's real-robot table): after the last observation of each
/// look (time step) and, at the end of the episode, per table the objects stand on: object (table)
/// accuracy and position error, with the household matching.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KitchenReport {
    pub episodes: usize,
    /// Index: look (time step) from 0; scored after its last observation.
    pub by_look: Vec<Tally>,
    /// After the episode's last observation, by the true table of each object.
    pub by_table: std::collections::BTreeMap<u32, Tally>,
}

impl KitchenReport {
    /// Scores one episode's steps: `steps[i]` is the memory after observation `i`.
    pub fn add_episode(&mut self, episode: &Episode, steps: &[Vec<Hypothesis>]) {
        for (i, (step, hypotheses)) in episode.steps.iter().zip(steps).enumerate() {
            let last_of_look = episode.steps.get(i + 1).is_none_or(|next| next.obs.t() != step.obs.t());
            if !last_of_look {
                continue;
            }
            let look = step.obs.t() as usize;
            if self.by_look.len() <= look {
                self.by_look.resize(look + 1, Tally::default());
            }
            let scene = Scene::new(hypotheses, &step.truth);
            let scores = scene.score();
            let tally = &mut self.by_look[look];
            tally.add(&scores);
            tally.scenes += 1;
            tally.gospa_sum += scene.gospa();
            if i + 1 == episode.steps.len() {
                for (s, object) in scores.iter().zip(&scene.objects) {
                    self.by_table.entry(object.table).or_default().add(std::slice::from_ref(s));
                }
            }
        }
        self.episodes += 1;
    }

    /// After the episode's last look.
    pub fn last(&self) -> Tally {
        self.by_look.last().copied().unwrap_or_default()
    }

    pub fn merge(mut self, other: &KitchenReport) -> KitchenReport {
        self.episodes += other.episodes;
        if self.by_look.len() < other.by_look.len() {
            self.by_look.resize(other.by_look.len(), Tally::default());
        }
        for (a, b) in self.by_look.iter_mut().zip(&other.by_look) {
            a.merge(b);
        }
        for (table, tally) in &other.by_table {
            self.by_table.entry(*table).or_default().merge(tally);
        }
        self
    }
}

/// Runs `estimator` (fresh per episode) over kitchen episodes.
pub fn evaluate_kitchen<E: Estimator>(
    episodes: &[Episode],
    mut make: impl FnMut(&Episode) -> E,
) -> Result<KitchenReport, EstimatorError> {
    let mut report = KitchenReport::default();
    for ep in episodes {
        let mut est = make(ep);
        let steps: Vec<Vec<Hypothesis>> =
            ep.steps.iter().map(|s| est.observe(&s.obs).map(|s| s.hypotheses)).collect::<Result<_, _>>()?;
        report.add_episode(ep, &steps);
    }
    Ok(report)
}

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
    /// The figures a run's JSON holds: the measures by look, and by table after the last look.
    pub fn figures(&self) -> KitchenFigures {
        let by_look = |f: fn(&Tally) -> f64| self.by_look.iter().map(f).collect();
        KitchenFigures {
            episodes: self.episodes,
            object_accuracy: by_look(Tally::table_accuracy),
            position_error: by_look(Tally::position_error),
            gospa: by_look(Tally::gospa),
            by_table: self.by_table.iter().map(|(table, t)| (*table, t.into())).collect(),
        }
    }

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

/// What `obm eval --task kitchen --json` writes for one method (beside what ran): each measure by
/// look (from the first), and by the true table after the episode's last look.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KitchenFigures {
    pub episodes: usize,
    pub object_accuracy: Vec<f64>,
    pub position_error: Vec<f64>,
    pub gospa: Vec<f64>,
    pub by_table: std::collections::BTreeMap<u32, KitchenTableFigures>,
}

/// The kitchen figures of the objects on one table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KitchenTableFigures {
    pub objects: usize,
    pub object_accuracy: f64,
    pub position_error: f64,
}

impl From<&Tally> for KitchenTableFigures {
    fn from(t: &Tally) -> Self {
        KitchenTableFigures {
            objects: t.objects,
            object_accuracy: t.table_accuracy(),
            position_error: t.position_error(),
        }
    }
}

//! Validation: a learned filter's metrics on held-out episodes, by batched inference without noise
//! (what training reports and what `obm eval` checks a checkpoint with).

use crate::Result;
use candle_core::Device;
use obm_world::episode::{Episode, Split};
use obm_world::sim::TaskSpec;

use super::estimator::step_of;
use super::train::TrainConfig;
use super::{BatchTensors, SlotFilter, TrainTask};
use crate::features::EpisodeBatch;
use crate::metrics::{HouseholdReport, KitchenReport, LastSeen, VectorReport};

/// What validation measured.
#[derive(Debug, Clone, PartialEq)]
pub enum Validation {
    Household(HouseholdReport),
    Vector(VectorReport),
    Kitchen(KitchenReport),
}

impl Validation {
    /// The figures to show and log, by name.
    pub fn figures(&self) -> Vec<(String, f64)> {
        match self {
            Validation::Household(r) => {
                let mut figures: Vec<(String, f64)> =
                    r.at.iter().map(|(s, t)| (format!("table_accuracy_{s}"), t.table_accuracy())).collect();
                // The same matched one to one (lab/NOTEBOOK.md point 2): what the paper's matching
                // cannot see, a second slot on one object.
                figures.extend(
                    r.at.iter().map(|(s, t)| (format!("table_accuracy_one_to_one_{s}"), t.table_accuracy_one_to_one())),
                );
                figures.extend(r.updated_slot_class_accuracy().map(|a| ("updated_slot_class_accuracy".into(), a)));
                figures.extend(r.updated_slot_table_accuracy().map(|a| ("updated_slot_table_accuracy".into(), a)));
                figures.extend(r.updated_slot_offset_error().map(|e| ("updated_slot_offset_error".into(), e)));
                figures
            }
            Validation::Kitchen(r) => {
                let last = r.last();
                vec![
                    ("object_accuracy".into(), last.table_accuracy()),
                    ("position_error".into(), last.position_error()),
                ]
            }
            Validation::Vector(r) => {
                r.at.iter()
                    .flat_map(|row| {
                        let n = row.observations;
                        let (nearest, matched, mse) = r.errors(n).unwrap_or_default();
                        [
                            (format!("error_{n}"), nearest),
                            (format!("matched_error_{n}"), matched),
                            (format!("matched_mse_{n}"), mse),
                        ]
                    })
                    .collect()
            }
        }
    }
}

/// Metrics of a model on episodes, batched inference without noise.
pub fn validate<M: SlotFilter>(net: &M, task: &TrainTask, episodes: &[Episode], device: &Device) -> Result<Validation> {
    let mut household = HouseholdReport::new();
    let mut vector = VectorReport::new(&task.report_steps());
    let mut kitchen = KitchenReport::default();
    for chunk in episodes.chunks(64) {
        let batch = EpisodeBatch::from_episodes(chunk, &net.dims())?;
        let tensors = BatchTensors::new(&batch, device)?;
        let outputs = net.unroll(&tensors, |_| None)?;
        for (b, ep) in chunk.iter().enumerate() {
            // The episode's own steps (a batch pads shorter episodes at the end).
            let full: Vec<crate::Step> =
                outputs.iter().take(ep.steps.len()).map(|out| step_of(out, b)).collect::<candle_core::Result<_>>()?;
            let steps: Vec<Vec<crate::Hypothesis>> = full.iter().map(|s| s.hypotheses.clone()).collect();
            match task {
                TrainTask::Clustering(_) | TrainTask::Tracking => {
                    for (t, (h, step)) in steps.iter().zip(&ep.steps).enumerate() {
                        vector.add(t + 1, h, &step.truth);
                    }
                }
                TrainTask::Household(_) => {
                    let mut last_seen = LastSeen::default();
                    for (t, ((h, out), step)) in steps.iter().zip(&full).zip(&ep.steps).enumerate() {
                        last_seen.record(t, step.observed);
                        household.add(t + 1, h, &step.truth, |o| last_seen.since(t, o));
                        household.add_observed(out, step);
                    }
                }
                TrainTask::Kitchen => kitchen.add_episode(ep, &steps),
            }
        }
        household.episodes += chunk.len();
        vector.episodes += chunk.len();
    }
    Ok(match task {
        TrainTask::Clustering(_) | TrainTask::Tracking => Validation::Vector(vector),
        TrainTask::Household(_) => Validation::Household(household),
        TrainTask::Kitchen => Validation::Kitchen(kitchen),
    })
}

/// The held-out episodes validation uses (test split: unseen meshes; a seed of its own). Vector tasks
/// validate on episodes as long as their longest report step.
pub fn validation_episodes(config: &TrainConfig) -> Vec<Episode> {
    let mut spec = config.task.spec();
    let longest = config.task.report_steps().into_iter().max().unwrap_or(1);
    match &mut spec {
        TaskSpec::Clustering(c) => c.steps = c.steps.max(longest),
        TaskSpec::Tracking(c) => c.steps = c.steps.max(longest),
        _ => {}
    }
    spec.generate_range(Split::Test, 0x5EED_0BAD, 0..config.validation_episodes)
}

//! The household report: table accuracy, position error and GOSPA at the paper's observation
//! counts, object recovery, and what the slot a detection updates shows.

use std::collections::BTreeMap;

use obm_world::episode::{Episode, TruthEntry};
use serde::{Deserialize, Serialize};

use super::matching::*;
use super::*;
use crate::estimator::{Estimator, EstimatorError, Hypothesis};

/// Running sums of table accuracy, position error and GOSPA at one report step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub objects: usize,
    pub correct: usize,
    pub position_error_sum: f64,
    /// The sum of [`ObjectScore::position_error_per_axis`] (absent in reports written before it).
    #[serde(default)]
    pub position_error_per_axis_sum: f64,
    /// Scenes (episode steps) whose GOSPA is summed.
    #[serde(default)]
    pub scenes: usize,
    #[serde(default)]
    pub gospa_sum: f64,
    /// Objects on the right table under the one-to-one matching ([`correct_one_to_one`]), summed
    /// over the same scenes.
    #[serde(default)]
    pub one_to_one_correct: usize,
    /// [`IdleSlots`] summed over the same scenes.
    #[serde(default)]
    pub used_slots: usize,
    #[serde(default)]
    pub idle_slots: usize,
    #[serde(default)]
    pub idle_beside_matched: usize,
    /// Objects whose matched slot is another object's match too (the many-to-one matching's slots that
    /// stand for several objects), and the sum of their position errors (report steps only): at 10
    /// observations on A a third of OBM-Net's objects, and half its position error (lab/NOTEBOOK.md,
    /// point 2).
    #[serde(default)]
    pub shared_objects: usize,
    #[serde(default)]
    pub shared_position_error_sum: f64,
    /// Right tables and position errors per scene again, for the standard errors over episodes
    /// (report steps only: one scene per episode).
    #[serde(default)]
    pub correct_by_scene: EpisodeMean,
    #[serde(default)]
    pub position_error_by_scene: EpisodeMean,
}

impl Tally {
    pub fn add(&mut self, scores: &[ObjectScore]) {
        for s in scores {
            self.objects += 1;
            self.correct += usize::from(s.correct_table);
            self.position_error_sum += s.position_error;
            self.position_error_per_axis_sum += s.position_error_per_axis;
        }
    }

    pub fn merge(&mut self, other: &Tally) {
        self.objects += other.objects;
        self.correct += other.correct;
        self.position_error_sum += other.position_error_sum;
        self.position_error_per_axis_sum += other.position_error_per_axis_sum;
        self.scenes += other.scenes;
        self.gospa_sum += other.gospa_sum;
        self.one_to_one_correct += other.one_to_one_correct;
        self.used_slots += other.used_slots;
        self.idle_slots += other.idle_slots;
        self.idle_beside_matched += other.idle_beside_matched;
        self.shared_objects += other.shared_objects;
        self.shared_position_error_sum += other.shared_position_error_sum;
        self.correct_by_scene.merge(&other.correct_by_scene);
        self.position_error_by_scene.merge(&other.position_error_by_scene);
    }

    /// The standard error over episodes of [`Self::table_accuracy`] (report steps only).
    pub fn table_accuracy_standard_error(&self) -> f64 {
        self.correct_by_scene.standard_error()
    }

    /// The standard error over episodes of [`Self::position_error`] (report steps only).
    pub fn position_error_standard_error(&self) -> f64 {
        self.position_error_by_scene.standard_error()
    }

    /// Mean GOSPA per scene.
    pub fn gospa(&self) -> f64 {
        self.gospa_sum / self.scenes.max(1) as f64
    }

    pub fn table_accuracy(&self) -> f64 {
        self.correct as f64 / self.objects.max(1) as f64
    }

    /// The share of the scored slots that no object is matched to (report steps only).
    pub fn idle_slot_share(&self) -> f64 {
        self.idle_slots as f64 / self.used_slots.max(1) as f64
    }

    /// The share of the objects whose matched slot is matched to another object as well (report
    /// steps only).
    pub fn shared_slot_share(&self) -> f64 {
        self.shared_objects as f64 / self.objects.max(1) as f64
    }

    /// The mean position error of the objects that share their matched slot (0 without any).
    pub fn shared_slot_position_error(&self) -> f64 {
        self.shared_position_error_sum / self.shared_objects.max(1) as f64
    }

    /// The share of the idle slots that sit beside a matched one (a second slot on one object).
    pub fn idle_beside_matched_share(&self) -> f64 {
        self.idle_beside_matched as f64 / self.idle_slots.max(1) as f64
    }

    /// Table accuracy under the one-to-one matching (report steps only).
    pub fn table_accuracy_one_to_one(&self) -> f64 {
        self.one_to_one_correct as f64 / self.objects.max(1) as f64
    }

    pub fn position_error(&self) -> f64 {
        self.position_error_sum / self.objects.max(1) as f64
    }

    /// The per-axis reading of the paper's "mean absolute error" (see the module's docs).
    pub fn position_error_per_axis(&self) -> f64 {
        self.position_error_per_axis_sum / self.objects.max(1) as f64
    }
}

/// Table accuracy and position error at 10, 25 and 50 observations, and object recovery: the share of
/// objects whose matched slot has the right table, by steps since the object was last seen (every step
/// of every episode counts).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HouseholdReport {
    pub episodes: usize,
    pub at: Vec<(usize, Tally)>,
    /// Index: steps since last seen (0 = seen at this step).
    pub recovery: Vec<Tally>,
    /// What the slot each detection went to says right after the update (methods with attention).
    #[serde(default)]
    pub updated: UpdatedSlots,
}

/// What the slot a detection went to (its most attended slot) says right after the update: whether
/// the memory writes what it sees where it reads it back. The class part tells whether it reads
/// classes from the clouds at all; the table and offset parts whether the slot holds the detection's
/// place, which is what matching a true object to a slot later relies on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdatedSlots {
    /// Detections counted.
    pub detections: usize,
    /// Of those, with a slot that has classes, and with the detected object's class the slot's most
    /// probable.
    pub with_class: usize,
    pub class_right: usize,
    /// With the detection's table the slot's most probable.
    pub table_right: usize,
    /// The sum of the distances from the slot's offset to the detection's (metres).
    pub offset_error: f64,
}

impl UpdatedSlots {
    fn merge(&mut self, other: &UpdatedSlots) {
        self.detections += other.detections;
        self.with_class += other.with_class;
        self.class_right += other.class_right;
        self.table_right += other.table_right;
        self.offset_error += other.offset_error;
    }
}

impl HouseholdReport {
    pub fn new() -> Self {
        HouseholdReport {
            episodes: 0,
            at: REPORT_STEPS.iter().map(|&s| (s, Tally::default())).collect(),
            recovery: Vec::new(),
            updated: UpdatedSlots::default(),
        }
    }

    /// Counts `detection` of an object of `class` and what the slot it went to says after `step`.
    pub fn add_detection(
        &mut self,
        step: &crate::Step,
        class: obm_world::ObjectClass,
        detection: &obm_world::observation::Detection,
    ) {
        if step.attention.is_empty() {
            return;
        }
        let slot = crate::estimator::argmax(&step.attention);
        let Some(h) = step.hypotheses.iter().find(|h| h.slot == slot) else { return };
        let u = &mut self.updated;
        u.detections += 1;
        if let Some(predicted) = h.class() {
            u.with_class += 1;
            u.class_right += usize::from(predicted == class);
        }
        u.table_right += usize::from(h.table() == detection.table);
        u.offset_error += offset_distance(h.offset, detection.offset);
    }

    /// Counts `step`'s observation, when it is a detection, with what `out` (the step's output) wrote.
    pub fn add_observed(&mut self, out: &crate::Step, step: &obm_world::episode::EpisodeStep) {
        if let (Some(class), Some(detection)) = (observed_class(step), step.obs.detection()) {
            self.add_detection(out, class, detection);
        }
    }

    /// The share of detections whose slot has their class (None without such detections).
    pub fn updated_slot_class_accuracy(&self) -> Option<f64> {
        let u = &self.updated;
        (u.with_class > 0).then(|| u.class_right as f64 / u.with_class as f64)
    }

    /// The share of detections whose slot has their table (None without detections).
    pub fn updated_slot_table_accuracy(&self) -> Option<f64> {
        let u = &self.updated;
        (u.detections > 0).then(|| u.table_right as f64 / u.detections as f64)
    }

    /// The mean distance from a detection's offset to its slot's, right after the update (metres).
    pub fn updated_slot_offset_error(&self) -> Option<f64> {
        let u = &self.updated;
        (u.detections > 0).then(|| u.offset_error / u.detections as f64)
    }

    /// Adds the scores of the hypotheses after observation number `count` (1-based);
    /// `since_seen(object)` gives the steps since each object was last observed.
    pub fn add(
        &mut self,
        count: usize,
        hypotheses: &[Hypothesis],
        truth: &[TruthEntry],
        since_seen: impl Fn(u32) -> usize,
    ) {
        let scene = Scene::new(hypotheses, truth);
        let scores = scene.score();
        if let Some((_, tally)) = self.at.iter_mut().find(|(s, _)| *s == count) {
            tally.add(&scores);
            tally.scenes += 1;
            tally.gospa_sum += scene.gospa();
            tally.one_to_one_correct += scene.correct_one_to_one();
            let idle = scene.idle_slots(&scores);
            tally.used_slots += idle.used;
            tally.idle_slots += idle.idle;
            tally.idle_beside_matched += idle.beside_matched;
            for shared in scores.iter().filter(|s| scores.iter().filter(|o| o.slot == s.slot).count() > 1) {
                tally.shared_objects += 1;
                tally.shared_position_error_sum += shared.position_error;
            }
            let correct = scores.iter().filter(|s| s.correct_table).count() as f64;
            tally.correct_by_scene.add(correct, scores.len());
            tally.position_error_by_scene.add(scores.iter().map(|s| s.position_error).sum(), scores.len());
        }
        for s in &scores {
            let since = since_seen(s.object);
            if self.recovery.len() <= since {
                self.recovery.resize(since + 1, Tally::default());
            }
            self.recovery[since].add(std::slice::from_ref(s));
        }
    }

    /// Adds another report's counts (reports of disjoint episodes).
    pub fn merge(mut self, other: &HouseholdReport) -> HouseholdReport {
        self.episodes += other.episodes;
        for ((_, a), (_, b)) in self.at.iter_mut().zip(&other.at) {
            a.merge(b);
        }
        if self.recovery.len() < other.recovery.len() {
            self.recovery.resize(other.recovery.len(), Tally::default());
        }
        for (a, b) in self.recovery.iter_mut().zip(&other.recovery) {
            a.merge(b);
        }
        self.updated.merge(&other.updated);
        self
    }

    /// The paper's JSON shape: `{"table_accuracy":{"10":..},"position_error":{"10":..}}`.
    /// The figures a run's JSON holds: each measure by observation count, and the recovery curve.
    pub fn figures(&self) -> HouseholdFigures {
        let by_step = |f: fn(&Tally) -> f64| self.at.iter().map(|(s, t)| (*s, f(t))).collect();
        HouseholdFigures {
            episodes: self.episodes,
            table_accuracy: by_step(Tally::table_accuracy),
            table_accuracy_one_to_one: by_step(Tally::table_accuracy_one_to_one),
            idle_slot_share: by_step(Tally::idle_slot_share),
            idle_beside_matched_share: by_step(Tally::idle_beside_matched_share),
            position_error: by_step(Tally::position_error),
            position_error_per_axis: by_step(Tally::position_error_per_axis),
            shared_slot_share: by_step(Tally::shared_slot_share),
            shared_slot_position_error: by_step(Tally::shared_slot_position_error),
            standard_error: HouseholdStandardErrors {
                table_accuracy: by_step(Tally::table_accuracy_standard_error),
                position_error: by_step(Tally::position_error_standard_error),
            },
            gospa: by_step(Tally::gospa),
            objects: by_step(|t| t.objects as f64),
            updated_slot_class_accuracy: self.updated_slot_class_accuracy(),
            updated_slot_table_accuracy: self.updated_slot_table_accuracy(),
            updated_slot_offset_error: self.updated_slot_offset_error(),
            recovery: self.recovery_curve(),
        }
    }

    /// The object-recovery curve: by steps since each object was last seen, how many there were and
    /// how well they were found.
    pub fn recovery_curve(&self) -> Vec<RecoveryPoint> {
        let point = |(since, t): (usize, &Tally)| RecoveryPoint {
            steps_since_seen: since,
            objects: t.objects,
            table_accuracy: t.table_accuracy(),
            position_error: t.position_error(),
        };
        self.recovery.iter().enumerate().map(point).collect()
    }

    pub fn tally(&self, steps: usize) -> Option<&Tally> {
        self.at.iter().find(|(s, _)| *s == steps).map(|(_, t)| t)
    }
}

/// Steps since each object was last observed, step by step through an episode.
#[derive(Debug, Clone, Default)]
pub struct LastSeen {
    seen_at: std::collections::HashMap<u32, usize>,
}

impl LastSeen {
    /// Records step `t` (0-based) of `episode`.
    pub fn record(&mut self, t: usize, observed: Option<u32>) {
        if let Some(o) = observed {
            self.seen_at.insert(o, t);
        }
    }

    pub fn since(&self, t: usize, object: u32) -> usize {
        self.seen_at.get(&object).map_or(t, |&s| t - s)
    }
}

/// Runs `estimator` (fresh per episode, from `make`) over episodes and reports the paper's metrics.
/// The class of the object a step's observation shows, if any.
pub fn observed_class(step: &obm_world::episode::EpisodeStep) -> Option<obm_world::ObjectClass> {
    let observed = step.observed?;
    step.truth.iter().find_map(|e| match e {
        TruthEntry::Object { object, class, .. } if *object == observed => Some(*class),
        _ => None,
    })
}

pub fn evaluate_household<E: Estimator>(
    episodes: &[Episode],
    mut make: impl FnMut(&Episode) -> E,
) -> Result<HouseholdReport, EstimatorError> {
    let mut report = HouseholdReport::new();
    for ep in episodes {
        let mut est = make(ep);
        let mut last_seen = LastSeen::default();
        for (t, step) in ep.steps.iter().enumerate() {
            let out = est.observe(&step.obs)?;
            last_seen.record(t, step.observed);
            report.add(t + 1, &out.hypotheses, &step.truth, |o| last_seen.since(t, o));
            report.add_observed(&out, step);
        }
        report.episodes += 1;
    }
    Ok(report)
}

/// A measure by observation count (JSON keys are the counts).
pub type ByStep = BTreeMap<usize, f64>;

/// What `obm eval --task household --json` writes for one method (beside what ran): see
/// [`Tally`] for what each measure is. A non-finite figure (no objects at a count) is written `null`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HouseholdFigures {
    pub episodes: usize,
    pub table_accuracy: ByStep,
    pub table_accuracy_one_to_one: ByStep,
    pub idle_slot_share: ByStep,
    pub idle_beside_matched_share: ByStep,
    pub position_error: ByStep,
    pub position_error_per_axis: ByStep,
    pub shared_slot_share: ByStep,
    pub shared_slot_position_error: ByStep,
    pub standard_error: HouseholdStandardErrors,
    pub gospa: ByStep,
    /// The objects scored at each count (a whole number, written as the other figures are).
    pub objects: ByStep,
    pub updated_slot_class_accuracy: Option<f64>,
    pub updated_slot_table_accuracy: Option<f64>,
    pub updated_slot_offset_error: Option<f64>,
    pub recovery: Vec<RecoveryPoint>,
}

/// The standard errors of the headline measures, by observation count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HouseholdStandardErrors {
    pub table_accuracy: ByStep,
    pub position_error: ByStep,
}

/// One point of the object-recovery curve: the objects last seen `steps_since_seen` steps ago, and
/// the share of them matched on the right table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecoveryPoint {
    pub steps_since_seen: usize,
    pub objects: usize,
    pub table_accuracy: f64,
    /// Absent in reports written before it.
    #[serde(default)]
    pub position_error: f64,
}

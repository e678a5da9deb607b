//! The paper's household metrics.
//!
//! Matching (SPEC.md): each true object i is matched to the slot k minimising
//! `|y_i^o - m_k^o| + CE(y_i^t, m_k^t)`, among the slots used for evaluation: the J most confident,
//! J being the number of true objects (the supplement evaluates the most confident slots). Table
//! accuracy is the share of objects whose matched slot's most likely table is right; position error
//! is the Euclidean offset error of the match, or 0.15 (half a table) when the table is wrong.
//!
//! The paper calls the position error "the mean absolute error between y_i^o and m_k^o", where its
//! matching writes the norm `||y_i^o - m_k^o||`. Read literally, a mean absolute error of a 2D offset
//! averages the two coordinates' absolute errors, which is 0.5-0.71 of the Euclidean distance (0.5
//! for an error along one axis, 0.71 along the diagonal). Which one the paper's figures (and the
//! issue's bars drawn from them) are is not said; the Euclidean one is the headline here, and the
//! per-axis reading is reported beside it ([`Tally::position_error_per_axis`]).

use obm_world::episode::{Episode, TruthEntry};
use serde::{Deserialize, Serialize};

use crate::estimator::{Estimator, Hypothesis};

/// The position error charged for a wrong table: half the 0.3 table.
pub const WRONG_TABLE_PENALTY: f64 = 0.15;

/// The observation counts the paper reports at.
pub const REPORT_STEPS: [usize; 3] = [10, 25, 50];

/// The score of one true object at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectScore {
    pub object: u32,
    pub slot: usize,
    pub correct_table: bool,
    pub position_error: f64,
    /// The per-axis reading of the position error: `(|dx| + |dy|) / 2`, or the same 0.15 on a
    /// wrong table (see the module's docs).
    pub position_error_per_axis: f64,
}

/// The `n` most confident slots, most confident first: the slots every measure here evaluates.
fn most_confident(hypotheses: &[Hypothesis], n: usize) -> Vec<&Hypothesis> {
    let mut by_confidence: Vec<&Hypothesis> = hypotheses.iter().collect();
    by_confidence.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    by_confidence.truncate(n);
    by_confidence
}

/// The paper's matching cost of slot `h` for an object on `table` at `offset`: the offset distance
/// plus the cross-entropy of the table.
fn match_cost(h: &Hypothesis, table: u32, offset: [f64; 2]) -> f64 {
    let p = h.table_probs.get(table as usize).copied().unwrap_or(0.0).max(1e-12);
    offset_distance(h.offset, offset) - p.ln()
}

/// The distance between two offsets on a table.
fn offset_distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The mean of the two coordinates' absolute differences.
fn per_axis_error(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).abs() + (a[1] - b[1]).abs()) / 2.0
}

/// One true object of a scene: its id, table and offset.
#[derive(Debug, Clone, Copy)]
struct Place {
    object: u32,
    table: u32,
    offset: [f64; 2],
}

/// One scene as every measure here sees it: the true objects and the J most confident slots (J = the
/// number of objects), sorted once for all the measures of a step.
struct Scene<'a> {
    objects: Vec<Place>,
    used: Vec<&'a Hypothesis>,
}

impl<'a> Scene<'a> {
    fn new(hypotheses: &'a [Hypothesis], truth: &[TruthEntry]) -> Self {
        let objects: Vec<Place> = truth
            .iter()
            .filter_map(|t| match t {
                TruthEntry::Object { object, table, offset, .. } => {
                    Some(Place { object: *object, table: *table, offset: *offset })
                }
                _ => None,
            })
            .collect();
        let used = most_confident(hypotheses, objects.len());
        Scene { objects, used }
    }

    /// The paper's matching: each object to the used slot of least cost, many to one.
    fn score(&self) -> Vec<ObjectScore> {
        self.objects
            .iter()
            .filter_map(|o| {
                let cost = |h: &&Hypothesis| match_cost(h, o.table, o.offset);
                let best = self.used.iter().min_by(|a, b| cost(a).total_cmp(&cost(b)))?;
                let correct_table = best.table() == o.table;
                let (position_error, position_error_per_axis) = if correct_table {
                    (offset_distance(best.offset, o.offset), per_axis_error(best.offset, o.offset))
                } else {
                    (WRONG_TABLE_PENALTY, WRONG_TABLE_PENALTY)
                };
                Some(ObjectScore {
                    object: o.object,
                    slot: best.slot,
                    correct_table,
                    position_error,
                    position_error_per_axis,
                })
            })
            .collect()
    }

    /// See [`correct_one_to_one`].
    fn correct_one_to_one(&self) -> usize {
        let (objects, used) = (&self.objects, &self.used);
        let (_, assigned) =
            assign_min(objects.len(), used.len(), |i, j| match_cost(used[j], objects[i].table, objects[i].offset));
        assigned.iter().enumerate().filter(|(i, j)| j.is_some_and(|j| used[j].table() == objects[*i].table)).count()
    }

    /// The used slots the matching `scores` gives an object, and those it gives none.
    fn matched_and_idle(&self, scores: &[ObjectScore]) -> (Vec<&'a Hypothesis>, Vec<&'a Hypothesis>) {
        self.used.iter().copied().partition(|h| scores.iter().any(|s| s.slot == h.slot))
    }

    /// See [`idle_slots`]; `scores` is [`Scene::score`]'s.
    fn idle_slots(&self, scores: &[ObjectScore]) -> IdleSlots {
        let (matched, idle) = self.matched_and_idle(scores);
        let beside = |h: &Hypothesis| {
            matched.iter().any(|m| m.table() == h.table() && offset_distance(m.offset, h.offset) <= WRONG_TABLE_PENALTY)
        };
        IdleSlots { used: self.used.len(), idle: idle.len(), beside_matched: idle.iter().filter(|h| beside(h)).count() }
    }

    /// See [`gospa`].
    fn gospa(&self) -> f64 {
        let (objects, used) = (&self.objects, &self.used);
        let (c, p) = (GOSPA_CUTOFF, GOSPA_ORDER);
        let unassigned = objects.len().abs_diff(used.len()) as f64 * c.powf(p) / GOSPA_ALPHA;
        let cost = |i: usize, j: usize| {
            let (o, h) = (objects[i], used[j]);
            let d = if h.table() == o.table { offset_distance(h.offset, o.offset) } else { c };
            d.min(c).powf(p)
        };
        let (total, _) = assign_min(objects.len(), used.len(), cost);
        (total + unassigned).powf(1.0 / p)
    }
}

/// Matches every true object to a slot and scores it.
pub fn score(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> Vec<ObjectScore> {
    Scene::new(hypotheses, truth).score()
}

/// The objects on the right table under the paper's matching made one-to-one: the same cost and the
/// same slots (the J most confident), but each slot matched to at most one object, the assignment
/// of least total cost (Hungarian). An object left without a slot counts as wrong. Beside the paper's
/// many-to-one matching it shows how much of a score comes from one slot standing for several objects
/// (docs/RESULTS.md, point 2).
pub fn correct_one_to_one(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> usize {
    Scene::new(hypotheses, truth).correct_one_to_one()
}

/// The ids of the J most confident slots that the paper's matching gives no object (the slots
/// [`idle_slots`] counts), most confident first.
pub fn idle_slot_ids(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> Vec<usize> {
    let scene = Scene::new(hypotheses, truth);
    scene.matched_and_idle(&scene.score()).1.iter().map(|h| h.slot).collect()
}

/// The slots the paper's matching scores that stand for no object, counted at one scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IdleSlots {
    /// The J most confident slots.
    pub used: usize,
    /// Of those, the ones no object is matched to.
    pub idle: usize,
    /// Of the idle ones, those on the table of a matched slot within half a table of it: a second slot
    /// on one object (the rest stand where no object is matched: left behind, or never one).
    pub beside_matched: usize,
}

/// Counts the J most confident slots that the paper's matching of `hypotheses` to `truth` leaves
/// without an object: why the one-to-one matching scores lower.
pub fn idle_slots(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> IdleSlots {
    let scene = Scene::new(hypotheses, truth);
    scene.idle_slots(&scene.score())
}

/// The one-to-one assignment of least total cost between `rows` and `cols` items (Hungarian, on
/// integer costs: kuhn_munkres needs an Ord weight): the total and each row's column, `None` for the
/// rows left over when they outnumber the columns.
pub(crate) fn assign_min(rows: usize, cols: usize, cost: impl Fn(usize, usize) -> f64) -> (f64, Vec<Option<usize>>) {
    use pathfinding::kuhn_munkres::kuhn_munkres_min;
    use pathfinding::matrix::Matrix;

    const SCALE: f64 = 1e9;
    if rows == 0 || cols == 0 {
        return (0.0, vec![None; rows]);
    }
    let scaled = |i, j| (cost(i, j) * SCALE).round() as i64;
    // kuhn_munkres assigns every row: rows must not outnumber columns.
    if rows <= cols {
        let (total, columns) = kuhn_munkres_min(&Matrix::from_fn(rows, cols, |(i, j)| scaled(i, j)));
        (total as f64 / SCALE, columns.into_iter().map(Some).collect())
    } else {
        let (total, by_column) = kuhn_munkres_min(&Matrix::from_fn(cols, rows, |(j, i)| scaled(i, j)));
        let mut assigned = vec![None; rows];
        for (j, i) in by_column.into_iter().enumerate() {
            assigned[i] = Some(j);
        }
        (total as f64 / SCALE, assigned)
    }
}

/// GOSPA's cut-off: an object further than this from every slot (or on another table) counts as
/// missed. Half a table, the paper's wrong-table penalty.
pub const GOSPA_CUTOFF: f64 = WRONG_TABLE_PENALTY;
/// GOSPA's order p (1: errors add up in metres, like the paper's position error).
pub const GOSPA_ORDER: f64 = 1.0;
/// GOSPA's alpha = 2: the version that splits into localisation, missed and false-object costs.
pub const GOSPA_ALPHA: f64 = 2.0;

/// The GOSPA distance (Rahmathullah, Garcia-Fernandez and Svensson, 2017) between the true objects and
/// the slots the paper's matching uses (the J most confident, J = the number of true objects), with
/// the base distance "offset distance on the same table, the cut-off on another table". Unlike the
/// paper's matching, GOSPA assigns one-to-one: a slot that stands for two objects pays for one.
pub fn gospa(hypotheses: &[Hypothesis], truth: &[TruthEntry]) -> f64 {
    Scene::new(hypotheses, truth).gospa()
}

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
    /// observations on A a third of OBM-Net's objects, and half its position error (docs/RESULTS.md,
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
    pub fn to_json(&self) -> serde_json::Value {
        let by_step = |f: &dyn Fn(&Tally) -> f64| {
            serde_json::Value::Object(self.at.iter().map(|(s, t)| (s.to_string(), serde_json::json!(f(t)))).collect())
        };
        serde_json::json!({
            "episodes": self.episodes,
            "table_accuracy": by_step(&|t| t.table_accuracy()),
            "table_accuracy_one_to_one": by_step(&|t| t.table_accuracy_one_to_one()),
            "idle_slot_share": by_step(&|t| t.idle_slot_share()),
            "idle_beside_matched_share": by_step(&|t| t.idle_beside_matched_share()),
            "position_error": by_step(&|t| t.position_error()),
            "position_error_per_axis": by_step(&|t| t.position_error_per_axis()),
            "shared_slot_share": by_step(&|t| t.shared_slot_share()),
            "shared_slot_position_error": by_step(&|t| t.shared_slot_position_error()),
            "standard_error": {
                "table_accuracy": by_step(&|t| t.table_accuracy_standard_error()),
                "position_error": by_step(&|t| t.position_error_standard_error()),
            },
            "gospa": by_step(&|t| t.gospa()),
            "objects": by_step(&|t| t.objects as f64),
            "updated_slot_class_accuracy": self.updated_slot_class_accuracy(),
            "updated_slot_table_accuracy": self.updated_slot_table_accuracy(),
            "updated_slot_offset_error": self.updated_slot_offset_error(),
            "recovery": self.recovery.iter().enumerate().map(|(since, t)| serde_json::json!({
                "steps_since_seen": since, "objects": t.objects, "table_accuracy": t.table_accuracy(),
                "position_error": t.position_error(),
            })).collect::<Vec<_>>(),
        })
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

pub fn evaluate_household<E: Estimator>(episodes: &[Episode], mut make: impl FnMut(&Episode) -> E) -> HouseholdReport {
    let mut report = HouseholdReport::new();
    for ep in episodes {
        let mut est = make(ep);
        let mut last_seen = LastSeen::default();
        for (t, step) in ep.steps.iter().enumerate() {
            let out = est.observe(&step.obs);
            last_seen.record(t, step.observed);
            report.add(t + 1, &out.hypotheses, &step.truth, |o| last_seen.since(t, o));
            report.add_observed(&out, step);
        }
        report.episodes += 1;
    }
    report
}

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
pub fn evaluate_kitchen<E: Estimator>(episodes: &[Episode], mut make: impl FnMut(&Episode) -> E) -> KitchenReport {
    let mut report = KitchenReport::default();
    for ep in episodes {
        let mut est = make(ep);
        let steps: Vec<Vec<Hypothesis>> = ep.steps.iter().map(|s| est.observe(&s.obs).hypotheses).collect();
        report.add_episode(ep, &steps);
    }
    report
}

/// Runs `estimator` (fresh per episode) over vector-task episodes and reports the errors at `steps`.
pub fn evaluate_vector<E: Estimator>(
    episodes: &[Episode],
    steps: &[usize],
    mut make: impl FnMut(&Episode) -> E,
) -> VectorReport {
    let mut report = VectorReport::new(steps);
    for ep in episodes {
        let mut est = make(ep);
        for (t, step) in ep.steps.iter().enumerate() {
            let out = est.observe(&step.obs);
            report.add(t + 1, &out.hypotheses, &step.truth);
        }
        report.episodes += 1;
    }
    report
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

    /// The standard errors across episodes of [`Self::errors`].
    pub fn standard_errors(&self, steps: usize) -> Option<(f64, f64, f64)> {
        let r = self.at.iter().find(|r| r.observations == steps)?;
        Some((r.nearest.standard_error(), r.matched.standard_error(), r.matched_sq.standard_error()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use obm_world::object::{MeshId, ObjectClass};

    #[test]
    fn a_detection_counts_what_the_slot_it_went_to_says_of_its_class_table_and_offset() {
        let with_class = |slot, class: ObjectClass| {
            let mut class_probs = vec![0.0; ObjectClass::ALL.len()];
            class_probs[class.index()] = 1.0;
            Hypothesis { slot, confidence: 0.5, table_probs: vec![1.0], offset: [0.0; 2], class_probs }
        };
        let hypotheses = vec![with_class(0, ObjectClass::Plant), with_class(1, ObjectClass::Basket)];
        let step = |attention: Vec<f64>| crate::Step {
            hypotheses: hypotheses.clone(),
            attention_raw: vec![],
            attention,
            relevance: 1.0,
        };
        // Both slots sit at (0, 0) on table 0; the detection is 5 cm off on table 0.
        let detection = obm_world::observation::Detection { table: 0, offset: [0.03, 0.04], class: None, points: None };
        let mut report = HouseholdReport::new();
        report.add_detection(&step(vec![0.2, 0.8]), ObjectClass::Basket, &detection); // slot 1: basket, right
        report.add_detection(&step(vec![0.9, 0.1]), ObjectClass::Basket, &detection); // slot 0: plant, wrong
        report.add_detection(&step(vec![]), ObjectClass::Basket, &detection); // no attention: not counted
        assert_eq!(report.updated.detections, 2);
        assert_eq!(report.updated_slot_class_accuracy(), Some(0.5));
        assert_eq!(report.updated_slot_table_accuracy(), Some(1.0));
        assert!((report.updated_slot_offset_error().unwrap() - 0.05).abs() < 1e-12);
        let elsewhere = obm_world::observation::Detection { table: 3, ..detection };
        report.add_detection(&step(vec![0.2, 0.8]), ObjectClass::Basket, &elsewhere);
        assert_eq!(report.updated_slot_table_accuracy(), Some(2.0 / 3.0));
        assert_eq!(HouseholdReport::new().updated_slot_class_accuracy(), None);
        assert_eq!(HouseholdReport::new().updated_slot_offset_error(), None);
    }

    fn hyp(slot: usize, confidence: f64, table: usize, offset: [f64; 2]) -> Hypothesis {
        let mut table_probs = vec![0.01; 8];
        table_probs[table] = 0.93;
        Hypothesis { slot, confidence, table_probs, offset, class_probs: vec![] }
    }

    fn truth(object: u32, table: u32, offset: [f64; 2]) -> TruthEntry {
        let class = ObjectClass::Plant;
        TruthEntry::Object { object, class, table, offset, mesh: MeshId { class, index: 0 }, yaw: 0.0 }
    }

    #[test]
    fn the_kitchen_report_scores_each_look_after_its_last_observation_and_each_table_at_the_end() {
        use obm_world::Observation;
        use obm_world::episode::{EpisodeStep, Split, Task};
        use obm_world::observation::Detection;
        let detection = |t: u64, table: u32| Observation::Detection {
            t,
            detection: Detection { table, offset: [0.0, 0.0], class: None, points: None },
        };
        let step = |obs, truth| EpisodeStep { obs, observed: None, robot: None, truth };
        // Look 0 shows two objects on table 0 (two observations), look 1 finds one of them on table 1.
        let episode = Episode {
            task: Task::Kitchen,
            config: None,
            variant: None,
            split: Split::Test,
            seed: 0,
            episode: 0,
            house: None,
            steps: vec![
                step(detection(0, 0), vec![truth(0, 0, [0.0, 0.0])]),
                step(detection(0, 0), vec![truth(0, 0, [0.0, 0.0]), truth(1, 0, [0.1, 0.0])]),
                step(detection(1, 1), vec![truth(0, 1, [0.0, 0.0]), truth(1, 0, [0.1, 0.0])]),
            ],
        };
        // A memory that is right until the object moves, and never learns that it did.
        let before = vec![hyp(0, 0.5, 0, [0.0, 0.0]), hyp(1, 0.5, 0, [0.1, 0.0])];
        let steps = vec![vec![hyp(0, 1.0, 0, [0.5, 0.5])], before.clone(), before];
        let mut report = KitchenReport::default();
        report.add_episode(&episode, &steps);
        assert_eq!(report.by_look.len(), 2);
        // The first observation of look 0 is not scored (the look is not over): its slot was wrong.
        assert_eq!((report.by_look[0].objects, report.by_look[0].correct), (2, 2));
        assert_eq!((report.by_look[1].objects, report.by_look[1].correct), (2, 1));
        assert_eq!(report.by_table[&1].table_accuracy(), 0.0);
        assert_eq!(report.by_table[&0].table_accuracy(), 1.0);
        let merged = report.clone().merge(&report);
        assert_eq!(merged.last().objects, 4);
        assert_eq!(merged.episodes, 2);
    }

    #[test]
    fn an_episode_mean_is_the_ratio_of_totals_with_episodes_as_the_samples() {
        // Three episodes of two points with per-point means 1, 2, 3: the mean is 2 and, with equal
        // point counts, the standard error is the sample deviation of the episode means (1) / sqrt 3.
        let mut all = EpisodeMean::default();
        for sum in [2.0, 4.0, 6.0] {
            all.add(sum, 2);
        }
        assert!((all.mean() - 2.0).abs() < 1e-12);
        assert!((all.standard_error() - 1.0 / 3f64.sqrt()).abs() < 1e-12);
        // Merging parts gives what adding everything to one gives.
        let (mut a, mut b) = (EpisodeMean::default(), EpisodeMean::default());
        a.add(2.0, 2);
        b.add(4.0, 2);
        b.add(6.0, 2);
        a.merge(&b);
        assert_eq!(a, all);
        // Unequal counts weigh episodes by their points; one episode has no spread to measure.
        let mut one = EpisodeMean::default();
        one.add(3.0, 3);
        assert_eq!((one.mean(), one.standard_error()), (1.0, 0.0));
        assert_eq!(EpisodeMean::default().mean(), 0.0);
    }

    #[test]
    fn vector_errors_use_the_most_confident_slots() {
        let h = |slot, confidence, x: f64, y: f64| Hypothesis {
            slot,
            confidence,
            table_probs: vec![],
            offset: [x, y],
            class_probs: vec![],
        };
        let hs = vec![h(0, 0.5, 0.0, 0.0), h(1, 0.4, 0.1, 0.0), h(2, 0.1, 5.0, 5.0)];
        let truth = vec![
            TruthEntry::Vector { object: 0, value: vec![0.0, 0.0] },
            TruthEntry::Vector { object: 1, value: vec![0.0, 0.3] },
        ];
        let s = vector_score(&hs, &truth);
        // Nearest: 0 and 0.3 (both to slot 0); one-to-one: slot 0 -> point 0, slot 1 -> point 1.
        assert!((s.nearest_sum - 0.3).abs() < 1e-9);
        assert!((s.matched_sum - 0.1f64.hypot(0.3)).abs() < 1e-6);
    }

    #[test]
    fn the_recovery_curve_is_made_of_the_tables_matches() {
        let hs = vec![hyp(0, 0.5, 2, [0.01, 0.0]), hyp(1, 0.3, 5, [0.0, 0.05])];
        let t = vec![truth(3, 2, [0.0, 0.0]), truth(9, 7, [0.1, 0.1])];
        let mut report = HouseholdReport::new();
        // One scored step: the objects of the curve are exactly the objects of the table at 10.
        report.add(10, &hs, &t, |o| if o == 3 { 0 } else { 4 });
        let at10 = *report.tally(10).unwrap();
        let mut curve = Tally::default();
        for bucket in &report.recovery {
            curve.merge(bucket);
        }
        assert_eq!((curve.objects, curve.correct), (at10.objects, at10.correct));
        assert_eq!(report.recovery[0].correct, 1);
        assert_eq!(report.recovery[4].correct, 0);
        assert_eq!(report.recovery[4].objects, 1);
    }

    #[test]
    fn objects_that_share_their_matched_slot_are_counted_with_their_position_errors() {
        // Objects 3 and 4 both nearest slot 0 (2 and 4 cm off), object 9 alone on slot 1 (on its table).
        let hs = vec![hyp(0, 0.4, 2, [0.0, 0.0]), hyp(1, 0.35, 5, [0.0, 0.05]), hyp(2, 0.25, 6, [0.1, 0.1])];
        let t = vec![truth(3, 2, [0.02, 0.0]), truth(4, 2, [0.0, -0.04]), truth(9, 5, [0.0, 0.05])];
        let mut report = HouseholdReport::new();
        report.add(10, &hs, &t, |_| 0);
        let at10 = report.tally(10).unwrap();
        assert_eq!(at10.shared_objects, 2);
        assert!((at10.shared_slot_share() - 2.0 / 3.0).abs() < 1e-12);
        assert!((at10.shared_slot_position_error() - 0.03).abs() < 1e-9);
        // Each object its own slot: none shared, and no error to average.
        let mut alone = HouseholdReport::new();
        alone.add(10, &hs, &[truth(3, 2, [0.02, 0.0]), truth(9, 5, [0.0, 0.05])], |_| 0);
        let at10 = alone.tally(10).unwrap();
        assert_eq!((at10.shared_objects, at10.shared_slot_position_error()), (0, 0.0));
        // Merged reports add their counts.
        let merged = report.merge(&alone);
        assert_eq!(merged.tally(10).unwrap().shared_objects, 2);
        assert_eq!(merged.tally(10).unwrap().objects, 5);
    }

    #[test]
    fn household_standard_errors_take_the_episodes_as_samples() {
        let hs = vec![hyp(0, 1.0, 2, [0.0, 0.0])];
        let mut report = HouseholdReport::new();
        // Two episodes of one object at 10 observations: on the slot's table, then on another.
        report.add(10, &hs, &[truth(0, 2, [0.0, 0.0])], |_| 0);
        report.add(10, &hs, &[truth(0, 7, [0.0, 0.0])], |_| 0);
        let at10 = report.tally(10).unwrap();
        // Episode accuracies 1 and 0: mean 1/2, sample deviation 1/sqrt 2, standard error 1/2.
        assert_eq!(at10.table_accuracy(), 0.5);
        assert!((at10.table_accuracy_standard_error() - 0.5).abs() < 1e-12);
        // Position errors 0 and the wrong-table penalty: the standard error is half the penalty.
        assert!((at10.position_error_standard_error() - WRONG_TABLE_PENALTY / 2.0).abs() < 1e-12);
        // Steps that are not report steps leave them alone.
        report.add(11, &hs, &[truth(0, 2, [0.0, 0.0])], |_| 0);
        assert!(report.tally(11).is_none());
    }

    #[test]
    fn gospa_charges_the_cutoff_for_wrong_tables_and_assigns_one_to_one() {
        let t = vec![truth(3, 2, [0.0, 0.0]), truth(9, 2, [0.1, 0.0])];
        // Both slots on the right table: the distances add up.
        let hs = vec![hyp(0, 0.5, 2, [0.01, 0.0]), hyp(1, 0.5, 2, [0.1, 0.02])];
        assert!((gospa(&hs, &t) - 0.03).abs() < 1e-6);
        // One slot on a wrong table: it pays the cut-off.
        let hs = vec![hyp(0, 0.5, 2, [0.01, 0.0]), hyp(1, 0.5, 4, [0.1, 0.0])];
        assert!((gospa(&hs, &t) - (0.01 + GOSPA_CUTOFF)).abs() < 1e-6);
        // Two slots at one object: the paper's matching forgives it, GOSPA does not.
        let hs = vec![hyp(0, 0.5, 2, [0.0, 0.0]), hyp(1, 0.5, 2, [0.0, 0.0])];
        assert!((gospa(&hs, &t) - 0.1).abs() < 1e-6);
        assert!(score(&hs, &t).iter().all(|s| s.correct_table));
        // Nothing believed: every object is missed, at c / alpha each.
        assert!((gospa(&[], &t) - GOSPA_CUTOFF).abs() < 1e-12);
    }

    #[test]
    fn one_to_one_matching_gives_each_slot_one_object_at_most() {
        // Two objects on table 2; one slot between them, the other on table 4.
        let t = vec![truth(3, 2, [0.0, 0.0]), truth(9, 2, [0.1, 0.0])];
        let hs = vec![hyp(0, 0.6, 2, [0.05, 0.0]), hyp(1, 0.4, 4, [0.0, 0.0])];
        // Many-to-one, both objects take slot 0 and are right; one-to-one, one of them gets slot 1.
        assert!(score(&hs, &t).iter().all(|s| s.correct_table && s.slot == 0));
        assert_eq!(correct_one_to_one(&hs, &t), 1);
        // With a slot at each object both matchings agree.
        let hs = vec![hyp(0, 0.6, 2, [0.0, 0.0]), hyp(1, 0.4, 2, [0.1, 0.0])];
        assert_eq!(correct_one_to_one(&hs, &t), 2);
        // More objects than slots: the one left over counts as wrong.
        assert_eq!(correct_one_to_one(&hs[..1], &t), 1);
        assert_eq!(correct_one_to_one(&[], &t), 0);
        // The report counts it at the report steps, over the same objects as the paper's figure.
        let mut report = HouseholdReport::new();
        report.add(10, &[hyp(0, 0.6, 2, [0.05, 0.0]), hyp(1, 0.4, 4, [0.0, 0.0])], &t, |_| 0);
        let at10 = report.tally(10).unwrap();
        assert_eq!((at10.table_accuracy(), at10.table_accuracy_one_to_one()), (1.0, 0.5));
        // Slot 1 (table 4) stands for no object, and not beside slot 0.
        assert_eq!((at10.used_slots, at10.idle_slots, at10.idle_beside_matched), (2, 1, 0));
        assert_eq!((at10.idle_slot_share(), at10.idle_beside_matched_share()), (0.5, 0.0));
        // Two slots on one object: the less confident one is idle, beside the matched one.
        let apart = vec![truth(3, 2, [0.0, 0.0]), truth(9, 5, [0.0, 0.0])];
        let twins = vec![hyp(0, 0.6, 2, [0.0, 0.0]), hyp(1, 0.4, 2, [0.03, 0.0])];
        let idle = idle_slots(&twins, &apart);
        assert_eq!(idle, IdleSlots { used: 2, idle: 1, beside_matched: 1 });
        assert_eq!(idle_slot_ids(&twins, &apart), vec![1], "the less confident twin");
    }

    #[test]
    fn the_per_axis_position_error_averages_the_coordinates_absolute_errors() {
        // 3 cm and 4 cm off: 5 cm Euclidean, 3.5 cm per axis; a wrong table costs 0.15 either way.
        let hs = vec![hyp(0, 0.6, 2, [0.03, -0.04]), hyp(1, 0.4, 5, [0.0, 0.0])];
        let t = vec![truth(3, 2, [0.0, 0.0]), truth(9, 6, [0.0, 0.0])];
        let s = score(&hs, &t);
        assert!((s[0].position_error - 0.05).abs() < 1e-12);
        assert!((s[0].position_error_per_axis - 0.035).abs() < 1e-12);
        assert_eq!((s[1].position_error, s[1].position_error_per_axis), (WRONG_TABLE_PENALTY, WRONG_TABLE_PENALTY));
        let mut tally = Tally::default();
        tally.add(&s);
        assert!((tally.position_error() - 0.1).abs() < 1e-12);
        assert!((tally.position_error_per_axis() - 0.0925).abs() < 1e-12);
        let json = {
            let mut r = HouseholdReport::new();
            r.add(10, &hs, &t, |_| 0);
            r.to_json()
        };
        assert!((json["position_error_per_axis"]["10"].as_f64().unwrap() - 0.0925).abs() < 1e-12);
    }

    #[test]
    fn matching_uses_the_most_confident_slots_and_penalises_wrong_tables() {
        let hs = vec![
            hyp(0, 0.5, 2, [0.01, 0.0]),
            hyp(1, 0.3, 5, [0.0, 0.05]),
            // Perfect for object 9 but the least confident: not used with two true objects.
            hyp(2, 0.2, 7, [0.1, 0.1]),
        ];
        let t = vec![truth(3, 2, [0.0, 0.0]), truth(9, 7, [0.1, 0.1])];
        let s = score(&hs, &t);
        assert_eq!(s[0].slot, 0);
        assert!(s[0].correct_table && (s[0].position_error - 0.01).abs() < 1e-12);
        assert!(!s[1].correct_table);
        assert_eq!(s[1].position_error, WRONG_TABLE_PENALTY);
        let mut tally = Tally::default();
        tally.add(&s);
        assert_eq!(tally.table_accuracy(), 0.5);
        assert!((tally.position_error() - 0.08).abs() < 1e-12);
    }
}

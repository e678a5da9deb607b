//! Which slot answers for which true object: the paper's matching (each object its nearest slot
//! among the J most confident) and the one-to-one assignment beside it.

use obm_world::episode::TruthEntry;

use super::{GOSPA_ALPHA, GOSPA_CUTOFF, GOSPA_ORDER, WRONG_TABLE_PENALTY};
use crate::estimator::Hypothesis;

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
pub(super) fn most_confident(hypotheses: &[Hypothesis], n: usize) -> Vec<&Hypothesis> {
    let mut by_confidence: Vec<&Hypothesis> = hypotheses.iter().collect();
    by_confidence.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    by_confidence.truncate(n);
    by_confidence
}

/// The paper's matching cost of slot `h` for an object on `table` at `offset`: the offset distance
/// plus the cross-entropy of the table.
pub(super) fn match_cost(h: &Hypothesis, table: u32, offset: [f64; 2]) -> f64 {
    let p = h.table_probs.get(table as usize).copied().unwrap_or(0.0).max(1e-12);
    offset_distance(h.offset, offset) - p.ln()
}

/// The distance between two offsets on a table.
pub(super) fn offset_distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The mean of the two coordinates' absolute differences.
pub(super) fn per_axis_error(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).abs() + (a[1] - b[1]).abs()) / 2.0
}

/// One true object of a scene: its id, table and offset.
#[derive(Debug, Clone, Copy)]
pub(super) struct Place {
    pub(super) object: u32,
    pub(super) table: u32,
    pub(super) offset: [f64; 2],
}

/// One scene as every measure here sees it: the true objects and the J most confident slots (J = the
/// number of objects), sorted once for all the measures of a step.
pub(super) struct Scene<'a> {
    pub(super) objects: Vec<Place>,
    pub(super) used: Vec<&'a Hypothesis>,
}

impl<'a> Scene<'a> {
    pub(super) fn new(hypotheses: &'a [Hypothesis], truth: &[TruthEntry]) -> Self {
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
    pub(super) fn score(&self) -> Vec<ObjectScore> {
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
    pub(super) fn correct_one_to_one(&self) -> usize {
        let (objects, used) = (&self.objects, &self.used);
        let (_, assigned) =
            assign_min(objects.len(), used.len(), |i, j| match_cost(used[j], objects[i].table, objects[i].offset));
        assigned.iter().enumerate().filter(|(i, j)| j.is_some_and(|j| used[j].table() == objects[*i].table)).count()
    }

    /// The used slots the matching `scores` gives an object, and those it gives none.
    pub(super) fn matched_and_idle(&self, scores: &[ObjectScore]) -> (Vec<&'a Hypothesis>, Vec<&'a Hypothesis>) {
        self.used.iter().copied().partition(|h| scores.iter().any(|s| s.slot == h.slot))
    }

    /// See [`idle_slots`]; `scores` is [`Scene::score`]'s.
    pub(super) fn idle_slots(&self, scores: &[ObjectScore]) -> IdleSlots {
        let (matched, idle) = self.matched_and_idle(scores);
        let beside = |h: &Hypothesis| {
            matched.iter().any(|m| m.table() == h.table() && offset_distance(m.offset, h.offset) <= WRONG_TABLE_PENALTY)
        };
        IdleSlots { used: self.used.len(), idle: idle.len(), beside_matched: idle.iter().filter(|h| beside(h)).count() }
    }

    /// See [`gospa`].
    pub(super) fn gospa(&self) -> f64 {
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
/// (lab/NOTEBOOK.md, point 2).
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

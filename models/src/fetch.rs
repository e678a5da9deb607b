//! Fetch plans: where to look for an object of a class, in what order, and the way between the places.
//!
//! Pure logic over the memory's hypotheses and the house; no model, no HTTP. The rule is the paper's
//! fetch task: visit the slots predicted to be of the class in order of confidence (ties broken by
//! distance from where the robot is), then the slots that give the class some probability, at most
//! [`MAX_VISITS`] of them; a slot that a planned look already covers (same table, within
//! [`LOOK_RADIUS`]) is not visited again. Between two places the robot
//! walks through the doors of the rooms on the way: the fewest rooms (breadth-first on the rooms'
//! door graph), each door at the middle of the wall two rooms share.
//!
//! A plan by class ends with a search: when every place the memory gives comes up empty (the object
//! moved since it was seen, or the memory never held it), the robot looks at the tables no visit went
//! to, nearest first, while the plan has room. The paper's rule is the visits alone; the search is
//! what a robot does next, and the fetch evaluation reports both.

use std::collections::{HashMap, VecDeque};

use obm_world::{House, ObjectClass, Room, Table};
use serde::{Deserialize, Serialize};

use crate::estimator::Hypothesis;

/// The paper's fetch task counts success within 10 visits.
pub const MAX_VISITS: usize = 10;

/// Slots below this confidence are not worth a visit: they hold no object (yet).
pub const MIN_CONFIDENCE: f64 = 0.02;

/// A slot whose most likely class is another one is still visited (after those of the class) when it
/// gives the class at least this probability.
pub const MIN_CLASS_PROBABILITY: f64 = 0.1;

/// How far from the spot it looks at one look sees (m): half the 0.3 m table, the paper's wrong-table
/// penalty. A slot within it of a spot already planned on the same table gets no visit of its own:
/// that look covers it (two slots often hold one object).
pub const LOOK_RADIUS: f64 = 0.15;

/// Confidences closer than this count as tied.
const TIE: f64 = 1e-6;

/// One place to look.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Visit {
    pub slot: usize,
    pub confidence: f64,
    /// The slot's probability of the requested class (absent for a query by slot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_probability: Option<f64>,
    pub table: u32,
    /// On the table, in its frame.
    pub offset: [f64; 2],
    /// In the world, on the table top.
    pub position: [f64; 3],
    /// The room the table stands in, if the house has rooms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room: Option<u32>,
    /// Length of the way from the previous visit (or the start).
    pub distance: f64,
}

/// An ordered plan of visits with the way between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FetchPlan {
    /// The class asked for (absent for a query by slot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<ObjectClass>,
    pub start: [f64; 2],
    pub visits: Vec<Visit>,
    /// The way on the floor: the start, the doors, every visit's table.
    pub path: Vec<[f64; 2]>,
    /// Total length of `path`.
    pub length: f64,
    /// After the visits, if none found it: the tables no visit went to, nearest first, one look at
    /// each table's middle, [`MAX_VISITS`] looks in all (none for a query by slot).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub search: Vec<SearchLook>,
    /// The search's way on the floor: from the last visit (or the start) through the doors to every
    /// searched table's middle (empty without a search; not counted in `length`, the paper's figure).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub search_path: Vec<[f64; 2]>,
}

/// A look at a table the memory gave no reason to visit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchLook {
    pub table: u32,
    /// The table's middle, in the world, on the table top.
    pub position: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room: Option<u32>,
    /// Length of the way from the previous look (the last visit, or the start).
    pub distance: f64,
}

impl FetchPlan {
    /// A plan that has not left `start` yet.
    fn empty(class: Option<ObjectClass>, start: [f64; 2]) -> Self {
        FetchPlan { class, start, visits: vec![], path: vec![start], length: 0.0, search: vec![], search_path: vec![] }
    }

    /// Every place the plan looks, in order: the visits, then the search.
    pub fn looks(&self) -> impl Iterator<Item = Look> + '_ {
        let visits = self.visits.iter().map(|v| Look { table: v.table, offset: v.offset, distance: v.distance });
        visits.chain(self.search.iter().map(|s| Look { table: s.table, offset: [0.0; 2], distance: s.distance }))
    }
}

/// Where one look of a plan looks (a visit or a search look).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    pub table: u32,
    /// On the table, in its frame.
    pub offset: [f64; 2],
    /// Length of the way from the previous look (or the start).
    pub distance: f64,
}

/// Plans where to look for an object of `class`, starting at `start` on the floor.
///
/// First the slots whose most likely class is `class`, by confidence (the paper's rule); then, while
/// the plan has room, the slots that only give the class some probability (at least
/// [`MIN_CLASS_PROBABILITY`]), by the confidence they put on it (confidence times class probability).
/// A memory that half-believes a cushion is a basket then still sends the robot there rather than
/// answering with an empty plan; each visit carries the class probability it was planned on.
pub fn plan_class(hypotheses: &[Hypothesis], house: &House, class: ObjectClass, start: [f64; 2]) -> FetchPlan {
    let p = |h: &Hypothesis| h.class_probs.get(class.index()).copied().unwrap_or(0.0);
    // Each slot worth a visit goes to one of the two groups, with the score it is ranked by.
    let mut of_class: Vec<(&Hypothesis, f64)> = vec![];
    let mut maybe: Vec<(&Hypothesis, f64)> = vec![];
    for h in hypotheses.iter().filter(|h| h.confidence >= MIN_CONFIDENCE) {
        if h.class() == Some(class) {
            of_class.push((h, h.confidence));
        } else if p(h) >= MIN_CLASS_PROBABILITY {
            maybe.push((h, h.confidence * p(h)));
        }
    }
    let mut plan = FetchPlan::empty(Some(class), start);
    let mut here = start;
    for remaining in [&mut of_class, &mut maybe] {
        remaining.sort_by(|a, b| b.1.total_cmp(&a.1));
        while plan.visits.len() < MAX_VISITS && !remaining.is_empty() {
            // Among the slots tied with the best one left, the nearest.
            let top = remaining[0].1;
            let tied = remaining.iter().take_while(|(_, score)| top - score <= TIE).count();
            let (i, _) = remaining[..tied]
                .iter()
                .enumerate()
                .filter_map(|(i, (h, _))| Some((i, walk(house, here, floor_of(house, h)?).1)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((0, 0.0));
            let (h, _) = remaining.remove(i);
            let covered = plan.visits.iter().any(|v| v.table == h.table() && dist(v.offset, h.offset) <= LOOK_RADIUS);
            if covered {
                continue;
            }
            if let Some(to) = push_visit(&mut plan, house, here, h, Some(p(h))) {
                here = to;
            }
        }
    }
    push_search(&mut plan, house, here);
    plan
}

/// Appends the search: the tables no visit went to, each time the nearest (on foot) from where the
/// robot is, until the plan holds [`MAX_VISITS`] looks.
fn push_search(plan: &mut FetchPlan, house: &House, mut here: [f64; 2]) {
    let mut left: Vec<&Table> = house.tables.iter().filter(|t| plan.visits.iter().all(|v| v.table != t.id)).collect();
    while plan.visits.len() + plan.search.len() < MAX_VISITS && !left.is_empty() {
        let (i, (way, distance)) = left
            .iter()
            .map(|t| walk(house, here, floor_at(t, [0.0, 0.0])))
            .enumerate()
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1).then(a.0.cmp(&b.0)))
            .expect("non-empty");
        let table = left.remove(i);
        if plan.search_path.is_empty() {
            plan.search_path.push(here);
        }
        plan.search_path.extend(way.into_iter().skip(1));
        here = floor_at(table, [0.0, 0.0]);
        plan.search.push(SearchLook {
            table: table.id,
            position: table.to_world([0.0, 0.0, 0.0]),
            room: room_of(house, table, here),
            distance,
        });
    }
}

/// The way to one slot (a query by slot id); `None` for an unknown slot.
pub fn plan_slot(hypotheses: &[Hypothesis], house: &House, slot: usize, start: [f64; 2]) -> Option<FetchPlan> {
    let h = hypotheses.iter().find(|h| h.slot == slot)?;
    let mut plan = FetchPlan::empty(None, start);
    push_visit(&mut plan, house, start, h, None)?;
    Some(plan)
}

/// Appends a visit of `h` and the way to it; returns where the robot then is.
fn push_visit(
    plan: &mut FetchPlan,
    house: &House,
    from: [f64; 2],
    h: &Hypothesis,
    class_probability: Option<f64>,
) -> Option<[f64; 2]> {
    let table = house.table(h.table())?;
    let position = table.to_world([h.offset[0], h.offset[1], 0.0]);
    let to = floor_at(table, h.offset);
    let (way, distance) = walk(house, from, to);
    plan.path.extend(way.into_iter().skip(1));
    plan.length += distance;
    plan.visits.push(Visit {
        slot: h.slot,
        confidence: h.confidence,
        class_probability,
        table: table.id,
        offset: h.offset,
        position,
        room: room_of(house, table, to),
        distance,
    });
    Some(to)
}

fn floor_of(house: &House, h: &Hypothesis) -> Option<[f64; 2]> {
    Some(floor_at(house.table(h.table())?, h.offset))
}

/// The floor below a point of a table's top, given in the table's frame.
fn floor_at(table: &Table, offset: [f64; 2]) -> [f64; 2] {
    let p = table.to_world([offset[0], offset[1], 0.0]);
    [p[0], p[1]]
}

/// The room a table stands in: the house's record of it, else the room holding `floor` (on it).
fn room_of(house: &House, table: &Table, floor: [f64; 2]) -> Option<u32> {
    table.room.or_else(|| room_at(house, floor).map(|r| r.id))
}

fn room_at(house: &House, p: [f64; 2]) -> Option<&Room> {
    house.rooms.iter().find(|r| r.contains(p))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The middle of the wall two touching rooms share (their door), if they touch.
pub fn door(a: &Room, b: &Room) -> Option<[f64; 2]> {
    let overlap = |lo1: f64, hi1: f64, lo2: f64, hi2: f64| {
        let (lo, hi) = (lo1.max(lo2), hi1.min(hi2));
        (hi >= lo).then_some((lo + hi) / 2.0)
    };
    let close = |x: f64, y: f64| (x - y).abs() < 1e-6;
    if close(a.max[0], b.min[0]) || close(b.max[0], a.min[0]) {
        let x = if close(a.max[0], b.min[0]) { a.max[0] } else { a.min[0] };
        return overlap(a.min[1], a.max[1], b.min[1], b.max[1]).map(|y| [x, y]);
    }
    if close(a.max[1], b.min[1]) || close(b.max[1], a.min[1]) {
        let y = if close(a.max[1], b.min[1]) { a.max[1] } else { a.min[1] };
        return overlap(a.min[0], a.max[0], b.min[0], b.max[0]).map(|x| [x, y]);
    }
    None
}

/// The way from `from` to `to` through the doors of the fewest rooms, and its length. Straight when
/// both are in one room, or outside the rooms' plan.
pub fn walk(house: &House, from: [f64; 2], to: [f64; 2]) -> (Vec<[f64; 2]>, f64) {
    let straight = (vec![from, to], dist(from, to));
    let (Some(a), Some(b)) = (room_at(house, from), room_at(house, to)) else { return straight };
    if a.id == b.id {
        return straight;
    }
    // Breadth-first over the door graph: the fewest rooms on the way.
    let mut previous: HashMap<u32, u32> = HashMap::new();
    let mut queue = VecDeque::from([a.id]);
    while let Some(r) = queue.pop_front() {
        if r == b.id {
            break;
        }
        for &n in house.room(r).map(|r| r.neighbors.as_slice()).unwrap_or(&[]) {
            if n != a.id && !previous.contains_key(&n) {
                previous.insert(n, r);
                queue.push_back(n);
            }
        }
    }
    if !previous.contains_key(&b.id) {
        return straight; // no door leads there: the plan says so by its straight line
    }
    let mut rooms = vec![b.id];
    while let Some(&p) = previous.get(rooms.last().expect("non-empty")) {
        rooms.push(p);
    }
    rooms.reverse();
    let mut way = vec![from];
    for pair in rooms.windows(2) {
        let (r1, r2) = (house.room(pair[0]), house.room(pair[1]));
        if let Some(d) = r1.zip(r2).and_then(|(r1, r2)| door(r1, r2)) {
            way.push(d);
        }
    }
    way.push(to);
    let length = way.windows(2).map(|w| dist(w[0], w[1])).sum();
    (way, length)
}

#[cfg(test)]
mod tests {
    use obm_world::{Pose2, Table};

    use super::*;

    /// Three rooms in a row, 0 | 1 | 2, each 2 x 2; a table in room 0 and one in room 2.
    fn house() -> House {
        let room = |id: u32, x: f64, neighbors: Vec<u32>| Room {
            id,
            name: format!("room {id}"),
            min: [x, 0.0],
            max: [x + 2.0, 2.0],
            neighbors,
        };
        let table = |id: u32, x: f64, room: u32| Table {
            id,
            pose: Pose2::new(x, 1.0, 0.0),
            size: [0.3, 0.3],
            height: 0.5,
            room: Some(room),
            location: None,
        };
        House {
            rooms: vec![room(0, 0.0, vec![1]), room(1, 2.0, vec![0, 2]), room(2, 4.0, vec![1])],
            tables: vec![table(0, 1.0, 0), table(1, 5.0, 2)],
        }
    }

    fn slot(slot: usize, confidence: f64, table: usize, class: ObjectClass) -> Hypothesis {
        let mut table_probs = vec![0.0; 2];
        table_probs[table] = 1.0;
        let mut class_probs = vec![0.0; ObjectClass::ALL.len()];
        class_probs[class.index()] = 0.9;
        Hypothesis { slot, confidence, table_probs, offset: [0.0, 0.0], class_probs }
    }

    #[test]
    fn visits_slots_of_the_class_by_confidence_through_the_doors() {
        let h = vec![
            slot(0, 0.2, 0, ObjectClass::Plant),
            slot(1, 0.5, 1, ObjectClass::Plant),
            slot(2, 0.3, 0, ObjectClass::Cushion),
            slot(3, 0.001, 0, ObjectClass::Plant), // holds nothing: never visited
        ];
        let plan = plan_class(&h, &house(), ObjectClass::Plant, [1.0, 0.5]);
        assert_eq!(plan.visits.iter().map(|v| v.slot).collect::<Vec<_>>(), vec![1, 0]);
        // start (room 0) -> door 0|1 -> door 1|2 -> table 1 -> door 1|2 -> door 0|1 -> table 0
        assert_eq!(plan.path, vec![[1.0, 0.5], [2.0, 1.0], [4.0, 1.0], [5.0, 1.0], [4.0, 1.0], [2.0, 1.0], [1.0, 1.0]]);
        let first = (1.0f64 + 0.25).sqrt() + 2.0 + 1.0;
        assert!((plan.visits[0].distance - first).abs() < 1e-12);
        assert!((plan.length - (first + 4.0)).abs() < 1e-12);
        assert_eq!(plan.visits[0].room, Some(2));
    }

    #[test]
    fn a_slot_next_to_a_planned_look_gets_no_visit_of_its_own() {
        let mut near = slot(1, 0.3, 1, ObjectClass::Plant);
        near.offset = [0.1, 0.0]; // 0.1 m from slot 0's spot on the same table: the same look
        let mut far = slot(2, 0.2, 1, ObjectClass::Plant);
        far.offset = [0.1, 0.12]; // 0.156 m away: a look of its own
        let h = vec![slot(0, 0.5, 1, ObjectClass::Plant), near, far, slot(3, 0.1, 0, ObjectClass::Plant)];
        let plan = plan_class(&h, &house(), ObjectClass::Plant, [1.0, 0.5]);
        assert_eq!(plan.visits.iter().map(|v| v.slot).collect::<Vec<_>>(), vec![0, 2, 3]);
    }

    #[test]
    fn ties_go_to_the_nearest_slot_first() {
        let h = vec![slot(0, 0.4, 1, ObjectClass::Mug), slot(1, 0.4, 0, ObjectClass::Mug)];
        let plan = plan_class(&h, &house(), ObjectClass::Mug, [0.5, 0.5]);
        assert_eq!(plan.visits.iter().map(|v| v.slot).collect::<Vec<_>>(), vec![1, 0]);
        let from_far = plan_class(&h, &house(), ObjectClass::Mug, [5.5, 0.5]);
        assert_eq!(from_far.visits.iter().map(|v| v.slot).collect::<Vec<_>>(), vec![0, 1]);
    }

    #[test]
    fn slots_that_only_may_be_of_the_class_come_after_those_that_are() {
        let mut unsure = slot(0, 0.6, 0, ObjectClass::Plant);
        unsure.class_probs[ObjectClass::Basket.index()] = 0.3; // plant .9 > basket .3
        let mut less_sure = slot(1, 0.9, 1, ObjectClass::Cushion);
        less_sure.class_probs[ObjectClass::Basket.index()] = 0.15; // .9 x .15 < .6 x .3
        let mut barely = slot(2, 0.9, 1, ObjectClass::Cushion);
        barely.class_probs[ObjectClass::Basket.index()] = 0.05; // below MIN_CLASS_PROBABILITY
        let mut sure = slot(3, 0.1, 1, ObjectClass::Basket);
        sure.offset = [0.0, 0.3]; // not where slot 1 is: a look of its own
        let plan = plan_class(&[unsure, less_sure, barely, sure], &house(), ObjectClass::Basket, [0.5, 0.5]);
        assert_eq!(plan.visits.iter().map(|v| v.slot).collect::<Vec<_>>(), vec![3, 0, 1]);
        let p: Vec<f64> = plan.visits.iter().map(|v| v.class_probability.unwrap()).collect();
        assert_eq!(p, vec![0.9, 0.3, 0.15]);
    }

    #[test]
    fn a_class_nobody_holds_gives_no_visits_but_a_search_and_a_slot_query_one_visit() {
        let h = vec![slot(0, 0.9, 0, ObjectClass::Plant)];
        let plan = plan_class(&h, &house(), ObjectClass::Basket, [4.5, 0.5]);
        assert!(plan.visits.is_empty() && plan.length == 0.0);
        // Nearest first from the start in room 2: table 1 (in it), then table 0 through two doors.
        assert_eq!(plan.search.iter().map(|s| s.table).collect::<Vec<_>>(), vec![1, 0]);
        assert!((plan.search[0].distance - (0.25f64 + 0.25).sqrt()).abs() < 1e-12);
        assert!((plan.search[1].distance - 4.0).abs() < 1e-12);
        assert_eq!(plan.search[1].room, Some(0));
        // The search's way: from the start to table 1's middle, then back through both doors to table 0.
        assert_eq!(plan.search_path, vec![[4.5, 0.5], [5.0, 1.0], [4.0, 1.0], [2.0, 1.0], [1.0, 1.0]]);
        assert_eq!(plan.path, vec![[4.5, 0.5]], "the visits' way goes nowhere");
        let plan = plan_slot(&h, &house(), 0, [0.5, 0.5]).unwrap();
        assert_eq!(plan.visits.len(), 1);
        assert!(plan.search.is_empty() && plan.search_path.is_empty(), "a query by slot goes to the slot only");
        assert!(plan_slot(&h, &house(), 7, [0.5, 0.5]).is_none());
    }

    #[test]
    fn the_search_skips_the_visited_tables_and_stops_at_the_plan_size() {
        let plan = plan_class(&[slot(0, 0.9, 0, ObjectClass::Plant)], &house(), ObjectClass::Plant, [0.5, 0.5]);
        assert_eq!(plan.visits.len(), 1);
        assert_eq!(plan.search.iter().map(|s| s.table).collect::<Vec<_>>(), vec![1], "table 0 had its visit");
        let looks: Vec<u32> = plan.looks().map(|l| l.table).collect();
        assert_eq!(looks, vec![0, 1]);
        assert_eq!(plan.search_path.first(), plan.path.last(), "the search starts where the visits end");

        // Ten slots of the class on ten spots of table 0 fill the plan: no room for a search.
        let spread: Vec<Hypothesis> = (0..12)
            .map(|i| {
                let mut h = slot(i, 0.9 - 0.01 * i as f64, 0, ObjectClass::Plant);
                h.offset = [0.0, 0.2 * i as f64];
                h
            })
            .collect();
        let plan = plan_class(&spread, &house(), ObjectClass::Plant, [0.5, 0.5]);
        assert_eq!((plan.visits.len(), plan.search.len()), (MAX_VISITS, 0));
    }
}

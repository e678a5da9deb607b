//! The paper's fetch task, played out in the simulated house.
//!
//! After an episode the robot is asked for an object of a class it has seen. It follows the memory's
//! plan ([`fetch::plan_class`]: slots of the class by confidence, ties by distance) from where it
//! stands, and at each visit looks at the planned table while the objects keep moving. A visit finds
//! the object when one of the requested class stands on that table within [`FOUND_RADIUS`] of the
//! planned offset. Each visit takes one observation interval, as the robot's moves between two
//! observations do in the episodes, so visit `i` (from 0) sees the world of frame `steps + i`: the
//! episode is simulated [`fetch::MAX_VISITS`] steps further than the memory is shown.

use std::collections::BTreeMap;

use obm_world::episode::Episode;
use obm_world::sim::household::Frame;
use obm_world::{House, ObjectClass};
use rand::SeedableRng;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::estimator::Hypothesis;
use crate::fetch::{self, FetchPlan};

/// How near the planned offset an object must stand to be found: what one look sees
/// ([`fetch::LOOK_RADIUS`]; the robot looks at the spot the memory gives and sees around it).
pub const FOUND_RADIUS: f64 = fetch::LOOK_RADIUS;

/// What the robot is asked for and where it stands when asked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FetchQuery {
    pub class: ObjectClass,
    pub start: [f64; 2],
}

impl FetchQuery {
    /// Query `index` of run `seed` after `episode`: a class drawn among the objects the episode showed
    /// (an object drawn uniformly, so classes count as often as their objects were seen), asked where
    /// the robot last stood. `None` when the episode showed no object.
    pub fn draw(episode: &Episode, frames: &[Frame], seed: u64, index: u64) -> Option<FetchQuery> {
        let mut seen: Vec<u32> = episode.steps.iter().filter_map(|s| s.observed).collect();
        seen.sort_unstable();
        seen.dedup();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xFE7C);
        let &object = seen.choose(&mut rng)?;
        let last = episode.steps.len().checked_sub(1)?;
        let class = frames.get(last)?.objects.get(object as usize)?.class;
        let start = episode.steps[last].robot.map(|r| [r.position[0], r.position[1]]).unwrap_or_else(|| {
            episode.house.as_ref().and_then(|h| h.tables.first()).map_or([0.0; 2], |t| [t.pose.x, t.pose.y])
        });
        Some(FetchQuery { class, start })
    }
}

/// How one query went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FetchOutcome {
    pub class: ObjectClass,
    /// Visits the plan holds (at most [`fetch::MAX_VISITS`]).
    pub planned: usize,
    /// Search looks after them ([`FetchPlan::search`]).
    #[serde(default)]
    pub searched: usize,
    /// The look (from 1; the visits first, then the search) that found the object, if one did.
    pub found_at: Option<usize>,
    /// Walking distance until found (or over the whole plan).
    pub distance: f64,
}

impl FetchOutcome {
    /// Found by one of the memory's visits (the paper's rule), not by the search after them.
    pub fn found_by_memory(&self) -> bool {
        self.found_at.is_some_and(|v| v <= self.planned)
    }
}

/// Plans with `hypotheses` and plays the plan against the world after the episode: `later[i]` is the
/// world at look `i` (a visit, or a search look after the visits).
pub fn play(hypotheses: &[Hypothesis], house: &House, query: &FetchQuery, later: &[Frame]) -> FetchOutcome {
    let plan: FetchPlan = fetch::plan_class(hypotheses, house, query.class, query.start);
    let mut outcome = FetchOutcome {
        class: query.class,
        planned: plan.visits.len(),
        searched: plan.search.len(),
        found_at: None,
        distance: 0.0,
    };
    for (i, look) in plan.looks().enumerate() {
        outcome.distance += look.distance;
        let Some(frame) = later.get(i) else { break };
        let found = frame.objects.iter().any(|o| {
            o.class == query.class
                && o.table == look.table
                && (o.offset[0] - look.offset[0]).hypot(o.offset[1] - look.offset[1]) <= FOUND_RADIUS
        });
        if found {
            outcome.found_at = Some(i + 1);
            break;
        }
    }
    outcome
}

/// Success rate and visits, over queries (and per class): by the memory's visits alone (the paper's
/// rule), and with the search after them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FetchTally {
    pub queries: usize,
    /// Queries one of the memory's visits found.
    pub found: usize,
    /// Sum of the visits of those queries.
    pub visits_when_found: usize,
    /// Sum of their walking distance.
    pub distance_when_found: f64,
    /// Queries whose plan had no visit (no slot believed to be of the class).
    pub empty_plans: usize,
    /// Queries found by a visit or, after the visits, by the search.
    #[serde(default)]
    pub found_with_search: usize,
    /// Sum of the looks (visits and search looks) of those queries.
    #[serde(default)]
    pub looks_when_found_with_search: usize,
}

impl FetchTally {
    pub fn add(&mut self, o: &FetchOutcome) {
        self.queries += 1;
        self.empty_plans += usize::from(o.planned == 0);
        if let Some(v) = o.found_at {
            self.found_with_search += 1;
            self.looks_when_found_with_search += v;
            if o.found_by_memory() {
                self.found += 1;
                self.visits_when_found += v;
                self.distance_when_found += o.distance;
            }
        }
    }

    pub fn merge(&mut self, other: &FetchTally) {
        self.queries += other.queries;
        self.found += other.found;
        self.visits_when_found += other.visits_when_found;
        self.distance_when_found += other.distance_when_found;
        self.empty_plans += other.empty_plans;
        self.found_with_search += other.found_with_search;
        self.looks_when_found_with_search += other.looks_when_found_with_search;
    }

    /// Share of queries that one of the memory's visits found (at most [`fetch::MAX_VISITS`]): the
    /// paper's success rate.
    pub fn success_rate(&self) -> f64 {
        self.found as f64 / self.queries.max(1) as f64
    }

    /// Mean number of slots visited by the successful queries (the paper's "hypotheses examined").
    pub fn mean_visits(&self) -> f64 {
        self.visits_when_found as f64 / self.found.max(1) as f64
    }

    /// Mean walking distance of the successful queries (metres).
    pub fn mean_distance(&self) -> f64 {
        self.distance_when_found / self.found.max(1) as f64
    }

    /// Share of queries found within [`fetch::MAX_VISITS`] looks, the search after the visits included.
    pub fn success_rate_with_search(&self) -> f64 {
        self.found_with_search as f64 / self.queries.max(1) as f64
    }

    /// Mean number of looks (visits and search looks) of the queries found with the search.
    pub fn mean_looks_with_search(&self) -> f64 {
        self.looks_when_found_with_search as f64 / self.found_with_search.max(1) as f64
    }
}

/// The fetch results of one method.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FetchReport {
    pub all: FetchTally,
    pub by_class: BTreeMap<String, FetchTally>,
}

impl FetchReport {
    /// The figures a run's JSON holds: the rates over every query, and by class.
    pub fn figures(&self) -> FetchFigures {
        let t = &self.all;
        FetchFigures {
            queries: t.queries,
            success_rate: t.success_rate(),
            mean_visits: t.mean_visits(),
            mean_distance: t.mean_distance(),
            empty_plans: t.empty_plans,
            success_rate_with_search: t.success_rate_with_search(),
            mean_looks_with_search: t.mean_looks_with_search(),
            by_class: self.by_class.iter().map(|(class, t)| (class.clone(), t.into())).collect(),
        }
    }

    pub fn add(&mut self, o: &FetchOutcome) {
        self.all.add(o);
        self.by_class.entry(o.class.to_string()).or_default().add(o);
    }

    pub fn merge(mut self, other: &FetchReport) -> FetchReport {
        self.all.merge(&other.all);
        for (class, tally) in &other.by_class {
            self.by_class.entry(class.clone()).or_default().merge(tally);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use obm_world::episode::Split;
    use obm_world::sim::{Configuration, HouseholdConfig, household};

    /// A slot that believes exactly what frame `frame` shows of object `object`.
    fn belief_of(frame: &Frame, house: &House, object: usize, slot: usize, confidence: f64) -> Hypothesis {
        let o = frame.objects[object];
        let mut h = Hypothesis::on_table(slot, confidence, o.table, house, o.offset);
        h.class_probs = ObjectClass::ALL.iter().map(|&c| f64::from(u8::from(c == o.class))).collect();
        h
    }

    #[test]
    fn a_memory_of_where_the_object_will_be_finds_it_at_the_first_visit_and_a_wrong_one_does_not() {
        let mut config = HouseholdConfig::new(Configuration::A);
        config.steps = 20 + fetch::MAX_VISITS;
        let sim = household::generate(&config, Split::Test, 3, 0);
        let house = sim.episode.house.clone().unwrap();
        let later = &sim.frames[20..];
        let object = 0;
        let class = later[0].objects[object].class;
        let query = FetchQuery { class, start: [0.0, 0.0] };

        let right = vec![belief_of(&later[0], &house, object, 0, 1.0)];
        let outcome = play(&right, &house, &query, later);
        assert_eq!(outcome.found_at, Some(1));
        assert_eq!(outcome.planned, 1);

        // The same belief on a table where no object of the class stands is never found.
        let empty_table = house
            .tables
            .iter()
            .find(|t| later.iter().all(|f| f.objects.iter().all(|o| o.table != t.id || o.class != class)))
            .expect("some table never holds the class")
            .id;
        let mut wrong = right[0].clone();
        wrong.table_probs = Hypothesis::on_table(0, 0.0, empty_table, &house, [0.0; 2]).table_probs;
        let outcome = play(&[wrong.clone()], &house, &query, later);
        assert!(!outcome.found_by_memory());
        // The search after it looks at the other tables, nearest first, and finds one there unless
        // the object stands off their middles (or keeps moving away from the looks).
        assert_eq!((outcome.planned, outcome.searched), (1, house.tables.len() - 1));
        if let Some(v) = outcome.found_at {
            assert!(v > 1, "found by the search, not by the wrong visit");
            let plan = fetch::plan_class(&[wrong.clone()], &house, class, query.start);
            let look = plan.looks().nth(v - 1).unwrap();
            assert!(later[v - 1].objects.iter().any(|o| o.class == class && o.table == look.table));
        }

        // Wrong first (more confident), right second: found at the second visit.
        wrong.confidence = 2.0;
        let right_second = belief_of(&later[1], &house, object, 1, 1.0);
        let outcome = play(&[wrong, right_second], &house, &query, later);
        assert_eq!(outcome.planned, 2);
        assert_eq!(outcome.found_at, Some(2));

        let mut tally = FetchTally::default();
        tally.add(&outcome);
        tally.add(&FetchOutcome { class, planned: 0, searched: 8, found_at: None, distance: 0.0 });
        tally.add(&FetchOutcome { class, planned: 1, searched: 7, found_at: Some(4), distance: 3.0 });
        assert_eq!((tally.success_rate(), tally.mean_visits(), tally.empty_plans), (1.0 / 3.0, 2.0, 1));
        assert_eq!((tally.success_rate_with_search(), tally.mean_looks_with_search()), (2.0 / 3.0, 3.0));
    }

    #[test]
    fn queries_ask_for_a_class_the_episode_showed() {
        let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 1, 4);
        for i in 0..20 {
            let q = FetchQuery::draw(&sim.episode, &sim.frames, 1, i).unwrap();
            let shown = sim
                .episode
                .steps
                .iter()
                .filter_map(|s| s.observed)
                .any(|o| sim.frames.last().unwrap().objects[o as usize].class == q.class);
            assert!(shown, "query {i} asks for {:?}", q.class);
        }
    }
}

/// What `obm eval --task fetch --json` writes for one method (beside what ran): see [`FetchTally`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FetchFigures {
    pub queries: usize,
    pub success_rate: f64,
    pub mean_visits: f64,
    pub mean_distance: f64,
    pub empty_plans: usize,
    pub success_rate_with_search: f64,
    pub mean_looks_with_search: f64,
    pub by_class: BTreeMap<String, FetchClassFigures>,
}

/// The fetch figures of the queries for one class.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FetchClassFigures {
    pub queries: usize,
    pub success_rate: f64,
    pub mean_visits: f64,
    pub success_rate_with_search: f64,
}

impl From<&FetchTally> for FetchClassFigures {
    fn from(t: &FetchTally) -> Self {
        FetchClassFigures {
            queries: t.queries,
            success_rate: t.success_rate(),
            mean_visits: t.mean_visits(),
            success_rate_with_search: t.success_rate_with_search(),
        }
    }
}

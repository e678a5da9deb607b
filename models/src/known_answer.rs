//! Known-answer episodes: short hand-made observation streams of a household whose right answer is
//! known, a behavioural check of a memory beside the aggregate figures of [`crate::metrics`].
//!
//! Aggregate figures over thousands of simulated episodes can hide a fault a robot would notice at
//! once (two weights of one recipe, better on every figure, kept an object's old place above its
//! fresh sighting; models/weights/README.md). Each episode here puts one habit of a memory to the
//! test: a repeated sighting, a jump, two objects on one table, a move seen, three tables at once.
//!
//! Every episode keeps to the simulator's laws (each class moves at its speed along its axis between
//! two observations, the jumper lands at the same offset on the next table in the house's order), so
//! that a memory which learnt those laws is right to use them.
//!
//! The answer is read the way the paper's metrics read a memory: with J objects in the episode, the
//! J most confident slots must hold each object on its table, and, where the episode says so, within
//! a tolerance of where it was last seen. The clouds are real ones from the simulator (a test
//! episode's first detection of each class, moved with the object), so that learned models see what
//! they were trained on; the house is that episode's. [`houses`] plays the same stories in many
//! houses, [`play`] runs a memory over them and [`score`] says how often it gets each right.

use crate::error::{Result, ensure};
use obm_world::episode::Split;
use obm_world::observation::Detection;
use obm_world::sim::dynamics::{ClassDynamics, Motion};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use obm_world::{House, ObjectClass, Observation, Point3, TableId};
use serde::Serialize;

use crate::estimator::{Estimator, EstimatorError, Hypothesis};

/// One object of an episode and where the right answer has it after the last observation.
#[derive(Debug, Clone, Serialize)]
pub struct Expected {
    /// A short name in the episode's story ("the basket").
    pub label: String,
    pub table: TableId,
    /// Where it was last seen (table frame).
    pub offset: [f64; 2],
    /// How far from `offset` a slot may be and still hold it (None: anywhere on its table, for an
    /// object that may have moved on its table since it was last seen).
    pub tolerance: Option<f64>,
}

/// A hand-made episode and its answer.
#[derive(Debug, Clone)]
pub struct KnownAnswer {
    pub name: &'static str,
    /// The story of the episode in one sentence.
    pub story: String,
    pub house: House,
    pub observations: Vec<Observation>,
    pub objects: Vec<Expected>,
}

/// How a memory did on one episode.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    pub episode: &'static str,
    /// Every object held by one of the J most confident slots.
    pub passed: bool,
    /// Per object, the confidence of the most confident slot that holds it (0: none does).
    pub held: Vec<(String, f64)>,
    /// The most confident slot that holds none of the objects (0 when every slot holds one).
    pub best_other: f64,
    /// The J most confident slots after the last observation.
    pub top: Vec<Hypothesis>,
}

impl Outcome {
    /// The smallest confidence of an object's slot less the largest of a slot holding none: positive
    /// when every object's slot outranks every other slot (how far a memory is from failing).
    pub fn margin(&self) -> f64 {
        self.held.iter().map(|(_, p)| *p).fold(f64::INFINITY, f64::min) - self.best_other
    }

    /// The J most confident slots in one line: table, offset and confidence of each.
    pub fn summary(&self) -> String {
        let slots: Vec<String> = self
            .top
            .iter()
            .map(|h| format!("table {} ({:+.2}, {:+.2}) p {:.2}", h.table(), h.offset[0], h.offset[1], h.confidence))
            .collect();
        slots.join("; ")
    }
}

/// A detection's cloud and where it was seen, to be shown again elsewhere.
#[derive(Debug, Clone)]
struct Cloud {
    offset: [f64; 2],
    points: Vec<Point3>,
}

impl Cloud {
    /// A detection at time `t` of this cloud moved to `offset` on `table`.
    fn seen(&self, t: u64, table: TableId, offset: [f64; 2]) -> Observation {
        let (dx, dy) = ((offset[0] - self.offset[0]) as f32, (offset[1] - self.offset[1]) as f32);
        let points = self.points.iter().map(|p| [p[0] + dx, p[1] + dy, p[2]]).collect();
        Observation::Detection { t, detection: Detection { table, offset, class: None, points: Some(points) } }
    }
}

fn expected(label: &str, table: TableId, offset: [f64; 2], tolerance: Option<f64>) -> Expected {
    Expected { label: label.to_string(), table, offset, tolerance }
}

/// How close to where it was last seen a just-seen object's slot must be: a sixth of the 0.3 m table.
pub const NEAR: f64 = 0.05;

/// The known-answer episodes of `config` in the house of its test episode `index` of `seed`, with
/// that episode's clouds: the same stories in another house and with other meshes for each `index`.
/// None when that episode shows no object of one of the three classes, whose cloud the stories need.
pub fn episodes(config: Configuration, seed: u64, index: u64) -> Result<Option<Vec<KnownAnswer>>> {
    let sim_config = HouseholdConfig::new(config);
    let sim = household::generate(&sim_config, Split::Test, seed, index);
    let house =
        sim.episode.house.clone().ok_or_else(|| crate::Error::Invalid("a household episode has a house".into()))?;
    let first_cloud = |class: ObjectClass| -> Option<Cloud> {
        sim.frames.iter().zip(&sim.episode.steps).find_map(|(frame, step)| match (&step.obs, frame.observed) {
            (Observation::Detection { detection: d, .. }, Some(i)) if frame.objects[i].class == class => {
                Some(Cloud { offset: d.offset, points: d.points.clone()? })
            }
            _ => None,
        })
    };
    let habits = config.classes();
    let class_where = |habit: fn(&ClassDynamics) -> bool| {
        habits
            .iter()
            .find(|d| habit(d))
            .map(|d| d.class)
            .ok_or_else(|| crate::Error::Invalid("every configuration has each habit".into()))
    };
    let (sideways, forward, jumper) = (
        class_where(|d| d.motion == Motion::Horizontal)?,
        class_where(|d| d.motion == Motion::Vertical)?,
        class_where(|d| d.teleports)?,
    );
    let names = |class: ObjectClass| format!("the {}", class.to_string().to_lowercase());
    let (name_s, name_f, name_j) = (names(sideways), names(forward), names(jumper));
    let (Some(cloud_s), Some(cloud_f), Some(cloud_j)) =
        (first_cloud(sideways), first_cloud(forward), first_cloud(jumper))
    else {
        return Ok(None);
    };
    let ids: Vec<TableId> = house.tables.iter().map(|t| t.id).collect();
    ensure!(ids.len() >= 7, Invalid, "the known-answer episodes need a house of at least 7 tables");
    // Tables apart in the world's order, and the table a jumper on `t1` lands on.
    let (t0, t1, t2, after_t1) = (ids[0], ids[3], ids[6], ids[4]);
    let empty = |t: u64| Observation::Empty { t };
    // Each class moves as the simulator moves it between two observations (`Motion::speed`, scaled,
    // times the seconds between observations): 1 cm along x, 1 cm along y, or 0.5 cm along both.
    let seconds = sim_config.dynamics.speed_scale * sim_config.dynamics.seconds_per_observation();
    let along = |class: ObjectClass, start: [f64; 2], t: u64| {
        let v = config.dynamics_of(class).expect("a class of the configuration").motion.speed();
        [start[0] + v[0] * seconds * t as f64, start[1] + v[1] * seconds * t as f64]
    };

    let jump = {
        let s = |t: u64| cloud_s.seen(t, t0, along(sideways, [-0.06, 0.0], t));
        let j = |t: u64| along(jumper, [-0.005, -0.005], t);
        KnownAnswer {
            name: "jump",
            story: format!(
                "{name_s} is seen four times on table {t0}; {name_j} twice on table {t1}, then once on table \
                 {after_t1}, the next in the house's order, after it jumped there as the simulator's jumps go"
            ),
            house: house.clone(),
            observations: vec![
                s(0),
                cloud_j.seen(1, t1, j(1)),
                s(2),
                cloud_j.seen(3, t1, j(3)),
                s(4),
                empty(5),
                s(6),
                empty(8),
                empty(10),
                cloud_j.seen(12, after_t1, j(12)),
            ],
            objects: vec![
                expected(&name_s, t0, along(sideways, [-0.06, 0.0], 6), None),
                expected(&name_j, after_t1, j(12), Some(NEAR)),
            ],
        }
    };
    let repeat = {
        let f = |t: u64| along(forward, [0.03, -0.04], t);
        KnownAnswer {
            name: "repeat",
            story: format!("{name_f} is seen four times in a row on table {t1}, then three empty looks"),
            house: house.clone(),
            observations: (0..4).map(|t| cloud_f.seen(t, t1, f(t))).chain((4..7).map(empty)).collect(),
            objects: vec![expected(&name_f, t1, f(3), Some(NEAR))],
        }
    };
    let neighbours = {
        let (a, b) = (|t: u64| along(sideways, [-0.08, -0.07], t), |t: u64| along(forward, [0.08, 0.02], t));
        KnownAnswer {
            name: "neighbours",
            story: format!(
                "{name_s} and {name_f} share table {t2}, about 0.2 m apart, and are seen in turn, three times each"
            ),
            house: house.clone(),
            observations: (0..6)
                .map(|t| if t % 2 == 0 { cloud_s.seen(t, t2, a(t)) } else { cloud_f.seen(t, t2, b(t)) })
                .collect(),
            objects: vec![expected(&name_s, t2, a(4), Some(NEAR)), expected(&name_f, t2, b(5), Some(NEAR))],
        }
    };
    let moved = {
        let f = |t: u64| along(forward, [0.02, -0.12], t);
        KnownAnswer {
            name: "moved",
            story: format!(
                "{name_f} is seen twice on table {t0}, then, after eleven empty looks, 0.12 m further along its axis"
            ),
            house: house.clone(),
            observations: std::iter::once(cloud_f.seen(0, t0, f(0)))
                .chain(std::iter::once(cloud_f.seen(1, t0, f(1))))
                .chain((2..13).map(empty))
                .chain(std::iter::once(cloud_f.seen(13, t0, f(13))))
                .collect(),
            objects: vec![expected(&name_f, t0, f(13), Some(NEAR))],
        }
    };
    let three_tables = {
        let (a, b, c) = (
            |t: u64| along(sideways, [0.0, 0.02], t),
            |t: u64| along(forward, [-0.03, -0.02], t),
            |t: u64| along(jumper, [0.03, -0.03], t),
        );
        KnownAnswer {
            name: "three-tables",
            story: format!(
                "{name_s} on table {t0}, {name_f} on table {t1} and {name_j} on table {t2}, each seen once, \
                 then each once more"
            ),
            house: house.clone(),
            observations: vec![
                cloud_s.seen(0, t0, a(0)),
                cloud_f.seen(1, t1, b(1)),
                cloud_j.seen(2, t2, c(2)),
                cloud_s.seen(3, t0, a(3)),
                cloud_f.seen(4, t1, b(4)),
                cloud_j.seen(5, t2, c(5)),
            ],
            objects: vec![
                expected(&name_s, t0, a(3), Some(NEAR)),
                expected(&name_f, t1, b(4), Some(NEAR)),
                expected(&name_j, t2, c(5), Some(NEAR)),
            ],
        }
    };
    Ok(Some(vec![jump, repeat, neighbours, moved, three_tables]))
}

/// Whether `slot` holds `object`: on its table and, where the episode asks, near where it was seen.
pub fn holds(slot: &Hypothesis, object: &Expected) -> bool {
    slot.table() == object.table
        && object
            .tolerance
            .is_none_or(|tol| (slot.offset[0] - object.offset[0]).hypot(slot.offset[1] - object.offset[1]) <= tol)
}

/// Runs `memory`, fresh, over `episode` and reads its answer from the J most confident slots.
pub fn check(episode: &KnownAnswer, memory: &mut dyn Estimator) -> Result<Outcome, EstimatorError> {
    for o in &episode.observations {
        memory.observe(o)?;
    }
    let mut slots = memory.hypotheses().to_vec();
    slots.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let top: Vec<Hypothesis> = slots.iter().take(episode.objects.len()).cloned().collect();
    let passed = episode.objects.iter().all(|o| top.iter().any(|h| holds(h, o)));
    let held = episode
        .objects
        .iter()
        .map(|o| (o.label.clone(), slots.iter().find(|h| holds(h, o)).map_or(0.0, |h| h.confidence)))
        .collect();
    let best_other = slots.iter().find(|h| !episode.objects.iter().any(|o| holds(h, o))).map_or(0.0, |h| h.confidence);
    Ok(Outcome { episode: episode.name, passed, held, best_other, top })
}

/// The episodes of `config` in each of `count` houses: the first `count` test episodes of `seed`
/// that show all three classes (an episode with few objects may lack one).
pub fn houses(config: Configuration, seed: u64, count: usize) -> Result<Vec<Vec<KnownAnswer>>> {
    let mut found = Vec::with_capacity(count);
    let mut index = 0;
    while found.len() < count {
        ensure!(index < 4 * count as u64 + 16, Invalid, "too few test episodes of {config} show all three classes");
        if let Some(episodes) = episodes(config, seed, index)? {
            found.push(episodes);
        }
        index += 1;
    }
    Ok(found)
}

/// How often a memory got one episode right over many houses.
#[derive(Debug, Clone, Serialize)]
pub struct Score {
    pub episode: &'static str,
    pub right: usize,
    pub houses: usize,
    /// The mean of [`Outcome::margin`].
    pub mean_margin: f64,
}

impl Score {
    pub fn share(&self) -> f64 {
        self.right as f64 / self.houses.max(1) as f64
    }
}

/// Every episode of `houses` (from [`houses`]) played by a fresh memory from `memory`: the outcomes
/// of each house, in the episodes' order.
pub fn play<E: Estimator>(
    houses: &[Vec<KnownAnswer>],
    memory: impl Fn(&KnownAnswer) -> Result<E> + Sync,
) -> Result<Vec<Vec<Outcome>>> {
    use rayon::prelude::*;
    houses
        .par_iter()
        .map(|episodes| episodes.iter().map(|e| Ok(check(e, &mut memory(e)?)?)).collect::<Result<Vec<_>>>())
        .collect()
}

/// Each episode's score over the houses [`play`] played.
pub fn score(outcomes: &[Vec<Outcome>]) -> Vec<Score> {
    let names = outcomes.first().map(|h| h.iter().map(|o| o.episode).collect::<Vec<_>>()).unwrap_or_default();
    names
        .iter()
        .enumerate()
        .map(|(i, &episode)| {
            let runs: Vec<&Outcome> = outcomes.iter().map(|h| &h[i]).collect();
            Score {
                episode,
                right: runs.iter().filter(|o| o.passed).count(),
                houses: runs.len(),
                mean_margin: runs.iter().map(|o| o.margin()).sum::<f64>() / runs.len().max(1) as f64,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::Step;

    /// A memory that ignores what it sees and always believes `slots`.
    #[derive(Clone)]
    struct Fixed(Vec<Hypothesis>);

    impl Estimator for Fixed {
        fn observe(&mut self, _: &Observation) -> Result<Step, EstimatorError> {
            Ok(Step::unattended(self.0.clone()))
        }

        fn hypotheses(&self) -> &[Hypothesis] {
            &self.0
        }

        fn name(&self) -> &str {
            "fixed"
        }
    }

    fn table_of(o: &Observation) -> TableId {
        match o {
            Observation::Detection { detection, .. } => detection.table,
            other => panic!("a detection, not {other:?}"),
        }
    }

    fn slot(house: &House, slot: usize, p: f64, object: &Expected, shift: f64) -> Hypothesis {
        Hypothesis::on_table(slot, p, object.table, house, [object.offset[0] + shift, object.offset[1]])
    }

    #[test]
    fn the_answer_is_read_from_the_j_most_confident_slots() {
        let episodes = episodes(Configuration::A, 1, 0).expect("configuration A's episodes").expect("all classes");
        let jump = episodes.iter().find(|e| e.name == "jump").expect("a jump episode");
        let (house, a, b) = (&jump.house, &jump.objects[0], &jump.objects[1]);
        // B's slot left on the table it jumped from.
        let stale = Expected { table: table_of(&jump.observations[1]), ..b.clone() };
        let memory = |p_b: f64, p_stale: f64| {
            Fixed(vec![slot(house, 0, 0.5, a, 0.0), slot(house, 1, p_b, b, 0.01), slot(house, 2, p_stale, &stale, 0.0)])
        };
        let right = check(jump, &mut memory(0.3, 0.2)).expect("a fixed memory takes anything");
        assert!(right.passed && (right.margin() - 0.1).abs() < 1e-12, "{right:?}");
        // The stale slot above the fresh sighting: B is not among the two most confident.
        let stale_first = check(jump, &mut memory(0.2, 0.3)).expect("a fixed memory takes anything");
        assert!(!stale_first.passed && (stale_first.margin() + 0.1).abs() < 1e-12, "{stale_first:?}");
        // A slot on B's table but too far from where B was seen does not hold it.
        let far = check(jump, &mut Fixed(vec![slot(house, 0, 0.5, a, 0.0), slot(house, 1, 0.5, b, NEAR + 0.01)]))
            .expect("a fixed memory takes anything");
        assert!(!far.passed, "{far:?}");
    }

    #[test]
    fn every_configuration_has_its_episodes_with_real_clouds() {
        for (config, house) in Configuration::ALL.into_iter().zip([0, 1, 17]) {
            let episodes = episodes(config, 1, house).expect("the episodes").expect("all three classes");
            assert_eq!(episodes.len(), 5);
            for e in &episodes {
                assert!(!e.objects.is_empty() && e.objects.len() <= 3, "{}", e.name);
                for o in &e.observations {
                    if let Observation::Detection { detection, .. } = o {
                        assert!(detection.points.as_ref().is_some_and(|p| p.len() >= 16), "{}: a cloud", e.name);
                        assert!(e.house.tables.iter().any(|t| t.id == detection.table), "{}", e.name);
                    }
                }
            }
        }
    }
}

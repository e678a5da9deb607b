//! Every hand-built baseline on a hand-made episode whose answer is known: two objects on a house of
//! three tables; A (a plant of configuration A) moves along its table's x axis and is seen often, B (a
//! basket: diagonal motion, teleports) is seen twice on table 1, then once on table 2 after it jumped.

use obm_models::Estimator;
use obm_models::clustering::Clustering;
use obm_models::ds_slam::{DsSlam, DsSlamParams};
use obm_models::estimator::{Hypothesis, Step};
use obm_models::strands::{Strands, StrandsParams};
use obm_models::tracker::{Association, Tracker, TrackerParams};
use obm_world::observation::Detection;
use obm_world::sim::{Configuration, HouseholdConfig, TeleportSchedule};
use obm_world::{House, Observation, Point3, Pose2, Table};

fn house() -> House {
    let table = |id: u32, x: f64| Table {
        id,
        pose: Pose2::new(x, 0.0, 0.0),
        size: [0.3, 0.3],
        height: 0.5,
        room: None,
        location: None,
    };
    House { rooms: vec![], tables: vec![table(0, 0.0), table(1, 1.0), table(2, 2.0)] }
}

/// The true models of the hand-made world: configuration A, one object per table.
fn config() -> HouseholdConfig {
    let mut c = HouseholdConfig::new(Configuration::A);
    c.tables = 3;
    c.objects_per_table = 1;
    c
}

/// A cloud of `height` and horizontal `extent` around `offset` (the descriptor the baselines read).
fn cloud(offset: [f64; 2], height: f32, extent: f32) -> Vec<Point3> {
    let (x, y) = (offset[0] as f32, offset[1] as f32);
    vec![[x - extent / 2.0, y, 0.0], [x + extent / 2.0, y, height / 2.0], [x, y + extent / 4.0, height]]
}

fn seen(t: u64, table: u32, offset: [f64; 2], tall: bool) -> Observation {
    let points = if tall { cloud(offset, 0.2, 0.05) } else { cloud(offset, 0.06, 0.12) };
    Observation::Detection { t, detection: Detection { table, offset, class: None, points: Some(points) } }
}

/// A at x = 0.01 t on table 0; B at (0, 0) on table 1 at t = 1 and (0.01, 0.01) at t = 3, then, having
/// teleported, at (0.055, 0.055) on table 2 at t = 12; empty looks in between.
fn episode() -> Vec<Observation> {
    let a = |t: u64| seen(t, 0, [0.01 * t as f64, 0.0], true);
    vec![
        a(0),
        seen(1, 1, [0.0, 0.0], false),
        a(2),
        seen(3, 1, [0.01, 0.01], false),
        a(4),
        Observation::Empty { t: 5 },
        a(6),
        Observation::Empty { t: 8 },
        Observation::Empty { t: 10 },
        seen(12, 2, [0.055, 0.055], false),
    ]
}

/// The true number of distinct objects after each observation of [`episode`].
const OBJECT_COUNTS: [usize; 10] = [1, 2, 2, 2, 2, 2, 2, 2, 2, 2];

fn run(estimator: &mut dyn Estimator) -> Step {
    episode().iter().map(|o| estimator.observe(o).unwrap()).last().expect("observations")
}

/// The two most confident slots (the paper's matching uses J = 2 here), most confident first.
fn top_two(step: &Step) -> Vec<Hypothesis> {
    let mut h = step.hypotheses.clone();
    h.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    h.truncate(2);
    h
}

fn near(a: [f64; 2], b: [f64; 2], tolerance: f64) -> bool {
    (a[0] - b[0]).hypot(a[1] - b[1]) <= tolerance
}

fn on(hypotheses: &[Hypothesis], table: u32) -> Option<&Hypothesis> {
    hypotheses.iter().find(|h| h.table() == table && h.confidence > 0.0)
}

#[test]
fn the_data_association_filters_follow_the_motion_and_the_teleport() {
    for association in [Association::MaximumLikelihood, Association::JointProbabilistic] {
        let mut tracker = Tracker::household(association, &house(), &config(), TrackerParams::default(), 10);
        let step = run(&mut tracker);
        assert_eq!(tracker.tracks().len(), 2, "{association:?}: one track per object, the teleport included");
        let top = top_two(&step);
        // A was last seen at x = 0.06 at t = 6; it moves on at 0.01 per step: x = 0.12 at t = 12,
        // folded at the edge (0.15 minus the plant's radius).
        let a = on(&top, 0).unwrap_or_else(|| panic!("{association:?}: A on table 0: {top:?}"));
        assert!(a.offset[0] > 0.06, "{association:?}: A's motion is predicted: {:?}", a.offset);
        let b = on(&top, 2).unwrap_or_else(|| panic!("{association:?}: B on table 2: {top:?}"));
        assert!(near(b.offset, [0.055, 0.055], 0.01), "{association:?}: {:?}", b.offset);
        assert!(on(&top, 1).is_none(), "{association:?}: nothing is left on table 1: {top:?}");
    }
}

#[test]
fn jpda_and_the_maximum_likelihood_filter_agree_when_nothing_is_ambiguous() {
    // Without teleports no track can explain a detection on another table, and the two objects are
    // far apart: every detection has one plausible explanation. (With teleports, B's first detection
    // could be A having jumped, and JPDA rightly hedges where the ML filter picks.)
    let mut world = config();
    world.dynamics.teleport = TeleportSchedule::Never;
    let observations: Vec<Observation> = episode().into_iter().filter(|o| o.t() < 12).collect();
    let mut daf = Tracker::household(Association::MaximumLikelihood, &house(), &world, TrackerParams::default(), 10);
    let mut jpda = Tracker::household(Association::JointProbabilistic, &house(), &world, TrackerParams::default(), 10);
    for obs in observations {
        let (a, b) = (daf.observe(&obs).unwrap(), jpda.observe(&obs).unwrap());
        for (x, y) in a.hypotheses.iter().zip(&b.hypotheses) {
            assert_eq!(x.table(), y.table(), "t = {}", obs.t());
            assert!(near(x.offset, y.offset, 1e-3), "t = {}: {:?} vs {:?}", obs.t(), x.offset, y.offset);
            assert!((x.confidence - y.confidence).abs() < 1e-3, "t = {}", obs.t());
        }
    }
}

#[test]
fn clustering_ignores_time_and_splits_the_teleported_object_over_two_tables() {
    let mut clustering = Clustering::new(&house(), OBJECT_COUNTS.to_vec(), 10);
    let top = top_two(&run(&mut clustering));
    // A's four detections on table 0 average to x = 0.03: no notion that it kept moving.
    let a = on(&top, 0).expect("A's cluster");
    assert!(near(a.offset, [0.03, 0.0], 1e-9), "{:?}", a.offset);
    // B's two detections on table 1 outweigh the one on table 2 in whichever cluster holds it (k-means
    // may put it with A's or with B's): no slot believes the teleport.
    assert!(on(&top, 1).is_some(), "{top:?}");
    assert!(on(&top, 2).is_none(), "{top:?}");
    assert!(top.iter().all(|h| h.table_probs[2] < 0.5), "{top:?}");
}

#[test]
fn strands_sees_the_object_reappear_on_another_table() {
    // B was last seen 9 observations before it reappears: longer than this window.
    let mut strands = Strands::new(&house(), StrandsParams { window: 5, ..StrandsParams::default() }, 10);
    let step = run(&mut strands);
    let used: Vec<_> = step.hypotheses.iter().filter(|h| h.confidence > 0.0).collect();
    assert_eq!(used.len(), 2, "B's reappearance joins its cluster: {used:?}");
    let top = top_two(&step);
    // No motion model: A sits where it was last seen.
    assert!(near(on(&top, 0).expect("A").offset, [0.06, 0.0], 1e-9));
    assert!(near(on(&top, 2).expect("B moved").offset, [0.055, 0.055], 1e-9));
}

#[test]
fn strands_does_not_move_a_cluster_seen_recently_to_another_table() {
    let mut strands = Strands::new(&house(), StrandsParams { window: 50, ..StrandsParams::default() }, 10);
    let step = run(&mut strands);
    // Table 1 was not looked at since B was seen there and B was seen within the window: a new object.
    assert_eq!(step.hypotheses.iter().filter(|h| h.confidence > 0.0).count(), 3);
}

#[test]
fn ds_slam_keeps_the_confirmed_object_where_it_was_confirmed() {
    let mut slam = DsSlam::new(&house(), DsSlamParams::default(), 10);
    let step = run(&mut slam);
    let top = top_two(&step);
    // A is confirmed (four hits) and follows its latest detection.
    assert!(near(on(&top, 0).expect("A").offset, [0.06, 0.0], 1e-9));
    // B was confirmed on table 1 (two hits); the single detection on table 2 is only a candidate,
    // and nothing on table 1 contradicted the old landmark.
    assert!(on(&top, 1).is_some(), "{top:?}");
    assert!(on(&top, 2).is_none(), "{top:?}");
    assert_eq!(step.hypotheses.iter().filter(|h| h.confidence > 0.0).count(), 3);
}

#[test]
fn ds_slam_replaces_an_object_that_moved_on_its_table() {
    let mut slam = DsSlam::new(&house(), DsSlamParams::default(), 10);
    for t in 0..3 {
        slam.observe(&seen(t, 0, [-0.1, 0.0], true)).unwrap();
    }
    // The same-looking object, far from the landmark: each such detection contradicts the landmark,
    // which loses its confirmation while the new one gains it.
    let mut last = None;
    for t in 3..6 {
        last = Some(slam.observe(&seen(t, 0, [0.1, 0.05], true)).unwrap());
    }
    let mut used: Vec<_> = last.unwrap().hypotheses.into_iter().filter(|h| h.confidence > 0.0).collect();
    used.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    assert_eq!(used.len(), 2, "{used:?}");
    assert!(near(used[0].offset, [0.1, 0.05], 1e-9));
    assert!(used[1].confidence < 0.01, "the old place is only a candidate now: {used:?}");
}

/// The house and episode with table ids 0, 1, 2 renamed to these (sparse and out of order).
const RENAMED: [u32; 3] = [7, 3, 12];

fn renamed_house() -> House {
    let mut house = house();
    for t in &mut house.tables {
        t.id = RENAMED[t.id as usize];
    }
    house
}

fn renamed(obs: &Observation) -> Observation {
    let mut obs = obs.clone();
    if let Observation::Detection { detection, .. } = &mut obs {
        detection.table = RENAMED[detection.table as usize];
    }
    obs
}

#[test]
fn table_distributions_are_indexed_by_table_id_whatever_the_ids() {
    // The hand-built methods number tables by position in the house; what they report must be by id
    // (the learned models', the metrics' and the API's convention), so renaming the tables renames
    // every answer and changes nothing else. (Clustering is left out: k-means restarts are random.)
    type Build = fn(&House) -> Box<dyn Estimator>;
    let methods: [(&str, Build); 4] = [
        ("daf", |h| {
            Box::new(Tracker::household(Association::MaximumLikelihood, h, &config(), TrackerParams::default(), 10))
        }),
        ("jpda", |h| {
            Box::new(Tracker::household(Association::JointProbabilistic, h, &config(), TrackerParams::default(), 10))
        }),
        ("strands", |h| Box::new(Strands::new(h, StrandsParams { window: 5, ..StrandsParams::default() }, 10))),
        ("ds-slam", |h| Box::new(DsSlam::new(h, DsSlamParams::default(), 10))),
    ];
    for (name, build) in methods {
        let (mut plain, mut renamed_memory) = (build(&house()), build(&renamed_house()));
        for obs in episode() {
            let (a, b) = (plain.observe(&obs).unwrap(), renamed_memory.observe(&renamed(&obs)).unwrap());
            for (x, y) in a.hypotheses.iter().zip(&b.hypotheses) {
                assert_eq!(y.table_probs.len(), 13, "{name}: one entry per id up to the largest");
                for (position, id) in RENAMED.iter().enumerate() {
                    assert_eq!(x.table_probs[position], y.table_probs[*id as usize], "{name}, t = {}", obs.t());
                }
                let total: f64 = y.table_probs.iter().sum();
                assert!((total - 1.0).abs() < 1e-9, "{name}: ids the house lacks get nothing: {y:?}");
                if x.confidence > 0.0 {
                    // (An unused slot's uniform distribution has no most likely table.)
                    assert_eq!(RENAMED[x.table() as usize], y.table(), "{name}, t = {}", obs.t());
                }
                assert_eq!((x.offset, x.confidence), (y.offset, y.confidence), "{name}, t = {}", obs.t());
            }
        }
    }
}

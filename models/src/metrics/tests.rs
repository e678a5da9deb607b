//! Hand-worked cases of the metrics: each number derived in a comment.

use obm_world::episode::{Episode, TruthEntry};

use super::matching::*;
use super::*;
use crate::estimator::Hypothesis;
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
    // Slot ids, not positions: slots 4 and 7 on object 3's table. Each object takes its cheapest slot,
    // slot 7 for both (object 9's table is neither's, and slot 7 is nearer), so slot 4 is idle; with
    // slot 4 on object 9's table, none is.
    let renumbered = vec![hyp(4, 0.4, 2, [0.03, 0.0]), hyp(7, 0.6, 2, [0.0, 0.0])];
    assert_eq!(idle_slot_ids(&renumbered, &apart), vec![4]);
    let each_its_own = vec![hyp(4, 0.4, 5, [0.0, 0.0]), hyp(7, 0.6, 2, [0.0, 0.0])];
    assert_eq!(idle_slot_ids(&each_its_own, &apart), Vec::<usize>::new());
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
        r.figures()
    };
    assert!((json.position_error_per_axis[&10] - 0.0925).abs() < 1e-12);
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

/// Costs where taking each row's cheapest free column in turn (greedy) is wrong:
/// row 0: [1, 2], row 1: [1, 100]. Greedy gives row 0 column 0 (1), then row 1 column 1 (100):
/// 101. The optimum crosses: row 0 column 1 (2), row 1 column 0 (1): 3.
#[test]
fn the_assignment_is_the_optimum_where_greedy_is_not() {
    let cost = [[1.0, 2.0], [1.0, 100.0]];
    let (total, columns) = assign_min(2, 2, |i, j| cost[i][j]);
    assert!((total - 3.0).abs() < 1e-9, "{total}");
    assert_eq!(columns, [Some(1), Some(0)]);
    // More rows than columns: the one column goes to the row of least cost (row 2, 0.5), not the
    // first row (greedy in row order: 1).
    let (total, columns) = assign_min(3, 1, |i, _| [1.0, 1.0, 0.5][i]);
    assert!((total - 0.5).abs() < 1e-9, "{total}");
    assert_eq!(columns, [None, None, Some(0)]);
}

/// Both offsets away from the table's centre, so that a sign flipped in a difference shows: slot at
/// (5, 2) cm, object at (2, 6) cm: differences 3 and -4 cm, distance 5 cm, per axis (3 + 4) / 2 = 3.5 cm.
#[test]
fn the_position_errors_measure_the_difference_of_two_offsets() {
    assert!((offset_distance([0.05, 0.02], [0.02, 0.06]) - 0.05).abs() < 1e-12);
    assert!((per_axis_error([0.05, 0.02], [0.02, 0.06]) - 0.035).abs() < 1e-12);
    let s = score(&[hyp(0, 1.0, 2, [0.05, 0.02])], &[truth(3, 2, [0.02, 0.06])]);
    assert_eq!(s.len(), 1);
    assert!((s[0].position_error - 0.05).abs() < 1e-12, "{s:?}");
    assert!((s[0].position_error_per_axis - 0.035).abs() < 1e-12, "{s:?}");
}

//! The `Estimator` seam as evaluation, the server and the viewer use it: a fallible observe that
//! changes nothing when it fails, a check that steps nothing, copies that step apart, and snapshots
//! that restore the whole memory, so that the restored estimator goes on exactly as the original.

use obm_models::estimator::{Estimator, EstimatorError, MemorySnapshot};
use obm_models::learned::obm_net::build;
use obm_models::learned::{LearnedNet, ObmConfig, ObmNet};
use obm_models::methods::{LearnedWeights, Method, SimulatedContext, household_estimator};
use obm_world::Observation;
use obm_world::episode::{Episode, Split};
use obm_world::observation::Detection;
use obm_world::sim::{Configuration, HouseholdConfig, household};

/// A freshly initialised OBM-Net (seeded): the seam does not depend on training.
fn net() -> ObmNet {
    build(ObmConfig::default(), 7, &candle_core::Device::Cpu).unwrap().0
}

fn episode() -> Episode {
    let mut config = HouseholdConfig::new(Configuration::A);
    config.steps = 24;
    household::generate(&config, Split::Test, 5, 0).episode
}

fn fresh(net: &ObmNet) -> Box<dyn Estimator> {
    LearnedNet::Obm(net.clone()).estimator().unwrap()
}

fn snapshot(e: &dyn Estimator) -> MemorySnapshot {
    e.snapshot().unwrap().expect("OBM-Net keeps snapshots")
}

#[test]
fn a_restored_memory_is_the_whole_memory_and_steps_on_as_the_original() {
    let (net, episode) = (net(), episode());
    let (first, rest) = episode.steps.split_at(12);
    let mut original = fresh(&net);
    for step in first {
        original.observe(&step.obs).unwrap();
    }
    let saved = snapshot(&*original);
    // Through JSON, as the server stores it.
    let stored: MemorySnapshot = serde_json::from_str(&serde_json::to_string(&saved).unwrap()).unwrap();
    let mut restored = fresh(&net);
    restored.restore(&stored).unwrap();
    assert_eq!(snapshot(&*restored), saved, "slot states, counts, cloud memory, fine hits and the last step");
    assert_eq!(restored.hypotheses(), original.hypotheses());
    assert!(!original.hypotheses().is_empty());

    let mut changed = false;
    for step in rest {
        let (a, b) = (original.observe(&step.obs).unwrap(), restored.observe(&step.obs).unwrap());
        assert_eq!(a, b, "step at t = {}", step.obs.t());
        changed |= a.hypotheses != saved.last.as_ref().unwrap().hypotheses;
    }
    assert!(changed, "the steps after the restore moved the memory");
    assert_eq!(snapshot(&*restored), snapshot(&*original));

    // A fresh memory given the same steps differs: the restore carried state, not a coincidence.
    let mut unrestored = fresh(&net);
    let after = unrestored.observe(&rest[0].obs).unwrap();
    let mut again = fresh(&net);
    again.restore(&stored).unwrap();
    assert_ne!(after, again.observe(&rest[0].obs).unwrap());
}

#[test]
fn a_snapshot_of_another_shape_is_refused_and_changes_nothing() {
    let (net, episode) = (net(), episode());
    let mut memory = fresh(&net);
    for step in &episode.steps[..5] {
        memory.observe(&step.obs).unwrap();
    }
    let before = snapshot(&*memory);
    let mut short = before.clone();
    short.s.pop();
    assert!(matches!(memory.restore(&short), Err(EstimatorError::Snapshot(_))));
    let mut counts = before.clone();
    counts.n.push(0.5);
    assert!(matches!(memory.restore(&counts), Err(EstimatorError::Snapshot(_))));
    let mut wrong_clouds = before.clone();
    wrong_clouds.clouds = vec![0.5; 7];
    assert!(matches!(memory.restore(&wrong_clouds), Err(EstimatorError::Snapshot(_))));
    assert_eq!(snapshot(&*memory), before);
}

#[test]
fn bad_input_is_an_error_of_check_and_observe_and_leaves_the_memory_as_it_was() {
    let (net, episode) = (net(), episode());
    let mut memory = fresh(&net);
    for step in &episode.steps[..6] {
        memory.observe(&step.obs).unwrap();
    }
    let before = snapshot(&*memory);
    let a_detection = episode.steps.iter().find_map(|s| s.obs.detection().cloned()).expect("a detection");
    let bad = [
        // A vector observation has no place in a household model.
        Observation::Vector { t: 7, value: vec![0.1, 0.2] },
        // A table the model has no channel for.
        Observation::Detection { t: 7, detection: Detection { table: 10_000, ..a_detection.clone() } },
        // A detection without its point cloud.
        Observation::Detection { t: 7, detection: Detection { points: None, ..a_detection } },
    ];
    for obs in &bad {
        assert!(matches!(memory.check(obs), Err(EstimatorError::Input(_))), "{obs:?}");
        assert!(matches!(memory.observe(obs), Err(EstimatorError::Input(_))), "{obs:?}");
        assert_eq!(snapshot(&*memory), before, "{obs:?} changed the memory");
    }
    // And the memory takes the next good observation as if nothing had happened.
    let mut twin = fresh(&net);
    twin.restore(&before).unwrap();
    let next = &episode.steps[6].obs;
    assert_eq!(memory.observe(next).unwrap(), twin.observe(next).unwrap());
}

#[test]
fn a_copy_steps_apart_from_its_original() {
    let (net, episode) = (net(), episode());
    let mut original = fresh(&net);
    for step in &episode.steps[..4] {
        original.observe(&step.obs).unwrap();
    }
    let before = snapshot(&*original);
    let mut copy = original.clone();
    for step in &episode.steps[4..10] {
        copy.observe(&step.obs).unwrap();
    }
    assert_eq!(snapshot(&*original), before, "stepping the copy left the original alone");
    assert_ne!(snapshot(&*copy), before);
}

#[test]
fn every_household_method_is_built_by_name_and_hand_built_ones_keep_no_snapshots() {
    let mut config = HouseholdConfig::new(Configuration::A);
    config.steps = 10;
    let sim = household::generate(&config, Split::Test, 5, 1);
    let context = SimulatedContext { episode: &sim.episode, config: &config, frames: &sim.frames };
    let no_weights = LearnedWeights::default();
    for method in Method::ALL {
        let built = household_estimator(method, &context, &no_weights);
        let Some(kind) = method.learned() else {
            let mut estimator = built.unwrap();
            assert_eq!(estimator.name(), method.name());
            for step in &sim.episode.steps {
                estimator.observe(&step.obs).unwrap();
            }
            assert_eq!(estimator.hypotheses().len(), obm_world::MAX_OBJECTS_SEEN, "{method}");
            assert!(estimator.snapshot().unwrap().is_none(), "{method}");
            let saved = MemorySnapshot { s: vec![], n: vec![], clouds: vec![], hits: vec![], last: None };
            assert!(matches!(estimator.restore(&saved), Err(EstimatorError::Snapshot(_))), "{method}");
            continue;
        };
        let refused = built.err().expect("a learned method without weights is refused").to_string();
        assert!(refused.contains(kind.title()), "{refused}");
    }
}

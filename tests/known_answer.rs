//! The shipped memories on the hand-made episodes whose answer is known (`obm_models::known_answer`),
//! played in the first 100 test houses: how often the J most confident slots hold the episode's J
//! objects. `obm eval --task known-answer --config X --model all --episodes 1000` prints the same
//! table over 1,000 houses; docs/RESULTS.md ("Known answers") quotes it.

use obm_models::known_answer::{self, KnownAnswer, Score};
use obm_models::methods::{self, LearnedWeights, Method};
use obm_models::obm::train::TrainTask;
use obm_world::sim::{Configuration, HouseholdConfig};

const HOUSES: usize = 100;

/// `method`'s score on each episode of `config` in `houses`, with the shipped weights when it is learned.
fn scores(config: Configuration, houses: &[Vec<KnownAnswer>], method: Method) -> Vec<Score> {
    let mut weights = LearnedWeights::default();
    if let Some(kind) = method.learned() {
        weights.load(kind, &TrainTask::Household(config).shipped_weights_of(kind)).expect("the shipped weights load");
    }
    let household = HouseholdConfig::new(config);
    let scores =
        known_answer::score(houses, |e| methods::untraced_household_estimator(method, &e.house, &household, &weights))
            .expect("the method runs without a simulation");
    let line: Vec<String> =
        scores.iter().map(|s| format!("{} {:.2} ({:+.2})", s.episode, s.share(), s.mean_margin)).collect();
    println!("{method} on {config}: {}", line.join(", "));
    scores
}

fn share(scores: &[Score], episode: &str) -> f64 {
    scores.iter().find(|s| s.episode == episode).unwrap_or_else(|| panic!("no episode {episode}")).share()
}

fn houses(config: Configuration) -> Vec<Vec<KnownAnswer>> {
    known_answer::houses(config, HOUSES).expect("the known-answer houses")
}

const LEARNED: [Method; 3] = [Method::Obm, Method::Lstm, Method::SetTransformer];
const HAND_BUILT: [Method; 4] = [Method::Strands, Method::DsSlam, Method::Daf, Method::Jpda];

/// Measured over 1,000 houses: every memory at least .94 on both (the lowest: OBM-Net on C, three
/// tables).
#[test]
fn every_shipped_memory_gets_a_repeated_sighting_and_three_tables_right() {
    for config in Configuration::ALL {
        let houses = houses(config);
        for method in LEARNED.into_iter().chain(HAND_BUILT) {
            let s = scores(config, &houses, method);
            assert!(share(&s, "repeat") >= 0.9 && share(&s, "three-tables") >= 0.9, "{method} on {config}: {s:#?}");
        }
    }
}

/// A move seen after eleven empty looks: the learned memories believe the new sighting (measured over
/// 1,000 houses: .87 to 1.0); of the hand-built ones, DS-SLAM keeps the old place first.
#[test]
fn the_learned_memories_believe_a_moved_object_where_it_was_seen_last() {
    for config in Configuration::ALL {
        let houses = houses(config);
        for method in LEARNED {
            let s = scores(config, &houses, method);
            assert!(share(&s, "moved") >= 0.8, "{method} on {config}: {s:#?}");
        }
    }
}

/// The hand-built baselines keep two objects on one table apart in every house; the learned
/// baselines never do, nor does OBM-Net.
#[test]
fn the_hand_built_baselines_keep_two_objects_on_one_table_apart() {
    let houses = houses(Configuration::A);
    for method in HAND_BUILT {
        let s = scores(Configuration::A, &houses, method);
        assert!(share(&s, "neighbours") == 1.0, "{method}: {s:#?}");
    }
}

/// A lawful jump (to the next table, at the same offset): OBM-Net on B believes the new sighting above
/// the old place (.997 of 1,000 houses); on A and C it does not as often (docs/RESULTS.md).
#[test]
fn obm_net_on_b_believes_a_jumper_on_the_next_table() {
    let s = scores(Configuration::B, &houses(Configuration::B), Method::Obm);
    assert!(share(&s, "jump") >= 0.9, "{s:#?}");
}

//! The shipped memories on the hand-made episodes whose answer is known (`obm_models::known_answer`),
//! played in the first 100 test houses through `obm eval --task known-answer --model all` (the
//! command lab/NOTEBOOK.md, "Known answers", quotes over 1,000 houses): how often the J most
//! confident slots hold the episode's J objects. The binary, not the library in-process, so that
//! candle's thread count is set as `obm` sets it (src/main.rs, `set_thread_count`): in a test
//! harness it would read /proc/cpuinfo on every matrix product, six times the time.

use std::collections::HashMap;
use std::sync::OnceLock;

use obm_world::sim::Configuration;

const HOUSES: &str = "100";

/// Each method's share of houses right per episode, for `config` (one run of the binary per
/// configuration, shared by every test of this file).
fn shares(config: Configuration) -> &'static HashMap<(String, String), f64> {
    static SHARES: [OnceLock<HashMap<(String, String), f64>>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    let i = Configuration::ALL.iter().position(|&c| c == config).expect("a configuration");
    SHARES[i].get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let json = dir.path().join("known-answer.json");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_obm"))
            .args(["eval", "--task", "known-answer", "--config", &config.to_string(), "--model", "all"])
            .args(["--episodes", HOUSES, "--json"])
            .arg(&json)
            .output()
            .expect("obm runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        println!("{}", String::from_utf8_lossy(&out.stdout));
        let runs: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(&json).expect("the JSON")).expect("valid JSON");
        let mut shares = HashMap::new();
        for run in &runs {
            let model = run["model"].as_str().expect("a model").to_string();
            for score in run["scores"].as_array().expect("scores") {
                let right = score["right"].as_f64().expect("right");
                let houses = score["houses"].as_f64().expect("houses");
                shares.insert(
                    (model.clone(), score["episode"].as_str().expect("an episode").to_string()),
                    right / houses,
                );
            }
        }
        shares
    })
}

fn share(config: Configuration, method: &str, episode: &str) -> f64 {
    *shares(config)
        .get(&(method.to_string(), episode.to_string()))
        .unwrap_or_else(|| panic!("no score of {method} on {episode} in {config}"))
}

const LEARNED: [&str; 3] = ["obm", "lstm", "set-transformer"];
const HAND_BUILT: [&str; 4] = ["strands", "ds-slam", "daf", "jpda"];

/// Measured over 1,000 houses: every memory at least .94 on both (the lowest: an earlier C checkpoint,
/// three tables).
#[test]
fn every_shipped_memory_gets_a_repeated_sighting_and_three_tables_right() {
    for config in Configuration::ALL {
        for method in LEARNED.into_iter().chain(HAND_BUILT) {
            for episode in ["repeat", "three-tables"] {
                let s = share(config, method, episode);
                assert!(s >= 0.9, "{method} on {config}, {episode}: {s}");
            }
        }
    }
}

/// A move seen after eleven empty looks: the learned memories believe the new sighting (measured over
/// 1,000 houses: .94 to 1.0); of the hand-built ones, DS-SLAM keeps the old place first.
#[test]
fn the_learned_memories_believe_a_moved_object_where_it_was_seen_last() {
    for config in Configuration::ALL {
        for method in LEARNED {
            let s = share(config, method, "moved");
            assert!(s >= 0.8, "{method} on {config}: {s}");
        }
    }
}

/// The hand-built baselines keep two objects on one table apart in every house; the learned
/// baselines never do, and OBM-Net on A in .41 of 1,000 houses.
#[test]
fn the_hand_built_baselines_keep_two_objects_on_one_table_apart() {
    for method in HAND_BUILT {
        let s = share(Configuration::A, method, "neighbours");
        assert!(s == 1.0, "{method}: {s}");
    }
}

/// The shipped A was chosen among second runs of its recipe partly for this (models/weights/README.md):
/// .41 of 1,000 houses against none for the run without the association loss.
#[test]
fn obm_net_on_a_keeps_two_objects_on_one_table_apart_in_a_third_of_houses() {
    let s = share(Configuration::A, "obm", "neighbours");
    assert!(s >= 0.3, "{s}");
}

/// A lawful jump (to the next table, at the same offset): OBM-Net on B believes the new sighting above
/// the old place (.997 of 1,000 houses); on A and C it does not (lab/NOTEBOOK.md, Known answers).
#[test]
fn obm_net_on_b_believes_a_jumper_on_the_next_table() {
    let s = share(Configuration::B, "obm", "jump");
    assert!(s >= 0.9, "{s}");
}

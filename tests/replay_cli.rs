//! End-to-end: `obm replay` records a simulated episode (from a file, or simulated on the spot) through
//! one estimator or two side by side.

use std::path::PathBuf;
use std::process::{Command, Output};

fn obm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_obm")).args(args).output().expect("the obm binary runs")
}

/// A directory for one test's files, removed when the test ends (pass or fail).
fn scratch_dir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("obm-replay-tests-").tempdir().unwrap()
}

fn entities(path: &PathBuf) -> Vec<String> {
    let mut file = std::fs::File::open(path).unwrap();
    let stores = rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::default(), &mut file).unwrap();
    let store = stores.values().find(|s| s.id().kind() == rerun::StoreKind::Recording).expect("a recording");
    store.all_entities_sorted().iter().map(|e| e.to_string()).collect()
}

#[test]
fn replay_compares_two_estimators_under_their_own_roots() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let episodes = scratch("episodes.jsonl");
    let out =
        obm(&["simulate", "--split", "test", "--episodes", "2", "--seed", "5", "--out", episodes.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rrd = scratch("compare.rrd");
    let args = ["replay", "--input", episodes.to_str().unwrap(), "--episode", "1", "--compare", "oracle"];
    let out = obm(&[&args[..], &["--out", rrd.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("through obm and oracle: 50 steps"));
    let e = entities(&rrd);
    for path in ["/obm/world/slots", "/oracle/world/slots", "/obm/memory/attention", "/oracle/memory/relevance"] {
        assert!(e.iter().any(|x| x == path), "{path} in {e:?}");
    }
    assert!(e.iter().any(|x| x == "/world/observations") && e.iter().any(|x| x == "/world/house/tables/0"));
}

#[test]
fn replay_refuses_what_it_cannot_do() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let rrd = scratch("refused.rrd");
    let out = rrd.to_str().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (&["replay", "--episode", "0"], "say where the recording goes"),
        (&["replay", "--input", "/nonexistent.jsonl", "--out", out], "cannot read"),
        (&["replay", "--out", out, "--connect", "localhost"], "not a Rerun viewer URL"),
    ];
    for (args, message) in cases {
        let out = obm(args);
        assert!(!out.status.success(), "{args:?} should fail");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert!(!rrd.exists(), "{args:?} left a recording behind");
    }
}

#[test]
fn replay_runs_the_baselines_too() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let rrd = scratch("baselines.rrd");
    let out =
        obm(&["replay", "--episode", "2", "--model", "daf", "--compare", "ds-slam", "--out", rrd.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("through daf and ds-slam: 50 steps"), "{out:?}");
    let e = entities(&rrd);
    for path in ["/daf/world/slots", "/ds-slam/world/slots"] {
        assert!(e.iter().any(|x| x == path), "{path} in {e:?}");
    }
}

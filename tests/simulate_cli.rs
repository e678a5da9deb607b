//! End-to-end: the `obm simulate` command as a user runs it.

use std::path::Path;
use std::process::{Command, Output};

use obm_world::Episode;
use obm_world::episode::Task;

fn obm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_obm")).args(args).output().expect("the obm binary runs")
}

/// A directory for one test's files, removed when the test ends (pass or fail).
fn scratch_dir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("obm-cli-tests-").tempdir().unwrap()
}

fn simulate(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["simulate", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let output = obm(&args);
    assert!(output.status.success(), "obm {args:?} failed: {}", String::from_utf8_lossy(&output.stderr));
    output
}

fn read_episodes(path: &Path) -> Vec<Episode> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line is an episode"))
        .collect()
}

#[test]
fn same_seed_same_bytes() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let args = ["--task", "household", "--config", "B", "--split", "test", "--episodes", "3", "--seed", "5"];
    let (a, b, c) = (scratch("a.jsonl"), scratch("b.jsonl"), scratch("c.jsonl"));
    simulate(&a, &args);
    simulate(&b, &args);
    let mut other = args;
    other[9] = "6";
    simulate(&c, &other);
    let (a, b, c) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), std::fs::read(c).unwrap());
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a.iter().filter(|&&x| x == b'\n').count(), 3, "one episode a line");
}

#[test]
fn every_task_writes_episodes_that_parse() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    for (task, extra) in [
        ("household", vec!["--no-points"]),
        ("kitchen", vec![]),
        ("clustering", vec!["--variant", "elongated"]),
        ("tracking", vec![]),
    ] {
        let out = scratch(&format!("{task}.jsonl"));
        let mut args = vec!["--task", task, "--episodes", "4", "--seed", "2"];
        args.extend(extra);
        let output = simulate(&out, &args);
        let summary = String::from_utf8_lossy(&output.stderr);
        assert!(summary.contains("wrote 4"), "{summary}");
        let episodes = read_episodes(&out);
        assert_eq!(episodes.len(), 4);
        assert!(episodes.iter().all(|e| e.task == task.parse::<Task>().unwrap()));
        assert_eq!(episodes.iter().map(|e| e.episode).collect::<Vec<_>>(), [0, 1, 2, 3]);
    }
}

#[test]
fn the_recording_holds_the_simulation() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let (out, rrd) = (scratch("rec.jsonl"), scratch("rec.rrd"));
    simulate(
        &out,
        &[
            "--split",
            "test",
            "--episodes",
            "2",
            "--seed",
            "1",
            "--record",
            rrd.to_str().unwrap(),
            "--record-episode",
            "1",
        ],
    );
    let episode = &read_episodes(&out)[1];

    let mut file = std::fs::File::open(&rrd).unwrap();
    let stores = rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::default(), &mut file).unwrap();
    let store = stores.values().find(|s| s.id().kind() == rerun::StoreKind::Recording).expect("a recording");
    let entities: Vec<String> = store.all_entities_sorted().iter().map(|e| e.to_string()).collect();
    let has = |path: &str| entities.iter().any(|e| e == path);
    let house = episode.house.as_ref().unwrap();
    for t in &house.tables {
        assert!(has(&format!("/world/house/tables/{}", t.id)), "{entities:?}");
    }
    for r in &house.rooms {
        assert!(has(&format!("/world/house/rooms/{}", r.id)));
    }
    for o in 0..16 {
        assert!(has(&format!("/world/objects/{o}")) && has(&format!("/world/objects/{o}/mesh")), "object {o}");
    }
    for path in ["/world/robot", "/world/robot/path", "/world/robot/view", "/world/observations", "/log"] {
        assert!(has(path), "{path} in {entities:?}");
    }
    let timelines: Vec<String> = store.schema().timelines().keys().map(|t| t.to_string()).collect();
    assert!(timelines.contains(&"step".to_string()) && timelines.contains(&"time".to_string()), "{timelines:?}");
}

#[test]
fn bad_arguments_fail_with_a_clear_message() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let out = scratch("bad.jsonl");
    let cases: [(&[&str], &str); 4] = [
        (&["--task", "sofa"], "unknown task"),
        (&["--config", "D"], "unknown configuration"),
        (&["--task", "clustering", "--record", "x.rrd"], "household episodes only"),
        (&["--episodes", "2", "--record", "x.rrd", "--record-episode", "5"], "out of range"),
    ];
    for (extra, message) in cases {
        let mut args = vec!["simulate", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let output = obm(&args);
        assert!(!output.status.success(), "{extra:?} should fail");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(message), "{extra:?}: {stderr}");
    }
}

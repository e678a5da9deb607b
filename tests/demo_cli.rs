//! End-to-end: the README's main job, `obm demo`, runs the whole product and leaves a finalised recording.

use std::process::Command;

#[test]
fn the_demo_streams_a_household_and_writes_its_recording() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo.rrd");
    let run = Command::new(env!("CARGO_BIN_EXE_obm"))
        .args(["demo", "--episode", "3", "--out", out.to_str().unwrap()])
        .output()
        .expect("the obm binary runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    for expected in ["streamed 50 observations", "objects on the right table", "fetch plans", "- plant:", "wrote "] {
        assert!(stdout.contains(expected), "{expected:?} in\n{stdout}");
    }
    let bytes = std::fs::read(&out).unwrap();
    assert!(!rerun::external::re_log_encoding::RawRrdManifest::from_rrd_bytes(&bytes).unwrap().is_empty(), "finalised");
    let stores =
        rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::default(), &mut bytes.as_slice()).unwrap();
    let store = stores.values().find(|s| s.id().kind() == rerun::StoreKind::Recording).unwrap();
    let entities: Vec<String> = store.all_entities_sorted().iter().map(|e| e.to_string()).collect();
    for e in ["/world/slots", "/memory/attention", "/plans/fetch/plant", "/plans/fetch/cushion"] {
        assert!(entities.iter().any(|x| x == e), "{e} in {entities:?}");
    }
}

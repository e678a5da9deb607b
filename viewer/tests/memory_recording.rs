//! Decodes memory recordings with rerun's own reader and checks them against the steps that made them.

use std::collections::BTreeMap;
use std::path::PathBuf;

use obm_models::Estimator;
use obm_models::estimator::Step;
use obm_models::learned::obm_net::build;
use obm_models::learned::{ObmConfig, ObmEstimator};
use obm_models::shape::SlotReadings;
use obm_viewer::recording::{self, Sinks};
use obm_viewer::{MemoryRecorder, memory_layout};
use obm_world::House;
use obm_world::episode::{Split, TruthEntry};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use rerun::external::re_log_encoding::RawRrdManifest;
use rerun::{ChunkStore, ChunkStoreConfig, StoreKind};

/// A directory for one test's files, removed when the test ends (pass or fail).
fn scratch_dir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("obm-viewer-test-").tempdir().unwrap()
}

/// Replays test episode 0 (seed 3) through a freshly initialised OBM-Net (seed 7) into `sinks`.
fn record(sinks: &Sinks) -> (Vec<Step>, House) {
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 0);
    let (net, _) = build(ObmConfig::default(), 7, &candle_core::Device::Cpu).unwrap();
    let mut est = ObmEstimator::on_cpu(net).unwrap();
    let house = sim.episode.house.clone().unwrap();
    let rec = recording::open("test", sinks, &memory_layout(&[""]).unwrap()).unwrap();
    let mut recorder = MemoryRecorder::new(rec, &house).unwrap();
    let mut steps = Vec::new();
    for (i, s) in sim.episode.steps.iter().enumerate() {
        recorder.begin_step(i as u64, i as f64 / 60.0);
        recorder.log_observation(&s.obs).unwrap();
        recorder.log_truth(&s.truth).unwrap();
        let step = est.observe(&s.obs).unwrap();
        let scores = obm_models::metrics::score(&step.hypotheses, &s.truth);
        recorder.log_memory("", &step, Some((&s.truth, &scores))).unwrap();
        steps.push(step);
    }
    recorder.finish();
    (steps, house)
}

fn stores(path: &PathBuf) -> BTreeMap<StoreKind, ChunkStore> {
    let mut file = std::fs::File::open(path).unwrap();
    ChunkStore::from_rrd_reader(&ChunkStoreConfig::default(), &mut file)
        .unwrap()
        .into_values()
        .map(|s| (s.id().kind(), s))
        .collect()
}

/// Every (step, value) of one component of one entity.
fn series<C: rerun::Component + Clone>(
    store: &ChunkStore,
    entity: &str,
    component: &'static str,
) -> Vec<(i64, Vec<C>)> {
    let mut rows = Vec::new();
    for chunk in store.iter_physical_chunks() {
        if chunk.entity_path().to_string() != entity {
            continue;
        }
        let Some(times) = chunk.timelines().get(&"step".into()) else { continue };
        let values = chunk.iter_component::<C>(component.into());
        rows.extend(times.times_raw().iter().copied().zip(values.map(|v| v.to_vec())));
    }
    rows.sort_by_key(|(t, _)| *t);
    rows
}

#[test]
fn a_recording_holds_every_step_of_the_memory_as_the_estimator_gave_it() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let path = scratch("memory.rrd");
    let (steps, house) = record(&Sinks { file: Some(path.clone()), connect: None });
    let bytes = std::fs::read(&path).unwrap();
    assert!(!RawRrdManifest::from_rrd_bytes(&bytes).unwrap().is_empty(), "the file is finalised with a footer");
    assert!(bytes.len() < 1_000_000, "a 50-step episode without meshes stays under 1 MB ({} bytes)", bytes.len());

    let stores = stores(&path);
    let blueprint = stores.get(&StoreKind::Blueprint).expect("the recording carries its blueprint");
    assert!(blueprint.all_entities_sorted().iter().any(|e| e.to_string().starts_with("/view/")), "views in it");
    let store = &stores[&StoreKind::Recording];
    let entities: Vec<String> = store.all_entities_sorted().iter().map(|e| e.to_string()).collect();
    let k = steps[0].hypotheses.len();
    let mut expected: Vec<String> =
        ["/world/observations", "/world/errors", "/memory/attention", "/memory/attention_raw"]
            .iter()
            .chain(&["/memory/confidence", "/memory/relevance", "/memory/updates"])
            .map(|s| s.to_string())
            .collect();
    expected.extend(house.tables.iter().map(|t| format!("/world/house/tables/{}", t.id)));
    expected.extend(["/world/slots", "/memory/confidence_by_slot", "/world/truth"].map(String::from));
    for e in &expected {
        assert!(entities.contains(e), "{e} missing from {entities:?}");
    }

    // One row per step on the `step` timeline, holding the step's own numbers.
    let relevance = series::<rerun::components::Scalar>(store, "/memory/relevance", "Scalars:scalars");
    assert_eq!(relevance.iter().map(|(t, _)| *t).collect::<Vec<_>>(), (0..steps.len() as i64).collect::<Vec<_>>());
    for ((_, r), step) in relevance.iter().zip(&steps) {
        assert_eq!(r[0].0.0, step.relevance);
    }
    let conf = series::<rerun::components::Scalar>(store, "/memory/confidence_by_slot", "Scalars:scalars");
    let pos = series::<rerun::components::Position3D>(store, "/world/slots", "Points3D:positions");
    let radii = series::<rerun::components::Radius>(store, "/world/slots", "Points3D:radii");
    assert_eq!((conf.len(), pos.len(), radii.len()), (steps.len(), steps.len(), steps.len()));
    // Where a belief is drawn, computed here from the estimator's own numbers: on the table it gives
    // the most probability, at its offset turned and moved by that table's pose, 3 cm up.
    let on_table = |table: usize, offset: [f64; 2]| {
        let t = house.tables.iter().find(|t| t.id as usize == table).expect("a table of the house");
        let (sin, cos) = t.pose.yaw.sin_cos();
        let [x, y] = [t.pose.x + cos * offset[0] - sin * offset[1], t.pose.y + sin * offset[0] + cos * offset[1]];
        [x as f32, y as f32, (t.height + 0.03) as f32]
    };
    for (t, step) in steps.iter().enumerate() {
        assert_eq!((conf[t].1.len(), pos[t].1.len(), radii[t].1.len()), (k, k, k), "one instance per slot");
        for (slot, h) in step.hypotheses.iter().enumerate() {
            assert_eq!(conf[t].1[slot].0.0, h.confidence, "slot {slot} step {t}");
            // The first of the most probable tables (an untrained model ties some).
            let most = h.table_probs.iter().copied().fold(f64::MIN, f64::max);
            let likeliest = h.table_probs.iter().position(|&p| p == most).unwrap();
            let [x, y, z] = on_table(likeliest, h.offset);
            let p = pos[t].1[slot];
            for (got, want) in [(p.x(), x), (p.y(), y), (p.z(), z)] {
                assert!((got - want).abs() < 1e-5, "slot {slot} step {t}: drawn at {p:?}, belief at {:?}", [x, y, z]);
            }
        }
        // A marker's size grows with its slot's confidence.
        let mut by_confidence: Vec<(f64, f32)> =
            step.hypotheses.iter().zip(&radii[t].1).map(|(h, r)| (h.confidence, r.0.0)).collect();
        by_confidence.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(by_confidence.windows(2).all(|w| w[0].1 <= w[1].1), "step {t}: {by_confidence:?}");
    }
    // Each true object where the simulator put it.
    let truth = series::<rerun::components::Position3D>(store, "/world/truth", "Points3D:positions");
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 0);
    assert_eq!(truth.len(), sim.episode.steps.len());
    for (t, s) in sim.episode.steps.iter().enumerate() {
        assert_eq!(truth[t].1.len(), s.truth.len(), "every object seen so far at step {t}");
        for (drawn, entry) in truth[t].1.iter().zip(&s.truth) {
            let TruthEntry::Object { table, offset, .. } = entry else { panic!("a household object") };
            let [x, y, z] = on_table(*table as usize, *offset);
            assert!((drawn.x() - x).abs() < 1e-5 && (drawn.y() - y).abs() < 1e-5 && (drawn.z() - z).abs() < 1e-5);
        }
    }
    // The attention bars are the step's attention, slot by slot.
    let attention = series::<rerun::components::TensorData>(store, "/memory/attention", "BarChart:values");
    assert_eq!(attention.len(), steps.len());
    for ((_, bars), step) in attention.iter().zip(&steps) {
        let rerun::datatypes::TensorBuffer::F64(values) = &bars[0].0.buffer else { panic!("f64 bars") };
        let values: Vec<f64> = values.iter().copied().collect();
        assert_eq!(values, step.attention, "the drawn attention");
    }
}

#[test]
fn a_live_viewer_that_is_not_there_does_not_fail_the_run() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let path = scratch("with-grpc.rrd");
    // Nothing listens on port 1: the gRPC sink gives up, the file gets everything.
    let sinks = Sinks { file: Some(path.clone()), connect: Some("rerun+http://127.0.0.1:1/proxy".into()) };
    let (steps, _) = record(&sinks);
    let bytes = std::fs::read(&path).unwrap();
    assert!(!RawRrdManifest::from_rrd_bytes(&bytes).unwrap().is_empty(), "finalised");
    let stores = stores(&path);
    let rows =
        series::<rerun::components::Scalar>(&stores[&StoreKind::Recording], "/memory/relevance", "Scalars:scalars");
    assert_eq!(rows.len(), steps.len());
}

#[test]
fn a_bad_viewer_url_is_a_clear_error() {
    let sinks = Sinks { file: None, connect: Some("localhost:9876".into()) };
    let err = recording::open("test", &sinks, &memory_layout(&[""]).unwrap()).unwrap_err();
    assert!(format!("{err:#}").contains("not a Rerun viewer URL"), "{err:#}");
    let err = recording::open("test", &Sinks::default(), &memory_layout(&[""]).unwrap()).unwrap_err();
    assert!(err.to_string().contains("needs a file or a viewer"));
}

#[test]
fn a_recording_still_being_written_has_a_finalised_copy() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    let path = scratch("growing.rrd");
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 1);
    let (net, _) = build(ObmConfig::default(), 7, &candle_core::Device::Cpu).unwrap();
    let mut est = ObmEstimator::on_cpu(net).unwrap();
    let house = sim.episode.house.clone().unwrap();
    let sinks = Sinks { file: Some(path.clone()), connect: None };
    let mut recorder =
        MemoryRecorder::new(recording::open("growing", &sinks, &memory_layout(&[""]).unwrap()).unwrap(), &house)
            .unwrap();
    for (i, s) in sim.episode.steps.iter().take(10).enumerate() {
        recorder.begin_step(i as u64, i as f64);
        let step = est.observe(&s.obs).unwrap();
        recorder.log_memory("", &step, None).unwrap();
    }
    recorder.flush().unwrap();
    let growing = std::fs::read(&path).unwrap();
    assert!(RawRrdManifest::from_rrd_bytes(&growing).unwrap().is_empty(), "no footer while the stream lives");
    let copy = recording::finalised_copy(&path).unwrap();
    assert!(!RawRrdManifest::from_rrd_bytes(&copy).unwrap().is_empty(), "the copy has its footer");
    let stores = ChunkStore::from_rrd_reader(&ChunkStoreConfig::default(), &mut copy.as_slice()).unwrap();
    let store = stores.values().find(|s| s.id().kind() == StoreKind::Recording).unwrap();
    let rows = series::<rerun::components::Scalar>(store, "/memory/relevance", "Scalars:scalars");
    assert_eq!(rows.len(), 10, "every step logged so far");
    recorder.finish();
}

/// A flush phase moves a recorder's sends earlier: with a period of 8 and a phase of 5, the first send
/// comes when the fourth step begins (the three steps before it), where a recorder without a phase
/// has sent nothing yet.
#[test]
fn a_flush_phase_sends_the_first_buffer_early() {
    let tmp = scratch_dir();
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 1);
    let (net, _) = build(ObmConfig::default(), 7, &candle_core::Device::Cpu).unwrap();
    let house = sim.episode.house.clone().unwrap();
    let relevance_rows = |phase: usize| {
        let path = tmp.path().join(format!("phase-{phase}.rrd"));
        let sinks = Sinks { file: Some(path.clone()), connect: None };
        let rec = recording::open("phase", &sinks, &memory_layout(&[""]).unwrap()).unwrap();
        let mut recorder = MemoryRecorder::new(rec, &house).unwrap().with_flush_every(8).with_flush_phase(phase);
        let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
        for (i, s) in sim.episode.steps.iter().take(4).enumerate() {
            recorder.begin_step(i as u64, i as f64);
            let step = est.observe(&s.obs).unwrap();
            recorder.log_memory("", &step, None).unwrap();
        }
        // What the recorder has sent, without sending its buffer.
        recorder.stream().flush_with_timeout(std::time::Duration::from_secs(5)).unwrap();
        let copy = recording::finalised_copy(&path).unwrap();
        let stores = ChunkStore::from_rrd_reader(&ChunkStoreConfig::default(), &mut copy.as_slice()).unwrap();
        let store = stores.values().find(|s| s.id().kind() == StoreKind::Recording).unwrap();
        let rows = series::<rerun::components::Scalar>(store, "/memory/relevance", "Scalars:scalars").len();
        recorder.finish();
        rows
    };
    assert_eq!(relevance_rows(0), 0);
    assert_eq!(relevance_rows(5), 3);
    assert_eq!(relevance_rows(8 + 5), 3, "the phase counts modulo the period");
}

/// The shipped OBM-Net and its shape head over test episode 0 (seed 3), with meshes.
#[test]
fn slots_carry_the_meshes_of_their_shapes_logged_only_when_they_change() {
    let tmp = scratch_dir();
    let scratch = |name: &str| tmp.path().join(name);
    use obm_models::learned::TrainTask;
    use obm_models::shape;
    let task = TrainTask::Household(Configuration::A);
    let weights = task.shipped_weights();
    let head_path = shape::head_beside(&weights);
    let (net, _, _) =
        obm_models::learned::checkpoint::load::<obm_models::learned::ObmNet>(&weights, &candle_core::Device::Cpu)
            .expect("the shipped weights load");
    let head = shape::load(&head_path, &candle_core::Device::Cpu).expect("the shipped shape head loads").0;
    let threshold = head.config().threshold;

    let path = scratch("meshes.rrd");
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 0);
    let house = sim.episode.house.clone().unwrap();
    let mut est = ObmEstimator::on_cpu(net).unwrap();
    let sinks = Sinks { file: Some(path.clone()), connect: None };
    let rec = recording::open("test-meshes", &sinks, &memory_layout(&[""]).unwrap()).unwrap();
    let mut recorder = MemoryRecorder::new(rec, &house).unwrap();
    recorder.set_shape_head("", head.clone());
    let mut features = Vec::new();
    for (i, s) in sim.episode.steps.iter().enumerate() {
        recorder.begin_step(i as u64, i as f64 / 60.0);
        let step = est.observe(&s.obs).unwrap();
        let scores = obm_models::metrics::score(&step.hypotheses, &s.truth);
        recorder.log_memory("", &step, Some((&s.truth, &scores))).unwrap();
        let slots = SlotReadings::of(&est).expect("a learned model has slot features");
        recorder.log_shapes("", &step, slots).unwrap();
        let f = slots.features;
        features.push(head.inputs(f, slots.clouds).unwrap());
    }
    let logged = recorder.meshes_logged();
    recorder.finish();
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size < 5_000_000, "a 50-step episode with meshes stays under 5 MB ({size} bytes)");
    let k = features[0].len();
    assert!(logged > 0 && logged < sim.episode.steps.len() * k / 4, "{logged} meshes: logged when they change");

    let stores = stores(&path);
    let store = &stores[&StoreKind::Recording];
    let (mut checked, mut clouds_drawn) = (0, 0);
    #[allow(clippy::needless_range_loop)] // slot indexes the inner rows of the per-step features
    for slot in 0..k {
        let entity = format!("/world/slots/{slot}/mesh");
        let positions = series::<rerun::components::Position3D>(store, &entity, "Mesh3D:vertex_positions");
        let Some((t, vertices)) = positions.iter().find(|(_, v)| !v.is_empty()) else { continue };
        // The mesh is the head's grid of this slot's input at that step, meshed at the threshold.
        let feature = candle_core::Tensor::from_vec(
            features[*t as usize][slot].clone(),
            (1, head.config().input_dim()),
            &candle_core::Device::Cpu,
        )
        .unwrap();
        let grid = &head.grids(&feature, None).unwrap()[0];
        let expected = obm_models::mesh::extract(grid, 32, threshold);
        assert_eq!(vertices.len(), expected.vertices.len(), "slot {slot} at step {t}");
        assert!(vertices.iter().zip(&expected.vertices).all(|(a, b)| [a.x(), a.y(), a.z()] == *b));
        if head.config().clouds {
            // The slot's cloud memory, drawn beside the mesh at every decode (the mesh's first one
            // among them): a point per cell shown, at that step's memory.
            let clouds =
                series::<rerun::components::Position3D>(store, &format!("{entity}/clouds"), "Points3D:positions");
            assert!(clouds.iter().any(|(s, _)| s == t), "slot {slot}'s cloud memory is logged with its mesh");
            for (s, points) in &clouds {
                let memory = &features[*s as usize][slot][head.config().feature_dim..];
                let shown = memory.iter().filter(|&&v| v >= obm_viewer::shapes::CLOUD_SHOWN).count();
                assert_eq!(points.len(), shown, "slot {slot}'s cloud memory at step {s}");
                clouds_drawn += shown;
            }
        }
        let placed = series::<rerun::components::Translation3D>(store, &entity, "Transform3D:translation");
        assert!(placed.iter().any(|(s, _)| s == t), "slot {slot}'s mesh is placed when it is logged");
        checked += 1;
    }
    assert!(checked > 0, "some slot has a mesh");
    assert!(!head.config().clouds || clouds_drawn > 0, "the shipped head reads cloud memory, and some is drawn");
}

/// The layout is encoded once per process and sent to every recording: each file still carries the
/// whole blueprint store and the command that activates it (what makes the viewer open with it).
#[test]
fn every_recording_of_a_shared_layout_carries_and_activates_the_blueprint() {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::external::re_log_types::LogMsg;
    let layout = memory_layout(&[""]).unwrap();
    assert!(std::sync::Arc::ptr_eq(&layout, &memory_layout(&[""]).unwrap()), "encoded once");
    assert!(!std::sync::Arc::ptr_eq(&layout, &memory_layout(&["obm", "daf"]).unwrap()), "one per set of roots");
    let tmp = scratch_dir();
    let house = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 3, 0).episode.house.unwrap();
    for name in ["first.rrd", "second.rrd"] {
        let path = tmp.path().join(name);
        let sinks = Sinks { file: Some(path.clone()), connect: None };
        MemoryRecorder::new(recording::open(name, &sinks, &layout).unwrap(), &house).unwrap().finish();
        let messages: Vec<LogMsg> =
            DecoderApp::decode_lazy(std::io::BufReader::new(std::fs::File::open(&path).unwrap()))
                .collect::<Result<_, _>>()
                .unwrap();
        // rerun's memory sink announces the blueprint store twice; one store all the same.
        let blueprint_ids: std::collections::BTreeSet<_> = messages
            .iter()
            .filter_map(|m| match m {
                LogMsg::SetStoreInfo(info) if info.info.store_id.kind() == StoreKind::Blueprint => {
                    Some(info.info.store_id.clone())
                }
                _ => None,
            })
            .collect();
        let activations: Vec<_> = messages
            .iter()
            .filter_map(|m| match m {
                LogMsg::BlueprintActivationCommand(cmd) => Some(cmd),
                _ => None,
            })
            .collect();
        assert_eq!(blueprint_ids.len(), 1, "{name}: one blueprint store");
        assert_eq!(activations.len(), 1, "{name}: one activation");
        assert!(blueprint_ids.contains(&activations[0].blueprint_id), "{name}: it activates that store");
        assert!(activations[0].make_active, "{name}: opened with the layout at once");
        // Every row of the layout's views and containers, whatever rerun announces the store with.
        let rows = |messages: &[LogMsg]| {
            messages
                .iter()
                .filter(|m| matches!(m, LogMsg::ArrowMsg(id, _) if id.kind() == StoreKind::Blueprint))
                .count()
        };
        assert!(rows(layout.messages()) > 0, "the layout has views");
        assert_eq!(rows(&messages), rows(layout.messages()), "{name}: every view and container");
    }
}

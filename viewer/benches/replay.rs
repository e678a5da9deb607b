//! What recording costs: one 50-step household episode through OBM-Net, with and without a memory
//! recording to a file. `cargo bench --workspace --bench replay`; the ratio of the two cases (same
//! run) is the recording overhead quoted in docs/BENCHMARKS.md (issue bar: at most 25%).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use obm_models::Estimator;
use obm_models::learned::obm_net::build;
use obm_models::learned::{ObmConfig, ObmEstimator};
use obm_viewer::recording::{self, EncodedBlueprint, Sinks};
use obm_viewer::simulation::APPLICATION_ID;
use obm_viewer::{MemoryRecorder, memory_blueprint, memory_layout};
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

/// The allocator of the `obm` binary, so that the bench measures what `obm replay` and the server run.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn replay(c: &mut Criterion) {
    // What `obm replay` and `obm serve` set at start (src/main.rs): unset, candle 0.11 reads
    // /proc/cpuinfo on every matrix product and the model case measures that instead of the model.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: first thing in the bench, before any thread exists that could read the environment.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    let sim = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 1, 0);
    let (net, _) = build(ObmConfig::default(), 0, &candle_core::Device::Cpu).unwrap();
    let house = sim.episode.house.clone().unwrap();
    let path = std::env::temp_dir().join("obm-bench-replay.rrd");
    let mut group = c.benchmark_group("replay_50_steps");
    group.sample_size(20);
    group.bench_function("without_recording", |b| {
        b.iter(|| {
            let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
            for s in &sim.episode.steps {
                black_box(est.observe(&s.obs).unwrap());
            }
        })
    });
    group.bench_function("with_recording", |b| {
        b.iter(|| {
            let mut est = ObmEstimator::on_cpu(net.clone()).unwrap();
            let sinks = Sinks { file: Some(path.clone()), connect: None };
            let rec = recording::open("bench", &sinks, &memory_layout(&[""]).unwrap()).unwrap();
            let mut recorder = MemoryRecorder::new(rec, &house).unwrap();
            for (i, s) in sim.episode.steps.iter().enumerate() {
                recorder.begin_step(i as u64, i as f64 / 60.0);
                recorder.log_observation(&s.obs).unwrap();
                recorder.log_truth(&s.truth).unwrap();
                let step = est.observe(&s.obs).unwrap();
                let scores = obm_models::metrics::score(&step.hypotheses, &s.truth);
                recorder.log_memory("", &step, Some((&s.truth, &scores))).unwrap();
            }
            recorder.finish();
        })
    });
    // What a recording costs before its first step: the stream, the blueprint, the house, the footer.
    group.bench_function("open_and_finish_only", |b| {
        b.iter(|| {
            let sinks = Sinks { file: Some(path.clone()), connect: None };
            let rec = recording::open("bench", &sinks, &memory_layout(&[""]).unwrap()).unwrap();
            MemoryRecorder::new(rec, &house).unwrap().finish();
        })
    });
    // The same, split: the stream alone (its threads, the file, the recording's properties), then
    // with the blueprint; the difference to `open_and_finish_only` is the house.
    group.bench_function("stream_only", |b| {
        b.iter(|| {
            let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID).recording_id("bench").send_properties(true);
            drop(rec.set_sinks((rerun::sink::FileSink::new(&path).unwrap(),)).unwrap());
        })
    });
    group.bench_function("stream_and_blueprint", |b| {
        b.iter(|| {
            let sinks = Sinks { file: Some(path.clone()), connect: None };
            drop(recording::open("bench", &sinks, &memory_layout(&[""]).unwrap()).unwrap());
        })
    });
    // Encoding the layout, which `memory_layout` does once per process (every recording did before).
    group.bench_function("encode_blueprint", |b| {
        b.iter(|| black_box(EncodedBlueprint::new(&memory_blueprint(&[""])).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, replay);
criterion_main!(benches);

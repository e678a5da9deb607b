//! Generation speed of the simulator: `cargo bench -p obm-world --bench generate`.
//!
//! The figure that matters is household episodes with point clouds per second on all cores (the
//! `parallel_64` case); `obm simulate --episodes 10000` quotes the same in practice (docs/BENCHMARKS.md).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use obm_world::episode::Split;
use obm_world::sim::shapes::ShapeLibrary;
use obm_world::sim::{ClusteringConfig, ClusteringVariant, Configuration, HouseholdConfig, TaskSpec};

fn household(c: &mut Criterion) {
    ShapeLibrary::standard(); // built once per process, outside the measurement
    let with_points = TaskSpec::Household(HouseholdConfig::new(Configuration::A));
    let mut group = c.benchmark_group("household");
    group.throughput(Throughput::Elements(1));
    let mut i = 0;
    group.bench_function("episode_with_points", |b| {
        b.iter(|| {
            i += 1;
            black_box(with_points.generate(Split::Train, 1, i))
        })
    });
    group.bench_function("episode_with_points_to_json", |b| {
        b.iter(|| {
            i += 1;
            black_box(serde_json::to_string(&with_points.generate(Split::Train, 1, i)).unwrap())
        })
    });
    group.throughput(Throughput::Elements(64));
    group.bench_function("parallel_64_with_points", |b| {
        b.iter(|| {
            i += 64;
            black_box(with_points.generate_range(Split::Train, 1, i..i + 64))
        })
    });
    group.finish();
}

fn clustering(c: &mut Criterion) {
    let spec = TaskSpec::Clustering(ClusteringConfig::new(ClusteringVariant::Normal));
    let mut i = 0;
    c.bench_function("clustering/episode", |b| {
        b.iter(|| {
            i += 1;
            black_box(spec.generate(Split::Train, 1, i))
        })
    });
}

criterion_group!(benches, household, clustering);
criterion_main!(benches);

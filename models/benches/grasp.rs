//! Grasp planning on one predicted occupancy grid (`grasp::plan_on_grid`, what `obm eval --task grasp`
//! does per object): on the threshold's reading alone against every reading pooled (the threshold's
//! and the four agreement levels', the default). The grid is a head-like one: a
//! 6 cm cylinder 7 cm tall whose occupancy falls off over a few millimetres around its surface.
//! `RAYON_NUM_THREADS=1 cargo bench -p obm-models --bench grasp`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use obm_models::grasp::{self, Candidates, GridReading, Gripper, Placement};
use obm_world::sim::occupancy::{GRID_HALF_EXTENT, GRID_RESOLUTION};

/// Occupancy probabilities of a soft cylinder (radius 3 cm, 7 cm tall) standing on the table.
fn soft_cylinder() -> Vec<f32> {
    let r = GRID_RESOLUTION;
    let voxel = 2.0 * GRID_HALF_EXTENT / r as f32;
    let at = |i: usize| -GRID_HALF_EXTENT + (i as f32 + 0.5) * voxel;
    (0..r * r * r)
        .map(|n| {
            let (x, y, z) = (at(n % r), at((n / r) % r), ((n / (r * r)) as f32 + 0.5) * voxel);
            // Signed distance inside the cylinder (positive inside), through a 3 mm logistic.
            let inside = (0.03 - x.hypot(y)).min(0.07 - z);
            1.0 / (1.0 + (-inside / 0.003).exp())
        })
        .collect()
}

fn plan_on_grid(c: &mut Criterion) {
    let grid = soft_cylinder();
    let gripper = Gripper::default();
    let mut group = c.benchmark_group("plan_on_grid_32");
    group.sample_size(20);
    for candidates in [Candidates::Threshold, Candidates::EveryReading] {
        let reading =
            GridReading { threshold: 0.35, levels: &grasp::AGREEMENT_LEVELS, placement: Placement::Robust, candidates };
        group.bench_function(candidates.name(), |b| {
            b.iter(|| black_box(grasp::plan_on_grid(&grid, GRID_RESOLUTION, &reading, &gripper)))
        });
    }
    group.finish();
}

criterion_group!(benches, plan_on_grid);
criterion_main!(benches);

//! Forward and backward of one dense layer and one GRU step at OBM-Net's training shapes (batch 64 x
//! K = 10 slots = 640 rows, 64 wide), candle_nn's layers against [`obm_models::nn`]'s, which add the
//! biases by a matrix product so that their gradients are not folds over the rows (measured in candle 0.11); and
//! the shape head's whole-grid decode of 16 slots (what a recording's meshes and the shape evaluation
//! cost), by its training path (the feature copied to every voxel) against `ShapeHead::grids` (the
//! input layer split into point and feature columns); and one training step of that head, split against
//! copied: `cargo bench -p obm-models --bench layers`. Run it with `RAYON_NUM_THREADS=1`, as training
//! does.

use std::hint::black_box;

use candle_core::{DType, Device, Tensor};
use candle_nn::rnn::{GRUConfig, GRUState, RNN};
use candle_nn::{Module, VarBuilder, VarMap};
use criterion::{Criterion, criterion_group, criterion_main};
use obm_models::nn::{Dense, Gru};

const ROWS: usize = 640;
const WIDTH: usize = 64;
/// An attend/update layer's input: slot state, inverse count, encoding.
const INPUT: usize = WIDTH + 1 + WIDTH;

fn input(rows: usize, width: usize) -> Tensor {
    Tensor::randn(0f32, 1.0, (rows, width), &Device::Cpu).unwrap()
}

fn dense(c: &mut Criterion) {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let theirs = candle_nn::linear(INPUT, WIDTH, vb.pp("candle")).unwrap();
    let ours = Dense::new(INPUT, WIDTH, vb.pp("ours")).unwrap();
    let x = input(ROWS, INPUT);
    let mut group = c.benchmark_group("dense_640x129_to_64_forward_backward");
    group.bench_function("candle_nn_linear", |b| {
        b.iter(|| black_box(theirs.forward(&x).unwrap().sum_all().unwrap().backward().unwrap()))
    });
    group.bench_function("obm_dense", |b| {
        b.iter(|| black_box(ours.forward(&x).unwrap().sum_all().unwrap().backward().unwrap()))
    });
    group.finish();
}

fn gru(c: &mut Criterion) {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let theirs = candle_nn::rnn::gru(WIDTH, WIDTH, GRUConfig::default(), vb.pp("candle")).unwrap();
    let ours = Gru::new(WIDTH, WIDTH, vb.pp("ours")).unwrap();
    let h = input(ROWS, WIDTH);
    let mut group = c.benchmark_group("gru_640x64_step_forward_backward");
    group.bench_function("candle_nn_gru", |b| {
        b.iter(|| {
            let next = theirs.step(&h, &GRUState { h: h.clone() }).unwrap().h;
            black_box(next.sum_all().unwrap().backward().unwrap())
        })
    });
    group.bench_function("obm_gru", |b| {
        b.iter(|| black_box(ours.step(&h, &h).unwrap().sum_all().unwrap().backward().unwrap()))
    });
    group.finish();
}

fn shape_grids(c: &mut Criterion) {
    use obm_models::learned::LearnedKind;
    use obm_models::shape::{self, ShapeHeadConfig};
    use obm_world::sim::occupancy::GRID_RESOLUTION;
    let (head, _) = shape::build(ShapeHeadConfig::for_filter(LearnedKind::Obm, WIDTH), 0, &Device::Cpu).unwrap();
    let slots = 16;
    let features = input(slots, WIDTH);
    let r = GRID_RESOLUTION;
    let centres = shape::voxel_centres(&Device::Cpu).unwrap();
    let mut group = c.benchmark_group("shape_head_16_grids_of_32768");
    group.sample_size(10);
    group.bench_function("per_voxel_logits", |b| {
        // The decode before `grids` was split: slabs of 8 z-layers with the feature copied to every voxel.
        b.iter(|| {
            let slab = r * r * 8;
            for start in (0..r * r * r).step_by(slab) {
                let points = centres
                    .narrow(0, start, slab)
                    .unwrap()
                    .unsqueeze(0)
                    .unwrap()
                    .broadcast_as((slots, slab, 3))
                    .unwrap();
                black_box(head.logits_by_copy(&features, &points.contiguous().unwrap(), None).unwrap());
            }
        })
    });
    group.bench_function("grids", |b| b.iter(|| black_box(head.grids(&features, None).unwrap())));
    group.finish();
}

/// One training step of the shape head (32 slot-object pairs x 512 sampled voxels, forward and
/// backward, `obm train-shape`'s defaults) for the paper's head (the 48-wide slot state) and the shipped
/// cloud-memory head (48 + 512), by the split input layer of `ShapeHead::logits` against the feature
/// copied to every voxel (`logits_by_copy`).
fn shape_training(c: &mut Criterion) {
    use obm_models::learned::LearnedKind;
    use obm_models::shape::{self, ShapeHeadConfig};
    let (pairs, points) = (32, 512);
    let mut group = c.benchmark_group("shape_head_training_step_32x512");
    for clouds in [false, true] {
        let config = ShapeHeadConfig::for_filter(LearnedKind::Obm, 48).with_clouds(clouds);
        let (head, _) = shape::build(config, 0, &Device::Cpu).unwrap();
        let features = input(pairs, config.input_dim());
        let at = (Tensor::rand(0f32, 1.0, (pairs, points, 3), &Device::Cpu).unwrap() * 0.16).unwrap();
        let width = config.input_dim();
        group.bench_function(format!("split_{width}_wide"), |b| {
            b.iter(|| black_box(head.logits(&features, &at, None).unwrap().sum_all().unwrap().backward().unwrap()))
        });
        group.bench_function(format!("copied_{width}_wide"), |b| {
            b.iter(|| {
                black_box(head.logits_by_copy(&features, &at, None).unwrap().sum_all().unwrap().backward().unwrap())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, dense, gru, shape_grids, shape_training);
criterion_main!(benches);

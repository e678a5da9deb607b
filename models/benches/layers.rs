//! Forward and backward of one dense layer and one GRU step at OBM-Net's training shapes (batch 64 x
//! K = 10 slots = 640 rows, 64 wide), candle_nn's layers against [`obm_models::nn`]'s, which add the
//! biases by a matrix product so that their gradients are not folds over the rows (PITFALLS.md):
//! `cargo bench -p obm-models --bench layers`. Run it with `RAYON_NUM_THREADS=1`, as training does.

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

criterion_group!(benches, dense, gru);
criterion_main!(benches);

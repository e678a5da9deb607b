//! Whether two shape heads on the same filter draw better shapes together than either alone: for
//! each true object after 50 observations, the grids of both heads for its matched slot, scored alone
//! (each at its own threshold) and averaged (at each head's threshold and at the best of a few).
//! `cargo run --release -p obm-models --example head_ensemble -- HEAD_A HEAD_B [EPISODES] [SEED] [CONFIG]`
//! (default 50 test episodes of seed 2, the selection seed; configuration A).

use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::obm::train::TrainTask;
use obm_models::shape::eval::{ThresholdSearch, grid_scores, predict_matched};
use obm_models::shape::target::aligned_occupancy;
use obm_models::shape::{self, FilterFn};
use obm_world::episode::{Episode, Split};
use obm_world::sim::{Configuration, HouseholdConfig, TaskSpec};

const CANDIDATES: [f32; 7] = [0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55];

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

/// The head's threshold and its grid of every match, in visiting order.
impl FilterFn<(f32, Vec<Vec<f32>>)> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<(f32, Vec<Vec<f32>>)> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let mut grids = Vec::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |_, grid| {
            grids.push(grid.to_vec())
        })?;
        Ok((head.config().threshold, grids))
    }
}

/// The truth of every match, in the same order.
struct Truths<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

impl FilterFn<Vec<Vec<bool>>> for Truths<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<Vec<Vec<bool>>> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let mut truths = Vec::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, _| {
            truths.push(aligned_occupancy(m.mesh, m.yaw))
        })?;
        Ok(truths)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (Some(a), Some(b)) = (args.next(), args.next()) else {
        anyhow::bail!("usage: head_ensemble HEAD_A HEAD_B [EPISODES] [SEED] [CONFIG]");
    };
    let episodes: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(50);
    let seed: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(2);
    let config: Configuration =
        args.next().map(|a| a.parse()).transpose().map_err(anyhow::Error::msg)?.unwrap_or(Configuration::A);
    let filter = TrainTask::Household(config).shipped_weights_of(LearnedKind::Obm);
    let eps = TaskSpec::Household(HouseholdConfig::new(config)).generate_range(Split::Test, seed, 0..episodes);
    let run = |head: &str| shape::with_filter(LearnedKind::Obm, &filter, Job { episodes: &eps, head: head.into() });
    let (ta, ga) = run(&a)?;
    let (tb, gb) = run(&b)?;
    let truths = shape::with_filter(LearnedKind::Obm, &filter, Truths { episodes: &eps, head: a.clone().into() })?;
    let n = truths.len() as f64;
    let mean = |f: &dyn Fn(usize) -> f64| (0..truths.len()).map(f).sum::<f64>() / n;
    let iou_a = mean(&|i| grid_scores(&ga[i], &truths[i], ta).1);
    let iou_b = mean(&|i| grid_scores(&gb[i], &truths[i], tb).1);
    let mut search = ThresholdSearch::new(&CANDIDATES);
    for i in 0..truths.len() {
        let averaged: Vec<f32> = ga[i].iter().zip(&gb[i]).map(|(p, q)| (p + q) / 2.0).collect();
        search.add(&averaged, &truths[i]);
    }
    let (best, _, best_iou) = search.best()?;
    println!("{episodes} test episodes of seed {seed}, configuration {config:?}, {} objects after 50", truths.len());
    println!("{a}: IoU {iou_a:.3} (threshold {ta:.2})");
    println!("{b}: IoU {iou_b:.3} (threshold {tb:.2})");
    println!("averaged: IoU {best_iou:.3} at the best threshold {best:.2} of {CANDIDATES:?}");
    Ok(())
}

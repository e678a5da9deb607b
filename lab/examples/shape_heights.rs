//! Where a shape head draws an object's top and bottom, against the truth, column by column: for each
//! true object after 50 observations, the head's grid for its matched slot is read along every vertical
//! column of the object's true footprint. Printed per class and by whether the slot's class is right:
//! the mean of (drawn top - true top) at several occupancy levels, the same for the bottom, the share of
//! columns drawn more than one voxel (5 mm) above the truth, and the highest voxel of each.
//! A head that draws the right heights but rounds a flat top shows a small mean and a high share and
//! highest voxel; one that draws everything too tall shows a large mean.
//! `cargo run --release -p obm-lab --example shape_heights -- [EPISODES] [SEED] [CONFIG] [HEAD] [train]`
//! (default 50 test episodes of seed 2, configuration A, the shipped head; `train` for training episodes).

mod common;

use std::collections::BTreeMap;

use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape;
use obm_models::shape::eval::predict_matched;
use obm_models::shape::target::aligned_occupancy;
use obm_world::episode::{Episode, Split};
use obm_world::sim::occupancy::{GRID_HALF_EXTENT, GRID_RESOLUTION};

/// The occupancy levels the tops are read at; the bottoms, share and highest voxel use the second.
const LEVELS: [f32; 4] = [0.3, 0.4, 0.5, 0.6];
/// One voxel's edge (mm).
const VOXEL_MM: f64 = 1000.0 * 2.0 * GRID_HALF_EXTENT as f64 / GRID_RESOLUTION as f64;

/// Per-object means, summed over the objects of a (class, class right) bin.
#[derive(Default)]
struct Bin {
    objects: usize,
    true_top: f64,
    top_error: [f64; 4],
    bottom_error: f64,
    share_over: f64,
    highest_true: f64,
    highest_drawn: f64,
}

/// (drawn - true) tops at each level, bottom at the second level, share of columns drawn over by
/// more than a voxel, mean true top; `None` for an empty truth.
fn columns(grid: &[f32], truth: &[bool]) -> Option<([f64; 4], f64, f64, f64)> {
    let r = GRID_RESOLUTION;
    let (mut tops, mut bottom, mut over, mut true_top, mut n, mut n_bottom) =
        ([0f64; 4], 0f64, 0f64, 0f64, 0usize, 0usize);
    for column in 0..r * r {
        let cell = |k: usize| k * r * r + column;
        let Some(t) = (0..r).rev().find(|&k| truth[cell(k)]) else { continue };
        n += 1;
        true_top += (t + 1) as f64;
        for (sum, &level) in tops.iter_mut().zip(&LEVELS) {
            let drawn = (0..r).rev().find(|&k| grid[cell(k)] >= level).map_or(-1.0, |k| k as f64);
            *sum += drawn - t as f64;
        }
        let drawn_top = (0..r).rev().find(|&k| grid[cell(k)] >= LEVELS[1]);
        over += f64::from(u8::from(drawn_top.is_some_and(|d| d > t + 1)));
        let true_bottom = (0..r).find(|&k| truth[cell(k)]).expect("a top, so a bottom");
        if let Some(d) = (0..r).find(|&k| grid[cell(k)] >= LEVELS[1]) {
            bottom += d as f64 - true_bottom as f64;
            n_bottom += 1;
        }
    }
    (n > 0).then(|| {
        let n = n as f64;
        (tops.map(|s| s / n * VOXEL_MM), bottom / n_bottom.max(1) as f64 * VOXEL_MM, over / n, true_top / n * VOXEL_MM)
    })
}

/// The height (mm) of the top face of the highest voxel `occupied` accepts (0 for none).
fn highest(occupied: impl Fn(usize) -> bool) -> f64 {
    let r = GRID_RESOLUTION;
    (0..r * r * r).filter(|&c| occupied(c)).map(|c| c / (r * r) + 1).max().map_or(0.0, |k| k as f64 * VOXEL_MM)
}

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

impl FilterFn<anyhow::Result<BTreeMap<(String, bool), Bin>>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<BTreeMap<(String, bool), Bin>> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let mut bins: BTreeMap<(String, bool), Bin> = BTreeMap::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, grid| {
            let truth = aligned_occupancy(m.mesh, m.yaw);
            let Some((tops, bottom, over, true_top)) = columns(grid, &truth) else { return };
            let bin = bins.entry((m.class.to_string(), m.slot_class == Some(m.class))).or_default();
            bin.objects += 1;
            bin.true_top += true_top;
            for (sum, e) in bin.top_error.iter_mut().zip(tops) {
                *sum += e;
            }
            bin.bottom_error += bottom;
            bin.share_over += over;
            bin.highest_true += highest(|c| truth[c]);
            bin.highest_drawn += highest(|c| grid[c] >= LEVELS[1]);
        })?;
        Ok(bins)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let selection = common::Selection::read(&mut args)?;
    let filter = selection.shipped_filter();
    let head = args.next::<std::path::PathBuf>("head")?.unwrap_or_else(|| shape::head_beside(&filter));
    let split: Split = args.next_or("split", Split::Test)?;
    let eps = selection.generate(split);
    let common::Selection { episodes, seed, config } = selection;
    let bins = LearnedNet::load(LearnedKind::Obm, &filter)?.with(Job { episodes: &eps, head: head.clone() })?;
    println!("{episodes} {split:?} episodes of seed {seed}, configuration {config:?}, head {}", head.display());
    println!(
        "| class | slot's class right | objects | true top (mm) | drawn - true top at {LEVELS:?} | drawn - true bottom | columns drawn > 5 mm over | highest voxel: true, drawn |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for ((class, right), b) in &bins {
        let n = b.objects as f64;
        let tops: Vec<String> = b.top_error.iter().map(|e| format!("{:+.1}", e / n)).collect();
        println!(
            "| {class} | {right} | {} | {:.1} | {} | {:+.1} | {:.2} | {:.1}, {:.1} |",
            b.objects,
            b.true_top / n,
            tops.join(" "),
            b.bottom_error / n,
            b.share_over / n,
            b.highest_true / n,
            b.highest_drawn / n
        );
    }
    Ok(())
}

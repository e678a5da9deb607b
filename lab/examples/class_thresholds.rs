//! Whether a shape head's occupancy threshold should depend on the class its slot holds: for each true
//! object after 50 observations, the head's grid for its matched slot is scored at every candidate
//! threshold, binned by the slot's most likely class (what the robot knows). Prints each bin's best
//! threshold and IoU against the head's own threshold, and the IoU over all objects with each bin at
//! its best. Thin-walled classes (baskets, trash cans) may want a lower threshold than solid ones.
//! `cargo run --release -p obm-lab --example class_thresholds -- [EPISODES] [SEED] [CONFIG] [HEAD]`
//! (default 50 test episodes of seed 2, the selection seed; configuration A; the shipped head).

mod common;

use std::collections::BTreeMap;

use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape;
use obm_models::shape::eval::{ThresholdSearch, grid_scores, predict_matched};
use obm_models::shape::target::aligned_occupancy;
use obm_world::episode::Episode;

const CANDIDATES: [f32; 13] = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7];

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

/// Per slot class: the search over candidates, and the IoU sum at the head's own threshold.
type Bins = BTreeMap<String, (ThresholdSearch<'static>, f64, usize)>;

impl FilterFn<anyhow::Result<(f32, Bins)>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<(f32, Bins)> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let own = head.config().threshold;
        let mut bins = Bins::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, grid| {
            let truth = aligned_occupancy(m.mesh, m.yaw);
            let key = m.slot_class.map_or_else(|| "none".to_string(), |c| c.to_string());
            let bin = bins.entry(key).or_insert_with(|| (ThresholdSearch::new(&CANDIDATES), 0.0, 0));
            bin.0.add(grid, &truth);
            bin.1 += grid_scores(grid, &truth, own).1;
            bin.2 += 1;
        })?;
        Ok((own, bins))
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let selection = common::Selection::read(&mut args)?;
    let filter = selection.shipped_filter();
    let head = args.next::<std::path::PathBuf>("head")?.unwrap_or_else(|| shape::head_beside(&filter));
    let eps = selection.generate(obm_world::episode::Split::Test);
    let common::Selection { episodes, seed, config } = selection;
    let (own, bins) = LearnedNet::load(LearnedKind::Obm, &filter)?.with(Job { episodes: &eps, head: head.clone() })?;
    println!(
        "{episodes} test episodes of seed {seed}, configuration {config:?}, head {} (threshold {own:.2})",
        head.display()
    );
    println!("| slot's class | objects | IoU at the head's threshold | best threshold | IoU there |");
    println!("|---|---|---|---|---|");
    let (mut objects, mut own_sum, mut best_sum) = (0usize, 0f64, 0f64);
    for (class, (search, own_iou, n)) in &bins {
        let (best, _, best_iou) = search.best()?;
        println!("| {class} | {n} | {:.3} | {best:.2} | {best_iou:.3} |", own_iou / *n as f64);
        objects += n;
        own_sum += own_iou;
        best_sum += best_iou * *n as f64;
    }
    println!(
        "all {objects} objects: IoU {:.3} at the head's threshold, {:.3} with each slot class at its best",
        own_sum / objects as f64,
        best_sum / objects as f64
    );
    Ok(())
}

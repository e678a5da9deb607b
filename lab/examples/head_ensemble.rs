//! Whether two shape heads on the same filter draw better shapes together than either alone: for
//! each true object after 50 observations, the grids of both heads for its matched slot, scored alone
//! (each at its own threshold) and averaged (at the best of a few thresholds, chosen on the same
//! objects).
//! `cargo run --release -p obm-lab --example head_ensemble -- HEAD_A HEAD_B [EPISODES] [SEED] [CONFIG]`
//! (default 50 test episodes of seed 2, the selection seed; configuration A).

mod common;

use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape;
use obm_models::shape::eval::{ThresholdSearch, grid_scores, predict_matched};
use obm_models::shape::target::aligned_occupancy;
use obm_world::episode::{Episode, Split};

const CANDIDATES: [f32; 7] = [0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55];

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

/// A head's threshold, and its grid and the truth of every match, in visiting order (the same for
/// both heads: the filter and the episodes decide the matches).
type Drawn = (f32, Vec<(Vec<f32>, Vec<bool>)>);

impl FilterFn<anyhow::Result<Drawn>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<Drawn> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let mut drawn = Vec::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, grid| {
            drawn.push((grid.to_vec(), aligned_occupancy(m.mesh, m.yaw)))
        })?;
        Ok((head.config().threshold, drawn))
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let (Some(a), Some(b)) = (args.next::<String>("head a")?, args.next::<String>("head b")?) else {
        anyhow::bail!("usage: head_ensemble HEAD_A HEAD_B [EPISODES] [SEED] [CONFIG]");
    };
    let selection = common::Selection::read(&mut args)?;
    let filter = selection.shipped_filter();
    let eps = selection.generate(Split::Test);
    let common::Selection { episodes, seed, config } = selection;
    let run = |head: &str| LearnedNet::load(LearnedKind::Obm, &filter)?.with(Job { episodes: &eps, head: head.into() });
    let (ta, da) = run(&a)?;
    let (tb, db) = run(&b)?;
    anyhow::ensure!(da.len() == db.len(), "the two heads saw different matches ({} and {})", da.len(), db.len());
    let n = da.len() as f64;
    let mean_iou = |drawn: &[(Vec<f32>, Vec<bool>)], t: f32| {
        drawn.iter().map(|(grid, truth)| grid_scores(grid, truth, t).1).sum::<f64>() / n
    };
    let (iou_a, iou_b) = (mean_iou(&da, ta), mean_iou(&db, tb));
    let mut search = ThresholdSearch::new(&CANDIDATES);
    for ((ga, truth), (gb, _)) in da.iter().zip(&db) {
        let averaged: Vec<f32> = ga.iter().zip(gb).map(|(p, q)| (p + q) / 2.0).collect();
        search.add(&averaged, truth);
    }
    let (best, _, best_iou) = search.best()?;
    println!("{episodes} test episodes of seed {seed}, configuration {config:?}, {} objects after 50", da.len());
    println!("{a}: IoU {iou_a:.3} (threshold {ta:.2})");
    println!("{b}: IoU {iou_b:.3} (threshold {tb:.2})");
    println!("averaged: IoU {best_iou:.3} at the best threshold {best:.2} of {CANDIDATES:?}");
    Ok(())
}

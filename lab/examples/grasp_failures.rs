//! Why top grasps planned on OBM-Net's reconstructions fail on the true shapes, class by class: for each
//! failed top grasp, the smallest change that makes it hold on the truth (the centre moved up or down,
//! the axis turned about z, or both), so the planner's error shows as height, heading or neither.
//! `cargo run --release -p obm-lab --example grasp_failures -- [EPISODES] [SEED] [CONFIG] [PLAN_LEVEL]
//! [HEAD]` (default 50 episodes of seed 2, configuration A, planned on the head's threshold, the shipped
//! filter and head).

mod common;

use std::collections::BTreeMap;

use obm_models::grasp::{self, Grasp, Gripper, TurnedShape};
use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape;
use obm_models::shape::eval::predict_matched;
use obm_world::episode::{Episode, Split};
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::sim::shapes::ShapeLibrary;

/// The grasp with its centre raised by `dz` and its axis turned by `turn` about z.
fn moved(g: &Grasp, dz: f32, turn: f32) -> Grasp {
    let (s, c) = turn.sin_cos();
    let a = g.axis;
    Grasp {
        center: [g.center[0], g.center[1], g.center[2] + dz],
        axis: [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]],
        ..*g
    }
}

#[derive(Default)]
struct Tally {
    objects: usize,
    held: usize,
    /// Failed top grasps by the smallest fix found: height, heading, both or neither.
    fixes: BTreeMap<&'static str, usize>,
    /// Failed grasps' |axis z| above 0.2 (not closing sideways).
    tilted: usize,
    /// The smallest height change that fixes a failed grasp (mm) -> count.
    dz_fix: BTreeMap<i32, usize>,
    /// (reconstruction's top - true top) in mm, over the failures fixed by height, and over all.
    top_error_fixed: Vec<f32>,
    top_error_all: Vec<f32>,
    /// Grasp centre height over the true height, over the failures fixed by height.
    relative_height: Vec<f32>,
    /// (true height in cm, reconstruction's top in cm, the slot's class right).
    heights: Vec<(f32, f32, bool)>,
}

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
    /// The occupancy level planned on (default: the head's threshold).
    plan_level: Option<f32>,
}

impl FilterFn<anyhow::Result<BTreeMap<String, Tally>>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<BTreeMap<String, Tally>> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let threshold = self.plan_level.unwrap_or(head.config().threshold);
        let lib = ShapeLibrary::standard();
        let gripper = Gripper::default();
        let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, grid| {
            let reading = common::shipped_grasp_reading(threshold, m.slot_class);
            let (reconstruction, ranked) = grasp::plan_on_grid(grid, GRID_RESOLUTION, &reading, &gripper);
            let shape = lib.get(m.mesh);
            let truth = TurnedShape { shape, yaw: m.yaw as f32 };
            let tally = tallies.entry(m.class.to_string()).or_default();
            tally.objects += 1;
            let recon_top = reconstruction.vertices.iter().map(|v| v[2]).fold(0f32, f32::max);
            tally.top_error_all.push((recon_top - shape.height) * 1000.0);
            tally.heights.push((shape.height * 100.0, recon_top * 100.0, m.slot_class == Some(m.class)));
            let Some(best) = ranked.first() else { return };
            if grasp::check(best, &gripper, &truth).is_ok() {
                tally.held += 1;
                return;
            }
            tally.tilted += usize::from(best.axis[2].abs() > 0.2);
            let holds = |dzs: &[f32], turns: &[f32]| {
                dzs.iter().any(|&dz| turns.iter().any(|&t| grasp::check(&moved(best, dz, t), &gripper, &truth).is_ok()))
            };
            let dzs: Vec<f32> = (-4..=4).map(|i| i as f32 * 0.0025).collect();
            let turns: Vec<f32> = (-6..=6).map(|i| (i as f32 * 5.0).to_radians()).collect();
            // The smallest height change that makes it hold, if any does.
            let mut by_size = dzs.clone();
            by_size.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
            let height_fix = by_size.into_iter().find(|&dz| holds(&[dz], &[0.0]));
            if let Some(dz) = height_fix {
                *tally.dz_fix.entry((dz * 1000.0).round() as i32).or_default() += 1;
                tally.top_error_fixed.push((recon_top - shape.height) * 1000.0);
                tally.relative_height.push(best.center[2] / shape.height);
            }
            let fix = if height_fix.is_some() {
                "height (within 1 cm)"
            } else if holds(&[0.0], &turns) {
                "heading (within 30 degrees)"
            } else if holds(&dzs, &turns) {
                "both"
            } else {
                "neither"
            };
            *tally.fixes.entry(fix).or_default() += 1;
        })?;
        Ok(tallies)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let selection = common::Selection::read(&mut args)?;
    let plan_level: Option<f32> = args.next("plan level")?;
    let filter = selection.shipped_filter();
    let head = args.next::<std::path::PathBuf>("head")?.unwrap_or_else(|| shape::head_beside(&filter));
    let eps = selection.generate(Split::Test);
    let tallies = LearnedNet::load(LearnedKind::Obm, &filter)?.with(Job { episodes: &eps, head, plan_level })?;
    for (class, t) in &tallies {
        let failed = t.objects - t.held;
        println!(
            "{class}: {} objects, top grasp holds {:.2}; of {failed} failures, tilted axis {}",
            t.objects,
            t.held as f64 / t.objects.max(1) as f64,
            t.tilted
        );
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
        println!(
            "  recon top - true top: all {:.1} mm, failures fixed by height {:.1} mm; their centre at {:.2} of the true height",
            mean(&t.top_error_all),
            mean(&t.top_error_fixed),
            mean(&t.relative_height)
        );
        for (lo, hi) in [(0.0, 3.0), (3.0, 4.0), (4.0, 6.0), (6.0, 20.0)] {
            for right in [true, false] {
                let bin: Vec<&(f32, f32, bool)> =
                    t.heights.iter().filter(|h| h.0 >= lo && h.0 < hi && h.2 == right).collect();
                if !bin.is_empty() {
                    let mean_top = mean(&bin.iter().map(|h| h.1).collect::<Vec<_>>());
                    let mean_true = mean(&bin.iter().map(|h| h.0).collect::<Vec<_>>());
                    println!(
                        "  true height {lo}-{hi} cm, class right {right}: {} objects, true {mean_true:.1} cm, reconstructed {mean_top:.1} cm",
                        bin.len()
                    );
                }
            }
        }
        println!("  smallest height fix (mm -> count): {:?}", t.dz_fix);
        for (fix, n) in &t.fixes {
            println!("  fixed by {fix}: {n}");
        }
    }
    Ok(())
}

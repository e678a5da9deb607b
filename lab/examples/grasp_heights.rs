//! Whether the height the slot's clouds saw places a top grasp better than the reconstruction does:
//! for each true object after 50 observations, the shipped top grasp on its matched slot's grid, and
//! the same grasp re-centred at half the slot's seen top (the middle of the highest voxel its fine hits
//! hold with a belief of at least 1/2; a cushion's flat band is at mid-height), or at half the true
//! height (what a perfect height would give), for the objects whose slot holds one of the given
//! classes. `cargo run --release -p obm-lab --example grasp_heights -- [EPISODES] [SEED] [CONFIG]
//! [SLOT_CLASSES|all]` (default 50 episodes of seed 2, configuration A, cushion; the shipped filter
//! and head).

mod common;

use std::collections::BTreeMap;

use obm_models::grasp::{self, Grasp, Gripper, TurnedShape};
use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape;
use obm_models::shape::eval::{MemoryReading, Pairing, SlotMatch, match_grids, slot_matches};
use obm_world::episode::{Episode, Split};
use obm_world::sim::occupancy::{GRID_HALF_EXTENT, GRID_RESOLUTION};
use obm_world::sim::shapes::ShapeLibrary;
use rayon::prelude::*;

/// The top of the highest voxel (metres) the slot's fine hits hold with at least `belief`, on a
/// level holding at least `at_least` of them.
fn seen_top(m: &SlotMatch, belief: f32, at_least: usize) -> Option<f32> {
    let voxel = 2.0 * GRID_HALF_EXTENT / GRID_RESOLUTION as f32;
    let mut levels = [0usize; GRID_RESOLUTION];
    for h in m.hits.iter().filter(|h| h.1 >= belief) {
        levels[usize::from(h.0[2])] += 1;
    }
    levels.iter().rposition(|&n| n >= at_least).map(|k| (k as f32 + 1.0) * voxel)
}

fn at_height(g: &Grasp, z: f32) -> Grasp {
    Grasp { center: [g.center[0], g.center[1], z], ..*g }
}

/// Per (true class, slot class right): objects and holds of each variant.
#[derive(Default, Clone)]
struct Tally {
    objects: usize,
    /// The shipped top grasp; re-centred at half the seen top (the highest level with a hit, with 3
    /// hits); at half the true height.
    held: [usize; 4],
    /// Seen top (3 hits) - true height (mm).
    top_error: Vec<f32>,
}

impl Tally {
    /// "objects | rate | rate | ...": the count and each variant's rate, as table cells.
    fn rates(&self) -> String {
        let rates = self.held.map(|h| format!("{:.3}", h as f64 / self.objects.max(1) as f64));
        format!("{} | {}", self.objects, rates.join(" | "))
    }
}

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
    /// Slot classes the rule applies to (all when empty).
    classes: Vec<obm_world::ObjectClass>,
}

impl FilterFn<anyhow::Result<BTreeMap<String, Tally>>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<BTreeMap<String, Tally>> {
        let device = candle_core::Device::Cpu;
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let threshold = head.config().threshold;
        let lib = ShapeLibrary::standard();
        let gripper = Gripper::default();
        let reading = MemoryReading { local: true, ..MemoryReading::of(head.config()) };
        let voxel = 2.0 * GRID_HALF_EXTENT / GRID_RESOLUTION as f32;
        let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
        for part in self.episodes.chunks(16) {
            let matches = slot_matches(net, part, |t| t == 50, reading, Pairing::Matched, &device)?;
            let refs: Vec<&SlotMatch> = matches.iter().collect();
            let grids = match_grids(&head, &refs, &device)?;
            let rows: Vec<(String, [bool; 4], Option<f32>)> = matches
                .par_iter()
                .zip(&grids)
                .map(|(m, grid)| {
                    let reading = common::shipped_grasp_reading(threshold, m.slot_class);
                    let (_, ranked) = grasp::plan_on_grid(grid, GRID_RESOLUTION, &reading, &gripper);
                    let shape = lib.get(m.mesh);
                    let truth = TurnedShape { shape, yaw: m.yaw as f32 };
                    let holds = |g: Option<Grasp>| g.is_some_and(|g| grasp::check(&g, &gripper, &truth).is_ok());
                    let applies = self.classes.is_empty() || m.slot_class.is_some_and(|c| self.classes.contains(&c));
                    let top = ranked.first().copied();
                    // The top grasp re-centred at half a height, for the objects whose slot's class the rule is for.
                    let at = |height: Option<f32>| match (top, height) {
                        (Some(g), Some(h)) if applies => Some(at_height(&g, h / 2.0)),
                        _ => top,
                    };
                    // A hit voxel's middle: its points lie anywhere in its 5 mm.
                    let seen = |at_least| seen_top(m, 0.5, at_least).map(|s| s - voxel / 2.0);
                    let held = [holds(top), holds(at(seen(1))), holds(at(seen(3))), holds(at(Some(shape.height)))];
                    let key = format!(
                        "{} (slot class {})",
                        m.class,
                        if m.slot_class == Some(m.class) { "right" } else { "wrong" }
                    );
                    (key, held, seen(3).map(|s| (s - shape.height) * 1000.0))
                })
                .collect();
            for (key, held, err) in rows {
                let t = tallies.entry(key).or_default();
                t.objects += 1;
                for (h, &ok) in t.held.iter_mut().zip(&held) {
                    *h += usize::from(ok);
                }
                t.top_error.extend(err);
            }
        }
        Ok(tallies)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let selection = common::Selection::read(&mut args)?;
    let classes: String = args.next_or("slot classes", "cushion".to_string())?;
    let classes = if classes == "all" {
        Vec::new()
    } else {
        classes.split(',').map(|c| c.parse().map_err(|e| anyhow::anyhow!("{e}"))).collect::<anyhow::Result<_>>()?
    };
    let filter = selection.shipped_filter();
    let head = shape::head_beside(&filter);
    let eps = selection.generate(Split::Test);
    let tallies = LearnedNet::load(LearnedKind::Obm, &filter)?.with(Job { episodes: &eps, head, classes })?;
    println!(
        "| objects (true class, slot's class) | n | shipped | at half the seen top | the same, 3 hits a level | at half the true height | seen top (3 hits) - true height (mm): mean, mean abs |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut all = Tally::default();
    for (key, t) in &tallies {
        let mean = t.top_error.iter().sum::<f32>() / t.top_error.len().max(1) as f32;
        let abs = t.top_error.iter().map(|e| e.abs()).sum::<f32>() / t.top_error.len().max(1) as f32;
        println!("| {key} | {} | {mean:.1}, {abs:.1} |", t.rates());
        all.objects += t.objects;
        for (a, b) in all.held.iter_mut().zip(&t.held) {
            *a += b;
        }
    }
    println!("| all | {} | |", all.rates());
    Ok(())
}

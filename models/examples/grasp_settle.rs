//! Experiment: does moving the top grasp down, where it still holds on the reconstruction, help?
use std::collections::BTreeMap;

use obm_models::grasp::{self, Grasp, Gripper, MeshSolid, TurnedShape};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::obm::train::TrainTask;
use obm_models::shape::eval::predict_matched;
use obm_models::shape::{self, FilterFn};
use obm_world::episode::{Episode, Split};
use obm_world::sim::occupancy::GRID_RESOLUTION;
use obm_world::sim::shapes::ShapeLibrary;
use obm_world::sim::{Configuration, HouseholdConfig, TaskSpec};

const VARIANTS: [&str; 7] = ["as planned", "R1 lowest of top key", "R2 key+height voxel", "R3 key+width, lowest", "R4 plants settled", "R5 lowest of top agreement", "R6 R1 + plants settled"];

fn lifted(g: &Grasp, dz: f32) -> Grasp {
    Grasp { center: [g.center[0], g.center[1], g.center[2] + dz], ..*g }
}

struct Job<'a> {
    episodes: &'a [Episode],
    head: std::path::PathBuf,
}

impl FilterFn<BTreeMap<String, (usize, [usize; 7])>> for Job<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> anyhow::Result<BTreeMap<String, (usize, [usize; 7])>> {
        let head = shape::load_for(&self.head, M::KIND, net.slot_feature_dim())?;
        let threshold = head.config().threshold;
        let lib = ShapeLibrary::standard();
        let gripper = Gripper::default();
        let mut tallies: BTreeMap<String, (usize, [usize; 7])> = BTreeMap::new();
        predict_matched(net, &head, self.episodes, &[50], &candle_core::Device::Cpu, |m, grid| {
            let closed = obm_models::mesh::close(grid, GRID_RESOLUTION);
            let others: Vec<MeshSolid> = grasp::AGREEMENT_LEVELS
                .iter()
                .filter_map(|&l| MeshSolid::new(&obm_models::mesh::extract(&closed, GRID_RESOLUTION, l)))
                .collect();
            let (mesh, ranked) =
                grasp::plan_on_grid(grid, GRID_RESOLUTION, threshold, &grasp::AGREEMENT_LEVELS, grasp::Placement::Robust, &gripper);
            let truth = TurnedShape { shape: lib.get(m.mesh), yaw: m.yaw as f32 };
            let tally = tallies.entry(m.class.to_string()).or_default();
            tally.0 += 1;
            let Some(best) = ranked.first().copied() else { return };
            let Some(solid) = MeshSolid::new(&mesh) else { return };
            let on = |g: &Grasp, s: &MeshSolid| grasp::check(g, &gripper, s).is_ok();
            let agreement = |g: &Grasp| others.iter().filter(|s| on(g, s)).count();
            let step = 0.0025;
            let walk = |g: &Grasp, dir: f32, keep: &dyn Fn(&Grasp) -> bool| {
                let mut k = 0;
                while k < 40 && keep(&lifted(g, dir * step * (k + 1) as f32)) {
                    k += 1;
                }
                dir * step * k as f32
            };
            let holds_mesh = |g: &Grasp| on(g, &solid);
            let a0 = agreement(&best);
            let keeps = |g: &Grasp| on(g, &solid) && agreement(g) >= a0;
            let low = walk(&best, -1.0, &holds_mesh);
            let high = walk(&best, 1.0, &holds_mesh);
            let low_a = walk(&best, -1.0, &keeps);
            let high_a = walk(&best, 1.0, &keeps);
            // Among the grasps with the top key (agreement, robustness), the lowest.
            let key = |g: &Grasp| (agreement(g), (g.score * 8.0).round() as i32);
            let k0 = key(&best);
            let lowest_key = ranked
                .iter()
                .take_while(|g| key(g) == k0)
                .min_by(|a, b| a.center[2].total_cmp(&b.center[2]))
                .copied()
                .unwrap_or(best);
            let round = |x: f32| (x / 0.005).round() as i32;
            let mut r2 = ranked.clone();
            r2.sort_by_key(|g| (std::cmp::Reverse(key(g)), round(g.center[2])));
            let lowest_agreement = ranked
                .iter()
                .take_while(|g| agreement(g) == k0.0)
                .min_by(|a, b| a.center[2].total_cmp(&b.center[2]))
                .copied()
                .unwrap_or(best);
            let r3 = ranked
                .iter()
                .take_while(|g| key(g) == k0 && round(g.width) == round(best.width))
                .min_by(|a, b| a.center[2].total_cmp(&b.center[2]))
                .copied()
                .unwrap_or(best);
            let plant = m.slot_class == Some(obm_world::object::ObjectClass::Plant);
            let settled = if plant { lifted(&best, low) } else { best };
            let settled_r1 = if plant { lifted(&lowest_key, walk(&lowest_key, -1.0, &holds_mesh)) } else { lowest_key };
            let _ = (high, high_a, low_a);
            let variants = [best, lowest_key, r2[0], r3, settled, lowest_agreement, settled_r1];
            for (i, g) in variants.iter().enumerate() {
                tally.1[i] += usize::from(grasp::check(g, &gripper, &truth).is_ok());
            }
        })?;
        Ok(tallies)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let episodes: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(50);
    let seed: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(2);
    let config: Configuration =
        args.next().map(|a| a.parse()).transpose().map_err(anyhow::Error::msg)?.unwrap_or(Configuration::A);
    let task = TrainTask::Household(config);
    let filter = task.shipped_weights_of(LearnedKind::Obm);
    let head = args.next().map(std::path::PathBuf::from).unwrap_or_else(|| shape::head_beside(&filter));
    let eps = TaskSpec::Household(HouseholdConfig::new(config)).generate_range(Split::Test, seed, 0..episodes);
    let tallies = shape::with_filter(LearnedKind::Obm, &filter, Job { episodes: &eps, head })?;
    let mut all = (0, [0usize; 7]);
    for (class, (n, held)) in &tallies {
        all.0 += n;
        for i in 0..7 {
            all.1[i] += held[i];
        }
        let rates: Vec<String> = VARIANTS.iter().zip(held).map(|(v, h)| format!("{v} {:.2}", *h as f64 / *n as f64)).collect();
        println!("{class} ({n}): {}", rates.join(", "));
    }
    let rates: Vec<String> = VARIANTS.iter().zip(all.1).map(|(v, h)| format!("{v} {:.3}", h as f64 / all.0 as f64)).collect();
    println!("all ({}): {}", all.0, rates.join(", "));
    Ok(())
}

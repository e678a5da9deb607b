//! Would OBM-Net's positions be closer if each slot reported the offsets its attention wrote into it,
//! rather than the offset its decoder draws? A probe, not a method: each slot keeps, per table, a
//! running offset of the detections written to it (a <- w r, the slot's own gated rule, as the cloud
//! memory does), and its hypothesis takes that offset on its most likely table when there is one.
//! A second memory writes hard: the most attended slot takes the detection's offset outright. The
//! household metrics (the paper's matching, 0.15 on a wrong table) are computed for all three.
//! `cargo run --release -p obm-lab --example offset_memory -- [WEIGHTS] [EPISODES] [SEED] [CONFIG]`

mod common;

use std::collections::HashMap;

use obm_models::Estimator;
use obm_models::estimator::Hypothesis;
use obm_models::learned::ObmEstimator;
use obm_models::metrics::score;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

const STEPS: [usize; 3] = [10, 25, 50];

/// Sums of (objects, right table, Euclidean error, per-axis error) per report step.
#[derive(Default, Clone, Copy)]
struct Tally([f64; 4]);

impl Tally {
    fn add(&mut self, hypotheses: &[Hypothesis], truth: &[obm_world::episode::TruthEntry]) {
        for s in score(hypotheses, truth) {
            self.0[0] += 1.0;
            self.0[1] += f64::from(u8::from(s.correct_table));
            self.0[2] += s.position_error;
            self.0[3] += s.position_error_per_axis;
        }
    }

    fn means(&self) -> [f64; 3] {
        let n = self.0[0].max(1.0);
        [self.0[1] / n, self.0[2] / n, self.0[3] / n]
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".into())?;
    let episodes: u64 = args.next_or("episodes", 200)?;
    let seed: u64 = args.next_or("seed", 2)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let config = HouseholdConfig::new(configuration);
    let mut tallies = [[Tally::default(); 3]; 3];
    for index in 0..episodes {
        let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
        let episode = household::generate(&config, Split::Test, seed, index).episode;
        // Per slot: table -> running offset.
        let mut memory: Vec<HashMap<u32, [f64; 2]>> = Vec::new();
        let mut hard: Vec<HashMap<u32, [f64; 2]>> = Vec::new();
        for (t, step) in episode.steps.iter().enumerate().take(50) {
            let out = est.observe(&step.obs).expect("a simulated observation fits the model");
            memory.resize(out.hypotheses.len(), HashMap::new());
            hard.resize(out.hypotheses.len(), HashMap::new());
            if let Some(d) = step.obs.detection() {
                if out.relevance > 0.5 {
                    hard[obm_models::estimator::argmax(&out.attention)].insert(d.table, d.offset);
                }
                for (slot, &w) in memory.iter_mut().zip(&out.attention) {
                    let a = (w * out.relevance).clamp(0.0, 1.0);
                    if a > 0.0 {
                        let m = slot.entry(d.table).or_insert(d.offset);
                        for (m, v) in m.iter_mut().zip(d.offset) {
                            *m += a * (v - *m);
                        }
                    }
                }
            }
            let Some(at) = STEPS.iter().position(|&s| s == t + 1) else { continue };
            tallies[0][at].add(&out.hypotheses, &step.truth);
            for (tally, memory) in tallies[1..].iter_mut().zip([&memory, &hard]) {
                let remembered: Vec<Hypothesis> = out
                    .hypotheses
                    .iter()
                    .zip(memory)
                    .map(|(h, m)| Hypothesis { offset: m.get(&h.table()).copied().unwrap_or(h.offset), ..h.clone() })
                    .collect();
                tally[at].add(&remembered, &step.truth);
            }
        }
    }
    println!("{episodes} test episodes of seed {seed}, configuration {configuration:?}, {weights}");
    println!("| offsets | table accuracy 10 / 25 / 50 | position error 10 / 25 / 50 | per axis 10 / 25 / 50 |");
    println!("|---|---|---|---|");
    for (name, tally) in ["decoded", "written (per-table memory)", "last written (hard)"].iter().zip(&tallies) {
        let m: Vec<[f64; 3]> = tally.iter().map(Tally::means).collect();
        println!(
            "| {name} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} |",
            m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1], m[0][2], m[1][2], m[2][2]
        );
    }
    Ok(())
}

//! How large one session's memory is after each observation count: the slots' fine hits (the cloud
//! memory's local evidence, `obm_models::shape::local`) per slot, and the snapshot the server stores
//! (JSON), with and without the hits. The server snapshots every 256 observations.
//!
//! `cargo run --release -p obm-lab --example memory_size -- [WEIGHTS] [EPISODES] [SEED]`
//! (default: the shipped household-a weights, 50 test episodes of seed 1).

mod common;

use obm_models::Estimator;
use obm_models::learned::estimator::ObmEstimator;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, TaskSpec};

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".to_string())?;
    let episodes: u64 = args.next_or("episodes", 50)?;
    let seed: u64 = args.next_or("seed", 1)?;
    let spec = TaskSpec::Household(HouseholdConfig::new(Configuration::A));
    let counts = [10, 25, 50];
    let mut hits = vec![Vec::new(); counts.len()];
    let mut sizes = vec![(0usize, 0usize); counts.len()];
    for episode in spec.generate_range(Split::Test, seed, 0..episodes) {
        let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
        for (t, step) in episode.steps.iter().enumerate() {
            est.observe(&step.obs).expect("a simulated observation fits the model");
            if let Some(i) = counts.iter().position(|&c| c == t + 1) {
                let snapshot = est.snapshot()?.expect("OBM-Net keeps snapshots");
                hits[i].extend(snapshot.hits.iter().map(Vec::len));
                let with = serde_json::to_string(&snapshot)?.len();
                let without = serde_json::to_string(&obm_models::learned::estimator::MemorySnapshot {
                    hits: Vec::new(),
                    ..snapshot
                })?
                .len();
                sizes[i].0 += with;
                sizes[i].1 += without;
            }
        }
    }
    println!(
        "| observations | fine hits per slot: mean, largest | snapshot JSON with hits | without |\n|---|---|---|---|"
    );
    for (i, c) in counts.iter().enumerate() {
        let h = &hits[i];
        let mean = h.iter().sum::<usize>() as f64 / h.len().max(1) as f64;
        let n = episodes.max(1) as f64;
        println!(
            "| {c} | {mean:.0}, {} | {:.1} kB | {:.1} kB |",
            h.iter().max().unwrap_or(&0),
            sizes[i].0 as f64 / n / 1000.0,
            sizes[i].1 as f64 / n / 1000.0
        );
    }
    Ok(())
}

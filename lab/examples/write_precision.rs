//! Where OBM-Net's write of a detection loses precision: for every detection of the test episodes,
//! the distance from the detected offset to the offset the most attended slot shows right after the
//! update, binned by how much of the detection that slot took (`r * a_max`), and split by whether the
//! slot held the same object before (a repeat), another object (a merge) or none.
//! `cargo run --release -p obm-lab --example write_precision -- WEIGHTS [EPISODES] [CONFIG]`.

mod common;

use std::collections::HashMap;

use obm_models::Estimator;
use obm_models::learned::ObmEstimator;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".into())?;
    let episodes: u64 = args.next_or("episodes", 200)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let edges = [0.0, 0.5, 0.7, 0.8, 0.9, 0.95, 1.01];
    // [bin] -> (count, sum of error, sum of table right)
    let mut bins = vec![(0usize, 0f64, 0usize); edges.len() - 1];
    let mut kinds: HashMap<&str, (usize, f64)> = HashMap::new();
    let mut merges: std::collections::BTreeMap<String, usize> = Default::default();
    let mut sightings: HashMap<&str, usize> = HashMap::new();
    // Detections of an object on another table than its last detection's (it jumped): the slot written.
    let mut jumps: HashMap<&str, usize> = HashMap::new();
    for index in 0..episodes {
        let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
        let sim = household::generate(&HouseholdConfig::new(configuration), Split::Test, 1, index);
        let mut holder: HashMap<usize, u32> = HashMap::new();
        // Each object's last detection: table and offset.
        let mut last: HashMap<u32, (u32, [f64; 2])> = HashMap::new();
        for step in &sim.episode.steps {
            let out = est.observe(&step.obs).expect("a simulated observation fits the model");
            let (obm_world::Observation::Detection { detection, .. }, Some(object)) = (&step.obs, step.observed) else {
                continue;
            };
            let Some(most) = (0..out.attention.len()).max_by(|&a, &b| out.attention[a].total_cmp(&out.attention[b]))
            else {
                continue;
            };
            let Some(h) = out.hypotheses.iter().find(|h| h.slot == most) else { continue };
            let error = (h.offset[0] - detection.offset[0]).hypot(h.offset[1] - detection.offset[1]);
            let taken = out.relevance * out.attention[most];
            let bin = edges.windows(2).position(|w| taken >= w[0] && taken < w[1]).unwrap_or(edges.len() - 2);
            bins[bin].0 += 1;
            bins[bin].1 += error;
            bins[bin].2 += usize::from(h.table() == detection.table);
            let kind = match holder.get(&most) {
                None => "new slot",
                Some(&o) if o == object => "its own slot",
                Some(_) => "another object's slot",
            };
            let e = kinds.entry(kind).or_default();
            e.0 += 1;
            e.1 += error;
            let class_of = |o: u32| {
                step.truth.iter().find_map(|t| match t {
                    obm_world::episode::TruthEntry::Object { object, class, .. } if *object == o => Some(*class),
                    _ => None,
                })
            };
            let first = !last.contains_key(&object);
            if let Some(&other) = holder.get(&most).filter(|&&o| o != object) {
                let (table, offset) = last[&other];
                let same_table = table == detection.table;
                let near =
                    same_table && (offset[0] - detection.offset[0]).hypot(offset[1] - detection.offset[1]) < 0.15;
                let same_class = class_of(other) == class_of(object);
                let key = format!(
                    "{} | {} | {} | {}",
                    if first { "first sighting" } else { "seen before" },
                    if same_class { "same class" } else { "other class" },
                    if same_table { "same table" } else { "other table" },
                    if near { "within 15 cm" } else { "-" }
                );
                *merges.entry(key).or_default() += 1;
            }
            *sightings.entry(if first { "first sighting" } else { "seen before" }).or_default() += 1;
            if let Some(&(table, _)) = last.get(&object).filter(|(table, _)| *table != detection.table) {
                let _ = table;
                *jumps.entry(kind).or_default() += 1;
            }
            last.insert(object, (detection.table, detection.offset));
            holder.insert(most, object);
        }
    }
    let total: usize = bins.iter().map(|b| b.0).sum();
    println!("| r * a_max | detections | share | offset error right after the write | table right |");
    println!("|---|---|---|---|---|");
    for (w, (n, e, t)) in edges.windows(2).zip(&bins) {
        if *n > 0 {
            println!(
                "| {:.2}-{:.2} | {n} | {:.3} | {:.4} | {:.3} |",
                w[0],
                w[1].min(1.0),
                *n as f64 / total as f64,
                e / *n as f64,
                *t as f64 / *n as f64
            );
        }
    }
    println!("\n| the slot written | detections | offset error |");
    println!("|---|---|---|");
    for (k, (n, e)) in &kinds {
        println!("| {k} | {n} | {:.4} |", e / *n as f64);
    }
    println!("\nsightings: {sightings:?}");
    println!("an object seen on another table than at its last detection (a jump), written into: {jumps:?}");
    println!(
        "\n| written into another object's slot: the detection | its class against the holder's | the holder's last table | offset | detections |"
    );
    println!("|---|---|---|---|---|");
    for (k, n) in &merges {
        println!("| {k} | {n} |");
    }
    Ok(())
}

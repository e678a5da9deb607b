//! Where OBM-Net's idle slots come from: after `steps` observations (default 10) of household test
//! episodes (seed 1), each of the J most confident slots that the paper's matching gives no object
//! (`metrics::idle_slot_ids`) is traced back to the last detection written to it (the detection's
//! most attended slot), and sorted by what became of that object since:
//! - seen again and written elsewhere, on the same table: the memory did not recognise it;
//! - seen again and written elsewhere, on another table: it moved, and the memory made a new slot;
//! - not seen again, now on another table: it moved unseen and the slot stayed behind;
//! - not seen again, on the same table: the slot drifted, or another slot took its match;
//! - never the most attended slot of any detection: confidence from the side weights of the top M,
//!   or the initial count, in the top J because fewer slots hold a detection than there are objects.
//!
//! Beside them it counts the objects whose slot (the most attended of their last detection) a later
//! detection of another object was written to: objects the memory merged into another's slot.
//!
//! `cargo run --release -p obm-lab --example stale_slots -- [WEIGHTS] [STEPS] [EPISODES] [CONFIG]`

mod common;

use std::collections::HashMap;

use obm_models::Estimator;
use obm_models::estimator::argmax;
use obm_models::learned::ObmEstimator;
use obm_models::metrics::{idle_slot_ids, observed_class};
use obm_world::episode::{Split, TruthEntry};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use obm_world::{ObjectClass, Observation};

/// The last detection written to a slot.
#[derive(Debug, Clone, Copy)]
struct Write {
    object: u32,
    step: usize,
    table: u32,
    class: ObjectClass,
}

/// Idle slots by what became of the object last written to them.
#[derive(Debug, Default)]
struct Origins {
    scenes: usize,
    used: usize,
    recognised_not: usize,
    moved_new_slot: usize,
    moved_unseen: usize,
    stayed_unseen: usize,
    side_weights_only: usize,
    /// Objects seen so far, and those whose last detection's slot another object's detection was
    /// written to since.
    objects: usize,
    overwritten: usize,
    /// Of those, by whether the overwriting detection was on the overwritten object's table (where it
    /// was last seen) and of its class: [same table][same class].
    overwritten_by: [[usize; 2]; 2],
}

impl Origins {
    fn idle(&self) -> usize {
        self.recognised_not + self.moved_new_slot + self.moved_unseen + self.stayed_unseen + self.side_weights_only
    }

    fn print(&self) {
        let idle = self.idle();
        println!(
            "{idle} idle of {} scored slots ({:.3}) in {} scenes",
            self.used,
            idle as f64 / self.used.max(1) as f64,
            self.scenes
        );
        println!("| the object last written to the idle slot | slots | share of the idle |");
        println!("|---|---|---|");
        for (what, n) in [
            ("seen again, written elsewhere, same table (not recognised)", self.recognised_not),
            ("seen again, written elsewhere, another table (moved, new slot)", self.moved_new_slot),
            ("not seen again, now on another table (moved unseen)", self.moved_unseen),
            ("not seen again, same table (drifted or out-matched)", self.stayed_unseen),
            ("never the most attended slot (side weights of the top M)", self.side_weights_only),
        ] {
            println!("| {what} | {n} | {:.3} |", n as f64 / idle.max(1) as f64);
        }
        println!(
            "{} of {} objects ({:.3}) had their slot written over by another object's detection since they were last seen",
            self.overwritten,
            self.objects,
            self.overwritten as f64 / self.objects.max(1) as f64
        );
        let [[other_table_other_class, other_table_same_class], [same_table_other_class, same_table_same_class]] =
            self.overwritten_by;
        println!(
            "  by a detection on its table: of its class {same_table_same_class}, of another class {same_table_other_class}; \
             on another table: of its class {other_table_same_class}, of another class {other_table_other_class}"
        );
    }
}

fn table_of(truth: &[TruthEntry], object: u32) -> Option<u32> {
    truth.iter().find_map(|e| match e {
        TruthEntry::Object { object: o, table, .. } if *o == object => Some(*table),
        _ => None,
    })
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".into())?;
    let steps: usize = args.next_or("steps", 10)?;
    let episodes: u64 = args.next_or("episodes", 1000)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let config = HouseholdConfig::new(configuration);
    let mut origins = Origins::default();
    for index in 0..episodes {
        let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
        let episode = household::generate(&config, Split::Test, 1, index).episode;
        let mut last_write: HashMap<usize, Write> = HashMap::new();
        let mut last_seen: HashMap<u32, usize> = HashMap::new();
        // Each object's last detection, and the detection that was written over its slot after it.
        let mut last_detection: HashMap<u32, Write> = HashMap::new();
        let mut written_over: HashMap<u32, Write> = HashMap::new();
        for (t, step) in episode.steps.iter().enumerate().take(steps) {
            let out = est.observe(&step.obs).expect("a simulated observation fits the model");
            if let (Observation::Detection { detection, .. }, Some(object)) = (&step.obs, step.observed) {
                let class = observed_class(step).expect("a detection shows a true object");
                let write = Write { object, step: t, table: detection.table, class };
                if let Some(previous) = last_write.insert(argmax(&out.attention), write)
                    && previous.object != object
                {
                    written_over.insert(previous.object, write);
                }
                written_over.remove(&object);
                last_detection.insert(object, write);
                last_seen.insert(object, t);
            }
            if t + 1 < steps {
                continue;
            }
            let objects = step.truth.iter().filter(|e| matches!(e, TruthEntry::Object { .. })).count();
            origins.scenes += 1;
            origins.used += objects.min(out.hypotheses.len());
            let mut slot_of: HashMap<u32, usize> = HashMap::new();
            for (&slot, w) in &last_write {
                slot_of.insert(w.object, slot);
            }
            origins.objects += last_seen.len();
            for object in last_seen.keys().filter(|o| !slot_of.contains_key(o)) {
                origins.overwritten += 1;
                if let (Some(mine), Some(over)) = (last_detection.get(object), written_over.get(object)) {
                    origins.overwritten_by[usize::from(mine.table == over.table)]
                        [usize::from(mine.class == over.class)] += 1;
                }
            }
            for slot in idle_slot_ids(&out.hypotheses, &step.truth) {
                let Some(w) = last_write.get(&slot) else {
                    origins.side_weights_only += 1;
                    continue;
                };
                let moved = table_of(&step.truth, w.object) != Some(w.table);
                let seen_again = last_seen.get(&w.object).is_some_and(|&s| s > w.step);
                *match (seen_again, moved) {
                    (true, false) => &mut origins.recognised_not,
                    (true, true) => &mut origins.moved_new_slot,
                    (false, true) => &mut origins.moved_unseen,
                    (false, false) => &mut origins.stayed_unseen,
                } += 1;
            }
        }
    }
    println!(
        "idle slots of {weights} after {steps} observations, {episodes} test episodes of configuration {configuration} (seed 1)"
    );
    origins.print();
    Ok(())
}

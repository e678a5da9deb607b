//! Why the slot the paper's matching gives an object holds another class (the shape, fetch and grasp
//! results inherit it: lab/NOTEBOOK.md, Shapes), and why moved objects cost the table accuracy. After
//! `steps` observations of household test episodes (seed 1), each true object is sorted by how its
//! matched slot relates to its *own slot*, the most attended slot of its last detection:
//! - matched to its own slot, no other object's detection written there since;
//! - matched to another slot although its own slot is still its own: the matching preferred another
//!   slot (printed: both slots' distance to the object and the probability they give its table);
//! - its own slot written over by another object's detection since (a merge);
//! - never detected;
//!
//! each split by whether the object moved to another table since it was last seen, with the share of
//! objects whose matched slot has their class and their table.
//!
//! `cargo run --release -p obm-lab --example matched_class -- [WEIGHTS] [STEPS] [EPISODES] [CONFIG]`

mod common;

use std::collections::{BTreeMap, HashMap};
use std::ops::AddAssign;

use obm_models::Estimator;
use obm_models::estimator::{Hypothesis, argmax};
use obm_models::learned::ObmEstimator;
use obm_models::metrics::score;
use obm_world::episode::{Split, TruthEntry};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use obm_world::{ObjectClass, Observation};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Relation {
    OwnSlot,
    ElsewhereOwnKept,
    OwnWrittenOver,
    NeverDetected,
}

impl Relation {
    fn title(self) -> &'static str {
        match self {
            Relation::OwnSlot => "its own slot",
            Relation::ElsewhereOwnKept => "another slot, its own still its own",
            Relation::OwnWrittenOver => "any, its own written over by another object",
            Relation::NeverDetected => "any, never detected",
        }
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct Count {
    objects: usize,
    class_right: usize,
    table_right: usize,
}

impl AddAssign for Count {
    fn add_assign(&mut self, other: Count) {
        self.objects += other.objects;
        self.class_right += other.class_right;
        self.table_right += other.table_right;
    }
}

impl Count {
    fn row(&self, what: &str, total: usize) -> String {
        let share = |n: usize| n as f64 / self.objects.max(1) as f64;
        format!(
            "| {what} | {} | {:.3} | {:.3} | {:.3} |",
            self.objects,
            self.objects as f64 / total.max(1) as f64,
            share(self.class_right),
            share(self.table_right)
        )
    }
}

/// Distance from a slot's offset to the object's, and the probability the slot gives the object's table.
fn place_fit(h: &Hypothesis, table: u32, offset: [f64; 2]) -> [f64; 2] {
    let distance = (h.offset[0] - offset[0]).hypot(h.offset[1] - offset[1]);
    [distance, h.table_probs.get(table as usize).copied().unwrap_or(0.0)]
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: String = args.next_or("weights", "models/weights/household-a.safetensors".into())?;
    let steps: usize = args.next_or("steps", 50)?;
    let episodes: u64 = args.next_or("episodes", 200)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let config = HouseholdConfig::new(configuration);
    let mut counts: BTreeMap<(Relation, bool), Count> = BTreeMap::new();
    // For the objects matched to another slot while their own is kept, by moved: the own slot's and the
    // matched slot's place_fit, summed, and how many.
    let mut elsewhere = [([0.0f64; 4], 0usize); 2];
    for index in 0..episodes {
        let mut est = ObmEstimator::from_checkpoint(std::path::Path::new(&weights))?;
        let episode = household::generate(&config, Split::Test, 1, index).episode;
        // Each object's own slot and the table it was last seen on; each slot's last object.
        let mut last_write: HashMap<u32, (usize, u32)> = HashMap::new();
        let mut owner: HashMap<usize, u32> = HashMap::new();
        for (t, step) in episode.steps.iter().enumerate().take(steps) {
            let out = est.observe(&step.obs).expect("a simulated observation fits the model");
            if let (Observation::Detection { detection, .. }, Some(object)) = (&step.obs, step.observed) {
                let slot = argmax(&out.attention);
                owner.insert(slot, object);
                last_write.insert(object, (slot, detection.table));
            }
            if t + 1 < steps {
                continue;
            }
            let objects: HashMap<u32, (u32, [f64; 2], ObjectClass)> = step
                .truth
                .iter()
                .filter_map(|e| match e {
                    TruthEntry::Object { object, table, offset, class, .. } => {
                        Some((*object, (*table, *offset, *class)))
                    }
                    TruthEntry::Vector { .. } => None,
                })
                .collect();
            for s in score(&out.hypotheses, &step.truth) {
                let (table, offset, class) = objects[&s.object];
                let (relation, moved) = match last_write.get(&s.object) {
                    None => (Relation::NeverDetected, false),
                    Some(&(own, seen_on)) => {
                        let moved = seen_on != table;
                        let relation = if owner.get(&own) != Some(&s.object) {
                            Relation::OwnWrittenOver
                        } else if s.slot == own {
                            Relation::OwnSlot
                        } else {
                            let (sums, n) = &mut elsewhere[usize::from(moved)];
                            let fits = [
                                place_fit(&out.hypotheses[own], table, offset),
                                place_fit(&out.hypotheses[s.slot], table, offset),
                            ];
                            for (sum, value) in sums.iter_mut().zip(fits.concat()) {
                                *sum += value;
                            }
                            *n += 1;
                            Relation::ElsewhereOwnKept
                        };
                        (relation, moved)
                    }
                };
                let one = Count {
                    objects: 1,
                    class_right: usize::from(out.hypotheses[s.slot].class() == Some(class)),
                    table_right: usize::from(s.correct_table),
                };
                *counts.entry((relation, moved)).or_default() += one;
            }
        }
    }
    let total: usize = counts.values().map(|c| c.objects).sum();
    let sum_where = |keep: &dyn Fn(Relation, bool) -> bool| {
        let mut all = Count::default();
        for (_, c) in counts.iter().filter(|((r, m), _)| keep(*r, *m)) {
            all += *c;
        }
        all
    };
    println!(
        "{weights}: {total} objects after {steps} observations, {episodes} test episodes of {configuration} (seed 1)"
    );
    println!("| matched slot | objects | share | class right | table right |");
    println!("|---|---|---|---|---|");
    let relations: std::collections::BTreeSet<Relation> = counts.keys().map(|(r, _)| *r).collect();
    for relation in relations {
        println!("{}", sum_where(&|r, _| r == relation).row(relation.title(), total));
        for moved in [false, true] {
            if let Some(c) = counts.get(&(relation, moved)) {
                let what = if moved { "moved since last seen" } else { "on the table where last seen" };
                println!("{}", c.row(&format!("- {what}"), total));
            }
        }
    }
    for moved in [false, true] {
        let what = if moved { "all moved since last seen" } else { "all on the table where last seen or never seen" };
        println!("{}", sum_where(&|_, m| m == moved).row(what, total));
    }
    println!("{}", sum_where(&|_, _| true).row("all", total));
    for (moved, (sums, n)) in elsewhere.iter().enumerate() {
        let mean = sums.map(|s| s / (*n).max(1) as f64);
        println!(
            "another slot, own kept, moved {}: own slot {:.3} m off, p(table) {:.3}; matched slot {:.3} m off, p(table) {:.3} ({n} objects)",
            moved == 1,
            mean[0],
            mean[1],
            mean[2],
            mean[3]
        );
    }
    Ok(())
}

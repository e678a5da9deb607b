//! What the robot's point clouds hold about an object's shape: the shape head's architecture trained
//! on the object's own clouds (the true association) instead of a slot's state. What it reaches is
//! what a filter's slots would have to keep of the clouds for a head on them to do as well, and a
//! floor on what the clouds hold (its reading of them is coarse). Issue 5's IoU bar is .6; on A the
//! paper's OBM-Net head (slot state only) reaches .456, the shipped one (with the slots' cloud memory)
//! .493, the true class's template .534 (lab/NOTEBOOK.md, Shapes).
//!
//! Each true object after `t` observations gets a feature made from every cloud of it seen so far (the
//! simulator keeps an object's yaw when it moves, so all of them show the same table-aligned shape):
//! the clouds, centred on each detection's reported offset (what the robot knows), voxelised onto an
//! 8^3 grid over the head's 16 cm cube (occupied or not; CELLS^3 with the third argument). The head
//! (positional encoding, 3 hidden layers of 64, `obm_models::shape::ShapeHead`) is trained on training
//! meshes at 10, 25 and 50 observations with the second stage's sampler and loss, its threshold chosen
//! on 64 validation episodes, and scored after 50 observations on the 200 test episodes of the shape
//! table in lab/NOTEBOOK.md (unseen meshes, seed 1), also by how many clouds of the object there were.
//!
//! `cargo run --release -p obm-lab --example shape_ceiling -- [ITERATIONS] [CONFIG] [CELLS] [global|local]`
//! (CELLS per axis of the feature, 8 by default, the cloud memory's; on B, 16 scored .434 against 8's
//! .469). With `local` the head also reads, at each voxel, the local evidence of every cloud of the
//! object (`obm_models::shape::local`). A fifth argument, `true`, centres every cloud on the object's
//! true offset instead of the detection's reported one (`reported`, the default).

mod common;

use std::collections::{BTreeMap, HashMap};

use candle_core::Device;
use obm_models::optim::AdamW;
use obm_models::shape::clouds::{CLOUD_CELLS, voxelise_onto};
use obm_models::shape::eval::{
    SlotMatch, THRESHOLD_CANDIDATES, ThresholdSearch, grid_scores, match_grids, match_logits,
};
use obm_models::shape::local;
use obm_models::shape::target::{aligned_occupancy, class_template, turn};
use obm_models::shape::train::{bce_with_logits, sample_voxels};
use obm_models::shape::{ShapeHead, ShapeHeadConfig, build};
use obm_world::episode::{Episode, Split, TruthEntry};
use obm_world::object::ObjectClass;
use obm_world::observation::Detection;
use obm_world::sim::Configuration;
use obm_world::sim::household::{HouseholdConfig, generate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// One object after some observations: its truth, its feature and the voxels its clouds hit (the
/// local evidence, [`local`], in `matched.hits`), and how many clouds made them.
struct Sample {
    matched: SlotMatch,
    views: usize,
}

/// Every true object of `episode` after each of `steps` observations, with its cloud feature on
/// `cells`^3 cells: the union of every cloud of it so far, each voxelised as the slots' cloud memory
/// voxelises it (`obm_models::shape::clouds`).
fn samples(episode: &Episode, index: usize, steps: &[usize], cells: usize, anchor: Anchor) -> Vec<Sample> {
    let mut out = Vec::new();
    for &t in steps.iter().filter(|&&t| t <= episode.steps.len()) {
        let last = t - 1;
        for entry in &episode.steps[last].truth {
            let TruthEntry::Object { object, class, mesh, yaw, .. } = *entry else { continue };
            let mut feature = vec![0f32; cells * cells * cells];
            let (mut views, mut hits) = (0, Vec::new());
            for step in &episode.steps[..=last] {
                let Some(detection) = step.obs.detection() else { continue };
                if step.observed != Some(object) {
                    continue;
                }
                views += 1;
                let detection = &anchor.centre(detection, object, &step.truth);
                hits = local::union(&hits, &local::hits(detection));
                for (f, v) in feature.iter_mut().zip(voxelise_onto(detection, cells).unwrap_or_default()) {
                    *f = f.max(v);
                }
            }
            out.push(Sample {
                matched: SlotMatch {
                    episode: index,
                    observations: t,
                    object,
                    class,
                    mesh,
                    yaw,
                    slot: 0,
                    slot_class: None,
                    feature,
                    hits,
                },
                views,
            });
        }
    }
    out
}

/// What each cloud is centred on before it is voxelised.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Anchor {
    /// The detection's reported offset (what the robot knows; 5 mm of noise per axis).
    Reported,
    /// The object's true offset when the cloud was taken: how much the reported offset's noise costs.
    True,
}

impl Anchor {
    fn centre(self, detection: &Detection, object: u32, truth: &[TruthEntry]) -> Detection {
        let mut centred = detection.clone();
        if self == Anchor::True {
            centred.offset = truth
                .iter()
                .find_map(|e| match e {
                    TruthEntry::Object { object: o, offset, .. } if *o == object => Some(*offset),
                    _ => None,
                })
                .expect("the observed object is in the truth");
        }
        centred
    }
}

/// The head's occupancy probabilities for each sample (a 32^3 grid each), in chunks.
fn grids(head: &ShapeHead, set: &[Sample], device: &Device) -> anyhow::Result<Vec<Vec<f32>>> {
    let mut out = Vec::with_capacity(set.len());
    for part in set.chunks(16) {
        let refs: Vec<&SlotMatch> = part.iter().map(|s| &s.matched).collect();
        out.extend(match_grids(head, &refs, device)?);
    }
    Ok(out)
}

fn episodes(config: &HouseholdConfig, split: Split, seed: u64, range: std::ops::Range<u64>) -> Vec<Episode> {
    range.into_par_iter().map(|i| generate(config, split, seed, i).episode).collect()
}

/// IoU sums by a key.
#[derive(Default)]
struct Tally {
    objects: usize,
    head: f64,
    template: f64,
}

impl Tally {
    fn add(&mut self, head: f64, template: f64) {
        self.objects += 1;
        self.head += head;
        self.template += template;
    }

    fn line(&self, name: &str) -> String {
        let n = self.objects.max(1) as f64;
        format!("| {name} | {} | {:.3} | {:.3} |", self.objects, self.head / n, self.template / n)
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let iterations: u64 = args.next_or("iterations", 3000)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let cells: usize = args.next_or("cells", CLOUD_CELLS)?;
    anyhow::ensure!((1..=32).contains(&cells), "cells per axis must be 1 to 32, not {cells}");
    let reading: String = args.next_or("reading", "global".to_string())?;
    anyhow::ensure!(
        reading == "global" || reading == "local",
        "the reading is global (the feature alone) or local (and the local evidence), not {reading}"
    );
    let with_local = reading == "local";
    let anchor = match args.next_or("anchor", "reported".to_string())?.as_str() {
        "reported" => Anchor::Reported,
        "true" => Anchor::True,
        other => anyhow::bail!("clouds are centred on the reported or the true offset, not {other}"),
    };
    let config = HouseholdConfig::new(configuration);
    let device = Device::Cpu;

    let train: Vec<Sample> = episodes(&config, Split::Train, 0, 0..1500)
        .iter()
        .enumerate()
        .flat_map(|(i, e)| samples(e, i, &[10, 25, 50], cells, anchor))
        .collect();
    let validation: Vec<Sample> = episodes(&config, Split::Test, 0x5EED_0BAD ^ 0x5A4E, 0..64)
        .iter()
        .enumerate()
        .flat_map(|(i, e)| samples(e, i, &[50], cells, anchor))
        .collect();
    let test: Vec<Sample> = episodes(&config, Split::Test, 1, 0..200)
        .iter()
        .enumerate()
        .flat_map(|(i, e)| samples(e, i, &[50], cells, anchor))
        .collect();
    println!(
        "configuration {configuration:?}: {} training objects, {} validation, {} test",
        train.len(),
        validation.len(),
        test.len()
    );

    let (mut head, varmap) = build(
        ShapeHeadConfig::for_filter(obm_models::learned::LearnedKind::Obm, cells * cells * cells)
            .with_local(with_local),
        0,
        &device,
    )?;
    let mut opt = AdamW::new(&varmap, 1e-3, 1e-4)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x5A4E_0001);
    let mut truths = HashMap::new();
    for it in 1..=iterations {
        let pairs: Vec<&SlotMatch> = (0..32).map(|_| &train[rng.random_range(0..train.len())].matched).collect();
        let (points, labels, importance) = sample_voxels(&pairs, 512, &mut truths, &mut rng, &device)?;
        let logits = match_logits(&head, &pairs, &points, &device)?;
        let loss = bce_with_logits(&logits, &labels, &importance)?;
        opt.apply(&loss.backward()?)?;
        if it % 500 == 0 {
            println!("iteration {it}: loss {:.4}", loss.to_scalar::<f32>()?);
        }
    }

    let truth_of = |m: &SlotMatch| aligned_occupancy(m.mesh, m.yaw);
    let mut search = ThresholdSearch::new(&THRESHOLD_CANDIDATES);
    for (s, grid) in validation.iter().zip(grids(&head, &validation, &device)?) {
        search.add(&grid, &truth_of(&s.matched));
    }
    let (threshold, _, _) = search.best()?;
    head.set_threshold(threshold);

    let templates: HashMap<ObjectClass, Vec<f32>> =
        config.configuration.classes().iter().map(|d| (d.class, class_template(d.class))).collect();
    let predicted = grids(&head, &test, &device)?;
    let (mut all, mut by_class, mut by_views) = (Tally::default(), BTreeMap::new(), BTreeMap::new());
    let mut accuracy = 0.0;
    for (s, grid) in test.iter().zip(&predicted) {
        let m = &s.matched;
        let truth = truth_of(m);
        let (voxel_accuracy, iou) = grid_scores(grid, &truth, threshold);
        let template = grid_scores(&turn(&templates[&m.class], m.yaw, 0.0), &truth, 0.5).1;
        accuracy += voxel_accuracy;
        all.add(iou, template);
        by_class.entry(m.class.name()).or_insert_with(Tally::default).add(iou, template);
        let views = match s.views {
            0..=1 => "1",
            2..=3 => "2-3",
            4..=7 => "4-7",
            _ => "8 or more",
        };
        by_views.entry(views).or_insert_with(Tally::default).add(iou, template);
    }
    println!(
        "\nafter 50 observations, 200 test episodes (seed 1), occupied from p = {threshold}: voxel accuracy {:.4}",
        accuracy / all.objects.max(1) as f64
    );
    println!("| objects | n | IoU from the clouds | class template, true pose |\n|---|---|---|---|");
    println!("{}", all.line("all"));
    for (name, tally) in &by_class {
        println!("{}", tally.line(name));
    }
    for (name, tally) in &by_views {
        println!("{}", tally.line(&format!("clouds of it so far: {name}")));
    }
    Ok(())
}

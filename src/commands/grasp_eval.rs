//! `obm eval --task grasp`: the grasp pipeline on the unseen test meshes of every class: occupancy
//! grid -> mesh (`obm_models::mesh`) -> ranked parallel-gripper grasps (`obm_models::grasp`) -> the
//! top-ranked grasp checked against the true shape by ray casting.
//!
//! The grid comes from the method: `oracle` uses each shape's true 32^3 grid, the upper bound of the
//! pipeline. The learned models have no shape head yet (issue 5), so they are refused rather than faked.

use std::collections::BTreeMap;

use anyhow::{Context, Result, bail};
use obm_models::grasp::{self, GraspFailure, Gripper};
use obm_models::mesh;
use obm_world::ObjectClass;
use obm_world::sim::shapes::ShapeLibrary;
use parry3d::math::Vector;

use super::eval::EvalArgs;

/// How the top-ranked grasps of one class did.
#[derive(Debug, Clone, Default, serde::Serialize)]
struct ClassTally {
    meshes: usize,
    held: usize,
    no_grasp: usize,
    failures: BTreeMap<String, usize>,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    match args.model.as_slice() {
        [m] if m == "oracle" || m == "all" => {}
        _ => bail!(
            "the grasp task runs on the true occupancy grids (--model oracle) for now: OBM-Net, the LSTM and the \
             Set Transformer have no shape head yet"
        ),
    }
    let gripper = Gripper::default();
    let lib = ShapeLibrary::standard();
    let mut tallies: BTreeMap<String, ClassTally> = BTreeMap::new();
    for class in ObjectClass::ALL {
        let tally = tallies.entry(class.to_string()).or_default();
        for shape in lib.split(class, true) {
            tally.meshes += 1;
            let grid = shape.occupancy();
            let cells: Vec<f32> = grid.cells().iter().map(|&c| f32::from(u8::from(c))).collect();
            let reconstruction = mesh::extract(&cells, grid.resolution, 0.5);
            let Some(best) = grasp::plan(&reconstruction, &gripper).into_iter().next() else {
                tally.no_grasp += 1;
                continue;
            };
            let cast = |o: [f32; 3], d: [f32; 3], max: f32| {
                shape.cast_local_ray(Vector::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]), max)
            };
            match grasp::check(&best, &gripper, cast) {
                Ok(()) => tally.held += 1,
                Err(failure) => *tally.failures.entry(failure_name(failure).into()).or_default() += 1,
            }
        }
    }
    let total = |f: fn(&ClassTally) -> usize| tallies.values().map(f).sum::<usize>();
    let (meshes, held) = (total(|t| t.meshes), total(|t| t.held));
    println!(
        "grasp, {meshes} unseen test meshes, true occupancy grids (the pipeline's upper bound); gripper: {:.0} cm \
         opening, {:.1} cm pads, {:.0} degree friction cone",
        gripper.max_opening * 100.0,
        gripper.pad * 100.0,
        gripper.friction_angle.to_degrees()
    );
    println!("| class | meshes | top grasp holds | no grasp found | failures |");
    println!("|---|---|---|---|---|");
    for (class, t) in &tallies {
        let failures: Vec<String> = t.failures.iter().map(|(f, n)| format!("{f} {n}")).collect();
        println!(
            "| {class} | {} | {:.2} | {} | {} |",
            t.meshes,
            t.held as f64 / t.meshes.max(1) as f64,
            t.no_grasp,
            failures.join(", ")
        );
    }
    println!("| all | {meshes} | {:.2} | {} | |", held as f64 / meshes.max(1) as f64, total(|t| t.no_grasp));
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "task": "grasp",
            "model": "oracle",
            "gripper": gripper,
            "meshes": meshes,
            "success_rate": held as f64 / meshes.max(1) as f64,
            "by_class": tallies,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn failure_name(f: GraspFailure) -> &'static str {
    match f {
        GraspFailure::NoContact => "no contact",
        GraspFailure::TooWide => "too wide",
        GraspFailure::NotFlat => "not flat",
        GraspFailure::HitsTable => "hits the table",
    }
}

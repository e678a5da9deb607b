//! The tuning of the hand-built baselines, on training episodes (never the test episodes the report
//! uses): a grid over each method's free parameters, scored by table accuracy at 10 / 25 / 50
//! observations. The defaults in the code are the winners; lab/NOTEBOOK.md quotes this output.
//!
//! `cargo run --release -p obm-lab --example tune_baselines -- [EPISODES] [CONFIG]`

mod common;

use obm_models::Estimator;
use obm_models::ds_slam::{DsSlam, DsSlamParams};
use obm_models::metrics::{HouseholdReport, evaluate_household};
use obm_models::strands::{Strands, StrandsParams};
use obm_models::tracker::{Association, Tracker, TrackerParams};
use obm_world::episode::{Episode, Split};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use rayon::prelude::*;

fn score<E: Estimator>(episodes: &[Episode], make: impl Fn(&Episode) -> E + Sync) -> HouseholdReport {
    episodes
        .par_iter()
        .map(|ep| evaluate_household(std::slice::from_ref(ep), &make).expect("a simulated episode fits every method"))
        .reduce(HouseholdReport::new, |a, b| a.merge(&b))
}

fn line(label: &str, r: &HouseholdReport) {
    let t = |s| r.tally(s).copied().unwrap_or_default();
    println!(
        "{label:<58} {:.3} {:.3} {:.3} | {:.3} {:.3} {:.3}",
        t(10).table_accuracy(),
        t(25).table_accuracy(),
        t(50).table_accuracy(),
        t(10).position_error(),
        t(25).position_error(),
        t(50).position_error()
    );
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let n: u64 = args.next_or("episodes", 200)?;
    let configuration: Configuration = args.next_or("configuration", Configuration::A)?;
    let config = HouseholdConfig::new(configuration);
    let episodes: Vec<Episode> =
        (0..n).into_par_iter().map(|i| household::generate(&config, Split::Train, 1000, i).episode).collect();
    println!("{n} training episodes of configuration {configuration} (seed 1000): table accuracy | position error");

    for q in [1e-5, 3e-5, 1e-4, 3e-4] {
        for gate in [9.0, 16.0, 25.0] {
            let params = TrackerParams { process_noise: q, gate, ..TrackerParams::default() };
            for association in [Association::MaximumLikelihood, Association::JointProbabilistic] {
                let r = score(&episodes, |ep| {
                    Tracker::household(association, ep.house.as_ref().unwrap(), &config, params, 10)
                });
                line(&format!("{association:?} process_noise {q:e} gate {gate}"), &r);
            }
        }
    }
    for radius in [0.02, 0.03, 0.05] {
        for widening in [0.004, 0.008, 0.012] {
            for window in [5, 10, 20] {
                for shape_tolerance in [0.01, 0.02, 0.04] {
                    let params =
                        StrandsParams { radius, widening, window, shape_tolerance, ..StrandsParams::default() };
                    let r = score(&episodes, |ep| Strands::new(ep.house.as_ref().unwrap(), params, 10));
                    line(
                        &format!("strands radius {radius} widening {widening} window {window} shape {shape_tolerance}"),
                        &r,
                    );
                }
            }
        }
    }
    for gate in [0.03, 0.06, 0.1] {
        for shape_tolerance in [0.01, 0.02, 0.04] {
            for miss in [0.2, 0.4, 0.6] {
                for threshold in [0.8, 1.5, 2.5] {
                    let params = DsSlamParams { gate, shape_tolerance, miss, threshold, ..DsSlamParams::default() };
                    let r = score(&episodes, |ep| DsSlam::new(ep.house.as_ref().unwrap(), params, 10));
                    line(&format!("ds-slam gate {gate} shape {shape_tolerance} miss {miss} threshold {threshold}"), &r);
                }
            }
        }
    }
    Ok(())
}

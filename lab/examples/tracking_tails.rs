//! Where tracking's matched MSE comes from: the per-episode matched MSE after `steps` observations
//! (default 40) of OBM-Net's weights and of the maximum-likelihood filter with the true models, on
//! the 1,000 test episodes of lab/NOTEBOOK.md (seed 1), as quantiles and as the share of the total
//! carried by the worst 5% of episodes. A model that is less precise everywhere moves the median; one
//! that loses or swaps tracks in some episodes moves the tail. With a second checkpoint, also the
//! paired difference of the two on the same episodes and its standard error (for these checkpoints
//! no smaller than either mean's: each loses tracks in episodes of its own).
//!
//! `cargo run --release -p obm-lab --example tracking_tails -- [WEIGHTS] [STEPS] [OTHER_WEIGHTS]`

mod common;

use std::path::PathBuf;

use obm_models::Estimator;
use obm_models::learned::ObmEstimator;
use obm_models::metrics::{EpisodeMean, VectorReport};
use obm_models::tracker::Association;
use obm_models::tracker::constant_velocity::ConstantVelocityTracker;
use obm_world::episode::{Episode, Split};
use obm_world::sim::TrackingConfig;

/// The matched MSE of each episode after `steps` observations.
fn per_episode<E: Estimator>(episodes: &[Episode], steps: usize, mut make: impl FnMut() -> E) -> Vec<f64> {
    episodes
        .iter()
        .map(|ep| {
            let mut est = make();
            let mut report = VectorReport::new(&[steps]);
            for (t, step) in ep.steps.iter().enumerate().take(steps) {
                let out = est.observe(&step.obs).expect("a simulated observation fits the model");
                report.add(t + 1, &out.hypotheses, &step.truth);
            }
            report.errors(steps).map_or(0.0, |e| e.2)
        })
        .collect()
}

fn summary(name: &str, mut values: Vec<f64>) {
    values.sort_by(f64::total_cmp);
    let q = |p: f64| values[((values.len() - 1) as f64 * p).round() as usize];
    let total: f64 = values.iter().sum();
    let worst: f64 = values[values.len() - values.len() / 20..].iter().sum();
    println!(
        "{name:>24}: mean {:.3} | median {:.3} | 90% {:.3} | 99% {:.3} | max {:.3} | worst 5% carry {:.0}% of the total",
        total / values.len() as f64,
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        100.0 * worst / total
    );
}

fn main() -> anyhow::Result<()> {
    let mut args = common::Positional::from_env();
    let weights: PathBuf = args.next_or("weights", "models/weights/tracking.safetensors".into())?;
    let steps: usize = args.next_or("steps", 40)?;
    let other: Option<PathBuf> = args.next("other weights")?;
    let config = TrackingConfig { steps, ..TrackingConfig::default() };
    let episodes: Vec<Episode> =
        (0..1000).map(|i| obm_world::sim::tracking::generate(&config, Split::Test, 1, i)).collect();
    println!("matched MSE per episode after {steps} observations, 1,000 test episodes (seed 1)");
    // A clone of a freshly loaded estimator is a fresh memory over the same (shared) weights.
    let fresh = ObmEstimator::from_checkpoint(&weights)?;
    let obm = per_episode(&episodes, steps, || fresh.clone());
    summary("OBM-Net", obm.clone());
    if let Some(other) = other {
        let fresh = ObmEstimator::from_checkpoint(&other)?;
        let theirs = per_episode(&episodes, steps, || fresh.clone());
        summary(&format!("{}", other.display()), theirs.clone());
        // Each episode one sample of weight one: EpisodeMean's mean and standard error are then the
        // plain ones.
        let mut diff = EpisodeMean::default();
        for (b, a) in theirs.iter().zip(&obm) {
            diff.add(b - a, 1);
        }
        println!(
            "{:>24}: mean {:+.3}, standard error {:.3} (the second minus the first, episode by episode)",
            "paired difference",
            diff.mean(),
            diff.standard_error()
        );
    }
    let filter = per_episode(&episodes, steps, || {
        ConstantVelocityTracker::new(Association::MaximumLikelihood, config, obm_world::MAX_OBJECTS_SEEN)
    });
    summary("filter, true models (daf)", filter);
    Ok(())
}

//! The calibration of the tracking task's observation noise (the paper does not give it): JPDA and the
//! maximum-likelihood filter with the true models, matched MSE at 10 / 20 / 30 / 40 observations on
//! 1,000 test episodes, for several noise levels. The simulator uses the level that lands nearest the
//! paper's JPDA (.316 / .157 / .142 / .141).
//!
//! `cargo run --release -p obm-lab --example calibrate_tracking`

use obm_models::metrics::evaluate_vector;
use obm_models::tracker::Association;
use obm_models::tracker::constant_velocity::ConstantVelocityTracker;
use obm_world::episode::Split;
use obm_world::sim::TrackingConfig;
fn main() {
    for sigma in [0.15, 0.2, 0.25, 0.3, 0.5] {
        let config = TrackingConfig { observation_sigma: sigma, ..TrackingConfig::default() };
        let eps: Vec<_> = (0..1000).map(|i| obm_world::sim::tracking::generate(&config, Split::Test, 1, i)).collect();
        for a in [Association::MaximumLikelihood, Association::JointProbabilistic] {
            let r = evaluate_vector(&eps, &[10, 20, 30, 40], |_| ConstantVelocityTracker::new(a, config, 10))
                .expect("a tracker takes every vector observation");
            let m: Vec<String> = [10, 20, 30, 40].iter().map(|&s| format!("{:.3}", r.errors(s).unwrap().2)).collect();
            println!("sigma {sigma} {a:?}: matched MSE {}", m.join(" "));
        }
    }
}

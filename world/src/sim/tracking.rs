//! The illustrative dynamic tracking task (the paper generated it with Stone Soup): 3 objects with
//! constant-velocity dynamics in the plane, one noisy position observation of a random object per step.
//!
//! Initial positions ~ N(0, 1.5^2), velocities ~ N(0, 0.02^2) per axis; the process noise is Stone Soup's
//! `ConstantVelocity(noise_diff_coeff = 1e-4)` with dt = 1 (per axis, covariance
//! q [[1/3, 1/2], [1/2, 1]]). The paper does not give the observation noise; we use sigma 0.2 per axis,
//! calibrated so that JPDA with the true models lands near the paper's JPDA errors (ours .163 / .153 /
//! .132 / .138 matched MSE at 10 / 20 / 30 / 40 observations on 1,000 test episodes, the paper's .316 /
//! .157 / .142 / .141; sigma 0.5 gave .61 / .56 / .60 / .65: `cargo run --release -p obm-lab --example
//! calibrate_tracking`). The truth is the current position of every object observed so far.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::rng;
use crate::episode::{Episode, EpisodeStep, Split, Task, TruthEntry};
use crate::observation::Observation;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingConfig {
    pub objects: usize,
    pub steps: usize,
    pub position_sigma: f64,
    pub velocity_sigma: f64,
    /// Stone Soup's `noise_diff_coeff` of the constant-velocity model.
    pub process_noise: f64,
    pub observation_sigma: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            objects: 3,
            steps: 40,
            position_sigma: 1.5,
            velocity_sigma: 0.02,
            process_noise: 1e-4,
            observation_sigma: 0.2,
        }
    }
}

/// Position and velocity of one object per axis: `[[x, vx], [y, vy]]`.
pub type CvState = [[f64; 2]; 2];

/// One constant-velocity step with Stone Soup's process noise (dt = 1).
pub fn advance(state: &mut CvState, q: f64, rng: &mut impl Rng) {
    // Cholesky factor of q [[1/3, 1/2], [1/2, 1]].
    let a = (q / 3.0).sqrt();
    let b = (q / 2.0) / a;
    let c = (q / 4.0).sqrt();
    for axis in state.iter_mut() {
        let (z0, z1): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
        axis[0] += axis[1] + a * z0;
        axis[1] += b * z0 + c * z1;
    }
}

pub fn generate(config: &TrackingConfig, split: Split, seed: u64, index: u64) -> Episode {
    let mut rng = rng::stream(seed, &format!("tracking/{split}"), index);
    let normal = |rng: &mut _, s: f64| s * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng);
    let mut objects: Vec<CvState> = (0..config.objects)
        .map(|_| {
            [
                [normal(&mut rng, config.position_sigma), normal(&mut rng, config.velocity_sigma)],
                [normal(&mut rng, config.position_sigma), normal(&mut rng, config.velocity_sigma)],
            ]
        })
        .collect();
    let mut seen = vec![false; objects.len()];
    let mut steps = Vec::with_capacity(config.steps);
    for t in 0..config.steps {
        let k = rng.random_range(0..objects.len());
        seen[k] = true;
        let value = (0..2).map(|axis| objects[k][axis][0] + normal(&mut rng, config.observation_sigma)).collect();
        let truth = (0..objects.len())
            .filter(|&i| seen[i])
            .map(|i| TruthEntry::Vector { object: i as u32, value: vec![objects[i][0][0], objects[i][1][0]] })
            .collect();
        steps.push(EpisodeStep {
            obs: Observation::Vector { t: t as u64, value },
            observed: Some(k as u32),
            robot: None,
            truth,
        });
        for o in &mut objects {
            advance(o, config.process_noise, &mut rng);
        }
    }
    Episode { task: Task::Tracking, config: None, variant: None, split, seed, episode: index, house: None, steps }
}

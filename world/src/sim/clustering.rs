//! The illustrative online clustering task (supplement of the paper): a stream of points from a mixture
//! of 3 components; the truth is the mean of every component observed so far.
//!
//! Means ~ U(-1, 1)^2 and, per variant:
//! - normal: isotropic sigma 0.2;
//! - mixed: isotropic sigma_c ~ U(0.04, 0.4) per component;
//! - elongated: sigma ~ U(0.04, 0.4) per dimension and component (axis-aligned);
//! - angular: both dimensions are angles, sigma 0.3 pi, means per dimension uniform on
//!   (-pi, -2pi/3) u (2pi/3, pi), values wrapped to (-pi, pi] (clusters straddle the wrap);
//! - noise: 2 informative dimensions (sigma 0.5) followed by 30 distractor dimensions ~ U(-1, 1); the
//!   truth is the 2-D mean of the informative dimensions.
//!
//! Each observation comes from a component drawn uniformly.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::rng;
use crate::episode::{Episode, EpisodeStep, Split, Task, TruthEntry};
use crate::observation::Observation;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClusteringVariant {
    Normal,
    Mixed,
    Elongated,
    Angular,
    Noise,
}

crate::named_enum!(ClusteringVariant, "clustering variant", {
    Normal => "normal",
    Mixed => "mixed",
    Elongated => "elongated",
    Angular => "angular",
    Noise => "noise",
});

impl ClusteringVariant {
    /// Dimension of an observation.
    pub fn observation_dim(self) -> usize {
        if self == ClusteringVariant::Noise { NOISE_INFORMATIVE + NOISE_DISTRACTORS } else { 2 }
    }
}

/// Informative and distractor dimensions of the noise variant.
pub const NOISE_INFORMATIVE: usize = 2;
pub const NOISE_DISTRACTORS: usize = 30;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusteringConfig {
    pub variant: ClusteringVariant,
    pub components: usize,
    /// Observations per problem (the paper trains on 30).
    pub steps: usize,
}

impl ClusteringConfig {
    pub fn new(variant: ClusteringVariant) -> Self {
        ClusteringConfig { variant, components: 3, steps: 30 }
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// A mixture component: its mean (the truth) and per-dimension standard deviation.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    pub mean: [f64; 2],
    pub sigma: [f64; 2],
}

/// Draws the components of one problem.
pub fn draw_components(config: &ClusteringConfig, rng: &mut impl Rng) -> Vec<Component> {
    (0..config.components)
        .map(|_| {
            let mut uniform_mean = || [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            match config.variant {
                ClusteringVariant::Normal => Component { mean: uniform_mean(), sigma: [0.2; 2] },
                ClusteringVariant::Mixed => {
                    let mean = uniform_mean();
                    let s = rng.random_range(0.04..0.4);
                    Component { mean, sigma: [s, s] }
                }
                ClusteringVariant::Elongated => {
                    let mean = uniform_mean();
                    Component { mean, sigma: [rng.random_range(0.04..0.4), rng.random_range(0.04..0.4)] }
                }
                ClusteringVariant::Angular => {
                    let mut angle = || {
                        let a = rng.random_range(2.0 * PI / 3.0..PI);
                        if rng.random_bool(0.5) { a } else { -a }
                    };
                    Component { mean: [angle(), angle()], sigma: [0.3 * PI; 2] }
                }
                ClusteringVariant::Noise => Component { mean: uniform_mean(), sigma: [0.5; 2] },
            }
        })
        .collect()
}

/// Draws one observation of a component.
pub fn sample(variant: ClusteringVariant, c: &Component, rng: &mut impl Rng) -> Vec<f64> {
    let mut g = |d: usize| {
        let z: f64 = StandardNormal.sample(rng);
        c.mean[d] + c.sigma[d] * z
    };
    let mut value = vec![g(0), g(1)];
    match variant {
        ClusteringVariant::Angular => value.iter_mut().for_each(|v| *v = wrap_angle(*v)),
        ClusteringVariant::Noise => value.extend((0..NOISE_DISTRACTORS).map(|_| rng.random_range(-1.0..1.0))),
        _ => {}
    }
    value
}

pub fn generate(config: &ClusteringConfig, split: Split, seed: u64, index: u64) -> Episode {
    let mut rng = rng::stream(seed, &format!("clustering/{}/{}", config.variant, split), index);
    let components = draw_components(config, &mut rng);
    let mut seen = vec![false; components.len()];
    let steps = (0..config.steps)
        .map(|t| {
            let c = rng.random_range(0..components.len());
            seen[c] = true;
            let value = sample(config.variant, &components[c], &mut rng);
            let truth = (0..components.len())
                .filter(|&k| seen[k])
                .map(|k| TruthEntry::Vector { object: k as u32, value: components[k].mean.to_vec() })
                .collect();
            EpisodeStep {
                obs: Observation::Vector { t: t as u64, value },
                observed: Some(c as u32),
                robot: None,
                truth,
            }
        })
        .collect();
    Episode {
        task: Task::Clustering,
        config: None,
        variant: Some(config.variant),
        split,
        seed,
        episode: index,
        house: None,
        steps,
    }
}

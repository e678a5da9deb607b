//! The simulator: every task of the paper, generated from a seed.
//!
//! [`TaskSpec`] names a task with its settings; [`TaskSpec::generate`] makes episode `index` of the run
//! with `seed`, independently of every other episode (so runs parallelise and stay byte-identical).

pub mod camera;
pub mod clustering;
pub mod dynamics;
pub mod floorplan;
pub mod household;
pub mod kitchen;
pub mod occupancy;
pub mod rng;
pub mod shapes;
pub mod tracking;

use rayon::prelude::*;

use crate::episode::{Episode, Split};
pub use clustering::{ClusteringConfig, ClusteringVariant};
pub use dynamics::{Configuration, DynamicsParams, TeleportSchedule};
pub use household::HouseholdConfig;
pub use kitchen::KitchenConfig;
pub use tracking::TrackingConfig;

/// A task and its generator settings.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskSpec {
    Household(HouseholdConfig),
    Kitchen(KitchenConfig),
    Clustering(ClusteringConfig),
    Tracking(TrackingConfig),
}

impl TaskSpec {
    /// Episode `index` of the run with `seed`.
    pub fn generate(&self, split: Split, seed: u64, index: u64) -> Episode {
        match self {
            TaskSpec::Household(c) => household::generate(c, split, seed, index).episode,
            TaskSpec::Kitchen(c) => kitchen::generate(c, split, seed, index),
            TaskSpec::Clustering(c) => clustering::generate(c, split, seed, index),
            TaskSpec::Tracking(c) => tracking::generate(c, split, seed, index),
        }
    }

    /// Episodes `range` of the run with `seed`, generated in parallel, in index order.
    pub fn generate_range(&self, split: Split, seed: u64, range: std::ops::Range<u64>) -> Vec<Episode> {
        range.into_par_iter().map(|i| self.generate(split, seed, i)).collect()
    }

    /// Leaves point clouds out of the observations (the episodes are otherwise the same).
    pub fn without_points(mut self) -> Self {
        match &mut self {
            TaskSpec::Household(c) => c.points = None,
            TaskSpec::Kitchen(c) => c.points = None,
            TaskSpec::Clustering(_) | TaskSpec::Tracking(_) => {}
        }
        self
    }
}

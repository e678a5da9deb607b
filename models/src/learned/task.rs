//! What a learned filter is trained and validated on: a task of the simulator, its episodes, its
//! input and output shapes, and where its shipped weights live.

use std::path::PathBuf;

use obm_world::sim::{
    ClusteringConfig, ClusteringVariant, Configuration, HouseholdConfig, KitchenConfig, TaskSpec, TrackingConfig,
};
use serde::{Deserialize, Serialize};

use super::LearnedKind;
use super::checkpoint;
use crate::features::FeatureDims;

/// What to train on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainTask {
    Household(Configuration),
    Clustering(ClusteringVariant),
    Tracking,
    /// The real-robot style kitchen: 3 tables, 5 looks, bowls and mugs.
    Kitchen,
}

impl TrainTask {
    /// The generator of the task's episodes.
    pub fn spec(&self) -> TaskSpec {
        match *self {
            TrainTask::Household(c) => TaskSpec::Household(HouseholdConfig::new(c)),
            TrainTask::Clustering(v) => TaskSpec::Clustering(ClusteringConfig::new(v)),
            TrainTask::Tracking => TaskSpec::Tracking(TrackingConfig::default()),
            TrainTask::Kitchen => TaskSpec::Kitchen(KitchenConfig::default()),
        }
    }

    /// The model's input and output shapes for the task.
    pub fn dims(&self) -> FeatureDims {
        match *self {
            TrainTask::Household(_) | TrainTask::Kitchen => FeatureDims::default(),
            TrainTask::Clustering(v) => FeatureDims::vector(v.observation_dim(), 10),
            TrainTask::Tracking => FeatureDims::vector(2, 10),
        }
    }

    /// The name of the task's shipped weights: `household-a`, `clustering-normal`, `tracking`.
    pub fn weights_name(&self) -> String {
        match self {
            TrainTask::Household(c) => format!("household-{}", c.to_string().to_lowercase()),
            TrainTask::Clustering(v) => format!("clustering-{v}"),
            TrainTask::Tracking => "tracking".into(),
            TrainTask::Kitchen => "kitchen".into(),
        }
    }

    /// The file of the task's weights: `household-a.safetensors`.
    pub fn weights_file(&self) -> String {
        format!("{}.safetensors", self.weights_name())
    }

    /// The task's shipped OBM-Net weights (see [`checkpoint::shipped_weights_dir`]).
    pub fn shipped_weights(&self) -> PathBuf {
        checkpoint::shipped_weights_dir().join(self.weights_file())
    }

    /// The task's shipped weights of a learned model: `household-a.safetensors` for OBM-Net,
    /// `lstm-household-a.safetensors` for the LSTM, ...
    pub fn shipped_weights_of(&self, kind: LearnedKind) -> PathBuf {
        checkpoint::shipped_weights_dir().join(format!("{}.safetensors", kind.weights_name(&self.weights_name())))
    }

    /// The observation counts validation reports at.
    pub fn report_steps(&self) -> Vec<usize> {
        match self {
            TrainTask::Household(_) => crate::metrics::REPORT_STEPS.to_vec(),
            TrainTask::Clustering(_) => vec![10, 30, 50, 100],
            TrainTask::Tracking => vec![10, 20, 30, 40],
            // Looks (time steps), not observations: see `KitchenReport`.
            TrainTask::Kitchen => vec![1, 2, 3, 4, 5],
        }
    }
}

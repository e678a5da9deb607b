//! Episodes: the dataset format `obm simulate` writes, one JSON object per line (see docs/dataset.md).

use serde::{Deserialize, Serialize};

use crate::house::{House, TableId};
use crate::object::{MeshId, ObjectClass, ObjectId};
use crate::observation::Observation;
use crate::sim::clustering::ClusteringVariant;
use crate::sim::dynamics::Configuration;

/// The tasks of the paper that the simulator generates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The simulated household (the paper's main task).
    Household,
    /// The real-robot style kitchen scenario (3 tables, 5 time steps, bowls and mugs).
    Kitchen,
    /// Illustrative: online clustering of a Gaussian mixture.
    Clustering,
    /// Illustrative: tracking 3 objects with constant-velocity dynamics.
    Tracking,
}

crate::named_enum!(Task, "task", {
    Household => "household",
    Kitchen => "kitchen",
    Clustering => "clustering",
    Tracking => "tracking",
});

/// Training or test data: test episodes use meshes no training episode uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Test,
}

crate::named_enum!(Split, "split", { Train => "train", Test => "test" });

/// Where the robot was and what it looked at when it made an observation (simulated episodes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotView {
    pub room: u32,
    /// The camera's position in the world.
    pub position: [f64; 3],
    /// The world point the camera looked at.
    pub look_at: [f64; 3],
}

/// One object of the ground truth: an object seen so far, in its current state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TruthEntry {
    /// An object on a table (household and kitchen).
    Object {
        object: ObjectId,
        class: ObjectClass,
        table: TableId,
        offset: [f64; 2],
        mesh: MeshId,
        /// Heading of the mesh about the vertical, relative to its table (radians; 0 in files written
        /// before the field existed). The shape head predicts the shape as it stands on the table.
        #[serde(default)]
        yaw: f64,
    },
    /// A latent point (illustrative tasks: a cluster mean, a tracked position).
    Vector { object: ObjectId, value: Vec<f64> },
}

impl TruthEntry {
    pub fn object(&self) -> ObjectId {
        match self {
            TruthEntry::Object { object, .. } | TruthEntry::Vector { object, .. } => *object,
        }
    }
}

/// One step of an episode: the observation, and the truth after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStep {
    pub obs: Observation,
    /// Ground truth: the object (or cluster) the observation shows; absent for empty looks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observed: Option<ObjectId>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotView>,
    /// Every object observed up to and including this step, in its current state, by object id.
    pub truth: Vec<TruthEntry>,
}

/// One problem: a sequence of observations with ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub task: Task,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<Configuration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<ClusteringVariant>,
    pub split: Split,
    /// The seed of the run that generated it; with `episode` it determines the episode.
    pub seed: u64,
    /// The episode's index within its run.
    pub episode: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub house: Option<House>,
    pub steps: Vec<EpisodeStep>,
}

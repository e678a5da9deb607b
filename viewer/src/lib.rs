//! Rerun recordings of OBM.
//!
//! The viewer never decides anything; it only draws. This first slice records simulated household
//! episodes ([`simulation`]): the house, its tables, every object moving with its mesh, the robot's path
//! and each observation's point cloud, on a `step` timeline. The memory's own view (slots, attention,
//! relevance, fetch plans) joins it with the estimators.

pub mod simulation;
pub mod training;

pub use simulation::record_household_episode;
pub use training::TrainingRecorder;

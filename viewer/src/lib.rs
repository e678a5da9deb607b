//! Rerun recordings of OBM. The viewer never decides anything; it only draws.
//!
//! - [`memory`]: every step of an estimator's memory (slots, attention, relevance, confidences, the
//!   matched truth), the debugging view of the filter;
//! - [`shapes`]: each slot's reconstructed mesh, from a shape head;
//! - [`recording`]: the sinks (file, live viewer) and the default blueprint of memory recordings;
//! - [`simulation`]: simulated household episodes (the house, objects moving with their meshes, the
//!   robot's path, each observation's point cloud);
//! - [`training`]: training scalars;
//! - [`plots`]: static report figures (the object-recovery curve).

pub mod error;
pub mod memory;
pub mod plots;
pub mod recording;
pub mod shapes;
pub mod simulation;
pub mod training;

pub use error::{Error, Result};
pub use memory::MemoryRecorder;
pub use recording::{Sinks, memory_blueprint, memory_layout};
pub use simulation::record_household_episode;
pub use training::TrainingRecorder;

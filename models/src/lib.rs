//! Estimators of the object-based memory, their training, metrics and evaluation.
//!
//! Every method implements [`Estimator`]: observations in, hypotheses (slots) out, with the
//! introspection the debugger shows. [`learned`] is the family of learned filters in candle: OBM-Net
//! and the paper's learned baselines (LSTM, online Set Transformer) behind one `SlotFilter` step, with
//! the training, losses and checkpoints they share; [`oracle`] the upper bound that knows identities,
//! dynamics and classes; [`clustering`], [`strands`], [`ds_slam`] and the data-association filters of
//! [`tracker`] the hand-built baselines of the paper's comparison, all reachable by name through
//! [`methods`]; [`metrics`] the paper's measures and [`known_answer`] hand-made episodes whose answer is known; [`fetch`] plans where to look for an object and
//! [`fetch_trial`] plays them out in the simulated house; [`mesh`] turns occupancy grids into meshes and
//! [`grasp`] plans parallel-gripper grasps on them; [`shape`] is the occupancy head that predicts each
//! slot's 3D shape; [`nn`] holds the dense and GRU layers every network is built from.

pub mod batch_clustering;
pub mod clustering;
pub mod ds_slam;
pub mod error;
pub mod estimator;
pub mod features;
pub mod fetch;
pub mod fetch_trial;
pub mod grasp;
pub mod known_answer;
pub mod learned;
pub mod mesh;
pub mod methods;
pub mod metrics;
pub mod nn;
pub mod optim;
pub mod oracle;
pub mod report;
pub mod segment;
pub mod shape;
pub mod strands;
pub mod tracker;

pub use error::{Error, FileError, OnFile, Result};
pub use estimator::{Estimator, Hypothesis, Step};

//! Estimators of the object-based memory, their training, metrics and evaluation.
//!
//! Every method implements [`Estimator`]: observations in, hypotheses (slots) out, with the
//! introspection the debugger shows. [`obm`] is OBM-Net in candle; [`oracle`] the upper bound that knows
//! identities and dynamics; [`clustering`], [`strands`], [`ds_slam`] and the data-association filters of
//! [`tracker`] the hand-built baselines of the paper's comparison, all reachable by name through
//! [`methods`]; [`metrics`] the paper's measures; [`fetch`] plans where to look for an object.

pub mod batch_clustering;
pub mod clustering;
pub mod ds_slam;
pub mod estimator;
pub mod features;
pub mod fetch;
pub mod fetch_trial;
pub mod grasp;
pub mod learned;
pub mod mesh;
pub mod methods;
pub mod metrics;
pub mod obm;
pub mod optim;
pub mod oracle;
pub mod report;
pub mod segment;
pub mod strands;
pub mod tracker;

pub use estimator::{Estimator, Hypothesis, Step};

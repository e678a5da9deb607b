//! Estimators of the object-based memory, their training, metrics and evaluation.
//!
//! Every method implements [`Estimator`]: observations in, hypotheses (slots) out, with the
//! introspection the debugger shows. [`obm`] is OBM-Net in candle; [`oracle`] the upper bound that knows
//! identities and dynamics; [`metrics`] the paper's measures; [`fetch`] plans where to look for an object.

pub mod estimator;
pub mod features;
pub mod fetch;
pub mod metrics;
pub mod obm;
pub mod optim;
pub mod oracle;

pub use estimator::{Estimator, Hypothesis, Step};

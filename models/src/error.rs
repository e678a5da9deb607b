//! The models crate's one error type: what can go wrong loading, training, evaluating and running a
//! method. The binary wraps it in `anyhow`; the server hands its message to a client as it is, so each
//! message is whole on one line (a wrapped cause is written after a colon rather than chained as a
//! `source`).

use std::path::{Path, PathBuf};

use crate::estimator::EstimatorError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor operation failed: a bug in a model (shapes) or the machine (memory).
    #[error(transparent)]
    Tensor(#[from] candle_core::Error),
    /// A file that cannot be read, written or decoded.
    #[error(transparent)]
    File(#[from] FileError),
    /// Weights that do not fit what asks for them: another kind of model, an architecture this build
    /// does not know, a resume with other settings than the run it continues.
    #[error("{0}")]
    Checkpoint(String),
    /// A method asked for what it does not have (a baseline without the simulation behind an episode,
    /// a shape head over a filter that keeps no cloud memory).
    #[error("{0}")]
    Unsupported(String),
    /// Inputs a computation cannot work with (no objects to learn from, too small a house).
    #[error("{0}")]
    Invalid(String),
    /// Training stopped because its loss was no longer finite.
    #[error("the {loss} diverged at iteration {iteration}")]
    Diverged { loss: &'static str, iteration: u64 },
    /// Observations that do not fit a model's inputs.
    #[error(transparent)]
    Input(#[from] crate::features::FeatureError),
    /// An estimator refused an observation of an evaluation episode.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// A value that cannot be written as JSON (a non-finite figure in a report).
    #[error("cannot write JSON: {0}")]
    Json(#[from] serde_json::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A file that cannot be read, written or decoded, and what was being done to it. The viewer's and the
/// server's errors hold it too (`?` turns it into any of them).
#[derive(Debug, Clone, thiserror::Error)]
#[error("cannot {action} {}: {cause}", path.display())]
pub struct FileError {
    pub action: &'static str,
    pub path: PathBuf,
    pub cause: String,
}

/// Names the file a failed read or write was about: `std::fs::read(p).on_file("read", p)?`.
pub trait OnFile<T> {
    fn on_file(self, action: &'static str, path: &Path) -> Result<T, FileError>;
}

impl<T, E: std::fmt::Display> OnFile<T> for std::result::Result<T, E> {
    fn on_file(self, action: &'static str, path: &Path) -> Result<T, FileError> {
        self.map_err(|e| FileError { action, path: path.to_path_buf(), cause: e.to_string() })
    }
}

/// `ensure!(condition, Variant, "format", args...)`: returns `Err(Error::Variant(message))` unless the
/// condition holds (anyhow's `ensure!`, with the kind of failure named).
macro_rules! ensure {
    ($cond:expr, $variant:ident, $($message:tt)+) => {
        if !$cond {
            return Err($crate::error::Error::$variant(format!($($message)+)).into());
        }
    };
}

/// `fail!(Variant, "format", args...)`: returns `Err(Error::Variant(message))`.
macro_rules! fail {
    ($variant:ident, $($message:tt)+) => {
        return Err($crate::error::Error::$variant(format!($($message)+)).into())
    };
}

pub(crate) use {ensure, fail};

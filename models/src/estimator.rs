//! The one seam between methods and everything that uses them (evaluation, server, viewer).

use dyn_clone::DynClone;
use obm_world::{House, ObjectClass, Observation, TableId};
use serde::{Deserialize, Serialize};

use crate::features::FeatureError;
pub use crate::learned::MemorySnapshot;
use crate::shape::ShapeSource;

/// One memory slot's belief: an object hypothesis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    pub slot: usize,
    /// Share of the memory's confidence (confidences of all slots sum to 1).
    pub confidence: f64,
    /// Probability of each table, indexed by table id (ids the house lacks get 0). The learned models'
    /// table channels are table ids, and so are the metrics' and the API's lookups; the hand-built
    /// methods, which number tables by their position in the house, convert with [`by_table_id`].
    pub table_probs: Vec<f64>,
    /// Offset on the most likely table (table frame).
    pub offset: [f64; 2],
    /// Probability of each class, in [`ObjectClass::ALL`] order (empty when the method has no classes).
    pub class_probs: Vec<f64>,
}

impl Hypothesis {
    /// The id of the most likely table.
    pub fn table(&self) -> TableId {
        argmax(&self.table_probs) as TableId
    }

    /// The most likely class, if the method predicts classes.
    pub fn class(&self) -> Option<ObjectClass> {
        (!self.class_probs.is_empty()).then(|| ObjectClass::ALL[argmax(&self.class_probs)])
    }

    /// A slot of a vector task (clustering, tracking): a point, no table or class.
    pub fn point(slot: usize, confidence: f64, point: [f64; 2]) -> Self {
        Hypothesis { slot, confidence, table_probs: vec![], offset: point, class_probs: vec![] }
    }

    /// A slot that believes nothing: no confidence, every table of `house` equally likely (no table
    /// distribution at all without a house: vector tasks).
    pub fn unused(slot: usize, house: Option<&House>) -> Self {
        let uniform = house.map(|house| {
            let share = 1.0 / house.tables.len().max(1) as f64;
            by_table_id(house, &vec![share; house.tables.len()])
        });
        Hypothesis {
            slot,
            confidence: 0.0,
            table_probs: uniform.unwrap_or_default(),
            offset: [0.0; 2],
            class_probs: vec![],
        }
    }

    /// A slot sure of table `table` (an id of `house`), without classes.
    pub fn on_table(slot: usize, confidence: f64, table: TableId, house: &House, offset: [f64; 2]) -> Self {
        let mut table_probs = vec![0.0; house.table_id_bound().max(table as usize + 1)];
        table_probs[table as usize] = 1.0;
        Hypothesis { slot, confidence, table_probs, offset, class_probs: vec![] }
    }
}

/// A distribution over `house.tables` in their order (how the hand-built methods number tables) as
/// [`Hypothesis::table_probs`], indexed by table id.
pub fn by_table_id(house: &House, by_position: &[f64]) -> Vec<f64> {
    let mut by_id = vec![0.0; house.table_id_bound()];
    for (table, p) in house.tables.iter().zip(by_position) {
        by_id[table.id as usize] = *p;
    }
    by_id
}

/// The position in `house.tables` of the most likely table of `table_probs` (by id): the table
/// [`Hypothesis::table`] reports, so that an offset taken on it agrees with it when tables tie.
pub fn most_likely_position(house: &House, table_probs: &[f64]) -> Option<usize> {
    house.table_index(argmax(table_probs) as TableId)
}

/// Completes `hypotheses` (slots 0..n) with unused slots up to `slots`.
pub fn pad_slots(hypotheses: &mut Vec<Hypothesis>, slots: usize, house: Option<&House>) {
    if hypotheses.len() >= slots {
        return;
    }
    // Every unused slot believes the same: build it once.
    let unused = Hypothesis::unused(0, house);
    for slot in hypotheses.len()..slots {
        hypotheses.push(Hypothesis { slot, ..unused.clone() });
    }
}

/// Normalises `weights` into confidences that sum to 1 (all zero when they sum to zero).
pub fn shares(weights: &[f64]) -> Vec<f64> {
    let total: f64 = weights.iter().sum();
    weights.iter().map(|w| if total > 0.0 { w / total } else { 0.0 }).collect()
}

/// The index of the largest value (the first of ties).
pub fn argmax(v: &[f64]) -> usize {
    v.iter().enumerate().fold(0, |best, (i, &x)| if x > v[best] { i } else { best })
}

/// What one observation did to the memory: the hypotheses after it and why they changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    pub hypotheses: Vec<Hypothesis>,
    /// Attention over slots before top-M suppression (empty for methods without attention).
    pub attention_raw: Vec<f64>,
    /// Attention after suppression: the weights the update used.
    pub attention: Vec<f64>,
    /// How much the observation was allowed to change the memory (0 ignores it).
    pub relevance: f64,
}

impl Step {
    /// The step of a method without attention (every hand-built one): the hypotheses, with every
    /// observation taken in full.
    pub fn unattended(hypotheses: Vec<Hypothesis>) -> Step {
        Step { hypotheses, attention_raw: vec![], attention: vec![], relevance: 1.0 }
    }
}

/// Why an estimator refused an observation, or a snapshot. The memory is unchanged after any of
/// them: a caller may go on with the next observation.
#[derive(Debug, thiserror::Error)]
pub enum EstimatorError {
    /// The observation does not fit the method (a table the model has no channel for, a cloud of the
    /// wrong shape, a vector where a detection belongs).
    #[error(transparent)]
    Input(#[from] FeatureError),
    /// The method's own computation failed (a tensor operation of a learned model).
    #[error("the model failed: {0}")]
    Model(String),
    /// The method keeps no snapshots, or a snapshot does not fit it.
    #[error("{0}")]
    Snapshot(String),
}

impl From<candle_core::Error> for EstimatorError {
    fn from(e: candle_core::Error) -> Self {
        EstimatorError::Model(e.to_string())
    }
}

/// An online estimator of the objects of one household: the one seam between methods and everything
/// that uses them (evaluation, the server, the viewer). Cloning a boxed estimator (it is
/// [`DynClone`]) copies its memory, which lets a caller step a copy and keep it only if all went well.
pub trait Estimator: DynClone + Send {
    /// Takes one observation (and lets time pass to the next) and returns the memory after it. On an
    /// error the memory is as it was.
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError>;

    /// Whether [`Estimator::observe`] would take `obs`, without stepping.
    fn check(&self, _obs: &Observation) -> Result<(), EstimatorError> {
        Ok(())
    }

    /// A short name for reports ("obm", "oracle", ...).
    fn name(&self) -> &str;

    /// The hypotheses after the last observation (none before the first).
    fn hypotheses(&self) -> &[Hypothesis];

    /// The whole memory as numbers, to store and [`Estimator::restore`] bit for bit; `None` for a
    /// method that keeps no snapshots (its log is replayed instead).
    fn snapshot(&self) -> Result<Option<MemorySnapshot>, EstimatorError> {
        Ok(None)
    }

    /// Puts back a memory saved by [`Estimator::snapshot`].
    fn restore(&mut self, _snapshot: &MemorySnapshot) -> Result<(), EstimatorError> {
        Err(EstimatorError::Snapshot(format!("{} keeps no snapshots", self.name())))
    }

    /// What a shape head can read of the slots: the learned filters offer it, the hand-built methods
    /// do not.
    fn shape_source(&self) -> Option<&dyn ShapeSource> {
        None
    }
}

dyn_clone::clone_trait_object!(Estimator);

/// A boxed estimator is an estimator (methods chosen by name at run time).
impl Estimator for Box<dyn Estimator> {
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        (**self).observe(obs)
    }

    fn check(&self, obs: &Observation) -> Result<(), EstimatorError> {
        (**self).check(obs)
    }

    fn name(&self) -> &str {
        (**self).name()
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        (**self).hypotheses()
    }

    fn snapshot(&self) -> Result<Option<MemorySnapshot>, EstimatorError> {
        (**self).snapshot()
    }

    fn restore(&mut self, snapshot: &MemorySnapshot) -> Result<(), EstimatorError> {
        (**self).restore(snapshot)
    }

    fn shape_source(&self) -> Option<&dyn ShapeSource> {
        (**self).shape_source()
    }
}

//! The one seam between methods and everything that uses them (evaluation, server, viewer).

use obm_world::{ObjectClass, Observation, TableId};
use serde::{Deserialize, Serialize};

/// One memory slot's belief: an object hypothesis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    pub slot: usize,
    /// Share of the memory's confidence (confidences of all slots sum to 1).
    pub confidence: f64,
    /// Probability of each table, in the house's table order.
    pub table_probs: Vec<f64>,
    /// Offset on the most likely table (table frame).
    pub offset: [f64; 2],
    /// Probability of each class, in [`ObjectClass::ALL`] order (empty when the method has no classes).
    pub class_probs: Vec<f64>,
}

impl Hypothesis {
    /// The most likely table.
    pub fn table(&self) -> TableId {
        argmax(&self.table_probs) as TableId
    }

    /// The most likely class, if the method predicts classes.
    pub fn class(&self) -> Option<ObjectClass> {
        (!self.class_probs.is_empty()).then(|| ObjectClass::ALL[argmax(&self.class_probs)])
    }

    /// A slot that believes nothing: no confidence, every table equally likely.
    pub fn unused(slot: usize, tables: usize) -> Self {
        Hypothesis {
            slot,
            confidence: 0.0,
            table_probs: vec![1.0 / tables.max(1) as f64; tables],
            offset: [0.0; 2],
            class_probs: vec![],
        }
    }

    /// A slot sure of its table (`table` is an index in the house's table order), without classes.
    pub fn on_table(slot: usize, confidence: f64, table: usize, tables: usize, offset: [f64; 2]) -> Self {
        let mut table_probs = vec![0.0; tables];
        table_probs[table] = 1.0;
        Hypothesis { slot, confidence, table_probs, offset, class_probs: vec![] }
    }
}

/// Completes `hypotheses` (slots 0..n) with unused slots up to `slots`.
pub fn pad_slots(hypotheses: &mut Vec<Hypothesis>, slots: usize, tables: usize) {
    for slot in hypotheses.len()..slots {
        hypotheses.push(Hypothesis::unused(slot, tables));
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

/// An online estimator of the objects of one household.
pub trait Estimator {
    /// Takes one observation (and lets time pass to the next) and returns the memory after it.
    fn observe(&mut self, obs: &Observation) -> Step;

    /// A short name for reports ("obm", "oracle", ...).
    fn name(&self) -> &str;

    /// Each slot's feature after the last observation, what a shape head ([`crate::shape`]) decodes:
    /// the learned models have them, the hand-built methods do not.
    fn slot_features(&self) -> Option<&[Vec<f32>]> {
        None
    }

    /// The width of [`Estimator::slot_features`], known before the first observation (so that a
    /// shape head can be checked against it up front).
    fn slot_feature_dim(&self) -> Option<usize> {
        None
    }
}

/// A boxed estimator is an estimator (methods chosen by name at run time).
impl<E: Estimator + ?Sized> Estimator for Box<E> {
    fn observe(&mut self, obs: &Observation) -> Step {
        (**self).observe(obs)
    }

    fn name(&self) -> &str {
        (**self).name()
    }

    fn slot_features(&self) -> Option<&[Vec<f32>]> {
        (**self).slot_features()
    }

    fn slot_feature_dim(&self) -> Option<usize> {
        (**self).slot_feature_dim()
    }
}

//! A learned model as an [`Estimator`]: one session's memory, stepped one observation at a time with the
//! same [`SlotFilter::step`] training uses (batch of one, no exploration noise, no autograd graph kept),
//! with the snapshots the server stores for the filters whose state has them.

use std::path::Path;

use crate::Result;
use candle_core::{D, Device, Tensor};
use obm_world::Observation;

use super::{ObmNet, SlotFilter, StepOutput, checkpoint};
use crate::estimator::{Estimator, EstimatorError, Hypothesis, Step};
use crate::features::observation_features;
use crate::shape::clouds::CloudMemory;
use crate::shape::{ShapeSource, SlotReadings};

/// Cloning is cheap (the weights are shared; the memory is a few kilobytes), which lets a caller step
/// a copy and keep it only if everything went well.
#[derive(Clone)]
pub struct LearnedEstimator<M: SlotFilter> {
    net: M,
    state: M::State,
    device: Device,
    last: Option<Step>,
    /// The slots' features after the last step (what [`ShapeSource::slot_readings`] offers).
    features: Vec<Vec<f32>>,
    /// What each slot has seen of the clouds, by the filter's attention (stays at zero, and is not
    /// offered, for filters without attention).
    clouds: CloudMemory,
}

/// OBM-Net's estimator.
pub type ObmEstimator = LearnedEstimator<ObmNet>;

impl<M: SlotFilter> LearnedEstimator<M> {
    pub fn new(net: M, device: Device) -> Result<Self> {
        let state = net.initial_state(1)?;
        let clouds = CloudMemory::new(net.slots());
        Ok(LearnedEstimator { net, state, device, last: None, features: Vec::new(), clouds })
    }

    /// A fresh memory over `net` on the CPU.
    pub fn on_cpu(net: M) -> Result<Self> {
        Self::new(net, Device::Cpu)
    }

    /// Loads a checkpoint written by `obm train`.
    pub fn from_checkpoint(weights: &Path) -> Result<Self> {
        let device = Device::Cpu;
        let (net, _varmap, _meta) = checkpoint::load(weights, &device)?;
        Self::new(net, device)
    }

    pub fn net(&self) -> &M {
        &self.net
    }
}

/// The whole memory of one session, as numbers (see [`Estimator::snapshot`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MemorySnapshot {
    /// Slot states, K x D, row-major.
    pub s: Vec<f32>,
    /// Soft counts, K.
    pub n: Vec<f32>,
    /// The slots' cloud memory, K x [`crate::shape::clouds::CLOUD_WIDTH`], row-major (empty in
    /// snapshots from before it).
    #[serde(default)]
    pub clouds: Vec<f32>,
    /// The slots' fine hits, K lists sorted by voxel (empty in snapshots from before them).
    #[serde(default)]
    pub hits: Vec<Vec<crate::shape::local::Hit>>,
    pub last: Option<Step>,
}

impl<M: SlotFilter> Estimator for LearnedEstimator<M> {
    /// One step; errors (bad input) leave the memory unchanged.
    fn observe(&mut self, obs: &Observation) -> Result<Step, EstimatorError> {
        let f = observation_features(obs, &self.net.dims())?;
        let encoded = self.net.encoder().encode_one(&f, &self.device)?;
        let (next, out) = self.net.step(&self.state, &encoded, None)?;
        let step = step_of(&out, 0)?;
        let features = out.slot_features.get(0)?.to_vec2::<f32>()?;
        // Nothing changes until every fallible part is done. No autograd history is kept across steps.
        self.state = M::detach(&next);
        self.features = features;
        self.clouds.update(obs, &step.attention, step.relevance);
        self.last = Some(step.clone());
        Ok(step)
    }

    fn check(&self, obs: &Observation) -> Result<(), EstimatorError> {
        observation_features(obs, &self.net.dims())?;
        Ok(())
    }

    fn name(&self) -> &str {
        M::KIND.name()
    }

    fn hypotheses(&self) -> &[Hypothesis] {
        self.last.as_ref().map(|s| s.hypotheses.as_slice()).unwrap_or(&[])
    }

    fn snapshot(&self) -> Result<Option<MemorySnapshot>, EstimatorError> {
        let Some((s, n)) = M::state_numbers(&self.state)? else { return Ok(None) };
        Ok(Some(MemorySnapshot {
            s,
            n,
            clouds: self.clouds.to_flat(),
            hits: self.clouds.hits().to_vec(),
            last: self.last.clone(),
        }))
    }

    fn restore(&mut self, snapshot: &MemorySnapshot) -> Result<(), EstimatorError> {
        let k = self.net.slots();
        // Snapshots from before the cloud memory have none: it starts empty again.
        let clouds = if snapshot.clouds.is_empty() {
            CloudMemory::new(k)
        } else {
            CloudMemory::from_flat(&snapshot.clouds, &snapshot.hits, k).ok_or_else(|| {
                EstimatorError::Snapshot(format!("the snapshot's cloud memory does not fit this model's {k} slots"))
            })?
        };
        self.state = self
            .net
            .state_from_numbers(&snapshot.s, &snapshot.n, &self.device)
            .map_err(|e| EstimatorError::Snapshot(e.to_string()))?;
        self.clouds = clouds;
        self.last = snapshot.last.clone();
        self.features.clear();
        Ok(())
    }

    fn shape_source(&self) -> Option<&dyn ShapeSource> {
        Some(self)
    }
}

impl<M: SlotFilter> ShapeSource for LearnedEstimator<M> {
    fn slot_feature_dim(&self) -> usize {
        self.net.slot_feature_dim()
    }

    /// The features after the last step; the cloud memory only from filters with slot attention (it
    /// stays at zero in the others).
    fn slot_readings(&self) -> Option<SlotReadings<'_>> {
        let last = self.last.as_ref()?;
        let attends = !last.attention.is_empty();
        Some(SlotReadings {
            features: (!self.features.is_empty()).then_some(self.features.as_slice())?,
            clouds: attends.then(|| self.clouds.slots()),
            hits: attends.then(|| self.clouds.hits()),
        })
    }
}

/// Session `b` of a batched step output as hypotheses.
pub fn step_of(out: &StepOutput, b: usize) -> candle_core::Result<Step> {
    let rows = |t: &Tensor| -> candle_core::Result<Vec<Vec<f64>>> {
        t.get(b)?.to_dtype(candle_core::DType::F64)?.to_vec2::<f64>()
    };
    let probs = |logits: &Tensor| -> candle_core::Result<Vec<Vec<f64>>> {
        if logits.dim(D::Minus1)? == 0 {
            return Ok(vec![Vec::new(); logits.dim(1)?]);
        }
        rows(&candle_nn::ops::softmax(logits, D::Minus1)?)
    };
    let table = probs(&out.table_logits)?;
    let class = probs(&out.class_logits)?;
    let offset = rows(&out.offset)?;
    let vec1 = |t: &Tensor| t.get(b)?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>();
    let optional = |t: &Option<Tensor>| t.as_ref().map(vec1).transpose().map(Option::unwrap_or_default);
    let confidence = vec1(&out.confidence)?;
    let hypotheses = (0..confidence.len())
        .map(|k| Hypothesis {
            slot: k,
            confidence: confidence[k],
            table_probs: table[k].clone(),
            offset: [offset[k][0], offset[k][1]],
            class_probs: class[k].clone(),
        })
        .collect();
    Ok(Step {
        hypotheses,
        attention_raw: optional(&out.attention_raw)?,
        attention: optional(&out.attention)?,
        relevance: vec1(&out.relevance)?[0],
    })
}

//! A learned model as an [`Estimator`]: one session's memory, stepped one observation at a time with the
//! same [`SlotFilter::step`] training uses (batch of one, no exploration noise, no autograd graph kept).
//! [`ObmEstimator`] is OBM-Net's, with the snapshots the server stores.

use std::path::Path;

use anyhow::Result;
use candle_core::{D, Device, Tensor};
use obm_world::Observation;

use super::{ObmNet, SlotFilter, SlotState, StepOutput, checkpoint};
use crate::estimator::{Estimator, Hypothesis, Step};
use crate::features::{FeatureError, observation_features};
use crate::shape::clouds::CloudMemory;

/// Cloning is cheap (the weights are shared; the memory is a few kilobytes), which lets a caller step
/// a copy and keep it only if everything went well.
#[derive(Clone)]
pub struct LearnedEstimator<M: SlotFilter> {
    net: M,
    state: M::State,
    device: Device,
    last: Option<Step>,
    /// The slots' features after the last step ([`Estimator::slot_features`]).
    features: Vec<Vec<f32>>,
    /// What each slot has seen of the clouds, by the filter's attention ([`Estimator::slot_clouds`];
    /// stays at zero, and is not offered, for filters without attention).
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

    /// Checks an observation against the model without changing the memory.
    pub fn check(&self, obs: &Observation) -> Result<(), FeatureError> {
        observation_features(obs, &self.net.dims()).map(|_| ())
    }

    /// One step; errors (bad input) leave the memory unchanged.
    pub fn try_observe(&mut self, obs: &Observation) -> Result<Step> {
        let f = observation_features(obs, &self.net.dims())?;
        let encoded = self.net.encoder().encode_one(&f, &self.device)?;
        let (next, out) = self.net.step(&self.state, &encoded, None)?;
        // Keep no autograd history across steps.
        self.state = M::detach(&next);
        let step = step_of(&out, 0)?;
        self.features = out.slot_features.get(0)?.to_vec2::<f32>()?;
        self.clouds.update(obs, &step.attention, step.relevance);
        self.last = Some(step.clone());
        Ok(step)
    }

    /// The hypotheses after the last observation (none before the first).
    pub fn hypotheses(&self) -> &[Hypothesis] {
        self.last.as_ref().map(|s| s.hypotheses.as_slice()).unwrap_or(&[])
    }
}

impl LearnedEstimator<ObmNet> {
    /// The memory as plain numbers (slot states, soft counts, the last step), to store and restore.
    pub fn snapshot(&self) -> Result<MemorySnapshot> {
        Ok(MemorySnapshot {
            s: self.state.s.flatten_all()?.to_vec1::<f32>()?,
            n: self.state.n.flatten_all()?.to_vec1::<f32>()?,
            clouds: self.clouds.to_flat(),
            hits: self.clouds.hits().to_vec(),
            last: self.last.clone(),
        })
    }

    /// Puts a memory saved by [`ObmEstimator::snapshot`] back, bit for bit.
    pub fn restore(&mut self, snapshot: &MemorySnapshot) -> Result<()> {
        let (k, d) = (self.net.config.slots, self.net.config.slot_dim);
        anyhow::ensure!(
            snapshot.s.len() == k * d && snapshot.n.len() == k,
            "the snapshot does not fit this model's {k} slots of width {d}"
        );
        // Snapshots from before the cloud memory have none: it starts empty again.
        let clouds = if snapshot.clouds.is_empty() {
            CloudMemory::new(k)
        } else {
            CloudMemory::from_flat(&snapshot.clouds, &snapshot.hits, k)
                .ok_or_else(|| anyhow::anyhow!("the snapshot's cloud memory does not fit this model's {k} slots"))?
        };
        self.state = SlotState {
            s: Tensor::from_slice(&snapshot.s, (1, k, d), &self.device)?,
            n: Tensor::from_slice(&snapshot.n, (1, k), &self.device)?,
        };
        self.clouds = clouds;
        self.last = snapshot.last.clone();
        self.features.clear();
        Ok(())
    }
}

/// The whole memory of one session, as numbers (see [`ObmEstimator::snapshot`]).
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
    fn observe(&mut self, obs: &Observation) -> Step {
        self.try_observe(obs).unwrap_or_else(|e| panic!("{} cannot take {obs:?}: {e}", M::KIND))
    }

    fn name(&self) -> &str {
        M::KIND.name()
    }

    fn slot_features(&self) -> Option<&[Vec<f32>]> {
        (!self.features.is_empty()).then_some(self.features.as_slice())
    }

    fn slot_feature_dim(&self) -> Option<usize> {
        Some(self.net.slot_feature_dim())
    }

    fn slot_clouds(&self) -> Option<&[Vec<f32>]> {
        self.last.as_ref().filter(|s| !s.attention.is_empty()).map(|_| self.clouds.slots())
    }

    fn slot_hits(&self) -> Option<&[Vec<crate::shape::local::Hit>]> {
        self.last.as_ref().filter(|s| !s.attention.is_empty()).map(|_| self.clouds.hits())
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

//! OBM-Net as an [`Estimator`]: one session's memory, stepped one observation at a time with the same
//! [`ObmNet::step`] training uses (batch of one, no exploration noise, no autograd graph kept).

use std::path::Path;

use anyhow::Result;
use candle_core::{D, Device, Tensor};
use obm_world::Observation;

use super::{EncodedStep, ObmNet, SlotState, StepOutput, checkpoint};
use crate::estimator::{Estimator, Hypothesis, Step};
use crate::features::{FeatureError, observation_features};

/// Cloning is cheap (the weights are shared; the memory is a few kilobytes), which lets a caller step
/// a copy and keep it only if everything went well.
#[derive(Clone)]
pub struct ObmEstimator {
    net: ObmNet,
    state: SlotState,
    device: Device,
    last: Option<Step>,
}

impl ObmEstimator {
    pub fn new(net: ObmNet, device: Device) -> Result<Self> {
        let state = net.initial_state(1)?;
        Ok(ObmEstimator { net, state, device, last: None })
    }

    /// A fresh memory over `net` on the CPU.
    pub fn on_cpu(net: ObmNet) -> Result<Self> {
        Self::new(net, Device::Cpu)
    }

    /// Loads a checkpoint written by `obm train`.
    pub fn from_checkpoint(weights: &Path) -> Result<Self> {
        let device = Device::Cpu;
        let (net, _varmap, _meta) = checkpoint::load(weights, &device)?;
        Self::new(net, device)
    }

    pub fn net(&self) -> &ObmNet {
        &self.net
    }

    /// Checks an observation against the model without changing the memory.
    pub fn check(&self, obs: &Observation) -> Result<(), FeatureError> {
        observation_features(obs, &self.net.config.dims).map(|_| ())
    }

    /// One step; errors (bad input) leave the memory unchanged.
    pub fn try_observe(&mut self, obs: &Observation) -> Result<Step> {
        let dims = self.net.config.dims;
        let f = observation_features(obs, &dims)?;
        let e = if dims.is_vector() {
            self.net.encode_vectors(&Tensor::from_slice(&f.value, (1, dims.vector), &self.device)?)?
        } else {
            let table = Tensor::from_slice(&f.table, (1, dims.tables), &self.device)?;
            let offset = Tensor::from_slice(&f.offset, (1, 2), &self.device)?;
            let clouds = usize::from(f.valid > 0.0);
            let cloud = &f.points[..clouds * dims.points * 3];
            let points = Tensor::from_slice(cloud, (clouds * dims.points, 3), &self.device)?;
            let placement = Tensor::ones((1, clouds), candle_core::DType::F32, &self.device)?;
            self.net.encode(&table, &offset, &points, &placement)?
        };
        let valid = Tensor::from_slice(&[f.valid], (1, 1), &self.device)?;
        let (next, out) = self.net.step(&self.state, &EncodedStep { e, valid }, None)?;
        // Keep no autograd history across steps.
        self.state = SlotState { s: next.s.detach(), n: next.n.detach() };
        let step = step_of(&out, 0)?;
        self.last = Some(step.clone());
        Ok(step)
    }

    /// The memory as plain numbers (slot states, soft counts, the last step), to store and restore.
    pub fn snapshot(&self) -> Result<MemorySnapshot> {
        Ok(MemorySnapshot {
            s: self.state.s.flatten_all()?.to_vec1::<f32>()?,
            n: self.state.n.flatten_all()?.to_vec1::<f32>()?,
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
        self.state = SlotState {
            s: Tensor::from_slice(&snapshot.s, (1, k, d), &self.device)?,
            n: Tensor::from_slice(&snapshot.n, (1, k), &self.device)?,
        };
        self.last = snapshot.last.clone();
        Ok(())
    }

    /// The hypotheses after the last observation (none before the first).
    pub fn hypotheses(&self) -> &[Hypothesis] {
        self.last.as_ref().map(|s| s.hypotheses.as_slice()).unwrap_or(&[])
    }
}

/// The whole memory of one session, as numbers (see [`ObmEstimator::snapshot`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MemorySnapshot {
    /// Slot states, K x D, row-major.
    pub s: Vec<f32>,
    /// Soft counts, K.
    pub n: Vec<f32>,
    pub last: Option<Step>,
}

impl Estimator for ObmEstimator {
    fn observe(&mut self, obs: &Observation) -> Step {
        self.try_observe(obs).unwrap_or_else(|e| panic!("OBM-Net cannot take {obs:?}: {e}"))
    }

    fn name(&self) -> &str {
        "obm"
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
        attention_raw: vec1(&out.attention_raw)?,
        attention: vec1(&out.attention)?,
        relevance: vec1(&out.relevance)?[0],
    })
}

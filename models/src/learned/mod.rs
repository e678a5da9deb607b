//! The learned slot filters, one model a file: OBM-Net ([`obm_net`]) and the paper's learned
//! baselines, an [`lstm`] and an online [`set_transformer`]. All three read observations through the
//! same [`ObservationEncoder`], emit the same [`StepOutput`] (K slots with table, offset, class and a
//! confidence that sums to 1), and differ only in their recurrent step, behind [`SlotFilter`]. Beside
//! them, what the family shares: the [`loss`]es, the training loop ([`train`]) on a [`task`], the
//! [`validation`], the [`checkpoint`]s, and the [`estimator`] that steps one session for inference.
//! [`LearnedNet`] is the one place a model kind is dispatched to its type.

pub mod checkpoint;
pub mod encoder;
pub mod estimator;
pub mod loss;
pub mod lstm;
pub mod obm_net;
pub mod set_transformer;
pub mod task;
pub mod train;
pub mod validation;

use std::fmt;
use std::path::Path;

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};
use obm_world::episode::Episode;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use encoder::{DetectionPlace, EncodedStep, INPUT_SCALE, Mlp2, ObservationEncoder};
pub use estimator::{LearnedEstimator, MemorySnapshot, ObmEstimator};
pub use lstm::{LstmConfig, LstmNet};
pub use obm_net::{ObmConfig, ObmNet, SlotState};
pub use set_transformer::{SetTransformerConfig, SetTransformerNet};
pub use task::TrainTask;
pub use validation::{Validation, validate, validation_episodes};

use crate::estimator::Estimator;
use crate::features::{EpisodeBatch, FeatureDims};

/// What one step produced, per session and slot.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// [B, K, tables]
    pub table_logits: Tensor,
    /// [B, K, 2], in metres (table frame).
    pub offset: Tensor,
    /// [B, K, classes]
    pub class_logits: Tensor,
    /// [B, K], sums to 1 over K.
    pub confidence: Tensor,
    /// [B, K] before suppression (OBM-Net only: the baselines have no slot attention).
    pub attention_raw: Option<Tensor>,
    /// [B, K] after suppression (OBM-Net only).
    pub attention: Option<Tensor>,
    /// [B, 1]: how much the observation changed the memory (the baselines: 1 for a detection, 0 for an
    /// empty look, as they have no gate).
    pub relevance: Tensor,
    /// [B, K, F]: what each slot's outputs were decoded from, the hypothesis state the shape head
    /// ([`crate::shape`]) is conditioned on (F = [`SlotFilter::slot_feature_dim`]).
    pub slot_features: Tensor,
}

/// A learned filter over K slots: one recurrent step, batched for training (autograd) and used with a
/// batch of one for inference, with no second copy of the math.
pub trait SlotFilter: Clone + Send + Sync + 'static {
    type Config: FilterConfig + Copy + PartialEq + fmt::Debug + Serialize + DeserializeOwned;
    /// The recurrent memory of a batch of sessions.
    type State: Clone + Send;
    /// The model's kind.
    const KIND: LearnedKind;

    fn new(config: Self::Config, vb: VarBuilder) -> Result<Self>;
    fn config(&self) -> &Self::Config;
    fn dims(&self) -> FeatureDims {
        self.config().dims()
    }
    fn slots(&self) -> usize {
        self.config().slots()
    }
    fn encoder(&self) -> &ObservationEncoder;
    /// The width F of [`StepOutput::slot_features`].
    fn slot_feature_dim(&self) -> usize;
    /// The memory before any observation, for `batch` sessions.
    fn initial_state(&self, batch: usize) -> Result<Self::State>;
    /// One step for a batch of sessions. `gumbel` [B, K] is exploration noise for models that attend
    /// over slots (ignored by the others). Returns the memory for the next step and this step's outputs.
    fn step(
        &self,
        state: &Self::State,
        obs: &EncodedStep,
        gumbel: Option<&Tensor>,
    ) -> Result<(Self::State, StepOutput)>;
    /// The state without its autograd history (inference keeps no graph across steps).
    fn detach(state: &Self::State) -> Self::State;

    /// One session's state as plain numbers (slot states K x D row-major, soft counts K), for
    /// snapshots; `None` for a filter that keeps none (a restart replays its whole log).
    fn state_numbers(_state: &Self::State) -> Result<Option<(Vec<f32>, Vec<f32>)>> {
        Ok(None)
    }

    /// The state of one session from [`SlotFilter::state_numbers`].
    fn state_from_numbers(&self, _s: &[f32], _n: &[f32], _device: &Device) -> Result<Self::State> {
        Err(candle_core::Error::Msg(format!("{} keeps no snapshots", Self::KIND.title())))
    }

    /// Runs the filter over whole episodes. `gumbel(t)` gives the noise of step `t`, if any.
    fn unroll(&self, batch: &BatchTensors, mut gumbel: impl FnMut(usize) -> Option<Tensor>) -> Result<Vec<StepOutput>> {
        let mut state = self.initial_state(batch.batch)?;
        let mut outputs = Vec::with_capacity(batch.steps);
        for (t, obs) in self.encoder().encode_batch(batch)?.iter().enumerate() {
            let noise = gumbel(t);
            let (next, out) = self.step(&state, obs, noise.as_ref())?;
            outputs.push(out);
            state = next;
        }
        Ok(outputs)
    }
}

/// What every filter's architecture says: the task's shapes and the number of slots.
pub trait FilterConfig {
    fn dims(&self) -> FeatureDims;
    fn slots(&self) -> usize;
}

/// Implements [`FilterConfig`] for configs with `dims` and `slots` fields.
macro_rules! filter_config {
    ($($config:ty),+) => {$(
        impl FilterConfig for $config {
            fn dims(&self) -> FeatureDims {
                self.dims
            }
            fn slots(&self) -> usize {
                self.slots
            }
        }
    )+};
}

filter_config!(ObmConfig, LstmConfig, SetTransformerConfig);

/// The learned models by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearnedKind {
    Obm,
    Lstm,
    SetTransformer,
}

obm_world::named_enum!(LearnedKind, "learned model", {
    Obm => "obm",
    Lstm => "lstm",
    SetTransformer => "set-transformer",
});

impl LearnedKind {
    /// The model's name in prose: "OBM-Net", "LSTM", "Set Transformer".
    pub fn title(self) -> &'static str {
        match self {
            LearnedKind::Obm => "OBM-Net",
            LearnedKind::Lstm => "LSTM",
            LearnedKind::SetTransformer => "Set Transformer",
        }
    }

    /// Whether the model attends over its slots ([`StepOutput::attention`]): what the slots' cloud
    /// memory (`crate::shape::clouds`) is gathered with.
    pub fn has_slot_attention(self) -> bool {
        self == LearnedKind::Obm
    }

    /// The name of this model's weights for a task: OBM-Net's are the task's (`household-a`), the
    /// baselines' carry their name in front (`lstm-household-a`).
    pub fn weights_name(self, task_weights: &str) -> String {
        match self {
            LearnedKind::Obm => task_weights.to_string(),
            other => format!("{}-{task_weights}", other.name()),
        }
    }

    /// This model's default architecture for a task's dimensions.
    pub fn default_config(self, dims: FeatureDims) -> LearnedConfig {
        match self {
            LearnedKind::Obm => LearnedConfig::Obm(ObmConfig { dims, ..ObmConfig::default() }),
            LearnedKind::Lstm => LearnedConfig::Lstm(LstmConfig { dims, ..LstmConfig::default() }),
            LearnedKind::SetTransformer => {
                LearnedConfig::SetTransformer(SetTransformerConfig { dims, ..SetTransformerConfig::default() })
            }
        }
    }
}

/// The loaded weights of any learned filter: the one place a [`LearnedKind`] becomes its type. Every
/// other use of a learned model (evaluation, shapes, the server) goes through [`LearnedNet::with`] or
/// the estimator it builds. Cloning shares the weights.
#[derive(Debug, Clone)]
pub enum LearnedNet {
    Obm(ObmNet),
    Lstm(LstmNet),
    SetTransformer(SetTransformerNet),
}

/// A computation over any filter type (a closure generic over the filter, which Rust closures cannot
/// be): what [`LearnedNet::with`] hands the loaded filter to.
pub trait FilterFn<R> {
    fn call<M: SlotFilter>(self, net: &M) -> R;
}

impl LearnedNet {
    /// Loads a `kind` checkpoint written by `obm train` (its architecture from the JSON beside it).
    pub fn load(kind: LearnedKind, weights: &Path) -> crate::Result<LearnedNet> {
        fn read<M: SlotFilter>(weights: &Path) -> crate::Result<M> {
            let (net, _, _) = checkpoint::load::<M>(weights, &Device::Cpu).map_err(|e| {
                crate::Error::Checkpoint(format!("cannot load {} from {}: {e}", M::KIND.title(), weights.display()))
            })?;
            Ok(net)
        }
        Ok(match kind {
            LearnedKind::Obm => LearnedNet::Obm(read(weights)?),
            LearnedKind::Lstm => LearnedNet::Lstm(read(weights)?),
            LearnedKind::SetTransformer => LearnedNet::SetTransformer(read(weights)?),
        })
    }

    /// Hands the filter, as its own type, to `f`.
    pub fn with<R>(&self, f: impl FilterFn<R>) -> R {
        match self {
            LearnedNet::Obm(net) => f.call(net),
            LearnedNet::Lstm(net) => f.call(net),
            LearnedNet::SetTransformer(net) => f.call(net),
        }
    }

    pub fn kind(&self) -> LearnedKind {
        struct Kind;
        impl FilterFn<LearnedKind> for Kind {
            fn call<M: SlotFilter>(self, _: &M) -> LearnedKind {
                M::KIND
            }
        }
        self.with(Kind)
    }

    pub fn dims(&self) -> FeatureDims {
        struct Dims;
        impl FilterFn<FeatureDims> for Dims {
            fn call<M: SlotFilter>(self, net: &M) -> FeatureDims {
                net.dims()
            }
        }
        self.with(Dims)
    }

    /// A fresh memory (one session) over these weights, on the CPU.
    pub fn estimator(&self) -> crate::Result<Box<dyn Estimator>> {
        struct Fresh;
        impl FilterFn<crate::Result<Box<dyn Estimator>>> for Fresh {
            fn call<M: SlotFilter>(self, net: &M) -> crate::Result<Box<dyn Estimator>> {
                Ok(Box::new(LearnedEstimator::on_cpu(net.clone())?))
            }
        }
        self.with(Fresh)
    }

    /// [`validate`] of these weights on `episodes`.
    pub fn validate(&self, task: &TrainTask, episodes: &[Episode]) -> crate::Result<Validation> {
        struct Validate<'a>(&'a TrainTask, &'a [Episode]);
        impl FilterFn<crate::Result<Validation>> for Validate<'_> {
            fn call<M: SlotFilter>(self, net: &M) -> crate::Result<Validation> {
                validate(net, self.0, self.1, &Device::Cpu)
            }
        }
        self.with(Validate(task, episodes))
    }
}

/// The architecture of any learned model (what a training run builds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearnedConfig {
    Obm(ObmConfig),
    Lstm(LstmConfig),
    SetTransformer(SetTransformerConfig),
}

impl LearnedConfig {
    pub fn kind(&self) -> LearnedKind {
        match self {
            LearnedConfig::Obm(_) => LearnedKind::Obm,
            LearnedConfig::Lstm(_) => LearnedKind::Lstm,
            LearnedConfig::SetTransformer(_) => LearnedKind::SetTransformer,
        }
    }

    fn as_filter_config(&self) -> &dyn FilterConfig {
        match self {
            LearnedConfig::Obm(c) => c,
            LearnedConfig::Lstm(c) => c,
            LearnedConfig::SetTransformer(c) => c,
        }
    }

    pub fn dims(&self) -> FeatureDims {
        self.as_filter_config().dims()
    }

    pub fn slots(&self) -> usize {
        self.as_filter_config().slots()
    }
}

/// The per-slot outputs every model decodes, from rows [B * K, tables + 2 + classes]:
/// (table logits [B, K, tables], offset [B, K, 2] in metres, class logits [B, K, classes]).
pub fn split_slot_outputs(y: &Tensor, b: usize, k: usize, dims: FeatureDims) -> Result<(Tensor, Tensor, Tensor)> {
    let table_logits = y.narrow(1, 0, dims.tables)?.reshape((b, k, dims.tables))?;
    // Household offsets are centimetres (scaled like the inputs); vector tasks' points are ~1.
    let position_scale = if dims.is_vector() { 1.0 } else { INPUT_SCALE };
    let offset = (y.narrow(1, dims.tables, 2)? / position_scale)?.reshape((b, k, 2))?;
    let class_logits = y.narrow(1, dims.tables + 2, dims.classes)?.reshape((b, k, dims.classes))?;
    Ok((table_logits, offset, class_logits))
}

/// A slot's feature for the shape head: its state [B, K, D] and its decoded class distribution
/// [B, K, classes] side by side (the class is what shapes depend on most; the head need not
/// re-learn the decoder to find it).
pub fn state_and_class(state: &Tensor, class_logits: &Tensor) -> Result<Tensor> {
    if class_logits.dim(candle_core::D::Minus1)? == 0 {
        return Ok(state.clone());
    }
    Tensor::cat(&[state, &candle_nn::ops::softmax(class_logits, candle_core::D::Minus1)?], 2)
}

/// The width of one slot's decoded outputs (table logits, offset, class logits).
pub fn slot_output_width(dims: FeatureDims) -> usize {
    dims.tables + 2 + dims.classes
}

/// An [`EpisodeBatch`] as tensors on a device.
pub struct BatchTensors {
    pub batch: usize,
    pub steps: usize,
    /// [B*T, tables], [B*T, 2], [B*T*P, 3], [B, T]
    pub obs_table: Tensor,
    pub obs_offset: Tensor,
    pub obs_points: Tensor,
    pub obs_valid: Tensor,
    /// [B*T, clouds]: which cloud belongs to which observation.
    pub placement: Tensor,
    /// [B*T, vector]: values of vector observations.
    pub obs_value: Tensor,
    /// [B, T, J, tables], [B, T, J, 2], [B, T, J, classes], [B, T, J]
    pub truth_table: Tensor,
    pub truth_offset: Tensor,
    pub truth_class: Tensor,
    pub truth_mask: Tensor,
    /// [B, T, classes]: the observed object's class, one-hot (zeros without one).
    pub obs_class: Tensor,
    /// The true object of each (b, t) observation, batch-major (see [`EpisodeBatch::observed`]).
    pub observed: Vec<Option<u32>>,
}

impl BatchTensors {
    pub fn new(b: &EpisodeBatch, device: &Device) -> Result<Self> {
        let (n, t, d) = (b.batch, b.steps, b.dims);
        let j = d.objects;
        let v = |data: &[f32], shape: &[usize]| Tensor::from_slice(data, shape, device);
        let clouds = b.cloud_index.len();
        let mut placement = vec![0f32; n * t * clouds];
        for (c, &i) in b.cloud_index.iter().enumerate() {
            placement[i * clouds + c] = 1.0;
        }
        Ok(BatchTensors {
            batch: n,
            steps: t,
            obs_table: v(&b.obs_table, &[n * t, d.tables])?,
            obs_offset: v(&b.obs_offset, &[n * t, 2])?,
            obs_points: v(&b.obs_points, &[clouds * d.points, 3])?,
            obs_valid: v(&b.obs_valid, &[n, t])?,
            placement: v(&placement, &[n * t, clouds])?,
            obs_value: v(&b.obs_value, &[n * t, d.vector])?,
            truth_table: v(&b.truth_table, &[n, t, j, d.tables])?,
            truth_offset: v(&b.truth_offset, &[n, t, j, 2])?,
            truth_class: v(&b.truth_class, &[n, t, j, d.classes])?,
            truth_mask: v(&b.truth_mask, &[n, t, j])?,
            obs_class: v(&b.obs_class, &[n, t, d.classes])?,
            observed: b.observed.clone(),
        })
    }
}

/// The number of scalar parameters in a VarMap.
pub fn parameter_count(varmap: &VarMap) -> usize {
    varmap.all_vars().iter().map(|v| v.elem_count()).sum()
}

/// Builds a model with its variables initialised from `seed` (candle's CPU RNG cannot be seeded).
pub fn build<M: SlotFilter>(config: M::Config, seed: u64, device: &Device) -> Result<(M, VarMap)> {
    let varmap = VarMap::new();
    let net = M::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    checkpoint::seeded_init(&varmap, seed)?;
    Ok((net, varmap))
}

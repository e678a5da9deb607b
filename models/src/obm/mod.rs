//! OBM-Net (Du, Lozano-Perez, Kaelbling 2022) in candle: a learned data-association filter with K slots.
//!
//! One recurrent step, exactly as SPEC.md gives it:
//! 1. `e = encode(z)`: a shared per-point MLP with max pooling over the cloud, joined by the table one-hot
//!    and the offset, then two dense layers;
//! 2. `w = softmax_k(attend(s_k, 1/(1+n_k), e))`, `a = suppress(w)`: the top-M weights, renormalised;
//! 3. `u_k = update(s_k, 1/(1+n_k), e)`;
//! 4. `r = sigmoid(NN2(mean_k NN1(s_k, 1/(1+n_k), e)))`, forced to 0 for empty looks (they carry no
//!    object, only the passage of time);
//! 5. `s_k <- (1 - r a_k) s_k + r a_k u_k`, `n_k += a_k`, `c = n / sum n`;
//! 6. `y_k = decode(s_k)`: table logits, offset, class logits;
//! 7. `s_k <- GRU(s_k)`: the learned transition to the next step.
//!
//! [`ObmNet::step`] is the only implementation of the math: training unrolls it over a batch with
//! autograd ([`ObmNet::unroll`]), inference calls it for one session ([`ObmEstimator`]).
//! VarBuilder paths mirror the modules: `point_mlp.l1`, `encoder.l2`, `attend.l1`, `transition`, ...

pub mod checkpoint;
pub mod estimator;
pub mod loss;
pub mod train;

use candle_core::{D, DType, Device, Result, Tensor};
use candle_nn::rnn::{GRU, GRUConfig, GRUState, RNN};
use candle_nn::{Linear, Module, VarBuilder};
use serde::{Deserialize, Serialize};

pub use estimator::ObmEstimator;

use crate::features::{EpisodeBatch, FeatureDims};

/// The architecture; defaults give about 50,000 parameters, as the paper's models.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObmConfig {
    /// K: memory slots.
    pub slots: usize,
    /// M: attention weights kept by suppression (the paper leaves it open; 3 trains reliably).
    pub top_m: usize,
    /// Width of a slot's state.
    pub slot_dim: usize,
    /// Width of the observation encoding.
    pub hidden: usize,
    /// Widths of the per-point MLP.
    pub point_hidden: [usize; 2],
    /// Width of the relevance network.
    pub relevance_hidden: usize,
    pub dims: FeatureDims,
    /// Soft count every slot starts with.
    pub initial_count: f64,
}

impl Default for ObmConfig {
    fn default() -> Self {
        ObmConfig {
            slots: 10,
            top_m: 3,
            slot_dim: 48,
            hidden: 64,
            point_hidden: [32, 64],
            relevance_hidden: 32,
            dims: FeatureDims::default(),
            initial_count: 0.01,
        }
    }
}

/// Offsets and point coordinates are a few centimetres; the network sees them scaled by this.
const INPUT_SCALE: f64 = 10.0;

/// Two dense layers with a ReLU between (and optionally after).
#[derive(Debug, Clone)]
struct Mlp2 {
    l1: Linear,
    l2: Linear,
    relu_out: bool,
}

impl Mlp2 {
    fn new(input: usize, hidden: usize, out: usize, relu_out: bool, vb: VarBuilder) -> Result<Self> {
        Ok(Mlp2 {
            l1: candle_nn::linear(input, hidden, vb.pp("l1"))?,
            l2: candle_nn::linear(hidden, out, vb.pp("l2"))?,
            relu_out,
        })
    }

    /// `x` must be 2-D and contiguous (see PITFALLS.md: broadcast inputs make Linear slow).
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.l2.forward(&self.l1.forward(x)?.relu()?)?;
        if self.relu_out { h.relu() } else { Ok(h) }
    }
}

/// The memory of a batch of sessions: slot states `s` [B, K, D] and soft counts `n` [B, K].
#[derive(Debug, Clone)]
pub struct SlotState {
    pub s: Tensor,
    pub n: Tensor,
}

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
    /// [B, K] before suppression.
    pub attention_raw: Tensor,
    /// [B, K] after suppression.
    pub attention: Tensor,
    /// [B, 1]
    pub relevance: Tensor,
}

/// The encoded observations of a batch: `e` [B, H] and validity [B, 1] per step.
pub struct EncodedStep {
    pub e: Tensor,
    pub valid: Tensor,
}

#[derive(Debug, Clone)]
pub struct ObmNet {
    pub config: ObmConfig,
    /// The per-point MLP of household clouds (vector tasks have none).
    point_mlp: Option<Mlp2>,
    encoder: Mlp2,
    attend: Mlp2,
    update: Mlp2,
    relevance_in: Mlp2,
    relevance_out: Mlp2,
    decoder: Mlp2,
    transition: GRU,
    init_slots: Tensor,
}

impl ObmNet {
    pub fn new(config: ObmConfig, vb: VarBuilder) -> Result<Self> {
        let c = &config;
        let d = c.dims;
        let slot_in = c.slot_dim + 1 + c.hidden;
        let (point_mlp, encoder_in) = if d.is_vector() {
            (None, d.vector)
        } else {
            let mlp = Mlp2::new(3, c.point_hidden[0], c.point_hidden[1], true, vb.pp("point_mlp"))?;
            (Some(mlp), c.point_hidden[1] + d.tables + 2)
        };
        Ok(ObmNet {
            point_mlp,
            encoder: Mlp2::new(encoder_in, c.hidden, c.hidden, true, vb.pp("encoder"))?,
            attend: Mlp2::new(slot_in, c.slot_dim, 1, false, vb.pp("attend"))?,
            update: Mlp2::new(slot_in, c.slot_dim, c.slot_dim, false, vb.pp("update"))?,
            relevance_in: Mlp2::new(slot_in, c.relevance_hidden, c.relevance_hidden, true, vb.pp("relevance_in"))?,
            relevance_out: Mlp2::new(c.relevance_hidden, c.relevance_hidden, 1, false, vb.pp("relevance_out"))?,
            decoder: Mlp2::new(c.slot_dim, c.slot_dim, d.tables + 2 + d.classes, false, vb.pp("decoder"))?,
            transition: candle_nn::rnn::gru(c.slot_dim, c.slot_dim, GRUConfig::default(), vb.pp("transition"))?,
            init_slots: vb.get_with_hints(
                (c.slots, c.slot_dim),
                "slots.init",
                candle_nn::Init::Randn { mean: 0.0, stdev: 0.1 },
            )?,
            config,
        })
    }

    /// Encodes `n` household observations: table one-hots [n, tables], offsets [n, 2], and the clouds of
    /// the `m` non-empty ones [m * points, 3] with `placement` [n, m] (row i has a 1 at its cloud, empty
    /// looks have none). Returns [n, H].
    pub fn encode(&self, table: &Tensor, offset: &Tensor, points: &Tensor, placement: &Tensor) -> Result<Tensor> {
        let point_mlp = self.point_mlp.as_ref().expect("a household model encodes clouds");
        let n = table.dim(0)?;
        let (m, p, f) = (placement.dim(1)?, self.config.dims.points, self.config.point_hidden[1]);
        let pooled = if m == 0 {
            Tensor::zeros((n, f), table.dtype(), table.device())?
        } else {
            let per_point = point_mlp.forward(&(points * INPUT_SCALE)?)?; // [m * P, F]
            // Max-pool over each cloud; the reduction runs over the last dimension (fast in candle).
            let pooled = per_point.reshape((m, p, f))?.transpose(1, 2)?.contiguous()?.max(D::Minus1)?;
            placement.matmul(&pooled)?
        };
        let x = Tensor::cat(&[pooled, table.clone(), (offset * INPUT_SCALE)?], 1)?.contiguous()?;
        self.encoder.forward(&x)
    }

    /// Encodes `n` vector observations [n, vector] (clustering, tracking). Returns [n, H].
    pub fn encode_vectors(&self, value: &Tensor) -> Result<Tensor> {
        self.encoder.forward(&value.contiguous()?)
    }

    /// The memory before any observation, for `batch` sessions.
    pub fn initial_state(&self, batch: usize) -> Result<SlotState> {
        let (k, d) = (self.config.slots, self.config.slot_dim);
        let s = self.init_slots.unsqueeze(0)?.broadcast_as((batch, k, d))?.contiguous()?;
        let n = Tensor::full(self.config.initial_count as f32, (batch, k), self.init_slots.device())?;
        Ok(SlotState { s, n })
    }

    /// One step of the filter for a batch of sessions. `gumbel` [B, K] is added to the attention logits
    /// (exploration noise during training; `None` at inference). Returns the memory for the next step
    /// (after the transition) and the outputs of this one.
    pub fn step(
        &self,
        state: &SlotState,
        obs: &EncodedStep,
        gumbel: Option<&Tensor>,
    ) -> Result<(SlotState, StepOutput)> {
        let c = &self.config;
        let (b, k, d) = state.s.dims3()?;
        let h = obs.e.dim(1)?;
        let inv_n = (state.n.affine(1.0, 1.0)?.recip()?).unsqueeze(2)?; // [B, K, 1]
        let e = obs.e.unsqueeze(1)?.broadcast_as((b, k, h))?;
        let x = Tensor::cat(&[state.s.clone(), inv_n, e.contiguous()?], 2)?.reshape((b * k, d + 1 + h))?;

        let mut logits = self.attend.forward(&x)?.reshape((b, k))?;
        if let Some(g) = gumbel {
            logits = (logits + g)?;
        }
        let attention_raw = candle_nn::ops::softmax(&logits, D::Minus1)?;
        let attention = suppress(&attention_raw, c.top_m.min(k))?;

        let u = self.update.forward(&x)?.reshape((b, k, d))?;
        let rel_hidden = self.relevance_in.forward(&x)?.reshape((b, k, c.relevance_hidden))?.mean(1)?;
        let relevance = (candle_nn::ops::sigmoid(&self.relevance_out.forward(&rel_hidden)?)? * &obs.valid)?; // [B, 1]

        let ra = attention.broadcast_mul(&relevance)?.unsqueeze(2)?; // [B, K, 1]
        let s = (&state.s + ra.broadcast_mul(&(u - &state.s)?)?)?;
        let n = (&state.n + attention.broadcast_mul(&obs.valid)?)?;
        let confidence = n.broadcast_div(&n.sum_keepdim(1)?)?;

        let flat = s.reshape((b * k, d))?;
        let y = self.decoder.forward(&flat)?;
        let dims = c.dims;
        let table_logits = y.narrow(1, 0, dims.tables)?.reshape((b, k, dims.tables))?;
        // Household offsets are centimetres (scaled like the inputs); vector tasks' points are ~1.
        let position_scale = if dims.is_vector() { 1.0 } else { INPUT_SCALE };
        let offset = (y.narrow(1, dims.tables, 2)? / position_scale)?.reshape((b, k, 2))?;
        let class_logits = y.narrow(1, dims.tables + 2, dims.classes)?.reshape((b, k, dims.classes))?;

        let next = self.transition.step(&flat, &GRUState { h: flat.clone() })?.h.reshape((b, k, d))?;
        let out = StepOutput { table_logits, offset, class_logits, confidence, attention_raw, attention, relevance };
        Ok((SlotState { s: next, n }, out))
    }

    /// Encodes every observation of a batch at once: [B, T] steps of [B, H] encodings.
    pub fn encode_batch(&self, batch: &BatchTensors) -> Result<Vec<EncodedStep>> {
        let (b, t) = (batch.batch, batch.steps);
        let e = if self.config.dims.is_vector() {
            self.encode_vectors(&batch.obs_value)?
        } else {
            self.encode(&batch.obs_table, &batch.obs_offset, &batch.obs_points, &batch.placement)?
        }
        .reshape((b, t, ()))?;
        (0..t)
            .map(|i| {
                Ok(EncodedStep {
                    e: e.narrow(1, i, 1)?.squeeze(1)?.contiguous()?,
                    valid: batch.obs_valid.narrow(1, i, 1)?.contiguous()?,
                })
            })
            .collect()
    }

    /// Runs the filter over whole episodes. `gumbel(t)` gives the noise of step `t`, if any.
    pub fn unroll(
        &self,
        batch: &BatchTensors,
        mut gumbel: impl FnMut(usize) -> Option<Tensor>,
    ) -> Result<Vec<StepOutput>> {
        let mut state = self.initial_state(batch.batch)?;
        let mut outputs = Vec::with_capacity(batch.steps);
        for (t, obs) in self.encode_batch(batch)?.iter().enumerate() {
            let noise = gumbel(t);
            let (next, out) = self.step(&state, obs, noise.as_ref())?;
            outputs.push(out);
            state = next;
        }
        Ok(outputs)
    }
}

/// Keeps the `m` largest weights of each row, zeroes the rest and renormalises.
pub fn suppress(w: &Tensor, m: usize) -> Result<Tensor> {
    // No top-k in candle: sort, read the m-th largest value, mask everything below it.
    let order = w.arg_sort_last_dim(false)?;
    let threshold = w.gather(&order.narrow(D::Minus1, m - 1, 1)?.contiguous()?, D::Minus1)?.detach();
    let mask = w.broadcast_ge(&threshold)?.to_dtype(w.dtype())?;
    let kept = (w * mask)?;
    kept.broadcast_div(&kept.sum_keepdim(D::Minus1)?)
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
        })
    }
}

/// The number of scalar parameters in a VarMap.
pub fn parameter_count(varmap: &candle_nn::VarMap) -> usize {
    varmap.all_vars().iter().map(|v| v.elem_count()).sum()
}

/// Builds a model with its variables initialised from `seed` (candle's CPU RNG cannot be seeded).
pub fn build(config: ObmConfig, seed: u64, device: &Device) -> Result<(ObmNet, candle_nn::VarMap)> {
    let varmap = candle_nn::VarMap::new();
    let net = ObmNet::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    checkpoint::seeded_init(&varmap, seed)?;
    Ok((net, varmap))
}

//! OBM-Net (Du, Lozano-Perez, Kaelbling 2022) in candle: a learned data-association filter with K slots.
//!
//! One recurrent step, exactly as the paper gives it:
//! 1. `e = encode(z)`: a shared per-point MLP with max pooling over the cloud, joined by the table one-hot
//!    and the offset, then two dense layers;
//! 2. `w = softmax_k(attend(s_k, 1/(1+n_k), e))`, `a = suppress(w)`: the top-M weights, renormalised
//!    (optionally plus a learnt term in how well each slot's decoded belief explains the detection:
//!    [`ObmConfig::attend_geometry`]);
//! 3. `u_k = update(s_k, 1/(1+n_k), e)` (optionally through tanh: [`ObmConfig::bounded_update`]);
//! 4. `r = sigmoid(NN2(mean_k NN1(s_k, 1/(1+n_k), e)))`, forced to 0 for empty looks (they carry no
//!    object, only the passage of time);
//! 5. `s_k <- (1 - r a_k) s_k + r a_k u_k`, `n_k += a_k`, `c = n / sum n`;
//! 6. `y_k = decode(s_k)`: table logits, offset, class logits;
//! 7. `s_k <- GRU(s_k)`: the learned transition to the next step.
//!
//! `ObmNet::step` ([`SlotFilter::step`]) is the only implementation of the math: training unrolls it
//! over a batch with autograd ([`SlotFilter::unroll`]), inference calls it for one session
//! ([`super::ObmEstimator`]).
//! VarBuilder paths mirror the modules: `point_mlp.l1`, `encoder.l2`, `attend.l1`, `transition`, ...

use candle_core::{D, Device, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use super::{
    DetectionPlace, EncodedStep, LearnedKind, Mlp2, ObservationEncoder, SlotFilter, StepOutput, slot_output_width,
    split_slot_outputs, state_and_class,
};
use crate::features::FeatureDims;
use crate::nn::{Dense, Gru, repeat_middle};

/// The architecture; defaults give about 50,000 parameters, as the paper's models.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// `u_k = tanh(update(...))` instead of the linear output: with the convex update of step 5 and the
    /// GRU, slot states then stay in [-1, 1]. Unbounded, they reach 20-55 in the shipped household
    /// weights, and the gradients through the recurrence explode (norms up to 10^5 before clipping).
    /// On in the shipped household checkpoints; `obm train --bounded-update` (absent from a config:
    /// off).
    #[serde(default)]
    pub bounded_update: bool,
    /// Adds to each slot's attention logit a learnt linear function (`attend_geometry`, 3 -> 1) of how
    /// well the slot's decoded belief before the update explains the detection: the log-probability
    /// it gives the detection's table (floored at -10; 0 on the vector tasks, which have no table),
    /// and the distance from its offset to the detection's (on the vector tasks: its point to the
    /// observed one), in units of [`ObmConfig::geometry_scale`], and that distance squared. Not in
    /// the paper, whose attention must find the slot's place inside `s_k` with an MLP; this is the
    /// gate of a classical data-association filter, handed to the learnt one, for telling apart two
    /// objects on one table (or two tracks near each other). The features are not detached: their
    /// gradient reaches the decoder too. On in the shipped tracking checkpoint, off in the others:
    /// `obm train --attend-geometry`, and `--warm-start` to add it to a trained checkpoint (from a
    /// fresh initialisation it learnt the wrong signs: lab/TRAINING-NOTEBOOK.md).
    #[serde(default)]
    pub attend_geometry: bool,
}

/// The unit of the offset distance in the household geometric attention term (metres): about two
/// steps of an object's drift, so that the learnt weights are of order one.
pub const GEOMETRY_SCALE: f64 = 0.02;

/// The unit of the distance in the vector tasks' geometric attention term: the tracking task's
/// observation noise (sigma 0.2, also the normal clusters' spread).
pub const VECTOR_GEOMETRY_SCALE: f64 = 0.2;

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
            bounded_update: false,
            attend_geometry: false,
        }
    }
}

impl ObmConfig {
    /// The unit of the geometric attention term's distance: [`GEOMETRY_SCALE`] on tables,
    /// [`VECTOR_GEOMETRY_SCALE`] on the vector tasks.
    pub fn geometry_scale(&self) -> f64 {
        if self.dims.is_vector() { VECTOR_GEOMETRY_SCALE } else { GEOMETRY_SCALE }
    }
}

/// The memory of a batch of sessions: slot states `s` [B, K, D] and soft counts `n` [B, K].
#[derive(Debug, Clone)]
pub struct SlotState {
    pub s: Tensor,
    pub n: Tensor,
}

#[derive(Debug, Clone)]
pub struct ObmNet {
    pub config: ObmConfig,
    encoder: ObservationEncoder,
    attend: Mlp2,
    /// The geometric attention term ([`ObmConfig::attend_geometry`]), when the config asks for it.
    attend_geometry: Option<Dense>,
    update: Mlp2,
    relevance_in: Mlp2,
    relevance_out: Mlp2,
    decoder: Mlp2,
    transition: Gru,
    init_slots: Tensor,
}

impl SlotFilter for ObmNet {
    type Config = ObmConfig;
    type State = SlotState;
    const KIND: LearnedKind = LearnedKind::Obm;

    fn new(config: ObmConfig, vb: VarBuilder) -> Result<Self> {
        let c = &config;
        let slot_in = c.slot_dim + 1 + c.hidden;
        Ok(ObmNet {
            encoder: ObservationEncoder::new(c.dims, c.point_hidden, c.hidden, &vb)?,
            attend: Mlp2::new(slot_in, c.slot_dim, 1, false, vb.pp("attend"))?,
            attend_geometry: if c.attend_geometry {
                Some(Dense::new(GEOMETRY_FEATURES, 1, vb.pp("attend_geometry"))?)
            } else {
                None
            },
            update: Mlp2::new(slot_in, c.slot_dim, c.slot_dim, false, vb.pp("update"))?,
            relevance_in: Mlp2::new(slot_in, c.relevance_hidden, c.relevance_hidden, true, vb.pp("relevance_in"))?,
            relevance_out: Mlp2::new(c.relevance_hidden, c.relevance_hidden, 1, false, vb.pp("relevance_out"))?,
            decoder: Mlp2::new(c.slot_dim, c.slot_dim, slot_output_width(c.dims), false, vb.pp("decoder"))?,
            transition: Gru::new(c.slot_dim, c.slot_dim, vb.pp("transition"))?,
            init_slots: vb.get_with_hints(
                (c.slots, c.slot_dim),
                "slots.init",
                candle_nn::Init::Randn { mean: 0.0, stdev: 0.1 },
            )?,
            config,
        })
    }

    fn config(&self) -> &ObmConfig {
        &self.config
    }

    fn encoder(&self) -> &ObservationEncoder {
        &self.encoder
    }

    /// A slot's state after the update (the one decoded) and its decoded class distribution.
    fn slot_feature_dim(&self) -> usize {
        self.config.slot_dim + self.config.dims.classes
    }

    /// The memory before any observation, for `batch` sessions.
    fn initial_state(&self, batch: usize) -> Result<SlotState> {
        let (k, d) = (self.config.slots, self.config.slot_dim);
        let s = self.init_slots.unsqueeze(0)?.broadcast_as((batch, k, d))?.contiguous()?;
        let n = Tensor::full(self.config.initial_count as f32, (batch, k), self.init_slots.device())?;
        Ok(SlotState { s, n })
    }

    /// One step of the filter for a batch of sessions. `gumbel` [B, K] is added to the attention logits
    /// (exploration noise during training; `None` at inference). Returns the memory for the next step
    /// (after the transition) and the outputs of this one.
    fn step(&self, state: &SlotState, obs: &EncodedStep, gumbel: Option<&Tensor>) -> Result<(SlotState, StepOutput)> {
        let c = &self.config;
        let (b, k, d) = state.s.dims3()?;
        let h = obs.e.dim(1)?;
        let inv_n = (state.n.affine(1.0, 1.0)?.recip()?).unsqueeze(2)?; // [B, K, 1]
        let e = repeat_middle(&obs.e, k)?; // [B, K, H]
        let x = Tensor::cat(&[state.s.clone(), inv_n, e], 2)?.reshape((b * k, d + 1 + h))?;

        let mut logits = self.attend.forward(&x)?.reshape((b, k))?;
        if let Some(geometry) = &self.attend_geometry {
            let place = obs.place.as_ref().ok_or_else(|| {
                candle_core::Error::Msg("the geometric attention term needs the observation's place".into())
            })?;
            logits = (logits + geometry.forward(&self.geometry_features(&state.s, place)?)?.reshape((b, k))?)?;
        }
        if let Some(g) = gumbel {
            logits = (logits + g)?;
        }
        let attention_raw = candle_nn::ops::softmax(&logits, D::Minus1)?;
        let attention = suppress(&attention_raw, c.top_m.min(k))?;

        let mut u = self.update.forward(&x)?.reshape((b, k, d))?;
        if c.bounded_update {
            u = u.tanh()?;
        }
        let rel_hidden = self.relevance_in.forward(&x)?.reshape((b, k, c.relevance_hidden))?.mean(1)?;
        let relevance = (candle_nn::ops::sigmoid(&self.relevance_out.forward(&rel_hidden)?)? * &obs.valid)?; // [B, 1]

        let ra = attention.broadcast_mul(&relevance)?.unsqueeze(2)?; // [B, K, 1]
        let s = (&state.s + ra.broadcast_mul(&(u - &state.s)?)?)?;
        let n = (&state.n + attention.broadcast_mul(&obs.valid)?)?;
        let confidence = n.broadcast_div(&n.sum_keepdim(1)?)?;

        let flat = s.reshape((b * k, d))?;
        let y = self.decoder.forward(&flat)?;
        let (table_logits, offset, class_logits) = split_slot_outputs(&y, b, k, c.dims)?;

        let next = self.transition.step(&flat, &flat)?.reshape((b, k, d))?;
        let out = StepOutput {
            table_logits,
            offset,
            confidence,
            attention_raw: Some(attention_raw),
            attention: Some(attention),
            relevance,
            slot_features: state_and_class(&s, &class_logits)?,
            class_logits,
        };
        Ok((SlotState { s: next, n }, out))
    }

    fn detach(state: &SlotState) -> SlotState {
        SlotState { s: state.s.detach(), n: state.n.detach() }
    }

    fn state_numbers(state: &SlotState) -> Result<Option<(Vec<f32>, Vec<f32>)>> {
        Ok(Some((state.s.flatten_all()?.to_vec1::<f32>()?, state.n.flatten_all()?.to_vec1::<f32>()?)))
    }

    fn state_from_numbers(&self, s: &[f32], n: &[f32], device: &Device) -> Result<SlotState> {
        let (k, d) = (self.config.slots, self.config.slot_dim);
        if s.len() != k * d || n.len() != k {
            return Err(candle_core::Error::Msg(format!(
                "the snapshot does not fit this model's {k} slots of width {d}"
            )));
        }
        Ok(SlotState { s: Tensor::from_slice(s, (1, k, d), device)?, n: Tensor::from_slice(n, (1, k), device)? })
    }
}

/// The inputs of the geometric attention term: one row per slot.
pub const GEOMETRY_FEATURES: usize = 3;

impl ObmNet {
    /// How well each slot's decoded belief explains the detection at `place`, [B * K, 3]: the log
    /// probability of the detection's table (floored at -10; 0 without tables), the offset distance
    /// in units of [`ObmConfig::geometry_scale`], and its square. `s` [B, K, D] is the memory before
    /// the update.
    pub fn geometry_features(&self, s: &Tensor, place: &DetectionPlace) -> Result<Tensor> {
        let (b, k, d) = s.dims3()?;
        let y = self.decoder.forward(&s.reshape((b * k, d))?)?;
        let (table_logits, offset, _) = split_slot_outputs(&y, b, k, self.config.dims)?;
        let table_fit = match &place.table {
            Some(table) => {
                let log_p = candle_nn::ops::log_softmax(&table_logits, D::Minus1)?;
                log_p.broadcast_mul(&table.unsqueeze(1)?)?.sum(D::Minus1)?.clamp(-10.0, 0.0)?
            }
            None => Tensor::zeros((b, k), s.dtype(), s.device())?,
        };
        let squared = offset.broadcast_sub(&place.offset.unsqueeze(1)?)?.sqr()?.sum(D::Minus1)?;
        // The epsilon keeps the gradient of the square root finite where a slot sits on the detection.
        let distance = (squared.affine(1.0, 1e-8)?.sqrt()? / self.config.geometry_scale())?;
        let features = Tensor::stack(&[table_fit, distance.clone(), distance.sqr()?], 2)?;
        features.reshape((b * k, GEOMETRY_FEATURES))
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

/// Builds OBM-Net with its variables initialised from `seed`.
pub fn build(config: ObmConfig, seed: u64, device: &Device) -> Result<(ObmNet, candle_nn::VarMap)> {
    super::build::<ObmNet>(config, seed, device)
}

//! The online Set Transformer baseline of the paper (Lee et al. 2019; h = 48, 4 heads): each step, the
//! K slot states and the encoded observation form one set, two self-attention blocks (SAB: multi-head
//! attention and a feed-forward layer, each with a residual and layer norm, as the paper's MAB) are
//! applied to it, and the K slot tokens that come out are the new memory. Each slot is decoded to its
//! table logits, offset, class logits and a confidence logit (softmax over slots).
//!
//! An empty look contributes no token: it is masked out of the attention, so the blocks still run (time
//! passes) but only over the slots. There is no learned transition and no gate: whether a slot keeps
//! its belief is whatever the attention makes of it, which is what the paper's comparison is about.

use candle_core::{D, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use super::{
    EncodedStep, LearnedKind, Mlp2, ObservationEncoder, SlotFilter, StepOutput, slot_output_width, split_slot_outputs,
};
use crate::features::FeatureDims;
use crate::nn::{Dense, tile_rows};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetTransformerConfig {
    /// K: memory slots.
    pub slots: usize,
    /// h: the width of every token (slots and the observation).
    pub width: usize,
    pub heads: usize,
    /// Self-attention blocks applied per step.
    pub blocks: usize,
    /// Hidden width of each block's feed-forward layer.
    pub feed_forward: usize,
    /// Widths of the per-point MLP (as OBM-Net's).
    pub point_hidden: [usize; 2],
    pub dims: FeatureDims,
}

impl Default for SetTransformerConfig {
    fn default() -> Self {
        SetTransformerConfig {
            slots: 10,
            width: 48,
            heads: 4,
            blocks: 2,
            feed_forward: 96,
            point_hidden: [32, 64],
            dims: FeatureDims::default(),
        }
    }
}

/// Layer normalisation over the last dimension, from plain ops (candle's fused LayerNorm drops
/// gradients, measured in candle 0.11).
#[derive(Debug, Clone)]
struct Norm {
    weight: Tensor,
    bias: Tensor,
}

impl Norm {
    fn new(width: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Norm {
            weight: vb.get_with_hints(width, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(width, "bias", candle_nn::Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let centred = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
        let std = (centred.sqr()?.mean_keepdim(D::Minus1)? + 1e-5)?.sqrt()?;
        // The scale and shift tiled over the rows ([`tile_rows`]): their gradients are then matrix
        // products, not folds over the rows.
        let n = x.dim(0)?;
        (centred.broadcast_div(&std)? * tile_rows(&self.weight, n)?)? + tile_rows(&self.bias, n)?
    }
}

/// One SAB: `H = norm1(X + MultiHead(X, X, X))`, `X' = norm2(H + FF(H))`.
#[derive(Debug, Clone)]
struct SelfAttentionBlock {
    heads: usize,
    query: Dense,
    key: Dense,
    value: Dense,
    output: Dense,
    norm1: Norm,
    feed_forward: Mlp2,
    norm2: Norm,
}

impl SelfAttentionBlock {
    fn new(c: &SetTransformerConfig, vb: VarBuilder) -> Result<Self> {
        let w = c.width;
        Ok(SelfAttentionBlock {
            heads: c.heads,
            query: Dense::new(w, w, vb.pp("query"))?,
            key: Dense::new(w, w, vb.pp("key"))?,
            value: Dense::new(w, w, vb.pp("value"))?,
            output: Dense::new(w, w, vb.pp("output"))?,
            norm1: Norm::new(w, vb.pp("norm1"))?,
            feed_forward: Mlp2::new(w, c.feed_forward, w, false, vb.pp("feed_forward"))?,
            norm2: Norm::new(w, vb.pp("norm2"))?,
        })
    }

    /// `x` [B * N, W] (B sets of N tokens), `key_bias` [B, 1, 1, N] added to the attention logits
    /// (a large negative number hides a token).
    fn forward(&self, x: &Tensor, b: usize, n: usize, key_bias: &Tensor) -> Result<Tensor> {
        let w = x.dim(1)?;
        let (h, dh) = (self.heads, w / self.heads);
        let split = |t: Tensor| t.reshape((b, n, h, dh))?.transpose(1, 2)?.contiguous(); // [B, H, N, dh]
        let q = split(self.query.forward(x)?)?;
        let k = split(self.key.forward(x)?)?;
        let v = split(self.value.forward(x)?)?;
        let logits = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?.broadcast_add(key_bias)?;
        let attended = candle_nn::ops::softmax(&logits, D::Minus1)?.matmul(&v)?; // [B, H, N, dh]
        let attended = attended.transpose(1, 2)?.contiguous()?.reshape((b * n, w))?;
        let hidden = self.norm1.forward(&(x + self.output.forward(&attended)?)?)?;
        self.norm2.forward(&(&hidden + self.feed_forward.forward(&hidden)?)?)
    }
}

#[derive(Debug, Clone)]
pub struct SetTransformerNet {
    config: SetTransformerConfig,
    encoder: ObservationEncoder,
    blocks: Vec<SelfAttentionBlock>,
    decoder: Mlp2,
    init_slots: Tensor,
    /// Added to the observation's encoding: tells the blocks which token is the observation.
    observation_token: Tensor,
}

/// A logit that hides a token from attention (finite: infinities poison gradients).
const HIDDEN: f64 = -1e4;

impl SlotFilter for SetTransformerNet {
    type Config = SetTransformerConfig;
    /// Slot states [B, K, W].
    type State = Tensor;
    const KIND: LearnedKind = LearnedKind::SetTransformer;

    fn new(config: SetTransformerConfig, vb: VarBuilder) -> Result<Self> {
        let c = &config;
        let init = candle_nn::Init::Randn { mean: 0.0, stdev: 0.1 };
        Ok(SetTransformerNet {
            encoder: ObservationEncoder::new(c.dims, c.point_hidden, c.width, &vb)?,
            blocks: (0..c.blocks)
                .map(|i| SelfAttentionBlock::new(c, vb.pp(format!("blocks.{i}"))))
                .collect::<Result<_>>()?,
            decoder: Mlp2::new(c.width, c.width, slot_output_width(c.dims) + 1, false, vb.pp("decoder"))?,
            init_slots: vb.get_with_hints((c.slots, c.width), "slots.init", init)?,
            observation_token: vb.get_with_hints(c.width, "observation_token.init", init)?,
            config,
        })
    }

    fn config(&self) -> &SetTransformerConfig {
        &self.config
    }

    fn encoder(&self) -> &ObservationEncoder {
        &self.encoder
    }

    /// A slot's token after the attention blocks (the one decoded) and its decoded class distribution.
    fn slot_feature_dim(&self) -> usize {
        self.config.width + self.config.dims.classes
    }

    fn initial_state(&self, batch: usize) -> Result<Tensor> {
        let (k, w) = (self.config.slots, self.config.width);
        self.init_slots.unsqueeze(0)?.broadcast_as((batch, k, w))?.contiguous()
    }

    fn step(&self, state: &Tensor, obs: &EncodedStep, _gumbel: Option<&Tensor>) -> Result<(Tensor, StepOutput)> {
        let (b, k, w) = state.dims3()?;
        let dims = self.config.dims;
        let n = k + 1;
        let observation = obs.e.broadcast_add(&self.observation_token)?.unsqueeze(1)?; // [B, 1, W]
        let mut x = Tensor::cat(&[state.clone(), observation], 1)?.reshape((b * n, w))?.contiguous()?;
        // Keys: every slot, and the observation unless it is an empty look.
        let slot_bias = Tensor::zeros((b, k), x.dtype(), x.device())?;
        let observation_bias = obs.valid.affine(-HIDDEN, HIDDEN)?; // 0 when valid, HIDDEN when empty
        let key_bias = Tensor::cat(&[slot_bias, observation_bias], 1)?.reshape((b, 1, 1, n))?;
        for block in &self.blocks {
            x = block.forward(&x, b, n, &key_bias)?;
        }
        let slots = x.reshape((b, n, w))?.narrow(1, 0, k)?.contiguous()?; // [B, K, W]
        let flat = slots.reshape((b * k, w))?;
        let y = self.decoder.forward(&flat)?;
        let (table_logits, offset, class_logits) = split_slot_outputs(&y, b, k, dims)?;
        let confidence_logits = y.narrow(1, slot_output_width(dims), 1)?.reshape((b, k))?;
        let slot_features = super::state_and_class(&slots, &class_logits)?;
        let out = StepOutput {
            table_logits,
            offset,
            class_logits,
            confidence: candle_nn::ops::softmax(&confidence_logits, D::Minus1)?,
            attention_raw: None,
            attention: None,
            relevance: obs.valid.clone(),
            slot_features,
        };
        Ok((slots, out))
    }

    fn detach(state: &Tensor) -> Tensor {
        state.detach()
    }
}

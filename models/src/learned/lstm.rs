//! The LSTM baseline of the paper: Dense h, Dense h, LSTM(h), Dense h, Dense out.
//!
//! The two first dense layers are the shared [`ObservationEncoder`] (after the per-point MLP of the
//! cloud); the LSTM's input is the encoding and the observation's validity (an empty look still says
//! which table was seen empty); the last dense layer writes all K slots at once, each with its table
//! logits, offset, class logits and a confidence logit (softmax over slots). The memory is nothing but
//! the LSTM's (h, c): no slot is ever kept from one step to the next, which is what the paper's
//! comparison is about.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use candle_nn::rnn::{LSTM, LSTMConfig, LSTMState, RNN};
use serde::{Deserialize, Serialize};

use super::{
    EncodedStep, LearnedKind, Mlp2, ObservationEncoder, SlotFilter, StepOutput, slot_output_width, split_slot_outputs,
};
use crate::features::FeatureDims;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LstmConfig {
    /// K: slots written per step.
    pub slots: usize,
    /// h: the width of every dense layer and of the LSTM (56 gives about 50,000 parameters).
    pub hidden: usize,
    /// Widths of the per-point MLP (as OBM-Net's).
    pub point_hidden: [usize; 2],
    pub dims: FeatureDims,
}

impl Default for LstmConfig {
    fn default() -> Self {
        LstmConfig { slots: 10, hidden: 56, point_hidden: [32, 64], dims: FeatureDims::default() }
    }
}

#[derive(Debug, Clone)]
pub struct LstmNet {
    config: LstmConfig,
    encoder: ObservationEncoder,
    lstm: LSTM,
    /// Dense h, then Dense out (K slots x (outputs + confidence logit)).
    head: Mlp2,
}

impl SlotFilter for LstmNet {
    type Config = LstmConfig;
    type State = LSTMState;
    const KIND: LearnedKind = LearnedKind::Lstm;

    fn new(config: LstmConfig, vb: VarBuilder) -> Result<Self> {
        let h = config.hidden;
        let out = config.slots * (slot_output_width(config.dims) + 1);
        Ok(LstmNet {
            encoder: ObservationEncoder::new(config.dims, config.point_hidden, h, &vb)?,
            lstm: candle_nn::rnn::lstm(h + 1, h, LSTMConfig::default(), vb.pp("lstm"))?,
            head: Mlp2::new(h, h, out, false, vb.pp("head"))?,
            config,
        })
    }

    fn config(&self) -> &LstmConfig {
        &self.config
    }

    fn encoder(&self) -> &ObservationEncoder {
        &self.encoder
    }

    /// The LSTM keeps no state per slot: a slot's feature is the shared hidden state h, the slot's
    /// one-hot index and the slot's decoded row (outputs and confidence logit).
    fn slot_feature_dim(&self) -> usize {
        self.config.hidden + self.config.slots + slot_output_width(self.config.dims) + 1
    }

    fn initial_state(&self, batch: usize) -> Result<LSTMState> {
        self.lstm.zero_state(batch)
    }

    fn step(&self, state: &LSTMState, obs: &EncodedStep, _gumbel: Option<&Tensor>) -> Result<(LSTMState, StepOutput)> {
        let (b, k, dims) = (obs.e.dim(0)?, self.config.slots, self.config.dims);
        let x = Tensor::cat(&[obs.e.clone(), obs.valid.clone()], 1)?.contiguous()?;
        let next = self.lstm.step(&x, state)?;
        let y = self.head.forward(&next.h)?.reshape((b * k, slot_output_width(dims) + 1))?;
        let (table_logits, offset, class_logits) = split_slot_outputs(&y, b, k, dims)?;
        let confidence_logits = y.narrow(1, slot_output_width(dims), 1)?.reshape((b, k))?;
        let hidden = next.h.unsqueeze(1)?.broadcast_as((b, k, self.config.hidden))?;
        let index = Tensor::eye(k, y.dtype(), y.device())?.unsqueeze(0)?.broadcast_as((b, k, k))?;
        let rows = y.reshape((b, k, slot_output_width(dims) + 1))?;
        let slot_features = Tensor::cat(&[hidden, index, rows], 2)?;
        let out = StepOutput {
            table_logits,
            offset,
            class_logits,
            confidence: candle_nn::ops::softmax(&confidence_logits, candle_core::D::Minus1)?,
            attention_raw: None,
            attention: None,
            relevance: obs.valid.clone(),
            slot_features,
        };
        Ok((next, out))
    }

    fn detach(state: &LSTMState) -> LSTMState {
        LSTMState::new(state.h.detach(), state.c.detach())
    }
}

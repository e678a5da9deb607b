//! The losses of SPEC.md, per step:
//! - `L_obj = sum_j min_k d(y_k, m_j) / (c_k + eps)`: every true object is found by a confident slot
//!   (optionally with the confidence capped at one object's share, see [`LossWeights::share_cap`]);
//! - `L_slot = sum_k min_j c_k d(y_k, m_j)`: every confident slot is a true object;
//! - `L_sparse = -log ||c||_2`: one slot per object.
//!
//! The distance combines the offset and the categorical parts:
//! `d = sqrt(|o_k - o_j|^2 + 1e-9) + table_weight * CE(table) + class_weight * CE(class)`, with the
//! cross-entropies of the slot's predicted distributions at the object's true table and class.

use candle_core::{D, Result, Tensor};
use serde::{Deserialize, Serialize};

use super::StepOutput;

/// The weights of the loss terms at one point of the schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    pub eps: f64,
    pub sparsity: f64,
    pub table_weight: f64,
    pub class_weight: f64,
    /// Counts a slot as fully confident in L_obj once it holds 1/J of the confidence (J: objects seen so
    /// far), i.e. weights by `1 / (min(J c_k, 1) + eps)`. With the paper's `1 / (c_k + eps)`, K = 10
    /// slots and up to 10 objects, one slot holding all the confidence earns up to 10x the credit of a
    /// slot per object, and training collapses into one slot (measured: docs/training.md).
    #[serde(default)]
    pub share_cap: bool,
}

/// The truth of one step: [B, J, tables], [B, J, 2], [B, J, classes], [B, J].
pub struct StepTruth {
    pub table: Tensor,
    pub offset: Tensor,
    pub class: Tensor,
    pub mask: Tensor,
}

/// The loss terms of one step, each averaged over the batch.
pub struct StepLoss {
    pub total: Tensor,
    pub obj: Tensor,
    pub slot: Tensor,
    pub sparse: Tensor,
}

/// A distance that stands for "no object here" in the minima (finite: infinities poison gradients).
const FAR: f64 = 1e4;

/// d(y_k, m_j) for every slot k and object j: [B, K, J].
pub fn distances(out: &StepOutput, truth: &StepTruth, w: &LossWeights) -> Result<Tensor> {
    let diff = out.offset.unsqueeze(2)?.broadcast_sub(&truth.offset.unsqueeze(1)?)?; // [B, K, J, 2]
    let offset = (diff.sqr()?.sum(D::Minus1)? + 1e-9)?.sqrt()?;
    // -log p_k(category of j) for every slot and object: [B, K, J] (nothing for vector tasks).
    let cross_entropy = |logits: &Tensor, onehot: &Tensor| -> Result<Option<Tensor>> {
        if logits.dim(D::Minus1)? == 0 {
            return Ok(None);
        }
        let log_p = candle_nn::ops::log_softmax(logits, D::Minus1)?;
        Ok(Some(log_p.matmul(&onehot.transpose(1, 2)?.contiguous()?)?.neg()?))
    };
    let mut d = offset;
    if let Some(ce) = cross_entropy(&out.table_logits, &truth.table)? {
        d = (d + (ce * w.table_weight)?)?;
    }
    if let Some(ce) = cross_entropy(&out.class_logits, &truth.class)? {
        d = (d + (ce * w.class_weight)?)?;
    }
    Ok(d)
}

pub fn step_loss(out: &StepOutput, truth: &StepTruth, w: &LossWeights) -> Result<StepLoss> {
    let d = distances(out, truth, w)?; // [B, K, J]
    let c = &out.confidence; // [B, K]
    let mask = &truth.mask; // [B, J]

    // L_obj: for each object the best slot, weighting distance by 1 / (c + eps).
    let credit = if w.share_cap {
        let objects = mask.sum_keepdim(D::Minus1)?; // [B, 1]
        c.broadcast_mul(&objects)?.clamp(0.0, 1.0)?
    } else {
        c.clone()
    };
    let weighted = d.broadcast_div(&(credit + w.eps)?.unsqueeze(2)?)?; // [B, K, J]
    let best_slot = weighted.transpose(1, 2)?.contiguous()?.min(D::Minus1)?; // [B, J]
    let obj = (best_slot * mask)?.sum(D::Minus1)?; // [B]

    // L_slot: for each slot the nearest real object, weighted by its confidence.
    let far = (mask.affine(-FAR, FAR)?).unsqueeze(1)?; // [B, 1, J]: FAR where there is no object
    let nearest = d.broadcast_add(&far)?.min(D::Minus1)?; // [B, K]
    let any_object = mask.max_keepdim(D::Minus1)?; // [B, 1]
    let slot = (c * nearest)?.sum(D::Minus1)?.unsqueeze(1)?.mul(&any_object)?.squeeze(1)?;

    let sparse = c.sqr()?.sum(D::Minus1)?.sqrt()?.log()?.neg()?; // [B]
    let total = ((&obj + &slot)? + (&sparse * w.sparsity)?)?.mean_all()?;
    Ok(StepLoss { total, obj: obj.mean_all()?, slot: slot.mean_all()?, sparse: sparse.mean_all()? })
}

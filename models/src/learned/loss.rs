//! The losses of the paper, per step:
//! - `L_obj = sum_j min_k d(y_k, m_j) / (c_k + eps)`: every true object is found by a confident slot
//!   (optionally with the confidence capped at one object's share, see [`LossWeights::share_cap`]);
//! - `L_slot = sum_k min_j c_k d(y_k, m_j)`: every confident slot is a true object;
//! - `L_sparse = -log ||c||_2`: one slot per object.
//!
//! [`ObjectMatching::OneToOne`] (an experiment, not the paper's) replaces L_obj's minimum over slots by
//! a one-to-one assignment of objects to slots (Hungarian, on the same weighted distances), so that two
//! slots on one object earn credit for one object only.
//!
//! The distance combines the offset and the categorical parts:
//! `d = sqrt(|o_k - o_j|^2 + 1e-9) + table_weight * CE(table) + class_weight * CE(class)`, with the
//! cross-entropies of the slot's predicted distributions at the object's true table and class.

use candle_core::{D, Result, Tensor};
use serde::{Deserialize, Serialize};

use super::{BatchTensors, StepOutput};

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
    /// How L_obj picks each object's slot.
    #[serde(default)]
    pub matching: ObjectMatching,
    /// With [`ObjectMatching::OneToOne`], the share of each object's L_obj term taken one to one; the
    /// rest is the paper's nearest slot (1: one to one alone).
    #[serde(default = "whole")]
    pub one_to_one_share: f64,
}

/// Serde's default for the shares (a checkpoint written before the field): all of it.
pub(crate) fn whole() -> f64 {
    1.0
}

/// How L_obj picks the slot that finds each object.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectMatching {
    /// The paper's: each object's best slot, `min_k`; several objects may share a slot, and a second
    /// slot on an object costs nothing (the learned memories leave 17-45% of their most confident
    /// slots to no object, lab/NOTEBOOK.md point 2).
    #[default]
    Nearest,
    /// Objects and slots assigned one to one by the least total weighted distance (Hungarian, the
    /// assignment held fixed in the gradient); objects beyond the slot count fall back to `min_k`.
    OneToOne,
}

obm_world::named_enum!(ObjectMatching, "object matching", { Nearest => "nearest", OneToOne => "one-to-one" });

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

/// The one-to-one assignment of the real objects to slots with the least total `weighted` cost:
/// a one-hot [B, K, J] of the chosen slot per object, and [B, J] with 1 where an object got one.
fn one_to_one(weighted: &Tensor, mask: &Tensor) -> Result<(Tensor, Tensor)> {
    let (b, k, j) = weighted.dims3()?;
    let costs = weighted.to_dtype(candle_core::DType::F64)?.to_vec3::<f64>()?;
    let real = mask.to_dtype(candle_core::DType::F64)?.to_vec2::<f64>()?;
    let mut chosen = vec![0f32; b * k * j];
    let mut assigned = vec![0f32; b * j];
    for (e, (cost, real)) in costs.iter().zip(&real).enumerate() {
        let objects: Vec<usize> = (0..j).filter(|&o| real[o] > 0.5).collect();
        let (_, slots) = crate::metrics::assign_min(objects.len(), k, |row, slot| cost[slot][objects[row]]);
        for (&o, slot) in objects.iter().zip(slots) {
            if let Some(slot) = slot {
                chosen[(e * k + slot) * j + o] = 1.0;
                assigned[e * j + o] = 1.0;
            }
        }
    }
    let device = weighted.device();
    let dtype = weighted.dtype();
    Ok((
        Tensor::from_vec(chosen, (b, k, j), device)?.to_dtype(dtype)?,
        Tensor::from_vec(assigned, (b, j), device)?.to_dtype(dtype)?,
    ))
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
    let per_object = match w.matching {
        ObjectMatching::Nearest => best_slot,
        ObjectMatching::OneToOne => {
            let (chosen, assigned) = one_to_one(&weighted, mask)?;
            let assigned_cost = (&weighted * &chosen)?.sum(1)?; // [B, J]
            let one_to_one = ((assigned_cost * &assigned)? + (&best_slot * assigned.affine(-1.0, 1.0)?)?)?;
            ((one_to_one * w.one_to_one_share)? + (best_slot * (1.0 - w.one_to_one_share))?)?
        }
    };
    let obj = (per_object * mask)?.sum(D::Minus1)?; // [B]

    // L_slot: for each slot the nearest real object, weighted by its confidence.
    let far = (mask.affine(-FAR, FAR)?).unsqueeze(1)?; // [B, 1, J]: FAR where there is no object
    let nearest = d.broadcast_add(&far)?.min(D::Minus1)?; // [B, K]
    let any_object = mask.max_keepdim(D::Minus1)?; // [B, 1]
    let slot = (c * nearest)?.sum(D::Minus1)?.unsqueeze(1)?.mul(&any_object)?.squeeze(1)?;

    let sparse = c.sqr()?.sum(D::Minus1)?.sqrt()?.log()?.neg()?; // [B]
    let total = ((&obj + &slot)? + (&sparse * w.sparsity)?)?.mean_all()?;
    Ok(StepLoss { total, obj: obj.mean_all()?, slot: slot.mean_all()?, sparse: sparse.mean_all()? })
}

// The losses over an unrolled batch: the paper's, summed over steps, and the per-detection terms
// a recipe may add by their own weights ([`super::train::TrainConfig`]).

/// The paper's loss summed over the steps of an unrolled batch, with its terms' sums for the progress
/// line (the per-detection losses are added apart, by their own weights).
pub struct SequenceLoss {
    /// sum_t (L_obj + L_slot + L_sparse), differentiable.
    pub total: Tensor,
    pub obj: f64,
    pub slot: f64,
    pub sparse: f64,
}

/// [`step_loss`] of each step of `outputs` against the truth of that step of `b`, summed.
pub fn sequence_loss(
    outputs: &[StepOutput],
    b: &BatchTensors,
    weights: &LossWeights,
) -> candle_core::Result<SequenceLoss> {
    let mut sum = SequenceLoss {
        total: Tensor::zeros((), candle_core::DType::F32, b.truth_mask.device())?,
        obj: 0.0,
        slot: 0.0,
        sparse: 0.0,
    };
    for (t, out) in outputs.iter().enumerate() {
        let l = step_loss(out, &step_truth(b, t)?, weights)?;
        sum.total = (sum.total + &l.total)?;
        sum.obj += f64::from(l.obj.to_scalar::<f32>()?);
        sum.slot += f64::from(l.slot.to_scalar::<f32>()?);
        sum.sparse += f64::from(l.sparse.to_scalar::<f32>()?);
    }
    Ok(sum)
}

/// The truth of step `t` of a batch.
fn step_truth(b: &BatchTensors, t: usize) -> candle_core::Result<StepTruth> {
    let at = |x: &Tensor| x.narrow(1, t, 1).and_then(|x| x.squeeze(1)).and_then(|x| x.contiguous());
    Ok(StepTruth {
        table: at(&b.truth_table)?,
        offset: at(&b.truth_offset)?,
        class: at(&b.truth_class)?,
        mask: at(&b.truth_mask)?,
    })
}

/// The per-detection class loss summed over steps (see [`super::train::TrainConfig::detection_class_weight`]): at each
/// step, sum_k a_k CE(class_k, observed class), averaged over the batch's detections. Models without
/// attention over slots use their confidence as the weights.
pub fn detection_class_loss(outputs: &[StepOutput], b: &BatchTensors) -> candle_core::Result<Tensor> {
    let device = b.obs_class.device();
    let mut total = Tensor::zeros((), candle_core::DType::F32, device)?;
    if b.obs_class.dim(2)? == 0 {
        return Ok(total);
    }
    for (t, out) in outputs.iter().enumerate() {
        let class = b.obs_class.narrow(1, t, 1)?.contiguous()?; // [B, 1, C]
        let detections = f64::from(class.sum_all()?.to_scalar::<f32>()?);
        if detections == 0.0 {
            continue;
        }
        let ce = cross_entropy_per_slot(&out.class_logits, &class)?;
        total = (total + ((ce * written_to(out)?)?.sum_all()? / detections)?)?;
    }
    Ok(total)
}

/// Which slots the per-detection place loss trains to show where the detection was seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlaceTarget {
    /// Every slot the detection is written to, by its attention weight (the top M after suppression).
    /// Trains up to M slots towards one place, which makes duplicates: a fine-tune of the shipped
    /// household-a with it lost table accuracy (lab/runs/README.md).
    #[default]
    Attended,
    /// The most attended slot alone: one slot answers for each detection.
    MostAttended,
}

obm_world::named_enum!(PlaceTarget, "place target", { Attended => "attended", MostAttended => "most-attended" });

/// The per-detection place loss summed over steps (see [`super::train::TrainConfig::detection_place_weight`]): at each
/// step, sum_k a_k (CE(table_k, detected table) + |offset_k - detected offset|), averaged over the
/// batch's detections, with a_k the attention ([`PlaceTarget::Attended`]) or 1 on the most attended
/// slot and 0 elsewhere ([`PlaceTarget::MostAttended`]). Models without attention over slots use
/// their confidence in its place.
pub fn detection_place_loss(
    outputs: &[StepOutput],
    b: &BatchTensors,
    target: PlaceTarget,
) -> candle_core::Result<Tensor> {
    let device = b.obs_valid.device();
    let mut total = Tensor::zeros((), candle_core::DType::F32, device)?;
    let tables = b.obs_table.dim(1)?;
    if tables == 0 {
        return Ok(total);
    }
    let obs_table = b.obs_table.reshape((b.batch, b.steps, tables))?;
    let obs_offset = b.obs_offset.reshape((b.batch, b.steps, 2))?;
    for (t, out) in outputs.iter().enumerate() {
        let detected = b.obs_valid.narrow(1, t, 1)?.contiguous()?; // [B, 1]: 1 for a detection
        let detections = f64::from(detected.sum_all()?.to_scalar::<f32>()?);
        if detections == 0.0 {
            continue;
        }
        let ce = cross_entropy_per_slot(&out.table_logits, &obs_table.narrow(1, t, 1)?.contiguous()?)?;
        let offset = obs_offset.narrow(1, t, 1)?.contiguous()?; // [B, 1, 2]
        let distance = (out.offset.broadcast_sub(&offset)?.sqr()?.sum(2)? + 1e-9)?.sqrt()?; // [B, K]
        let written = written_to(out)?;
        let written = match target {
            PlaceTarget::Attended => written,
            // Ties (rare) share the loss.
            PlaceTarget::MostAttended => written.broadcast_ge(&written.max_keepdim(1)?)?.to_dtype(written.dtype())?,
        };
        let weights = written.broadcast_mul(&detected)?;
        total = (total + (((ce + distance)? * weights)?.sum_all()? / detections)?)?;
    }
    Ok(total)
}

/// A step's attention over slots, which the losses on where detections go need (OBM-Net has it, the
/// baselines do not).
fn slot_attention<'a>(attention: Option<&'a Tensor>, loss: &str) -> candle_core::Result<&'a Tensor> {
    attention.ok_or_else(|| candle_core::Error::Msg(format!("the {loss} loss needs attention over slots")))
}

/// The per-detection commitment loss summed over steps (see [`super::train::TrainConfig::detection_commit_weight`]):
/// at each step, `-ln(r max_k a_k)` averaged over the batch's detections, with `a` the attention after
/// suppression and `r` the relevance. Unlike the other per-detection losses it trains where the
/// detection goes (the attention and the relevance), not what the slots show.
pub fn detection_commit_loss(outputs: &[StepOutput], b: &BatchTensors) -> candle_core::Result<Tensor> {
    let device = b.obs_valid.device();
    let mut total = Tensor::zeros((), candle_core::DType::F32, device)?;
    for (t, out) in outputs.iter().enumerate() {
        let detected = b.obs_valid.narrow(1, t, 1)?.contiguous()?; // [B, 1]: 1 for a detection
        let detections = f64::from(detected.sum_all()?.to_scalar::<f32>()?);
        if detections == 0.0 {
            continue;
        }
        let attention = slot_attention(out.attention.as_ref(), "commitment")?;
        // The share of the detection the most attended slot takes: r a_max [B, 1] (0 for empty looks,
        // whose relevance is forced to 0; the mask keeps them out).
        let taken = attention.max_keepdim(1)?.broadcast_mul(&out.relevance)?;
        let surprise = (taken + 1e-6)?.log()?.neg()?;
        total = (total + ((surprise * &detected)?.sum_all()? / detections)?)?;
    }
    Ok(total)
}

/// The slots each detection of a batch should go to, from the simulator's identities and the
/// memory's own writes (each detection's most attended slot, as the metrics trace them): for an
/// object whose last detection's slot no other object's detection has been written to since, that
/// slot; otherwise every slot that holds no other object (the last detection written to it was of
/// this object, or none was). `[t][b]`: a mask over the K slots, `None` for steps without a detection.
pub fn association_targets(
    outputs: &[StepOutput],
    b: &BatchTensors,
) -> candle_core::Result<Vec<Vec<Option<Vec<f32>>>>> {
    let attention: Vec<Vec<Vec<f32>>> = outputs
        .iter()
        .map(|out| slot_attention(out.attention.as_ref(), "association")?.to_vec2::<f32>())
        .collect::<candle_core::Result<_>>()?;
    let k = attention.first().and_then(|a| a.first()).map_or(0, Vec::len);
    let mut targets = vec![vec![None; b.batch]; outputs.len()];
    for e in 0..b.batch {
        // The object whose detection was last written to each slot, and each object's slot.
        let mut holder: Vec<Option<u32>> = vec![None; k];
        let mut slot_of: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
        for (t, weights) in attention.iter().enumerate() {
            let Some(object) = b.observed[e * b.steps + t] else { continue };
            let own = slot_of.get(&object).copied().filter(|&s| holder[s] == Some(object));
            let mask: Vec<f32> = match own {
                Some(slot) => (0..k).map(|s| f32::from(u8::from(s == slot))).collect(),
                None => holder.iter().map(|h| f32::from(u8::from(h.is_none_or(|h| h == object)))).collect(),
            };
            if mask.iter().any(|&m| m > 0.0) {
                targets[t][e] = Some(mask);
            }
            let written = crate::estimator::argmax(&weights[e].iter().map(|&w| f64::from(w)).collect::<Vec<_>>());
            holder[written] = Some(object);
            slot_of.insert(object, written);
        }
    }
    Ok(targets)
}

/// The per-detection association loss summed over steps (see
/// [`super::train::TrainConfig::detection_association_weight`]): at each step, `-ln(sum_k in target w_k)` averaged
/// over the batch's detections, with `w` the attention before suppression (so that a target slot
/// outside the top M still gets a gradient) and the target of [`association_targets`].
pub fn detection_association_loss(outputs: &[StepOutput], b: &BatchTensors) -> candle_core::Result<Tensor> {
    let device = b.obs_valid.device();
    let mut total = Tensor::zeros((), candle_core::DType::F32, device)?;
    let targets = association_targets(outputs, b)?;
    for (out, step_targets) in outputs.iter().zip(&targets) {
        let detections = step_targets.iter().flatten().count();
        if detections == 0 {
            continue;
        }
        let raw = slot_attention(out.attention_raw.as_ref(), "association")?;
        let k = raw.dim(1)?;
        let mut mask = Vec::with_capacity(b.batch * k);
        let mut counted = Vec::with_capacity(b.batch);
        for target in step_targets {
            mask.extend(target.clone().unwrap_or_else(|| vec![0.0; k]));
            counted.push(f32::from(u8::from(target.is_some())));
        }
        let mask = Tensor::from_vec(mask, (b.batch, k), device)?;
        let counted = Tensor::from_vec(counted, b.batch, device)?;
        let on_target = (raw * mask)?.sum(1)?; // [B]
        let surprise = (on_target + 1e-6)?.log()?.neg()?;
        total = (total + ((surprise * counted)?.sum_all()? / detections as f64)?)?;
    }
    Ok(total)
}

/// -log p_k(target) for every slot: logits [B, K, C], a one-hot target [B, 1, C] -> [B, K].
fn cross_entropy_per_slot(logits: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let log_p = candle_nn::ops::log_softmax(logits, candle_core::D::Minus1)?;
    log_p.broadcast_mul(target)?.sum(2)?.neg()
}

/// How much of a step's observation each slot was written [B, K]: the attention (or, for models
/// without it, the confidence), held fixed so that the per-detection losses train the slots' heads
/// and what feeds them, not where the observation goes.
fn written_to(out: &StepOutput) -> candle_core::Result<Tensor> {
    Ok(out.attention.as_ref().unwrap_or(&out.confidence).detach())
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor, Var};

    use super::*;

    /// Two slots (one on object 0, one 3 m away) and two objects 0.2 m apart, plus a padded third
    /// object the mask leaves out: the paper's L_obj lets both objects use the first slot, the
    /// one-to-one one must send object 1 to the far slot.
    fn scene(device: &Device) -> (Var, StepOutput, StepTruth) {
        let slots = Var::from_vec(vec![0f32, 0.0, 3.0, 0.0], (1, 2, 2), device).unwrap();
        let empty = |k| Tensor::zeros((1, k, 0), DType::F32, device).unwrap();
        let out = StepOutput {
            table_logits: empty(2),
            offset: slots.as_tensor().clone(),
            class_logits: empty(2),
            confidence: Tensor::new(&[[0.5f32, 0.5]], device).unwrap(),
            attention_raw: None,
            attention: None,
            relevance: Tensor::ones((1, 1), DType::F32, device).unwrap(),
            slot_features: empty(2),
        };
        let truth = StepTruth {
            table: empty(3),
            offset: Tensor::new(&[[[0f32, 0.0], [0.2, 0.0], [9.0, 9.0]]], device).unwrap(),
            class: empty(3),
            mask: Tensor::new(&[[1f32, 1.0, 0.0]], device).unwrap(),
        };
        (slots, out, truth)
    }

    fn weights(matching: ObjectMatching) -> LossWeights {
        LossWeights {
            eps: 0.1,
            sparsity: 0.0,
            table_weight: 0.1,
            class_weight: 0.05,
            share_cap: true,
            matching,
            one_to_one_share: 1.0,
        }
    }

    #[test]
    fn one_to_one_obj_gives_each_object_its_own_slot_where_the_paper_s_lets_them_share() {
        let device = Device::Cpu;
        let (slots, out, truth) = scene(&device);
        // Both slots hold a share of 1/2 = 1/J: full credit, so each cost is d / (1 + eps).
        let nearest = step_loss(&out, &truth, &weights(ObjectMatching::Nearest)).unwrap();
        let shared = f64::from(nearest.obj.to_scalar::<f32>().unwrap());
        assert!((shared - 0.2 / 1.1).abs() < 1e-3, "nearest L_obj {shared}");
        let one_to_one = step_loss(&out, &truth, &weights(ObjectMatching::OneToOne)).unwrap();
        let own = f64::from(one_to_one.obj.to_scalar::<f32>().unwrap());
        assert!((own - 2.8 / 1.1).abs() < 1e-3, "one-to-one L_obj {own}");

        // Only the one-to-one loss pulls the far slot towards object 1 (-x); the padded object pulls
        // nothing.
        let far_slot_x = |loss: &StepLoss| {
            let grads = loss.obj.backward().unwrap();
            grads.get(slots.as_tensor()).unwrap().to_vec3::<f32>().unwrap()[0][1][0]
        };
        assert_eq!(far_slot_x(&nearest), 0.0);
        assert!((far_slot_x(&one_to_one) - 1.0 / 1.1).abs() < 1e-4);

        // A blend takes its share of each.
        let blend = LossWeights { one_to_one_share: 0.25, ..weights(ObjectMatching::OneToOne) };
        let mixed = f64::from(step_loss(&out, &truth, &blend).unwrap().obj.to_scalar::<f32>().unwrap());
        assert!((mixed - (0.25 * own + 0.75 * shared)).abs() < 1e-4, "blended L_obj {mixed}");
    }

    #[test]
    fn one_to_one_obj_falls_back_to_the_nearest_slot_for_objects_beyond_the_slot_count() {
        let device = Device::Cpu;
        let (_, out, mut truth) = scene(&device);
        truth.mask = Tensor::new(&[[1f32, 1.0, 1.0]], &device).unwrap(); // three objects, two slots
        let loss = step_loss(&out, &truth, &weights(ObjectMatching::OneToOne)).unwrap();
        let obj = f64::from(loss.obj.to_scalar::<f32>().unwrap());
        // J = 3: credit min(3 * 0.5, 1) = 1. The two slots go to the two objects of least total
        // (0 -> slot 0, 1 -> slot 1: 2.8); object 2, at (9, 9), is left over at its nearest, slot 1.
        let far = (36f64 + 81.0).sqrt();
        assert!((obj - (2.8 + far) / 1.1).abs() < 1e-3, "L_obj {obj}");
    }
}

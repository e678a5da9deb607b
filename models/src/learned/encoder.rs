//! What every learned model reads from an observation: a household detection's point cloud through a
//! shared per-point MLP with max pooling, joined by the table one-hot and the offset, then two dense
//! layers; a vector observation (clustering, tracking) straight through the two dense layers.
//!
//! VarBuilder paths sit at the model's root (`point_mlp.l1`, `encoder.l2`), as OBM-Net has always
//! named them, so that its shipped checkpoints load unchanged.

use candle_core::{D, Result, Tensor};
use candle_nn::VarBuilder;

use super::BatchTensors;
use crate::features::{FeatureDims, ObsFeatures};
use crate::nn::Dense;

/// Offsets and point coordinates are a few centimetres; the networks see them scaled by this.
pub const INPUT_SCALE: f64 = 10.0;

/// Two dense layers with a ReLU between (and optionally after).
#[derive(Debug, Clone)]
pub struct Mlp2 {
    l1: Dense,
    l2: Dense,
    relu_out: bool,
}

impl Mlp2 {
    pub fn new(input: usize, hidden: usize, out: usize, relu_out: bool, vb: VarBuilder) -> Result<Self> {
        Ok(Mlp2 { l1: Dense::new(input, hidden, vb.pp("l1"))?, l2: Dense::new(hidden, out, vb.pp("l2"))?, relu_out })
    }

    /// `x` must be 2-D and contiguous (see [`Dense::forward`]).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.l2.forward(&self.l1.forward(x)?.relu()?)?;
        if self.relu_out { h.relu() } else { Ok(h) }
    }
}

/// The encoded observations of a batch at one step: `e` [B, H] and validity [B, 1] (0: an empty look).
pub struct EncodedStep {
    pub e: Tensor,
    pub valid: Tensor,
    /// Where the observations were seen, unencoded: OBM-Net's geometric attention term
    /// ([`crate::learned::ObmConfig::attend_geometry`]) compares it with each slot's decoded belief, and
    /// refuses a step without it. The encoder always gives it; `None` serves tests that hand a
    /// model without the term an encoding of their own.
    pub place: Option<DetectionPlace>,
}

/// The table one-hots [B, tables] and offsets in metres [B, 2] of a batch's detections at one step
/// (zeros for empty looks); for the vector tasks, no table and the observed point's first two
/// coordinates, the ones the slots decode.
#[derive(Debug, Clone)]
pub struct DetectionPlace {
    pub table: Option<Tensor>,
    pub offset: Tensor,
}

/// Observation encoder shared by OBM-Net and the learned baselines.
#[derive(Debug, Clone)]
pub struct ObservationEncoder {
    dims: FeatureDims,
    /// The per-point MLP of household clouds (vector tasks have none).
    point_mlp: Option<Mlp2>,
    encoder: Mlp2,
}

impl ObservationEncoder {
    /// `point_hidden`: widths of the per-point MLP; `hidden`: width of the encoding.
    pub fn new(dims: FeatureDims, point_hidden: [usize; 2], hidden: usize, vb: &VarBuilder) -> Result<Self> {
        let (point_mlp, encoder_in) = if dims.is_vector() {
            (None, dims.vector)
        } else {
            let mlp = Mlp2::new(3, point_hidden[0], point_hidden[1], true, vb.pp("point_mlp"))?;
            (Some(mlp), point_hidden[1] + dims.tables + 2)
        };
        Ok(ObservationEncoder {
            dims,
            point_mlp,
            encoder: Mlp2::new(encoder_in, hidden, hidden, true, vb.pp("encoder"))?,
        })
    }

    /// Encodes `n` household observations: table one-hots [n, tables], offsets [n, 2], and the clouds of
    /// the `m` non-empty ones [m * points, 3] with `placement` [n, m] (row i has a 1 at its cloud, empty
    /// looks have none). Returns [n, H].
    pub fn encode(&self, table: &Tensor, offset: &Tensor, points: &Tensor, placement: &Tensor) -> Result<Tensor> {
        let point_mlp = self.point_mlp.as_ref().expect("a household model encodes clouds");
        let n = table.dim(0)?;
        let m = placement.dim(1)?;
        let p = self.dims.points;
        let pooled = if m == 0 {
            let f = point_mlp.l2.weight().dim(0)?;
            Tensor::zeros((n, f), table.dtype(), table.device())?
        } else {
            let per_point = point_mlp.forward(&(points * INPUT_SCALE)?)?; // [m * P, F]
            let f = per_point.dim(1)?;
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

    /// Encodes one session's observation (inference).
    pub fn encode_one(&self, f: &ObsFeatures, device: &candle_core::Device) -> Result<EncodedStep> {
        let dims = self.dims;
        let (e, place) = if dims.is_vector() {
            let value = Tensor::from_slice(&f.value, (1, dims.vector), device)?;
            let place = DetectionPlace { table: None, offset: value.narrow(1, 0, 2)?.contiguous()? };
            (self.encode_vectors(&value)?, Some(place))
        } else {
            let table = Tensor::from_slice(&f.table, (1, dims.tables), device)?;
            let offset = Tensor::from_slice(&f.offset, (1, 2), device)?;
            let clouds = usize::from(f.valid > 0.0);
            let cloud = &f.points[..clouds * dims.points * 3];
            let points = Tensor::from_slice(cloud, (clouds * dims.points, 3), device)?;
            let placement = Tensor::ones((1, clouds), candle_core::DType::F32, device)?;
            (self.encode(&table, &offset, &points, &placement)?, Some(DetectionPlace { table: Some(table), offset }))
        };
        Ok(EncodedStep { e, valid: Tensor::from_slice(&[f.valid], (1, 1), device)?, place })
    }

    /// Encodes every observation of a batch at once, then splits them into steps.
    pub fn encode_batch(&self, batch: &BatchTensors) -> Result<Vec<EncodedStep>> {
        let (b, t) = (batch.batch, batch.steps);
        let e = if self.dims.is_vector() {
            self.encode_vectors(&batch.obs_value)?
        } else {
            self.encode(&batch.obs_table, &batch.obs_offset, &batch.obs_points, &batch.placement)?
        }
        .reshape((b, t, ()))?;
        let at_step = |x: &Tensor, i: usize| x.narrow(1, i, 1)?.squeeze(1)?.contiguous();
        let (tables, offsets) = if self.dims.is_vector() {
            (None, batch.obs_value.reshape((b, t, ()))?.narrow(2, 0, 2)?)
        } else {
            (Some(batch.obs_table.reshape((b, t, ()))?), batch.obs_offset.reshape((b, t, 2))?)
        };
        (0..t)
            .map(|i| {
                let table = tables.as_ref().map(|table| at_step(table, i)).transpose()?;
                let place = Some(DetectionPlace { table, offset: at_step(&offsets, i)? });
                Ok(EncodedStep { e: at_step(&e, i)?, valid: batch.obs_valid.narrow(1, i, 1)?.contiguous()?, place })
            })
            .collect()
    }
}

//! The shape head: a slot's object as a 32^3 occupancy grid, decoded by an MLP on a voxel's (x, y, z)
//! conditioned on the slot's hypothesis state, as the paper does after Occupancy Networks (Mescheder et
//! al. 2019).
//!
//! - [`ShapeHead`]: the network: the voxel's coordinates and the slot's feature
//!   ([`crate::learned::StepOutput::slot_features`]) through a ReLU MLP to one occupancy logit.
//! - [`clouds`]: each slot's cloud memory, the clouds the filter's attention gave it, which OBM-Net's
//!   shipped heads read beside the slot's feature (not in the paper: the slot state alone keeps little
//!   of the clouds).
//! - [`target`]: the ground truth, the object's mesh as it stands on its table (turned by its yaw).
//! - [`train`]: the second training stage. The filter is frozen: its shipped weights keep the numbers of
//!   the household reports, and the head learns what the slot states already hold about shape.
//! - [`eval`]: voxel accuracy and IoU of the matched slots on unseen meshes, with the class template
//!   (the mean training shape of the true class, turned by the true yaw) as a reference.
//!
//! The grid is the world's (`obm_world::sim::occupancy`): x and y in [-0.08, 0.08], z in [0, 0.16]
//! metres, in the object's table-aligned frame (origin at its footprint centre), cells x fastest.

pub mod clouds;
pub mod eval;
pub mod local;
pub mod reconstruction;
pub mod target;
pub mod train;

use std::path::Path;

use crate::error::{OnFile, ensure};
use candle_core::{D, DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};
use obm_world::sim::occupancy::{GRID_HALF_EXTENT, GRID_RESOLUTION, OccupancyGrid};
use serde::{Deserialize, Serialize};

use crate::learned::LearnedKind;
use crate::learned::checkpoint::{self, CheckpointMeta};
use crate::nn::Dense;

/// The name shape-head checkpoints carry in their `model` field.
pub const SHAPE_HEAD_MODEL: &str = "shape-head";

/// The head's architecture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeHeadConfig {
    /// The filter whose slot features the head reads.
    pub filter: LearnedKind,
    /// Width F of those features.
    pub feature_dim: usize,
    /// Width of every hidden layer.
    pub hidden: usize,
    /// Hidden layers after the first.
    pub layers: usize,
    /// The occupancy probability from which a voxel counts as occupied (in the scores and for meshes):
    /// chosen at the end of training on the validation episodes, to maximise IoU, as Occupancy Networks
    /// choose theirs (a head calibrated to mostly empty grids puts uncertain surfaces below 1/2).
    #[serde(default = "half")]
    pub threshold: f32,
    /// Whether the head also reads each slot's cloud memory ([`clouds::CloudMemory`], an addition to
    /// the paper): its input feature is then the slot's feature followed by [`clouds::CLOUD_WIDTH`]
    /// values. Heads from before it have none.
    #[serde(default)]
    pub clouds: bool,
    /// Whether the head also reads, at each voxel, the local cloud evidence of [`local`] (an addition to
    /// the paper): [`local::LOCAL_WIDTH`] values per voxel joining the encoded point. Heads from before
    /// it have none.
    #[serde(default)]
    pub local: bool,
}

fn half() -> f32 {
    0.5
}

impl ShapeHeadConfig {
    /// The default head for a filter with `feature_dim`-wide slot features.
    pub fn for_filter(filter: LearnedKind, feature_dim: usize) -> Self {
        ShapeHeadConfig { filter, feature_dim, hidden: 64, layers: 3, threshold: 0.5, clouds: false, local: false }
    }

    /// The same head reading the slots' cloud memory too.
    pub fn with_clouds(self, clouds: bool) -> Self {
        ShapeHeadConfig { clouds, ..self }
    }

    /// The same head reading the local cloud evidence at each voxel too.
    pub fn with_local(self, local: bool) -> Self {
        ShapeHeadConfig { local, ..self }
    }

    /// The width of what the head is conditioned on: the slot's feature, then its cloud memory if read.
    pub fn input_dim(&self) -> usize {
        self.feature_dim + if self.clouds { clouds::CLOUD_WIDTH } else { 0 }
    }

    /// The width of what the head reads at each voxel: the encoded point, then its local evidence if read.
    fn point_dim(&self) -> usize {
        ENCODED_POINT + if self.local { local::LOCAL_WIDTH } else { 0 }
    }
}

#[derive(Debug, Clone)]
pub struct ShapeHead {
    config: ShapeHeadConfig,
    /// (encoded x, y, z; feature) -> hidden.
    input: Dense,
    layers: Vec<Dense>,
    out: Dense,
}

/// Octaves of the positional encoding.
const FREQUENCIES: usize = 4;
/// Width of an encoded point: (x, y, z), then sin and cos of each at every octave.
const ENCODED_POINT: usize = 3 * (1 + 2 * FREQUENCIES);

/// Grid coordinates scaled to about [-1, 1] on every axis, with sin(2^i pi x) and cos(2^i pi x) for
/// i < [`FREQUENCIES`] (the positional encoding of NeRF): a small ReLU MLP on raw coordinates learns
/// only smooth blobs, slowly.
fn encode_points(points: &Tensor) -> Result<Tensor> {
    let e = GRID_HALF_EXTENT as f64;
    let shift = Tensor::new(&[0f32, 0.0, 1.0], points.device())?;
    let x = (points / e)?.broadcast_sub(&shift)?;
    let mut parts = vec![x.clone()];
    for i in 0..FREQUENCIES {
        let scaled = (&x * (std::f64::consts::PI * f64::from(1u32 << i)))?;
        parts.push(scaled.sin()?);
        parts.push(scaled.cos()?);
    }
    Tensor::cat(&parts, D::Minus1)
}

impl ShapeHead {
    pub fn new(config: ShapeHeadConfig, vb: VarBuilder) -> Result<Self> {
        let h = config.hidden;
        Ok(ShapeHead {
            input: Dense::new(config.point_dim() + config.input_dim(), h, vb.pp("input"))?,
            layers: (0..config.layers)
                .map(|i| Dense::new(h, h, vb.pp(format!("layers.{i}"))))
                .collect::<Result<_>>()?,
            out: Dense::new(h, 1, vb.pp("out"))?,
            config,
        })
    }

    pub fn config(&self) -> &ShapeHeadConfig {
        &self.config
    }

    /// Sets the occupancy threshold (see [`ShapeHeadConfig::threshold`]).
    pub fn set_threshold(&mut self, threshold: f32) {
        self.config.threshold = threshold;
    }

    /// What the head is conditioned on for each slot: its feature, followed by its cloud memory when the
    /// head reads it (an error if it does and there is none: a filter without slot attention).
    pub fn inputs(&self, features: &[Vec<f32>], clouds: Option<&[Vec<f32>]>) -> crate::Result<Vec<Vec<f32>>> {
        ensure!(
            features.iter().all(|f| f.len() == self.config.feature_dim),
            Invalid,
            "the shape head reads slot features of width {}, and these are not",
            self.config.feature_dim
        );
        if !self.config.clouds {
            return Ok(features.to_vec());
        }
        let clouds = clouds.ok_or_else(|| {
            crate::Error::Unsupported("this shape head reads the slots' cloud memory, which only OBM-Net keeps".into())
        })?;
        ensure!(
            clouds.len() == features.len(),
            Invalid,
            "{} cloud memories for {} slots",
            clouds.len(),
            features.len()
        );
        Ok(features.iter().zip(clouds).map(|(f, c)| [f.as_slice(), c.as_slice()].concat()).collect())
    }

    /// Occupancy logits [N, P] at `points` [N, P, 3] (grid frame, metres) for inputs [N, F]
    /// ([`Self::inputs`]): training's path.
    ///
    /// The feature joins the point at the input (Occupancy Networks' simple decoder), with the input
    /// layer split into the point's columns and the feature's, as in [`Self::grids`]: each feature goes
    /// through its columns once, not once per point. With the cloud memory's 512 values (or more) the
    /// copy of [`Self::logits_by_copy`] made the feature's share of the first layer P times the work of
    /// everything else. The feature's share reaches the points through a batched product with ones, not
    /// a broadcast, so that its gradient is a product too and not a fold over a middle dimension
    /// (measured in candle 0.11). `cargo bench -p obm-models --bench layers -- shape_head_training` compares them.
    /// `local` [N, P, [`local::LOCAL_WIDTH`]] is the local evidence ([`local`]) at each point, for a
    /// head that reads it (an error if the head reads it and none is given, or the reverse).
    pub fn logits(&self, features: &Tensor, points: &Tensor, local: Option<&Tensor>) -> Result<Tensor> {
        let (n, p, _) = points.dims3()?;
        let h = self.config.hidden;
        let columns = self.input_columns()?;
        let feature_columns = &columns.feature;
        let mut per_point = encode_points(points)?.reshape((n * p, ENCODED_POINT))?.matmul(&columns.point)?;
        match (local, &columns.local) {
            (Some(values), Some(local_columns)) => {
                per_point = (per_point + values.reshape((n * p, local::LOCAL_WIDTH))?.matmul(local_columns)?)?;
            }
            (None, None) => {}
            _ => candle_core::bail!(
                "the head reads local evidence: {}, and it was given: {}",
                self.config.local,
                local.is_some()
            ),
        }
        // [N, 1, h]: each feature through its columns, with the bias.
        let per_feature = features.detach().matmul(feature_columns)?.broadcast_add(self.input.bias())?.unsqueeze(1)?;
        let to_points = Tensor::ones((n, p, 1), per_feature.dtype(), per_feature.device())?;
        let pre_activation = (per_point + to_points.matmul(&per_feature)?.reshape((n * p, h))?)?;
        self.after_input(&pre_activation)?.reshape((n, p))
    }

    /// [`Self::logits`] written as the decoder reads: the feature copied to every point and joined to
    /// its encoding before one dense layer. The same function (a test holds them together, with their
    /// gradients); kept as the reference the split path is tested and benchmarked against.
    pub fn logits_by_copy(&self, features: &Tensor, points: &Tensor, local: Option<&Tensor>) -> Result<Tensor> {
        let (n, p, _) = points.dims3()?;
        let f = self.config.input_dim();
        let per_point = features.detach().unsqueeze(1)?.broadcast_as((n, p, f))?;
        let mut parts = vec![encode_points(points)?];
        parts.extend(local.cloned());
        parts.push(per_point.contiguous()?);
        let x = Tensor::cat(&parts, 2)?.reshape((n * p, self.config.point_dim() + f))?;
        self.after_input(&self.input.forward(&x)?)?.reshape((n, p))
    }

    /// The input layer's weight split by what it reads, transposed for right products.
    fn input_columns(&self) -> Result<InputColumns> {
        let weight = self.input.weight();
        let columns = |start: usize, width: usize| weight.narrow(1, start, width)?.t()?.contiguous();
        Ok(InputColumns {
            point: columns(0, ENCODED_POINT)?,
            local: if self.config.local { Some(columns(ENCODED_POINT, local::LOCAL_WIDTH)?) } else { None },
            feature: columns(self.config.point_dim(), self.config.input_dim())?,
        })
    }

    /// The rest of the network from the input layer's pre-activations [rows, h]: one logit per row.
    fn after_input(&self, pre_activation: &Tensor) -> Result<Tensor> {
        let mut h = pre_activation.relu()?;
        for layer in &self.layers {
            h = layer.forward(&h)?.relu()?;
        }
        self.out.forward(&h)
    }

    /// Occupancy probabilities on the whole grid for each of the inputs `features` [N, F]: N grids of 32^3 cells,
    /// x fastest (the world's order). Decoded a slab of z at a time to bound memory.
    ///
    /// The same function as [`Self::logits`] (a test holds them together). Every grid has the same
    /// points, so each point's share of the split input layer is computed once for all grids, and no
    /// graph is kept (`cargo bench -p obm-models --bench layers -- shape_head`).
    /// `local`: for a head that reads the local evidence, each grid's [`local::features`]
    /// (voxel-major, [`local::CELLS`] x [`local::LOCAL_WIDTH`]).
    pub fn grids(&self, features: &Tensor, local: Option<&[Vec<f32>]>) -> Result<Vec<Vec<f32>>> {
        let n = features.dim(0)?;
        let r = GRID_RESOLUTION;
        let h = self.config.hidden;
        let centres = voxel_centres(features.device())?;
        let columns = self.input_columns()?;
        if self.config.local != local.is_some() || local.is_some_and(|l| l.len() != n) {
            candle_core::bail!(
                "the head reads local evidence: {}, and it was given it for {n} grids: {}",
                self.config.local,
                local.is_some()
            );
        }
        // [N, h]: each grid's feature through the input layer, with the bias.
        let per_feature = features.detach().matmul(&columns.feature)?.broadcast_add(self.input.bias())?;
        let mut grids = vec![Vec::with_capacity(r * r * r); n];
        let slab = r * r * 8;
        for start in (0..r * r * r).step_by(slab) {
            // [P, h]: each point's share, the same for every grid.
            let per_point = encode_points(&centres.narrow(0, start, slab)?)?.matmul(&columns.point)?;
            let mut pre_activation = per_point.unsqueeze(0)?.broadcast_add(&per_feature.unsqueeze(1)?)?;
            if let (Some(values), Some(local_columns)) = (local, &columns.local) {
                let w = local::LOCAL_WIDTH;
                let rows: Vec<f32> =
                    values.iter().flat_map(|v| v[start * w..(start + slab) * w].iter().copied()).collect();
                let per_local = Tensor::from_vec(rows, (n * slab, w), features.device())?.matmul(local_columns)?;
                pre_activation = (pre_activation + per_local.reshape((n, slab, h))?)?;
            }
            let pre_activation = pre_activation.reshape((n * slab, h))?;
            let logits = self.after_input(&pre_activation)?.reshape((n, slab))?;
            let probs = candle_nn::ops::sigmoid(&logits)?.to_vec2::<f32>()?;
            for (grid, row) in grids.iter_mut().zip(probs) {
                grid.extend(row);
            }
        }
        Ok(grids)
    }
}

/// The input layer's weight split by what it reads, transposed for right products: the encoded
/// point's columns [E, h], the local evidence's [L, h] (heads that read it) and the feature's [F, h].
struct InputColumns {
    point: Tensor,
    local: Option<Tensor>,
    feature: Tensor,
}

/// What a shape head may read of one session's slots after a step: their features and, from filters
/// with slot attention, the cloud memory's coarse grids and fine hits ([`clouds::CloudMemory`]).
#[derive(Debug, Clone, Copy)]
pub struct SlotReadings<'a> {
    pub features: &'a [Vec<f32>],
    pub clouds: Option<&'a [Vec<f32>]>,
    pub hits: Option<&'a [Vec<local::Hit>]>,
}

impl<'a> SlotReadings<'a> {
    /// What `estimator` offers after its last step (`None` before the first, or from a method without
    /// slot features).
    pub fn of<E: crate::estimator::Estimator + ?Sized>(estimator: &'a E) -> Option<Self> {
        estimator.shape_source()?.slot_readings()
    }
}

/// A filter whose slots a shape head can read: the learned filters, through
/// [`crate::estimator::Estimator::shape_source`].
pub trait ShapeSource {
    /// The width of a slot's feature, known before the first observation (so that a head can be
    /// checked against it up front).
    fn slot_feature_dim(&self) -> usize;

    /// The slots' readings after the last step (`None` before the first).
    fn slot_readings(&self) -> Option<SlotReadings<'_>>;
}

/// The voxel centre of a grid cell index (grid frame, metres; x fastest, the world's order).
pub fn voxel_centre(cell: usize) -> [f32; 3] {
    let r = GRID_RESOLUTION;
    let c = OccupancyGrid::center_of(r, cell % r, (cell / r) % r, cell / (r * r));
    [c.x, c.y, c.z]
}

/// Every cell's [`voxel_centre`], in cell order: [32^3, 3].
pub fn voxel_centres(device: &Device) -> Result<Tensor> {
    let cells = GRID_RESOLUTION.pow(3);
    Tensor::from_vec((0..cells).flat_map(voxel_centre).collect(), (cells, 3), device)
}

/// Builds a head with its variables initialised from `seed`.
pub fn build(config: ShapeHeadConfig, seed: u64, device: &Device) -> Result<(ShapeHead, VarMap)> {
    let varmap = VarMap::new();
    let head = ShapeHead::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    checkpoint::seeded_init(&varmap, seed)?;
    Ok((head, varmap))
}

/// The checkpoint description of a head.
pub fn meta(config: &ShapeHeadConfig, training: serde_json::Value) -> crate::Result<CheckpointMeta> {
    Ok(CheckpointMeta { model: SHAPE_HEAD_MODEL.into(), config: serde_json::to_value(config)?, training })
}

/// Loads a head written by `obm train-shape`.
pub fn load(weights: &Path, device: &Device) -> crate::Result<(ShapeHead, CheckpointMeta)> {
    let meta = checkpoint::load_meta(weights)?;
    ensure!(
        meta.model == SHAPE_HEAD_MODEL,
        Checkpoint,
        "{} holds a {} model, not a shape head",
        weights.display(),
        meta.model
    );
    let config: ShapeHeadConfig = serde_json::from_value(meta.config.clone())
        .map_err(|e| crate::Error::Checkpoint(format!("the shape head's architecture is unreadable: {e}")))?;
    let mut varmap = VarMap::new();
    let head = ShapeHead::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    varmap.load(weights).on_file("load weights from", weights)?;
    Ok((head, meta))
}

/// The shipped head's file name for a filter's weights: `shape-household-a`, `shape-lstm-household-a`.
pub fn weights_name(filter_weights: &str) -> String {
    format!("shape-{filter_weights}")
}

/// Where the head of a filter checkpoint is shipped: `shape-<stem>.safetensors` beside it.
pub fn head_beside(filter_weights: &Path) -> std::path::PathBuf {
    let stem = filter_weights.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    filter_weights.with_file_name(format!("{}.safetensors", weights_name(&stem)))
}

/// Loads a head and checks that it decodes the slots of a `kind` filter with `feature_dim`-wide
/// features.
pub fn load_for(weights: &Path, kind: LearnedKind, feature_dim: usize) -> crate::Result<ShapeHead> {
    let (head, _) = load(weights, &Device::Cpu)?;
    ensure!(
        head.config().filter == kind && head.config().feature_dim == feature_dim,
        Checkpoint,
        "{} was trained on {} slots of width {}, not {}'s of width {feature_dim}",
        weights.display(),
        head.config().filter.title(),
        head.config().feature_dim,
        kind.title()
    );
    ensure!(
        !head.config().clouds || kind.has_slot_attention(),
        Unsupported,
        "{} reads the slots' cloud memory, which the {} has no slot attention to gather",
        weights.display(),
        kind.title()
    );
    Ok(head)
}

//! From episodes to the fixed-size arrays the learned models consume.
//!
//! A household observation becomes: a table one-hot, the 2D offset, the point cloud relative to the
//! offset (its shape, independent of where it stands), and a validity flag (0 for empty looks). The
//! truth becomes per-object table and class one-hots and offsets, padded to K objects with a mask.
//! A vector observation (clustering, tracking) becomes its value; its truth, the 2-D latent point in
//! place of the offset, with no tables and no classes.

use obm_world::episode::{Episode, EpisodeStep, TruthEntry};
use obm_world::{ObjectClass, Observation};

/// The shapes of a household problem's features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureDims {
    pub tables: usize,
    pub points: usize,
    pub classes: usize,
    /// Truth objects per step (K).
    pub objects: usize,
    /// Dimension of vector observations (0: household observations).
    #[serde(default)]
    pub vector: usize,
}

impl Default for FeatureDims {
    fn default() -> Self {
        FeatureDims { tables: 8, points: 64, classes: ObjectClass::ALL.len(), objects: 10, vector: 0 }
    }
}

impl FeatureDims {
    /// The dimensions of a vector task with `input`-dimensional observations.
    pub fn vector(input: usize, objects: usize) -> Self {
        FeatureDims { tables: 0, points: 0, classes: 0, objects, vector: input }
    }

    pub fn is_vector(&self) -> bool {
        self.vector > 0
    }
}

/// One observation as flat arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsFeatures {
    pub table: Vec<f32>,
    pub offset: [f32; 2],
    /// `points` x 3, relative to the offset.
    pub points: Vec<f32>,
    /// The value of a vector observation (`dims.vector` numbers).
    pub value: Vec<f32>,
    pub valid: f32,
}

/// Why an observation cannot be turned into features.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    #[error("table {0} is outside the model's {1} tables")]
    UnknownTable(u32, usize),
    #[error("the model needs point clouds and the detection has none")]
    MissingPoints,
    #[error("the model takes household detections, not vector observations")]
    WrongKind,
    #[error("the model takes {expected}-dimensional vector observations (got {got})")]
    VectorSize { expected: usize, got: usize },
}

/// Resamples a cloud to exactly `n` points (every point once while they last, then cycling), so that
/// clouds of any size feed the model deterministically.
pub fn resample(points: &[[f32; 3]], n: usize) -> Vec<[f32; 3]> {
    if points.is_empty() {
        return vec![[0.0; 3]; n];
    }
    if points.len() == n {
        return points.to_vec();
    }
    // Evenly spaced picks: a deterministic stand-in for random sampling.
    (0..n).map(|i| points[i * points.len() / n]).collect()
}

pub fn observation_features(obs: &Observation, dims: &FeatureDims) -> Result<ObsFeatures, FeatureError> {
    let mut f = ObsFeatures {
        table: vec![0.0; dims.tables],
        offset: [0.0; 2],
        points: vec![0.0; dims.points * 3],
        value: vec![0.0; dims.vector],
        valid: 0.0,
    };
    match obs {
        Observation::Empty { .. } => Ok(f),
        Observation::Vector { value, .. } if dims.is_vector() => {
            if value.len() != dims.vector {
                return Err(FeatureError::VectorSize { expected: dims.vector, got: value.len() });
            }
            f.value = value.iter().map(|&v| v as f32).collect();
            f.valid = 1.0;
            Ok(f)
        }
        Observation::Vector { .. } => Err(FeatureError::WrongKind),
        Observation::Detection { .. } if dims.is_vector() => Err(FeatureError::WrongKind),
        Observation::Detection { detection, .. } => {
            let t = detection.table as usize;
            if t >= dims.tables {
                return Err(FeatureError::UnknownTable(detection.table, dims.tables));
            }
            f.table[t] = 1.0;
            f.offset = detection.offset.map(|v| v as f32);
            let points = detection.points.as_ref().ok_or(FeatureError::MissingPoints)?;
            for (i, p) in resample(points, dims.points).into_iter().enumerate() {
                f.points[3 * i] = p[0] - f.offset[0];
                f.points[3 * i + 1] = p[1] - f.offset[1];
                f.points[3 * i + 2] = p[2];
            }
            f.valid = 1.0;
            Ok(f)
        }
    }
}

/// The truth of one step as flat arrays, padded to `dims.objects`.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthFeatures {
    /// objects x tables one-hot.
    pub table: Vec<f32>,
    /// objects x 2.
    pub offset: Vec<f32>,
    /// objects x classes one-hot.
    pub class: Vec<f32>,
    /// objects: 1 for a real object, 0 for padding.
    pub mask: Vec<f32>,
}

pub fn truth_features(truth: &[TruthEntry], dims: &FeatureDims) -> TruthFeatures {
    let mut f = TruthFeatures {
        table: vec![0.0; dims.objects * dims.tables],
        offset: vec![0.0; dims.objects * 2],
        class: vec![0.0; dims.objects * dims.classes],
        mask: vec![0.0; dims.objects],
    };
    for (j, entry) in truth.iter().take(dims.objects).enumerate() {
        match entry {
            TruthEntry::Object { table, offset, class, .. } if !dims.is_vector() => {
                f.table[j * dims.tables + (*table as usize).min(dims.tables - 1)] = 1.0;
                f.offset[2 * j] = offset[0] as f32;
                f.offset[2 * j + 1] = offset[1] as f32;
                f.class[j * dims.classes + class.index().min(dims.classes - 1)] = 1.0;
                f.mask[j] = 1.0;
            }
            // Vector tasks: the latent point takes the offset's place.
            TruthEntry::Vector { value, .. } if dims.is_vector() && value.len() >= 2 => {
                f.offset[2 * j] = value[0] as f32;
                f.offset[2 * j + 1] = value[1] as f32;
                f.mask[j] = 1.0;
            }
            _ => {}
        }
    }
    f
}

/// A batch of episodes, flattened batch-major: index (b, t) is `b * steps + t`. Episodes shorter than
/// the longest (the kitchen's: one observation per detected object) are padded with empty looks whose
/// truth has no object, which no loss term but the sparsity regulariser sees.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeBatch {
    pub batch: usize,
    pub steps: usize,
    pub dims: FeatureDims,
    pub obs_table: Vec<f32>,
    pub obs_offset: Vec<f32>,
    /// Clouds of the non-empty observations only (empty looks have none to encode), in order.
    pub obs_points: Vec<f32>,
    pub obs_valid: Vec<f32>,
    /// Values of vector observations, `dims.vector` per step.
    pub obs_value: Vec<f32>,
    /// For each cloud in `obs_points`, the flat (b, t) index of its observation.
    pub cloud_index: Vec<usize>,
    pub truth_table: Vec<f32>,
    pub truth_offset: Vec<f32>,
    pub truth_class: Vec<f32>,
    pub truth_mask: Vec<f32>,
    /// One-hot class of the object each step's observation shows (zeros for empty looks and tasks
    /// without classes), `dims.classes` per step: training's per-detection class signal.
    pub obs_class: Vec<f32>,
    /// The true object each step's observation shows (`None` for empty looks and padding): the
    /// identities training's association loss supervises with.
    pub observed: Vec<Option<u32>>,
}

impl EpisodeBatch {
    pub fn from_episodes(episodes: &[Episode], dims: &FeatureDims) -> Result<EpisodeBatch, FeatureError> {
        let steps = episodes.iter().map(|e| e.steps.len()).max().unwrap_or(0);
        let mut b = EpisodeBatch {
            batch: episodes.len(),
            steps,
            dims: *dims,
            obs_table: Vec::new(),
            obs_offset: Vec::new(),
            obs_points: Vec::new(),
            obs_valid: Vec::new(),
            obs_value: Vec::new(),
            cloud_index: Vec::new(),
            truth_table: Vec::new(),
            truth_offset: Vec::new(),
            truth_class: Vec::new(),
            truth_mask: Vec::new(),
            obs_class: Vec::new(),
            observed: Vec::new(),
        };
        let padding = EpisodeStep { obs: Observation::Empty { t: 0 }, observed: None, robot: None, truth: Vec::new() };
        for ep in episodes {
            for step in ep.steps.iter().chain(std::iter::repeat(&padding)).take(steps) {
                let o = observation_features(&step.obs, dims)?;
                b.obs_table.extend(o.table);
                b.obs_offset.extend(o.offset);
                if o.valid > 0.0 {
                    b.cloud_index.push(b.obs_valid.len());
                    b.obs_points.extend(o.points);
                }
                b.obs_valid.push(o.valid);
                b.obs_value.extend(o.value);
                let t = truth_features(&step.truth, dims);
                b.truth_table.extend(t.table);
                b.truth_offset.extend(t.offset);
                b.truth_class.extend(t.class);
                b.truth_mask.extend(t.mask);
                let mut class = vec![0.0; dims.classes];
                if let Some(c) = crate::metrics::observed_class(step).filter(|_| dims.classes > 0) {
                    class[c.index().min(dims.classes - 1)] = 1.0;
                }
                b.obs_class.extend(class);
                b.observed.push(step.observed.filter(|_| o.valid > 0.0));
            }
        }
        Ok(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use obm_world::episode::Split;
    use obm_world::sim::{KitchenConfig, TaskSpec};

    #[test]
    fn a_batch_pads_shorter_episodes_with_object_free_empty_looks() {
        let spec = TaskSpec::Kitchen(KitchenConfig::default());
        let episodes = spec.generate_range(Split::Train, 0, 0..12);
        let lengths: Vec<usize> = episodes.iter().map(|e| e.steps.len()).collect();
        let longest = *lengths.iter().max().unwrap();
        assert!(lengths.iter().any(|&l| l < longest), "kitchen episodes differ in length: {lengths:?}");
        let dims = FeatureDims::default();
        let b = EpisodeBatch::from_episodes(&episodes, &dims).unwrap();
        assert_eq!(b.steps, longest);
        for (e, &len) in lengths.iter().enumerate() {
            for t in 0..longest {
                let i = e * longest + t;
                let objects: f32 = b.truth_mask[i * dims.objects..(i + 1) * dims.objects].iter().sum();
                if t >= len {
                    assert_eq!((b.obs_valid[i], objects), (0.0, 0.0), "episode {e} step {t} is padding");
                } else {
                    let seen = episodes[e].steps[t].truth.len() as f32;
                    assert_eq!(objects, seen, "episode {e} step {t} keeps its truth");
                }
            }
        }
        assert_eq!(b.cloud_index.len(), b.obs_valid.iter().filter(|&&v| v > 0.0).count());
    }
}

//! Checkpoints: the weights as safetensors and, beside them, a JSON file with the architecture and how
//! the weights were made (command, seed, iterations, validation figures).

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::SlotFilter;
use crate::Error;
use crate::error::{OnFile, Result, ensure};

/// The repository's `models/weights`, where `obm train` writes and everything else finds the shipped
/// checkpoints: `$OBM_WEIGHTS_DIR` if set, else `models/weights` in the working directory (the
/// checkout `obm` runs in) or the nearest directory above it that has one (tests run in their
/// crate's directory, `server/` or `viewer/`), else this crate's `weights/` in the checkout it was
/// built from. The working directory comes before the build's checkout because several checkouts
/// may share one build: Cargo does not rebuild a crate moved to another path, so the checkout baked
/// in at compile time may be another clone's, or one since deleted (CI's clones share a target
/// directory).
pub fn shipped_weights_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("OBM_WEIGHTS_DIR") {
        return PathBuf::from(dir);
    }
    let here = PathBuf::from("models/weights");
    if here.is_dir() {
        return here;
    }
    let above = std::env::current_dir()
        .ok()
        .and_then(|cwd| cwd.ancestors().skip(1).map(|d| d.join("models/weights")).find(|d| d.is_dir()));
    above.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights"))
}

/// What is written beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// The model's kind: "obm", "lstm", "set-transformer".
    pub model: String,
    /// The model's architecture (its `Config`, which depends on the kind).
    pub config: serde_json::Value,
    /// Free-form description of the training run (task, configuration, command, seed, progress).
    pub training: serde_json::Value,
}

impl CheckpointMeta {
    pub fn new<M: SlotFilter>(config: &M::Config, training: serde_json::Value) -> Result<Self> {
        Ok(CheckpointMeta { model: M::KIND.name().into(), config: serde_json::to_value(config)?, training })
    }

    /// The architecture, if the checkpoint holds an `M`.
    pub fn config_of<M: SlotFilter>(&self) -> Result<M::Config> {
        ensure!(
            self.model == M::KIND.name(),
            Checkpoint,
            "the checkpoint holds a {} model, not {}",
            self.model,
            M::KIND.name()
        );
        // Configs refuse unknown fields: a field this build does not know is an architecture it would
        // otherwise silently build without (a checkpoint written by a newer obm).
        serde_json::from_value(self.config.clone()).map_err(|e| {
            Error::Checkpoint(format!("the checkpoint's architecture is unreadable (one written by a newer obm?): {e}"))
        })
    }
}

/// `weights.safetensors` -> `weights.json`.
pub fn meta_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// `weights.safetensors` -> `weights.optimizer.safetensors`: the optimiser's state beside a
/// checkpoint, which `--resume` (and a warm start) continue from.
pub fn optimizer_path(weights: &Path) -> PathBuf {
    weights.with_extension("optimizer.safetensors")
}

pub fn save(varmap: &VarMap, meta: &CheckpointMeta, weights: &Path) -> Result<()> {
    if let Some(dir) = weights.parent() {
        std::fs::create_dir_all(dir).on_file("create", dir)?;
    }
    // Write to temporary names and rename, so that an interrupted save never leaves a torn checkpoint.
    let tmp = weights.with_extension("safetensors.tmp");
    varmap.save(&tmp).on_file("write", &tmp)?;
    let meta_tmp = weights.with_extension("json.tmp");
    std::fs::write(&meta_tmp, serde_json::to_string_pretty(meta)?).on_file("write", &meta_tmp)?;
    std::fs::rename(&tmp, weights).on_file("rename into place", weights)?;
    std::fs::rename(&meta_tmp, meta_path(weights)).on_file("rename into place", &meta_path(weights))?;
    Ok(())
}

pub fn load_meta(weights: &Path) -> Result<CheckpointMeta> {
    let path = meta_path(weights);
    let text = std::fs::read_to_string(&path).on_file("read", &path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::Checkpoint(format!("{} is not a checkpoint description: {e}", path.display())))
}

/// Loads a checkpoint of an `M`: the architecture from the JSON, then the weights into a freshly built
/// model.
pub fn load<M: SlotFilter>(weights: &Path, device: &Device) -> Result<(M, VarMap, CheckpointMeta)> {
    let meta = load_meta(weights)?;
    let config =
        meta.config_of::<M>().map_err(|e| Error::Checkpoint(format!("cannot load {}: {e}", weights.display())))?;
    let mut varmap = VarMap::new();
    let net = M::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    varmap.load(weights).on_file("load weights from", weights)?;
    Ok((net, varmap, meta))
}

/// Initialises every variable from `seed`, visiting them in name order (the VarMap is a HashMap):
/// dense and recurrent weights U(-1/sqrt(fan_in), 1/sqrt(fan_in)), biases 0, layer-norm gains 1,
/// learned embeddings (`*.init`: slots, the Set Transformer's observation token) N(0, 0.1^2).
pub fn seeded_init(varmap: &VarMap, seed: u64) -> candle_core::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data = varmap.data().lock().expect("varmap lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let shape = var.shape().clone();
        let n = shape.elem_count();
        let values: Vec<f32> = if name.ends_with(".init") {
            let normal = Normal::new(0.0f32, 0.1).expect("valid normal");
            (0..n).map(|_| normal.sample(&mut rng)).collect()
        } else if name.contains("bias") {
            vec![0.0; n]
        } else if name.contains("norm") && name.ends_with("weight") {
            vec![1.0; n]
        } else {
            let fan_in = *shape.dims().last().unwrap_or(&1) as f32;
            let bound = 1.0 / fan_in.sqrt();
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        var.set(&Tensor::from_vec(values, shape, var.device())?)?;
    }
    Ok(())
}

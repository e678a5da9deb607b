//! Training OBM-Net on the simulated household, episodes generated on the fly.
//!
//! The recipe follows ../shared/design/TRAINING-NOTES.md (measured to avoid slot collapse); every
//! number is a field of [`TrainConfig`], and docs/training.md records the choices the paper leaves open:
//! - Gumbel noise on the attention logits, scale 1.0 ramped linearly to 0 over the first 40%;
//! - eps of L_obj annealed geometrically from 1.0 to 0.05 over the first 50%, then constant;
//! - sparsity weight 0 for the first 20%, then a linear ramp to 0.1 over the next 30%;
//! - AdamW, lr 1e-3 with cosine decay to 5e-5, batch 32, fresh episodes every batch, gradient-norm
//!   clipping at 1.0; losses summed over objects and slots, averaged over batch and time.

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result};
use candle_core::{Device, Tensor};
use obm_world::episode::{Episode, Split};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, CheckpointMeta};
use super::estimator::step_of;
use super::loss::{LossWeights, StepTruth, step_loss};
use super::{BatchTensors, ObmConfig, ObmNet, build, parameter_count};
use crate::features::EpisodeBatch;
use crate::metrics::{HouseholdReport, LastSeen};
use crate::optim::AdamW;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub configuration: Configuration,
    pub iterations: u64,
    pub batch: usize,
    pub lr: f64,
    pub lr_min: f64,
    pub weight_decay: f64,
    pub clip_norm: f64,
    pub gumbel_scale: f64,
    /// Share of training over which the Gumbel noise ramps to 0.
    pub gumbel_until: f64,
    pub eps_start: f64,
    pub eps_end: f64,
    pub eps_until: f64,
    pub sparsity: f64,
    pub sparsity_from: f64,
    pub sparsity_until: f64,
    pub table_weight: f64,
    pub class_weight: f64,
    /// See [`LossWeights::share_cap`].
    #[serde(default)]
    pub share_cap: bool,
    pub seed: u64,
    pub validate_every: u64,
    pub validation_episodes: u64,
    pub checkpoint_every: u64,
    pub model: ObmConfig,
}

impl TrainConfig {
    pub fn household(configuration: Configuration) -> Self {
        TrainConfig {
            configuration,
            iterations: 3000,
            batch: 32,
            lr: 1e-3,
            lr_min: 5e-5,
            weight_decay: 1e-4,
            clip_norm: 1.0,
            gumbel_scale: 1.0,
            gumbel_until: 0.4,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_until: 0.5,
            sparsity: 0.1,
            sparsity_from: 0.2,
            sparsity_until: 0.5,
            table_weight: 0.1,
            class_weight: 0.05,
            share_cap: true,
            seed: 0,
            validate_every: 250,
            validation_episodes: 64,
            checkpoint_every: 100,
            model: ObmConfig::default(),
        }
    }

    /// The schedule at `iteration`: (Gumbel scale, loss weights, learning rate).
    pub fn schedule(&self, iteration: u64) -> (f64, LossWeights, f64) {
        let p = iteration as f64 / self.iterations.max(1) as f64;
        let gumbel = self.gumbel_scale * (1.0 - p / self.gumbel_until).max(0.0);
        let eps = if p >= self.eps_until {
            self.eps_end
        } else {
            self.eps_start * (self.eps_end / self.eps_start).powf(p / self.eps_until)
        };
        let ramp =
            ((p - self.sparsity_from) / (self.sparsity_until - self.sparsity_from)).clamp(0.0, 1.0);
        let lr =
            self.lr_min + 0.5 * (self.lr - self.lr_min) * (1.0 + (std::f64::consts::PI * p).cos());
        let weights = LossWeights {
            eps,
            sparsity: self.sparsity * ramp,
            table_weight: self.table_weight,
            class_weight: self.class_weight,
            share_cap: self.share_cap,
        };
        (gumbel, weights, lr)
    }
}

/// Progress of a training run, reported after every iteration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Progress {
    pub iteration: u64,
    pub iterations: u64,
    pub loss: f64,
    pub obj: f64,
    pub slot: f64,
    pub sparse: f64,
    pub grad_norm: f64,
    pub sequences_per_second: f64,
    /// Table accuracy at 10 / 25 / 50 observations on held-out test meshes (when validated).
    pub validation: Option<[f64; 3]>,
}

/// The truth of step `t` of a batch.
fn step_truth(b: &BatchTensors, t: usize) -> candle_core::Result<StepTruth> {
    let at = |x: &Tensor| {
        x.narrow(1, t, 1)
            .and_then(|x| x.squeeze(1))
            .and_then(|x| x.contiguous())
    };
    Ok(StepTruth {
        table: at(&b.truth_table)?,
        offset: at(&b.truth_offset)?,
        class: at(&b.truth_class)?,
        mask: at(&b.truth_mask)?,
    })
}

/// Gumbel(0, 1) noise [B, K] from our own seeded stream.
fn gumbel(
    rng: &mut ChaCha8Rng,
    b: usize,
    k: usize,
    scale: f64,
    device: &Device,
) -> candle_core::Result<Tensor> {
    let v: Vec<f32> = (0..b * k)
        .map(|_| {
            let u: f64 = rng.random_range(1e-9..1.0);
            (-(-u.ln()).ln() * scale) as f32
        })
        .collect();
    Tensor::from_vec(v, (b, k), device)
}

/// Household metrics of a model on episodes, batched inference without noise.
pub fn validate(net: &ObmNet, episodes: &[Episode], device: &Device) -> Result<HouseholdReport> {
    let mut report = HouseholdReport::new();
    for chunk in episodes.chunks(64) {
        let batch = EpisodeBatch::from_episodes(chunk, &net.config.dims)?;
        let tensors = BatchTensors::new(&batch, device)?;
        let outputs = net.unroll(&tensors, |_| None)?;
        let mut last_seen = vec![LastSeen::default(); chunk.len()];
        for (t, out) in outputs.iter().enumerate() {
            for (b, ep) in chunk.iter().enumerate() {
                last_seen[b].record(t, ep.steps[t].observed);
                let step = step_of(out, b)?;
                report.add(t + 1, &step.hypotheses, &ep.steps[t].truth, |o| {
                    last_seen[b].since(t, o)
                });
            }
        }
        report.episodes += chunk.len();
    }
    Ok(report)
}

/// The held-out episodes validation uses (test meshes, a seed of their own).
pub fn validation_episodes(config: &TrainConfig) -> Vec<Episode> {
    let c = HouseholdConfig::new(config.configuration);
    (0..config.validation_episodes)
        .map(|i| household::generate(&c, Split::Test, 0x5EED_0BAD, i).episode)
        .collect()
}

/// Trains (or resumes) and writes checkpoints to `weights`. `command` is recorded beside them.
pub fn train(
    config: &TrainConfig,
    weights: &PathBuf,
    resume: bool,
    command: &str,
    mut on_progress: impl FnMut(&Progress),
) -> Result<HouseholdReport> {
    let device = Device::Cpu;
    let (net, varmap) = build(config.model, config.seed, &device)?;
    let mut opt = AdamW::new(&varmap, config.lr, config.weight_decay)?;
    let mut start = 0;
    if resume && weights.exists() {
        let meta = checkpoint::load_meta(weights)?;
        anyhow::ensure!(
            meta.config == config.model,
            "the checkpoint's architecture differs from this run's"
        );
        let mut vm = varmap.clone();
        vm.load(weights)
            .with_context(|| format!("cannot resume from {}", weights.display()))?;
        opt.load(&weights.with_extension("optimizer.safetensors"))?;
        start = opt.step;
    }
    let parameters = parameter_count(&varmap);
    let validation = validation_episodes(config);

    // Episodes are generated on a thread of their own while the model trains.
    let (tx, rx) = mpsc::sync_channel::<(u64, EpisodeBatch)>(2);
    let producer_config = config.clone();
    let dims = config.model.dims;
    std::thread::spawn(move || {
        let c = HouseholdConfig::new(producer_config.configuration);
        for it in start..producer_config.iterations {
            let b = producer_config.batch as u64;
            let episodes: Vec<Episode> = (it * b..(it + 1) * b)
                .map(|i| household::generate(&c, Split::Train, producer_config.seed, i).episode)
                .collect();
            let batch = EpisodeBatch::from_episodes(&episodes, &dims)
                .expect("simulated episodes fit the model");
            if tx.send((it, batch)).is_err() {
                return;
            }
        }
    });

    let mut last_report = HouseholdReport::new();
    let started = Instant::now();
    let mut done = 0u64;
    for (it, batch) in rx.iter() {
        let (scale, weights_now, lr) = config.schedule(it);
        opt.lr = lr;
        let tensors = BatchTensors::new(&batch, &device)?;
        // Exploration noise from a stream per iteration, so a resumed run draws what the original would.
        let mut noise_rng =
            ChaCha8Rng::seed_from_u64(config.seed ^ it.wrapping_mul(0x6A09_E667_F3BC_C909));
        let k = config.model.slots;
        let outputs = net.unroll(&tensors, |_| {
            (scale > 0.0)
                .then(|| gumbel(&mut noise_rng, batch.batch, k, scale, &device))
                .transpose()
                .ok()
                .flatten()
        })?;
        let mut total = Tensor::zeros((), candle_core::DType::F32, &device)?;
        let (mut obj, mut slot, mut sparse) = (0.0, 0.0, 0.0);
        for (t, out) in outputs.iter().enumerate() {
            let l = step_loss(out, &step_truth(&tensors, t)?, &weights_now)?;
            total = (total + &l.total)?;
            obj += f64::from(l.obj.to_scalar::<f32>()?);
            slot += f64::from(l.slot.to_scalar::<f32>()?);
            sparse += f64::from(l.sparse.to_scalar::<f32>()?);
        }
        let steps = outputs.len() as f64;
        let loss = (total / steps)?;
        let mut grads = loss.backward()?;
        let grad_norm = opt.clip(&mut grads, config.clip_norm)?;
        opt.apply(&grads)?;
        done += 1;

        let iteration = it + 1;
        let mut progress = Progress {
            iteration,
            iterations: config.iterations,
            loss: f64::from(loss.to_scalar::<f32>()?),
            obj: obj / steps,
            slot: slot / steps,
            sparse: sparse / steps,
            grad_norm,
            sequences_per_second: (done * config.batch as u64) as f64
                / started.elapsed().as_secs_f64(),
            validation: None,
        };
        anyhow::ensure!(
            progress.loss.is_finite(),
            "the loss diverged at iteration {iteration}"
        );
        let last = iteration == config.iterations;
        if iteration % config.validate_every == 0 || last {
            last_report = validate(&net, &validation, &device)?;
            let acc = |s| {
                last_report
                    .tally(s)
                    .map(|t| t.table_accuracy())
                    .unwrap_or(0.0)
            };
            progress.validation = Some([acc(10), acc(25), acc(50)]);
        }
        if iteration % config.checkpoint_every == 0 || last {
            let meta = CheckpointMeta {
                model: "obm".into(),
                config: config.model,
                training: serde_json::json!({
                    "task": "household",
                    "configuration": config.configuration,
                    "command": command,
                    "seed": config.seed,
                    "iteration": iteration,
                    "parameters": parameters,
                    "train_config": config,
                    "last_validation": progress.validation,
                }),
            };
            checkpoint::save(&varmap, &meta, weights)?;
            opt.save(&weights.with_extension("optimizer.safetensors"))?;
        }
        on_progress(&progress);
    }
    Ok(last_report)
}

//! The shape head's training: a second stage on a frozen filter.
//!
//! Why a second stage: the filter's shipped weights stay those the household, fetch and kitchen reports
//! measured, and the head's cost (a few hundred voxels per matched slot) stays out of the filter's
//! training. The price: the head can only use what the slot states already keep about shape, learnt for
//! tables, offsets and classes (docs/training.md).
//!
//! Each round simulates a few training episodes (training meshes), runs the frozen filter over them and
//! matches every true object to a slot every few observations, as the metrics do; the head then takes
//! gradient steps on random pairs of that pool, each with a sample of voxels: three quarters uniform over
//! the grid, one quarter among the occupied voxels (so thin shapes are not drowned by empty space),
//! importance-weighted back to uniform. Loss: binary cross-entropy on the occupancy logits. With
//! [`Pairing::Holding`] each object is paired with the slot holding its detections rather than the slot
//! the metrics match to it (see there why). With `extra_meshes` the training episodes also show the
//! extra training meshes, so the head sees a hundred instances per class instead of ten.
//!
//! Resuming: each checkpoint also writes the optimiser's state (`<stem>.optimizer.safetensors`) and the
//! voxel sampler's position, and the rounds are drawn from the iteration number, so a run continued from
//! a checkpoint takes the steps the uninterrupted run would have taken, bit for bit.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use crate::Error;
use crate::error::{OnFile, Result, ensure, fail};
use candle_core::{Device, Tensor};
use obm_world::episode::Split;
use obm_world::object::MeshId;
use obm_world::sim::TaskSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::eval::{
    MemoryReading, Pairing, ShapeReport, SlotMatch, THRESHOLD_CANDIDATES, best_threshold, evaluate_shapes,
    match_logits, slot_matches,
};
use super::target::{CELLS, aligned_occupancy};
use super::{ShapeHead, ShapeHeadConfig, build, meta, voxel_centre};
use crate::learned::TrainTask;
use crate::learned::checkpoint;
use crate::learned::{SlotFilter, parameter_count};
use crate::optim::{AdamW, cosine_decay};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeTrainConfig {
    pub task: TrainTask,
    pub iterations: u64,
    /// Episodes simulated per round of the pool.
    pub episodes_per_round: usize,
    /// Gradient steps per round.
    pub steps_per_round: u64,
    /// Matched slots per gradient step.
    pub pairs: usize,
    /// Voxels sampled per pair.
    pub points: usize,
    /// Objects are matched after every `match_every`-th observation (from the 5th).
    pub match_every: usize,
    pub lr: f64,
    /// With a value, the learning rate decays from `lr` to it along a cosine over the iterations;
    /// without, it stays at `lr` (a constant rate levels off early: lab/TRAINING-NOTEBOOK.md).
    #[serde(default)]
    pub lr_min: Option<f64>,
    pub weight_decay: f64,
    pub seed: u64,
    /// Whether the head also reads the slots' cloud memory ([`super::clouds`]; OBM-Net only).
    #[serde(default)]
    pub clouds: bool,
    /// Whether the head also reads the local evidence of the slots' fine hits at each voxel
    /// ([`super::local`]; OBM-Net only).
    #[serde(default)]
    pub local: bool,
    /// Which slot each training object is paired with ([`Pairing`]); validation always scores the
    /// matched slot, as the shape metrics do.
    #[serde(default)]
    pub pairing: Pairing,
    /// Whether the training episodes also draw from the extra training meshes
    /// ([`obm_world::sim::shapes::EXTRA_TRAIN_INSTANCES`] per class beside the standard ten; validation
    /// and every test stay on the unseen test meshes).
    #[serde(default)]
    pub extra_meshes: bool,
    /// Width of the head's hidden layers (absent from older checkpoints, whose heads have 64).
    #[serde(default = "default_hidden")]
    pub hidden: usize,
    pub validate_every: u64,
    pub validation_episodes: u64,
    pub checkpoint_every: u64,
}

fn default_hidden() -> usize {
    64
}

impl Default for ShapeTrainConfig {
    fn default() -> Self {
        ShapeTrainConfig {
            task: TrainTask::Household(obm_world::sim::Configuration::A),
            iterations: 3000,
            episodes_per_round: 8,
            steps_per_round: 4,
            pairs: 32,
            points: 512,
            match_every: 5,
            lr: 1e-3,
            lr_min: None,
            weight_decay: 1e-4,
            seed: 0,
            clouds: false,
            local: false,
            pairing: Pairing::Matched,
            extra_meshes: false,
            hidden: default_hidden(),
            validate_every: 500,
            validation_episodes: 64,
            checkpoint_every: 100,
        }
    }
}

impl ShapeTrainConfig {
    /// The learning rate of the step after `done` steps: constant, or the cosine from `lr` (the first
    /// step) to `lr_min` (the last).
    pub fn learning_rate(&self, done: u64) -> f64 {
        match self.lr_min {
            None => self.lr,
            Some(lr_min) => {
                let share = done as f64 / self.iterations.saturating_sub(1).max(1) as f64;
                cosine_decay(self.lr, lr_min, share.min(1.0))
            }
        }
    }
}

/// Progress after every gradient step.
#[derive(Debug, Clone)]
pub struct ShapeProgress {
    pub iteration: u64,
    pub iterations: u64,
    pub loss: f64,
    /// The step's learning rate.
    pub lr: f64,
    /// Voxel accuracy on the step's sampled voxels (threshold 1/2).
    pub sample_accuracy: f64,
    pub pairs_per_second: f64,
    /// Threshold, voxel accuracy and IoU at the last report step on the validation episodes, when
    /// validated (the threshold that maximises the IoU, see [`super::ShapeHeadConfig::threshold`]).
    pub validation: Option<(f32, f64, f64)>,
}

/// Each (mesh, yaw bits) target of a round: the table-aligned grid and its occupied cells.
pub type Targets = HashMap<(MeshId, u64), (Vec<bool>, Vec<usize>)>;

/// Points [N, P, 3], labels [N, P] and importance weights [N, P] for a minibatch of pairs.
///
/// Voxels are drawn from a mixture, three quarters uniform and one quarter among the occupied ones; each
/// is weighted by uniform / mixture probability, so the weighted loss is the loss under uniform
/// sampling (what voxel accuracy measures, and a head calibrated to it thresholds at 1/2) with less
/// variance on the few occupied voxels.
pub fn sample_voxels(
    pairs: &[&SlotMatch],
    points: usize,
    truths: &mut Targets,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
    let n = pairs.len() * points;
    let (mut xyz, mut labels, mut weights) = (Vec::with_capacity(n * 3), Vec::with_capacity(n), Vec::with_capacity(n));
    for m in pairs {
        let (grid, occupied) = truths.entry((m.mesh, m.yaw.to_bits())).or_insert_with(|| {
            let grid = aligned_occupancy(m.mesh, m.yaw);
            let occupied = (0..CELLS).filter(|&c| grid[c]).collect();
            (grid, occupied)
        });
        let share = if occupied.is_empty() { 0.0 } else { 0.25 };
        let occupied_weight = occupied.len() as f32 / ((1.0 - share) * occupied.len() as f32 + share * CELLS as f32);
        for p in 0..points {
            let cell = if share > 0.0 && p % 4 == 3 {
                occupied[rng.random_range(0..occupied.len())]
            } else {
                rng.random_range(0..CELLS)
            };
            xyz.extend(voxel_centre(cell));
            labels.push(f32::from(u8::from(grid[cell])));
            weights.push(if grid[cell] { occupied_weight } else { 1.0 / (1.0 - share) });
        }
    }
    let shape = (pairs.len(), points);
    Ok((
        Tensor::from_vec(xyz, (pairs.len(), points, 3), device)?,
        Tensor::from_vec(labels, shape, device)?,
        Tensor::from_vec(weights, shape, device)?,
    ))
}

/// Weighted mean binary cross-entropy of `logits` against 0/1 `labels`:
/// max(x, 0) - x y + log(1 + e^-|x|), weighted by `weights`.
pub fn bce_with_logits(logits: &Tensor, labels: &Tensor, weights: &Tensor) -> candle_core::Result<Tensor> {
    let softplus = logits.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    let loss = (logits.relu()? - (logits * labels)? + softplus)?;
    (loss * weights)?.sum_all()? / f64::from(weights.sum_all()?.to_scalar::<f32>()?)
}

/// Where a resumed run picks up: the checkpoint's step count, its threshold and its voxel sampler's
/// position, read after the head's and optimiser's variables were set from it.
struct ResumePoint {
    iteration: u64,
    threshold: f32,
    rng_word_pos: u128,
    command: String,
}

/// Sets `varmap` and `opt` from the checkpoint at `weights` and returns where its run stopped. Refuses a
/// checkpoint of another filter, architecture or configuration (only the iteration count may grow):
/// a resumed run continues the same run.
fn resume_from(
    weights: &Path,
    filter_weights: &Path,
    config: &ShapeTrainConfig,
    head_config: &ShapeHeadConfig,
    varmap: &mut candle_nn::VarMap,
    opt: &mut AdamW,
) -> Result<ResumePoint> {
    let cannot = |e: &dyn std::fmt::Display| Error::Checkpoint(format!("cannot resume {}: {e}", weights.display()));
    let (held_head, meta) = super::load(weights, &Device::Cpu).map_err(|e| cannot(&e))?;
    let training = &meta.training;
    let command = training["command"].as_str().unwrap_or("?").to_owned();
    let held: ShapeTrainConfig = serde_json::from_value(training["train_config"].clone()).map_err(|e| cannot(&e))?;
    let held_filter = training["filter_weights"].as_str().unwrap_or("?");
    let filter_name = filter_weights.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    ensure!(
        held_filter == filter_name,
        Checkpoint,
        "{} is the head of {held_filter}, not of {filter_name}: resume it on its own filter",
        weights.display()
    );
    ensure!(
        ShapeTrainConfig { iterations: config.iterations, ..held } == *config,
        Checkpoint,
        "{} was trained by `{command}`, whose settings differ from this run's: resume it with that \
         command and --resume (only --iterations may change)",
        weights.display()
    );
    ensure!(
        ShapeHeadConfig { threshold: head_config.threshold, ..*held_head.config() } == *head_config,
        Checkpoint,
        "{} has another architecture than this run's head",
        weights.display()
    );
    ensure!(
        held.lr_min.is_none() || held.iterations == config.iterations,
        Checkpoint,
        "{} decays its learning rate over {} iterations (--lr-min): resume it with --iterations {}",
        weights.display(),
        held.iterations,
        held.iterations
    );
    let iteration = training["iteration"].as_u64().ok_or_else(|| cannot(&"it names no iteration"))?;
    ensure!(
        iteration < config.iterations,
        Checkpoint,
        "{} has already trained for {iteration} iterations: pass a larger --iterations to train it further",
        weights.display()
    );
    let rng_word_pos = training["rng_word_pos"].as_str().and_then(|s| s.parse().ok()).ok_or_else(|| {
        Error::Checkpoint(format!("{} was written before train-shape could resume", weights.display()))
    })?;
    varmap.load(weights).map_err(|e| cannot(&e))?;
    let optimizer = checkpoint::optimizer_path(weights);
    opt.load(&optimizer).on_file("read the optimiser state", &optimizer)?;
    ensure!(
        opt.step == iteration,
        Checkpoint,
        "{} holds the optimiser of step {}, the head of step {iteration}",
        optimizer.display(),
        opt.step
    );
    Ok(ResumePoint { iteration, threshold: held_head.config().threshold, rng_word_pos, command })
}

/// Trains a shape head on the frozen `net` and writes it to `weights` (with `filter_weights`, the
/// filter's checkpoint, and `command` recorded beside it), or with `resume` continues the run whose
/// checkpoint `weights` holds: the resumed run draws what the uninterrupted one would have. Returns the
/// head as written (its threshold chosen on validation) and its last validation.
pub fn train_shape_head<M: SlotFilter>(
    net: &M,
    filter_weights: &Path,
    config: &ShapeTrainConfig,
    weights: &Path,
    command: &str,
    resume: bool,
    mut on_progress: impl FnMut(&ShapeProgress),
) -> Result<(ShapeHead, ShapeReport)> {
    let device = Device::Cpu;
    let head_config = ShapeHeadConfig {
        hidden: config.hidden,
        ..ShapeHeadConfig::for_filter(M::KIND, net.slot_feature_dim())
            .with_clouds(config.clouds)
            .with_local(config.local)
    };
    let (mut head, mut varmap) = build(head_config, config.seed, &device)?;
    let parameters = parameter_count(&varmap);
    let mut opt = AdamW::new(&varmap, config.lr, config.weight_decay)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5A4E_0001);
    let (start, command) = if resume {
        let point = resume_from(weights, filter_weights, config, &head_config, &mut varmap, &mut opt)?;
        head.set_threshold(point.threshold);
        rng.set_word_pos(point.rng_word_pos);
        (point.iteration, point.command)
    } else {
        (0, command.to_owned())
    };
    let spec = config.task.spec();
    let validation: Vec<_> = spec.generate_range(Split::Test, 0x5EED_0BAD ^ 0x5A4E, 0..config.validation_episodes);
    let mut training_spec = spec.clone();
    if config.extra_meshes {
        let TaskSpec::Household(household) = &mut training_spec else {
            fail!(Invalid, "extra training meshes exist for the household task only");
        };
        household.extra_training_meshes = true;
    }
    let steps = config.task.report_steps();
    let mut truths = HashMap::new();
    let mut pool: Vec<SlotMatch> = Vec::new();
    let mut last_report = None;
    let started = Instant::now();
    for it in start..config.iterations {
        if it % config.steps_per_round == 0 || it == start {
            let round = it / config.steps_per_round;
            let n = config.episodes_per_round as u64;
            let episodes: Vec<_> =
                (round * n..(round + 1) * n).map(|i| training_spec.generate(Split::Train, config.seed, i)).collect();
            let every = config.match_every.max(1);
            let reading = MemoryReading::of(&head_config);
            pool = slot_matches(net, &episodes, |t| t >= 5 && t % every == 0, reading, config.pairing, &device)?;
            truths.clear();
        }
        ensure!(!pool.is_empty(), Invalid, "the training episodes have no objects to learn shapes from");
        let pairs: Vec<&SlotMatch> = (0..config.pairs).map(|_| &pool[rng.random_range(0..pool.len())]).collect();
        let (points, labels, importance) = sample_voxels(&pairs, config.points, &mut truths, &mut rng, &device)?;
        let logits = match_logits(&head, &pairs, &points, &device)?;
        let loss = bce_with_logits(&logits, &labels, &importance)?;
        let grads = loss.backward()?;
        opt.lr = config.learning_rate(it);
        opt.apply(&grads)?;

        let predicted = logits.ge(0.0)?.to_dtype(candle_core::DType::F32)?;
        let sample_accuracy =
            f64::from(predicted.eq(&labels)?.to_dtype(candle_core::DType::F32)?.mean_all()?.to_scalar::<f32>()?);
        let iteration = it + 1;
        let mut progress = ShapeProgress {
            iteration,
            iterations: config.iterations,
            loss: f64::from(loss.to_scalar::<f32>()?),
            lr: opt.lr,
            sample_accuracy,
            pairs_per_second: ((iteration - start) as usize * config.pairs) as f64 / started.elapsed().as_secs_f64(),
            validation: None,
        };
        if !progress.loss.is_finite() {
            return Err(Error::Diverged { loss: "shape loss", iteration });
        }
        let last = iteration == config.iterations;
        if iteration % config.validate_every == 0 || last {
            let at = &steps[steps.len() - 1..];
            let chosen = best_threshold(net, &head, &validation, at, &THRESHOLD_CANDIDATES, &device)?;
            head.set_threshold(chosen.0);
            progress.validation = Some(chosen);
            if last {
                last_report = Some(evaluate_shapes(net, &head, &validation, at, &device, |_| ())?);
            }
        }
        if iteration % config.checkpoint_every == 0 || last {
            let meta = meta(
                head.config(),
                serde_json::json!({
                    "task": config.task,
                    "filter": M::KIND,
                    "filter_weights": filter_weights.file_name().map(|f| f.to_string_lossy().into_owned()),
                    "command": command,
                    "seed": config.seed,
                    "iteration": iteration,
                    // As a string: JSON numbers do not hold 128 bits.
                    "rng_word_pos": rng.get_word_pos().to_string(),
                    "parameters": parameters,
                    "train_config": config,
                    "last_validation": progress.validation.map(|(t, a, i)| serde_json::json!({"threshold": t, "voxel_accuracy": a, "iou": i})),
                }),
            )?;
            checkpoint::save(&varmap, &meta, weights)?;
            opt.save(&checkpoint::optimizer_path(weights))?;
        }
        on_progress(&progress);
    }
    let report = last_report.ok_or_else(|| Error::Invalid("nothing to train: zero iterations".into()))?;
    Ok((head, report))
}

//! The training loop of every learned filter (OBM-Net and the baselines: the same data, losses and
//! schedule), on episodes of a [`TrainTask`] generated on the fly.
//!
//! The recipe is the one measured to avoid slot collapse; every
//! number is a field of [`TrainConfig`], and docs/training.md records the choices the paper leaves open:
//! - Gumbel noise on the attention logits, scale 1.0 ramped linearly to 0 over the first 40%;
//! - eps of L_obj annealed geometrically from 1.0 to 0.05 over the first 50%, then constant;
//! - sparsity weight 0 for the first 20%, then a linear ramp to 0.1 over the next 30%;
//! - AdamW, lr 1e-3 with cosine decay to 5e-5, batch 32, fresh episodes every batch, gradient-norm
//!   clipping at 1.0; losses summed over objects and slots, averaged over batch and time.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use crate::Error;
use crate::error::{OnFile, Result, ensure};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use obm_world::episode::{Episode, Split};
use obm_world::sim::{Configuration, TaskSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::checkpoint::{self, CheckpointMeta};
use super::loss::{
    LossWeights, ObjectMatching, PlaceTarget, SequenceLoss, detection_association_loss, detection_class_loss,
    detection_commit_loss, detection_place_loss, sequence_loss,
};
use super::{
    BatchTensors, LearnedConfig, LearnedKind, LstmNet, ObmNet, SetTransformerNet, SlotFilter, TrainTask, Validation,
    build, parameter_count, validate, validation_episodes,
};
use crate::features::{EpisodeBatch, FeatureDims};
use crate::optim::{AdamW, Clipping};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub task: TrainTask,
    pub iterations: u64,
    pub batch: usize,
    pub lr: f64,
    pub lr_min: f64,
    pub weight_decay: f64,
    pub clip_norm: f64,
    /// Whether `clip_norm` bounds the global gradient norm (the shipped recipes) or each tensor's.
    #[serde(default)]
    pub clipping: Clipping,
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
    /// How L_obj picks each object's slot: the paper's nearest slot in every shipped recipe (see
    /// [`ObjectMatching`]).
    #[serde(default)]
    pub matching: ObjectMatching,
    /// See [`LossWeights::one_to_one_share`].
    #[serde(default = "super::loss::whole")]
    pub one_to_one_share: f64,
    /// Weight of an extra, per-detection class loss: the cross-entropy of the detected object's class
    /// under the class heads of the slots the detection was written to (weighted by the attention,
    /// held fixed). Not in the paper; 0 (off) in every shipped recipe. An experiment on why the set
    /// loss alone teaches no classes (lab/NOTEBOOK.md, Shapes).
    #[serde(default)]
    pub detection_class_weight: f64,
    /// Weight of an extra, per-detection place loss: the table cross-entropy and offset distance of
    /// the detection under the slots it was written to (weighted by the attention, held fixed), so
    /// that a slot shows where what it was given was seen. Not in the paper; 0 (off) in every shipped
    /// recipe. An experiment on why a slot shows the detection's table only 60% of the time right
    /// after the update (lab/NOTEBOOK.md, Shapes).
    #[serde(default)]
    pub detection_place_weight: f64,
    /// When set, the place loss is a warm-up: its weight falls linearly from `detection_place_weight`
    /// to 0 at this share of training and stays 0 after it, so the paper's loss alone finishes the run
    /// (the constant weight made a run unstable after 3,500 iterations: lab/runs/README.md).
    /// `None`: the weight is constant.
    #[serde(default)]
    pub detection_place_until: Option<f64>,
    /// Which slots the place loss asks to show the detection's place (see [`PlaceTarget`]).
    #[serde(default)]
    pub detection_place_target: PlaceTarget,
    /// Weight of an extra, per-detection commitment loss, `-ln(r max_k a_k)`: each detection written
    /// whole (relevance 1) into one slot (all of the kept attention). The update `u_k` still sees the
    /// slot's old state, so a committed write can average what the slot held with what it sees; what
    /// it loses is the blend of a slot's old and new decodings, which on the shipped household-a sits
    /// 4 cm from the detection and on its table 70% of the time when `r a < 0.3`, against 1 cm and
    /// 100% when `r a > 0.8`. Fine-tunes with it make the write almost exact and move none of the
    /// household metrics (lab/TRAINING-NOTEBOOK.md). Not in the paper; 0 (off) in every shipped recipe;
    /// OBM-Net only (the baselines have no attention).
    #[serde(default)]
    pub detection_commit_weight: f64,
    /// Weight of an extra, per-detection association loss, supervised by the simulator's object
    /// identities ([`detection_association_loss`]): a detection of an object seen before goes to the
    /// slot its last detection went to, and one of a new object to a slot that holds no other object.
    /// After 10 observations on A, 15% of the objects seen have had their slot written over by another
    /// object's detection, mostly on the same table (`lab/examples/stale_slots.rs`). Not in the
    /// paper; 0.5 in the shipped household-a recipe and 1 in tracking's, 0 (off) in the others;
    /// OBM-Net only.
    #[serde(default)]
    pub detection_association_weight: f64,
    /// The teleporting class's jump probability per dynamics step in the training episodes (None:
    /// the simulator's 0.05): more jumps for a memory to learn them from. Validation and every
    /// evaluation keep the simulator's law. Household tasks only; not in the paper; unset in every
    /// shipped recipe.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teleport_probability: Option<f64>,
    pub seed: u64,
    pub validate_every: u64,
    pub validation_episodes: u64,
    pub checkpoint_every: u64,
    pub model: LearnedConfig,
}

impl TrainConfig {
    /// The household recipe (see docs/training.md).
    pub fn household(configuration: Configuration) -> Self {
        TrainConfig {
            task: TrainTask::Household(configuration),
            iterations: 3000,
            batch: 32,
            lr: 1e-3,
            lr_min: 5e-5,
            weight_decay: 1e-4,
            clip_norm: 1.0,
            clipping: Clipping::Global,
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
            matching: ObjectMatching::Nearest,
            one_to_one_share: 1.0,
            detection_class_weight: 0.0,
            detection_place_weight: 0.0,
            detection_place_until: None,
            detection_place_target: PlaceTarget::Attended,
            detection_commit_weight: 0.0,
            detection_association_weight: 0.0,
            teleport_probability: None,
            seed: 0,
            validate_every: 250,
            validation_episodes: 64,
            checkpoint_every: 100,
            model: LearnedKind::Obm.default_config(FeatureDims::default()),
        }
        .with_model(LearnedKind::Obm)
    }

    /// The same recipe for another learned model (its default architecture for the task).
    /// On the household task OBM-Net's slot update is the bounded one ([`super::ObmConfig::bounded_update`]):
    /// measured better on A and B (docs/training.md; fresh runs on C learnt a degenerate memory with
    /// either); the vector tasks keep the linear one (no better on tracking).
    pub fn with_model(mut self, kind: LearnedKind) -> Self {
        self.model = kind.default_config(self.task.dims());
        if let (LearnedConfig::Obm(c), TrainTask::Household(_)) = (&mut self.model, self.task) {
            c.bounded_update = true;
        }
        self
    }

    /// The name of the weights this run writes: `household-a`, `lstm-household-a`, ...
    pub fn weights_name(&self) -> String {
        self.model.kind().weights_name(&self.task.weights_name())
    }

    /// The kitchen: the household recipe on its short episodes (about 8 observations of up to 4 objects),
    /// validated on more of them.
    pub fn kitchen() -> Self {
        let mut c = TrainConfig::household(Configuration::A);
        c.task = TrainTask::Kitchen;
        c.iterations = 1500;
        c.validation_episodes = 256;
        // The shipped kitchen weights have the linear slot update: the bounded one is unmeasured there.
        c.with_model(LearnedKind::Obm)
    }

    /// The illustrative tasks: the recipe measured for them (batch 64, the paper's L_obj weighting).
    pub fn vector(task: TrainTask) -> Self {
        let mut c = TrainConfig::household(Configuration::A);
        c.task = task;
        c.batch = 64;
        c.iterations = 1500;
        c.share_cap = false;
        // Tracking's matched MSE is heavy-tailed: on 256 episodes the same weights measured .16-.33
        // at 40 observations across seeds (standard error ~.05), on 1,000 ~.027 (lab/NOTEBOOK.md).
        c.validation_episodes = if task == TrainTask::Tracking { 1000 } else { 256 };
        c.model = LearnedKind::Obm.default_config(task.dims());
        c
    }

    /// The schedule at `iteration`: (Gumbel scale, loss weights, learning rate).
    pub fn schedule(&self, iteration: u64) -> (f64, LossWeights, f64) {
        let p = self.share_done(iteration);
        let gumbel = self.gumbel_scale * (1.0 - p / self.gumbel_until).max(0.0);
        let eps = if p >= self.eps_until {
            self.eps_end
        } else {
            self.eps_start * (self.eps_end / self.eps_start).powf(p / self.eps_until)
        };
        let ramp = ((p - self.sparsity_from) / (self.sparsity_until - self.sparsity_from)).clamp(0.0, 1.0);
        let lr = crate::optim::cosine_decay(self.lr, self.lr_min, p);
        let weights = LossWeights {
            eps,
            sparsity: self.sparsity * ramp,
            table_weight: self.table_weight,
            class_weight: self.class_weight,
            share_cap: self.share_cap,
            matching: self.matching,
            one_to_one_share: self.one_to_one_share,
        };
        (gumbel, weights, lr)
    }

    /// The weight of the per-detection place loss at `iteration` (see
    /// [`TrainConfig::detection_place_until`]).
    pub fn detection_place_weight_at(&self, iteration: u64) -> f64 {
        match self.detection_place_until {
            None => self.detection_place_weight,
            Some(until) => {
                self.detection_place_weight * (1.0 - self.share_done(iteration) / until.max(f64::EPSILON)).max(0.0)
            }
        }
    }

    /// The share of the run done at `iteration`, what every schedule is a function of.
    fn share_done(&self, iteration: u64) -> f64 {
        iteration as f64 / self.iterations.max(1) as f64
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
    /// At a validation: the largest gradient norm (before clipping) since the previous one, and the
    /// variables that carried most of the squared gradient over those iterations, with their shares
    /// (at most [`GRADIENT_SHARES`], largest first). Empty otherwise.
    pub grad_norm_max: f64,
    pub gradient_shares: Vec<(String, f64)>,
    pub sequences_per_second: f64,
    /// Validation figures when validated: table accuracy at 10 / 25 / 50 observations on held-out test
    /// meshes (household), or errors per observation count (clustering, tracking).
    pub validation: Option<Vec<(String, f64)>>,
}

/// How many variables a validation line names as carrying the gradient.
pub const GRADIENT_SHARES: usize = 3;

/// Squared gradient norms per variable, summed since the last validation: which parameters the large
/// norms come from (the household runs clip norms of 10-10,000 to 1).
struct GradientTally {
    squared: Vec<f64>,
    max_norm: f64,
}

impl GradientTally {
    fn new(variables: usize) -> Self {
        GradientTally { squared: vec![0.0; variables], max_norm: 0.0 }
    }

    fn add(&mut self, norm: f64, squared: &[f64]) {
        self.max_norm = self.max_norm.max(norm);
        for (sum, x) in self.squared.iter_mut().zip(squared) {
            *sum += x;
        }
    }

    /// The largest shares, by name, and resets the tally.
    fn take<'a>(&mut self, names: impl Iterator<Item = &'a str>) -> (f64, Vec<(String, f64)>) {
        let total: f64 = self.squared.iter().sum();
        let mut shares: Vec<(String, f64)> =
            names.zip(&self.squared).map(|(n, &x)| (n.to_string(), x / total.max(f64::MIN_POSITIVE))).collect();
        shares.sort_by(|a, b| b.1.total_cmp(&a.1));
        shares.truncate(GRADIENT_SHARES);
        let max = self.max_norm;
        *self = GradientTally::new(self.squared.len());
        (max, shares)
    }
}

/// Gumbel(0, 1) noise [B, K] from our own seeded stream.
fn gumbel(rng: &mut ChaCha8Rng, b: usize, k: usize, scale: f64, device: &Device) -> candle_core::Result<Tensor> {
    let v: Vec<f32> = (0..b * k)
        .map(|_| {
            let u: f64 = rng.random_range(1e-9..1.0);
            (-(-u.ln()).ln() * scale) as f32
        })
        .collect();
    Tensor::from_vec(v, (b, k), device)
}

/// Where a run starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// From the seeded initialisation, at iteration 0.
    Fresh,
    /// From the checkpoint being written (weights, optimiser state and iteration), if it exists.
    Resume,
    /// From another checkpoint of a model that lacks some of this run's variables (an added module,
    /// such as [`super::ObmConfig::attend_geometry`]): its weights, optimiser state and iteration,
    /// every variable it lacks at zero, so that an additive module starts switched off and the run
    /// continues the checkpoint's function and schedule. The variables it has must have this run's
    /// shapes.
    WarmStart(PathBuf),
}

/// How far a call of [`train`] goes: to the end of the recipe's `iterations`, or to a checkpoint before
/// it (a session's share of a long run), from which `--resume` continues exactly as if the run had
/// never stopped: the schedule is the recipe's either way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StopAt(pub Option<u64>);

/// Trains (or resumes) and writes checkpoints to `weights`. `command` is recorded beside them.
pub fn train(
    config: &TrainConfig,
    weights: &PathBuf,
    start: &Start,
    stop: StopAt,
    command: &str,
    on_progress: impl FnMut(&Progress),
) -> Result<Validation> {
    ensure!(config.model.dims() == config.task.dims(), Invalid, "the model's dimensions do not fit the task");
    let run = Run { config, weights, start, stop, command };
    match config.model {
        LearnedConfig::Obm(c) => train_model::<ObmNet>(c, &run, on_progress),
        LearnedConfig::Lstm(c) => train_model::<LstmNet>(c, &run, on_progress),
        LearnedConfig::SetTransformer(c) => train_model::<SetTransformerNet>(c, &run, on_progress),
    }
}

/// What one call of [`train`] was asked to do.
struct Run<'a> {
    config: &'a TrainConfig,
    weights: &'a PathBuf,
    start: &'a Start,
    stop: StopAt,
    command: &'a str,
}

/// Sets every variable of `varmap` that `source` holds to its value there and the others to zero;
/// returns the names set to zero. Refuses a variable whose shape differs, and a tensor of `source`
/// that `varmap` lacks (a module the run would silently drop).
pub fn load_warm_start(varmap: &VarMap, source: &Path) -> Result<Vec<String>> {
    let held = candle_core::safetensors::load(source, &Device::Cpu).on_file("read the weights of", source)?;
    let data = varmap.data().lock().expect("varmap lock");
    let mut dropped: Vec<&String> = held.keys().filter(|name| !data.contains_key(*name)).collect();
    dropped.sort();
    ensure!(
        dropped.is_empty(),
        Checkpoint,
        "{} holds {dropped:?}, which this run's model lacks: warm starts add modules, they do not remove them",
        source.display()
    );
    let mut zeroed = Vec::new();
    for (name, var) in data.iter() {
        match held.get(name) {
            Some(t) => {
                ensure!(
                    t.shape() == var.shape(),
                    Checkpoint,
                    "{} holds {name} as {:?}, this run's model as {:?}: warm starts add modules, they do not resize them",
                    source.display(),
                    t.dims(),
                    var.dims()
                );
                var.set(t)?;
            }
            None => {
                var.set(&var.zeros_like()?)?;
                zeroed.push(name.clone());
            }
        }
    }
    zeroed.sort();
    Ok(zeroed)
}

fn train_model<M: SlotFilter>(
    model: M::Config,
    run: &Run<'_>,
    mut on_progress: impl FnMut(&Progress),
) -> Result<Validation> {
    let Run { config, weights, start: how, stop, command } = *run;
    // The last iteration this call runs: the recipe's, or the one it was asked to stop after.
    let end = stop.0.map_or(config.iterations, |n| n.min(config.iterations));
    let device = Device::Cpu;
    let (net, varmap) = build::<M>(model, config.seed, &device)?;
    let mut opt = AdamW::new(&varmap, config.lr, config.weight_decay)?;
    let mut start = 0;
    match how {
        Start::Resume if weights.exists() => {
            let meta = checkpoint::load_meta(weights)?;
            ensure!(
                meta.config_of::<M>()? == model,
                Checkpoint,
                "the checkpoint's architecture differs from this run's"
            );
            let mut vm = varmap.clone();
            vm.load(weights).on_file("resume from", weights)?;
            opt.load(&checkpoint::optimizer_path(weights))?;
            start = opt.step;
        }
        Start::WarmStart(source) => {
            // The kind must match; the architecture differs by the modules the run adds.
            checkpoint::load_meta(source)?
                .config_of::<M>()
                .map_err(|e| Error::Checkpoint(format!("cannot warm-start from {}: {e}", source.display())))?;
            load_warm_start(&varmap, source)?;
            // The optimiser keeps zero moments for the variables the checkpoint lacks.
            opt.load(&checkpoint::optimizer_path(source)).on_file("read the optimiser state of", source)?;
            start = opt.step;
        }
        Start::Resume | Start::Fresh => {}
    }
    let parameters = parameter_count(&varmap);
    let validation = validation_episodes(config);

    // Episodes are generated on a thread of their own while the model trains.
    let (tx, rx) = mpsc::sync_channel::<(u64, EpisodeBatch)>(2);
    let producer_config = config.clone();
    let dims = config.model.dims();
    std::thread::spawn(move || {
        let mut spec = producer_config.task.spec();
        if let (Some(probability), TaskSpec::Household(household)) = (producer_config.teleport_probability, &mut spec) {
            household.dynamics.teleport = obm_world::sim::TeleportSchedule::Random { probability };
        }
        for it in start..end {
            let b = producer_config.batch as u64;
            let episodes: Vec<Episode> =
                (it * b..(it + 1) * b).map(|i| spec.generate(Split::Train, producer_config.seed, i)).collect();
            let batch = EpisodeBatch::from_episodes(&episodes, &dims).expect("simulated episodes fit the model");
            if tx.send((it, batch)).is_err() {
                return;
            }
        }
    });

    let mut last_report = None;
    let mut gradients = GradientTally::new(opt.var_names().count());
    let started = Instant::now();
    let mut done = 0u64;
    for (it, batch) in rx.iter() {
        let (scale, weights_now, lr) = config.schedule(it);
        opt.lr = lr;
        let tensors = BatchTensors::new(&batch, &device)?;
        // Exploration noise from a stream per iteration, so a resumed run draws what the original would.
        let mut noise_rng = ChaCha8Rng::seed_from_u64(config.seed ^ it.wrapping_mul(0x6A09_E667_F3BC_C909));
        let k = config.model.slots();
        let outputs = net.unroll(&tensors, |_| {
            (scale > 0.0).then(|| gumbel(&mut noise_rng, batch.batch, k, scale, &device)).transpose().ok().flatten()
        })?;
        let SequenceLoss { mut total, obj, slot, sparse } = sequence_loss(&outputs, &tensors, &weights_now)?;
        if config.detection_class_weight > 0.0 {
            total = (total + (detection_class_loss(&outputs, &tensors)? * config.detection_class_weight)?)?;
        }
        let place_weight = config.detection_place_weight_at(it);
        if place_weight > 0.0 {
            total =
                (total + (detection_place_loss(&outputs, &tensors, config.detection_place_target)? * place_weight)?)?;
        }
        if config.detection_association_weight > 0.0 {
            total = (total + (detection_association_loss(&outputs, &tensors)? * config.detection_association_weight)?)?;
        }
        if config.detection_commit_weight > 0.0 {
            total = (total + (detection_commit_loss(&outputs, &tensors)? * config.detection_commit_weight)?)?;
        }
        let steps = outputs.len() as f64;
        let loss = (total / steps)?;
        let mut grads = loss.backward()?;
        let (grad_norm, squared) = opt.clip_reporting(&mut grads, config.clip_norm, config.clipping)?;
        gradients.add(grad_norm, &squared);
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
            grad_norm_max: 0.0,
            gradient_shares: vec![],
            sequences_per_second: (done * config.batch as u64) as f64 / started.elapsed().as_secs_f64(),
            validation: None,
        };
        if !progress.loss.is_finite() {
            return Err(Error::Diverged { loss: "loss", iteration });
        }
        let last = iteration == end;
        if iteration % config.validate_every == 0 || last {
            let report = validate(&net, &config.task, &validation, &device)?;
            progress.validation = Some(report.figures());
            (progress.grad_norm_max, progress.gradient_shares) = gradients.take(opt.var_names());
            last_report = Some(report);
        }
        if iteration % config.checkpoint_every == 0 || last {
            let meta = CheckpointMeta::new::<M>(
                &model,
                serde_json::json!({
                    "task": config.task,
                    "command": command,
                    "seed": config.seed,
                    "iteration": iteration,
                    "parameters": parameters,
                    "train_config": config,
                    "last_validation": progress.validation,
                }),
            )?;
            checkpoint::save(&varmap, &meta, weights)?;
            opt.save(&checkpoint::optimizer_path(weights))?;
        }
        on_progress(&progress);
    }
    last_report.ok_or_else(|| Error::Invalid(format!("nothing to train: the run had already reached iteration {end}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gradient_tally_names_the_largest_shares_since_the_last_take_and_starts_over() {
        let names = ["a", "b", "c", "d"];
        let mut tally = GradientTally::new(names.len());
        tally.add(3.0, &[1.0, 6.0, 0.0, 2.0]);
        tally.add(10.0, &[1.0, 90.0, 0.0, 0.0]);
        let (max, shares) = tally.take(names.into_iter());
        assert_eq!(max, 10.0);
        let named: Vec<&str> = shares.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(named, ["b", "a", "d"]);
        assert!((shares[0].1 - 0.96).abs() < 1e-12, "{shares:?}");
        assert!((shares[1].1 - 0.02).abs() < 1e-12, "{shares:?}");
        let (max, shares) = tally.take(names.into_iter());
        assert_eq!(max, 0.0);
        assert!(shares.iter().all(|(_, s)| *s == 0.0));
    }
}

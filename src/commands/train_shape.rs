//! `obm train-shape`: trains the shape head of a learned filter (a second stage: the filter is frozen).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use obm_models::learned::TrainTask;
use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::shape::eval::{Pairing, ShapeReport};
use obm_models::shape::train::{ShapeTrainConfig, train_shape_head};
use obm_models::shape::{self, ShapeHead};
use obm_world::sim::Configuration;

#[derive(Args, Debug)]
pub struct TrainShapeArgs {
    /// Household class configuration of the filter: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// The filter whose slots the head decodes: obm, lstm or set-transformer.
    #[arg(long, default_value = "obm")]
    pub model: LearnedKind,
    /// The filter's checkpoint (default: its shipped weights for the configuration).
    #[arg(long)]
    pub filter_weights: Option<PathBuf>,
    #[arg(long, default_value_t = 3000)]
    pub iterations: u64,
    /// The learning rate (of the first step, with --lr-min).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Decay the learning rate from --lr to this along a cosine over the iterations (default: keep it
    /// at --lr).
    #[arg(long)]
    pub lr_min: Option<f64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Validation episodes (test split, unseen meshes).
    #[arg(long, default_value_t = 64)]
    pub validation_episodes: u64,
    #[arg(long, default_value_t = 500)]
    pub validate_every: u64,
    /// Let the head read each slot's cloud memory beside its state: the clouds the filter's attention
    /// gave the slot (OBM-Net only; an addition to the paper, see `obm_models::shape::clouds`).
    #[arg(long)]
    pub clouds: bool,
    /// Let the head also read, at each voxel, the local evidence of the slot's fine hits: where its
    /// clouds hit the 32^3 grid, near each voxel and above or below it (OBM-Net only; an addition to
    /// the paper, see `obm_models::shape::local`).
    #[arg(long)]
    pub local: bool,
    /// Which slot each training object is paired with: `matched` (the slot the household metrics match
    /// to it, what the shape metrics score) or `holding` (the slot its last detection went to, while no
    /// other object's has gone there since: the head learns to draw what a slot holds; OBM-Net only).
    /// Validation scores the matched slot either way.
    #[arg(long, default_value_t = Pairing::Matched)]
    pub pairing: Pairing,
    /// Let the training episodes also show the extra training meshes (90 more per class beside the
    /// standard ten, from the same shape families; validation and tests stay on the unseen test meshes).
    /// Not in the paper, whose head sees the task's training meshes only.
    #[arg(long)]
    pub extra_meshes: bool,
    /// Width of the head's hidden layers.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub hidden: u64,
    /// The head's checkpoint (default: models/weights/shape-<filter weights>.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite --out if it holds a checkpoint.
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Continue the run whose checkpoint --out holds, with the settings that started it (only
    /// --iterations may change); it draws what the uninterrupted run would have.
    #[arg(long)]
    pub resume: bool,
}

struct Train<'a> {
    filter_weights: &'a Path,
    config: &'a ShapeTrainConfig,
    out: &'a Path,
    command: String,
    resume: bool,
    bar: ProgressBar,
}

impl FilterFn<anyhow::Result<(ShapeHead, ShapeReport)>> for Train<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> Result<(ShapeHead, ShapeReport)> {
        let bar = self.bar;
        let mut first = true;
        let report =
            train_shape_head(net, self.filter_weights, self.config, self.out, &self.command, self.resume, |p| {
                if std::mem::take(&mut first) && self.resume {
                    // Start the bar and its rate where the checkpoint stopped, not at 0.
                    bar.set_position(p.iteration - 1);
                    bar.reset_eta();
                    let line = format!("resuming {} after iteration {}", self.out.display(), p.iteration - 1);
                    if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) }
                }
                bar.set_position(p.iteration);
                bar.set_message(format!(
                    "loss {:.4}, sampled voxels right {:.3}, lr {:.1e}, {:.0} pairs/s",
                    p.loss, p.sample_accuracy, p.lr, p.pairs_per_second
                ));
                if let Some((threshold, accuracy, iou)) = p.validation {
                    let line = format!(
                        "iteration {}: loss {:.4}; validation: voxel accuracy {accuracy:.4}, IoU {iou:.3} \
                     (occupied from p = {threshold:.2})",
                        p.iteration, p.loss
                    );
                    if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) }
                }
            })?;
        bar.finish_and_clear();
        Ok(report)
    }
}

pub fn run(args: &TrainShapeArgs) -> Result<()> {
    let task = TrainTask::Household(args.config);
    if !(args.lr.is_finite() && args.lr > 0.0) {
        bail!("--lr must be a positive number, not {}", args.lr);
    }
    if let Some(lr_min) = args.lr_min
        && !(lr_min.is_finite() && (0.0..=args.lr).contains(&lr_min))
    {
        bail!("--lr-min must lie between 0 and --lr ({}), not {lr_min}", args.lr);
    }
    for (set, flag) in [(args.clouds, "--clouds"), (args.local, "--local")] {
        if set && !args.model.has_slot_attention() {
            bail!(
                "{flag} needs slot attention to gather the clouds with, which only OBM-Net has (not the {})",
                args.model.title()
            );
        }
    }
    if args.pairing == Pairing::Holding && !args.model.has_slot_attention() {
        bail!(
            "--pairing holding needs slot attention to see which slot holds an object, which only OBM-Net has (not the {})",
            args.model.title()
        );
    }
    let filter_weights = args.filter_weights.clone().unwrap_or_else(|| task.shipped_weights_of(args.model));
    if !filter_weights.exists() {
        bail!("no {} weights at {}: train the filter first (obm train)", args.model.title(), filter_weights.display());
    }
    let stem = filter_weights.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("models/weights/{}.safetensors", shape::weights_name(&stem))));
    if args.resume && !out.exists() {
        bail!("--resume: {} holds no checkpoint to continue", out.display());
    }
    if out.exists() && !args.force && !args.resume {
        bail!(
            "{} already holds a checkpoint: pass --resume to continue it, --force to overwrite it, or --out to \
             write elsewhere",
            out.display()
        );
    }
    let config = ShapeTrainConfig {
        task,
        iterations: args.iterations,
        lr: args.lr,
        lr_min: args.lr_min,
        seed: args.seed,
        clouds: args.clouds,
        local: args.local,
        pairing: args.pairing,
        extra_meshes: args.extra_meshes,
        hidden: args.hidden as usize,
        validation_episodes: args.validation_episodes,
        validate_every: args.validate_every.max(1),
        ..ShapeTrainConfig::default()
    };
    let bar = ProgressBar::new(config.iterations).with_style(
        ProgressStyle::with_template("{spinner} train-shape [{bar:30}] {pos}/{len} {msg} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let command = super::command_line();
    let train =
        Train { filter_weights: &filter_weights, config: &config, out: &out, command, resume: args.resume, bar };
    let (head, report) = LearnedNet::load(args.model, &filter_weights)?.with(train)?;
    let last = report.last();
    println!("occupied from p = {:.2} (the threshold with the best validation IoU)", head.config().threshold);
    println!(
        "validation ({} episodes, unseen meshes, after {} observations): voxel accuracy {:.4}, IoU {:.3} \
         (class template: {:.4}, {:.3}; {} objects)",
        report.episodes,
        report.at.keys().next_back().copied().unwrap_or(0),
        last.accuracy(),
        last.iou(),
        last.template_accuracy(),
        last.template_iou(),
        last.objects
    );
    println!("checkpoint: {}", out.display());
    Ok(())
}

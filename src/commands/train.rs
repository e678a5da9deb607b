//! `obm train`: trains OBM-Net with a progress bar; checkpoints are resumable with `--resume`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use obm_models::obm::train::{TrainConfig, train};
use obm_world::episode::Task;
use obm_world::sim::Configuration;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The task to train on (household for now).
    #[arg(long, default_value = "household")]
    pub task: Task,
    /// Household class configuration: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    #[arg(long, default_value_t = 3000)]
    pub iterations: u64,
    /// Episodes per batch.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Checkpoint file (default: models/weights/household-<config>.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from the checkpoint at --out (weights, optimiser state and iteration).
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 250)]
    pub validate_every: u64,
    /// Weight of the table cross-entropy in the loss distance (default: TrainConfig's).
    #[arg(long)]
    pub table_weight: Option<f64>,
    /// Weight of the class cross-entropy in the loss distance.
    #[arg(long)]
    pub class_weight: Option<f64>,
    /// Also write the training scalars as a Rerun recording (losses, gradient norm, validation).
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
    /// Use the paper's L_obj weighting 1/(c + eps) instead of the share-capped one.
    #[arg(long)]
    pub paper_obj_weighting: bool,
}

pub fn run(args: &TrainArgs) -> Result<()> {
    if args.task != Task::Household {
        bail!(
            "training covers the household task so far (got --task {})",
            args.task
        );
    }
    let mut config = TrainConfig::household(args.config);
    config.iterations = args.iterations;
    config.batch = args.batch;
    config.lr = args.lr;
    config.seed = args.seed;
    config.validate_every = args.validate_every.max(1);
    config.table_weight = args.table_weight.unwrap_or(config.table_weight);
    config.class_weight = args.class_weight.unwrap_or(config.class_weight);
    config.share_cap = !args.paper_obj_weighting;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "models/weights/household-{}.safetensors",
            args.config.to_string().to_lowercase()
        ))
    });
    let command = std::env::args().collect::<Vec<_>>().join(" ");

    let bar = ProgressBar::new(config.iterations).with_style(
        ProgressStyle::with_template("{spinner} train [{bar:30}] {pos}/{len} {msg} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let recorder = args
        .record
        .as_ref()
        .map(|path| {
            obm_viewer::TrainingRecorder::create(
                path,
                &format!("household-{}-{}", args.config, args.seed),
            )
        })
        .transpose()?;
    let mut last_validation = String::new();
    let report = train(&config, &out, args.resume, &command, |p| {
        if let Some(r) = &recorder {
            let mut scalars = vec![
                ("loss/total", p.loss),
                ("loss/obj", p.obj),
                ("loss/slot", p.slot),
                ("loss/sparse", p.sparse),
                ("grad_norm", p.grad_norm),
                ("sequences_per_second", p.sequences_per_second),
            ];
            if let Some([a, b, c]) = p.validation {
                scalars.extend([
                    ("validation/table_accuracy_10", a),
                    ("validation/table_accuracy_25", b),
                    ("validation/table_accuracy_50", c),
                ]);
            }
            // A recording that cannot be written must not stop training.
            if let Err(e) = r.log(p.iteration, &scalars) {
                eprintln!("warning: training recording: {e:#}");
            }
        }
        bar.set_position(p.iteration);
        if let Some([a, b, c]) = p.validation {
            last_validation = format!(" val acc {a:.3}/{b:.3}/{c:.3}");
            let line = format!(
                "iteration {}: loss {:.4} (obj {:.4} slot {:.4} sparse {:.3}) |g| {:.2}, {:.1} seq/s; table accuracy at 10/25/50: {a:.3} / {b:.3} / {c:.3}",
                p.iteration, p.loss, p.obj, p.slot, p.sparse, p.grad_norm, p.sequences_per_second
            );
            // A hidden bar (no terminal) swallows println: fall back to stderr so logs keep the line.
            if bar.is_hidden() {
                eprintln!("{line}")
            } else {
                bar.println(line)
            }
        }
        bar.set_message(format!(
            "loss {:.4} {:.1} seq/s{last_validation}",
            p.loss, p.sequences_per_second
        ));
    })?;
    bar.finish_and_clear();
    if let Some(r) = recorder {
        r.finish()?;
    }
    for (steps, tally) in &report.at {
        println!(
            "after {steps:>2} observations: table accuracy {:.3}, position error {:.3} ({} objects)",
            tally.table_accuracy(),
            tally.position_error(),
            tally.objects
        );
    }
    println!("checkpoint: {}", out.display());
    Ok(())
}

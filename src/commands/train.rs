//! `obm train`: trains OBM-Net (or a learned baseline) with a progress bar; checkpoints are resumable
//! with `--resume`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use obm_models::learned::ObmNet;
use obm_models::learned::checkpoint;
use obm_models::learned::loss::ObjectMatching;
use obm_models::learned::{LearnedConfig, LearnedKind, LstmNet, SetTransformerNet};
use obm_models::learned::{
    TrainTask, Validation,
    loss::PlaceTarget,
    train::{Start, StopAt, TrainConfig, train},
};
use obm_world::episode::Task;

#[derive(Args, Debug)]
pub struct TrainArgs {
    #[command(flatten)]
    pub target: super::TaskArgs,
    /// The learned model: obm (OBM-Net), or the paper's learned baselines lstm and set-transformer
    /// (trained with the same data, losses and schedule).
    #[arg(long, default_value = "obm")]
    pub model: LearnedKind,
    /// Iterations (default: household 4500, kitchen, clustering and tracking 1500).
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Episodes per batch (default: household 32, clustering and tracking 64).
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Checkpoint file (default: models/weights/<task>.safetensors, e.g. household-a).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from the checkpoint at --out (weights, optimiser state and iteration).
    #[arg(long)]
    pub resume: bool,
    /// Start over even if --out holds a checkpoint (it is overwritten).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Stop after this iteration of the --iterations recipe, with a checkpoint: the same command with
    /// --resume goes on exactly as if the run had not stopped (a long run over several sessions).
    #[arg(long, value_name = "ITERATION")]
    pub stop_after: Option<u64>,
    /// Continue another checkpoint's run into --out with modules added to its architecture (so far
    /// `--attend-geometry`): its weights, optimiser state and iteration, the added variables at zero,
    /// so the run starts from the checkpoint's function and schedule. Its architecture is kept
    /// otherwise, as by --resume.
    #[arg(long, value_name = "CHECKPOINT", conflicts_with = "resume")]
    pub warm_start: Option<PathBuf>,
    #[arg(long, default_value_t = 250)]
    pub validate_every: u64,
    /// Weight of the table cross-entropy in the loss distance (default: TrainConfig's).
    #[arg(long)]
    pub table_weight: Option<f64>,
    /// Weight of the class cross-entropy in the loss distance.
    #[arg(long)]
    pub class_weight: Option<f64>,
    /// Weight of the experimental per-detection class loss (0: off, the paper's loss alone; see
    /// `TrainConfig::detection_class_weight`).
    #[arg(long, default_value_t = 0.0)]
    pub detection_class_weight: f64,
    /// Weight of the experimental per-detection place loss (0: off; see
    /// `TrainConfig::detection_place_weight`).
    #[arg(long, default_value_t = 0.0)]
    pub detection_place_weight: f64,
    /// Make the place loss a warm-up: its weight falls linearly to 0 at this share of the run (e.g.
    /// 0.2) and the paper's loss alone trains the rest (default: constant weight).
    #[arg(long, value_name = "SHARE")]
    pub detection_place_until: Option<f64>,
    /// Which slots the place loss trains: `attended` (every slot the detection is written to, by its
    /// attention) or `most-attended` (that slot alone): see `obm_models::learned::loss::PlaceTarget`.
    #[arg(long, default_value = "attended")]
    pub detection_place_target: PlaceTarget,
    /// Weight of the experimental per-detection commitment loss, `-ln(r max_k a_k)`: each detection
    /// written whole into one slot (0: off; OBM-Net only; see `TrainConfig::detection_commit_weight`).
    #[arg(long, default_value_t = 0.0)]
    pub detection_commit_weight: f64,
    /// Weight of the experimental per-detection association loss, supervised by the simulator's
    /// object identities: each detection to its object's slot, or a new object's to a free one (0: off;
    /// OBM-Net only; see `TrainConfig::detection_association_weight`).
    #[arg(long, default_value_t = 0.0)]
    pub detection_association_weight: f64,
    /// Household: the teleporting class's jump probability per dynamics step in the training
    /// episodes (default: the simulator's 0.05; validation keeps it); see
    /// `TrainConfig::teleport_probability`.
    #[arg(long)]
    pub teleport_probability: Option<f64>,
    /// Also write the training scalars as a Rerun recording (losses, gradient norm, validation).
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
    /// Width of OBM-Net's slot state (default: ObmConfig's 48). A fresh run only: a resumed one keeps
    /// its checkpoint's architecture.
    #[arg(long)]
    pub slot_dim: Option<usize>,
    /// Width h of the LSTM's layers or of the Set Transformer's tokens (defaults 56 and 48: about
    /// 50,000 parameters on the household task, fewer on the vector tasks, whose inputs are 2 wide).
    /// The Set Transformer's must be a multiple of its 4 heads. A fresh run only, like --slot-dim.
    #[arg(long)]
    pub width: Option<usize>,
    /// Use the paper's L_obj weighting 1/(c + eps) (the default for clustering and tracking) rather than
    /// the share-capped one (the household default).
    #[arg(long)]
    pub paper_obj_weighting: bool,
    /// Use the share-capped L_obj weighting 1/(min(J c, 1) + eps) (the household default) on the
    /// clustering and tracking tasks too: it keeps the confidence from piling into one slot (see
    /// docs/training.md, "The choices the paper leaves open").
    #[arg(long, conflicts_with = "paper_obj_weighting")]
    pub capped_obj_weighting: bool,
    /// Clip each tensor's gradient to the norm on its own (`per-tensor`) instead of the global norm
    /// (`global`, the shipped recipes): see `optim::Clipping`.
    #[arg(long, default_value = "global")]
    pub clipping: obm_models::optim::Clipping,
    /// How L_obj picks each object's slot: `nearest` (the paper's minimum over slots) or `one-to-one`
    /// (a Hungarian assignment, so a second slot on one object earns nothing; an experiment): see
    /// `obm_models::learned::loss::ObjectMatching`.
    #[arg(long, default_value = "nearest")]
    pub object_matching: ObjectMatching,
    /// With `--object-matching one-to-one`, the share of L_obj taken one to one (the rest the paper's
    /// nearest slot; default 1, one to one alone).
    #[arg(long, value_name = "SHARE")]
    pub one_to_one_share: Option<f64>,
    /// Bound OBM-Net's slot updates with tanh (`ObmConfig::bounded_update`), so slot states stay in
    /// [-1, 1]: the household default. A fresh run only, like --slot-dim.
    #[arg(long)]
    pub bounded_update: bool,
    /// OBM-Net's linear slot update of the paper's 2-layer MLP (the default for the other tasks, and the
    /// architecture of household runs before the bounded one became their default). A fresh run only.
    #[arg(long, conflicts_with = "bounded_update")]
    pub linear_update: bool,
    /// Add OBM-Net's geometric attention term (`ObmConfig::attend_geometry`: each slot's attention
    /// also weighs how well its decoded table and offset, or its point on the vector tasks, explain
    /// the detection; not in the paper). A fresh run or a --warm-start.
    #[arg(long)]
    pub attend_geometry: bool,
}

impl TrainArgs {
    /// The slot update asked for on the command line, if any: `Some(true)` for the bounded one.
    fn slot_update(&self) -> Option<bool> {
        match (self.bounded_update, self.linear_update) {
            (true, _) => Some(true),
            (_, true) => Some(false),
            _ => None,
        }
    }
}

fn update_name(bounded: bool) -> &'static str {
    if bounded { "bounded (tanh)" } else { "linear" }
}

/// The weight of `--detection-{loss}-weight`, a loss on where OBM-Net's attention writes a detection:
/// refused when negative, or for a model without attention over slots.
fn attention_loss_weight(loss: &str, weight: f64, model: LearnedKind) -> Result<f64> {
    if weight < 0.0 || !weight.is_finite() {
        bail!("--detection-{loss}-weight must be 0 or more, got {weight}");
    }
    if weight > 0.0 && model != LearnedKind::Obm {
        bail!(
            "--detection-{loss}-weight trains where OBM-Net's attention writes a detection; the {} has no attention",
            model.title()
        );
    }
    Ok(weight)
}

fn config_of(args: &TrainArgs) -> Result<TrainConfig> {
    let mut config = match args.target.task {
        Task::Household => {
            let mut c = TrainConfig::household(args.target.config);
            c.iterations = 4500;
            c
        }
        Task::Clustering => TrainConfig::vector(TrainTask::Clustering(args.target.variant)),
        Task::Tracking => TrainConfig::vector(TrainTask::Tracking),
        Task::Kitchen => TrainConfig::kitchen(),
    };
    config = config.with_model(args.model);
    config.iterations = args.iterations.unwrap_or(config.iterations);
    config.batch = args.batch.unwrap_or(config.batch);
    config.lr = args.lr;
    config.seed = args.seed;
    config.validate_every = args.validate_every.max(1);
    config.table_weight = args.table_weight.unwrap_or(config.table_weight);
    config.class_weight = args.class_weight.unwrap_or(config.class_weight);
    config.detection_class_weight = args.detection_class_weight;
    config.detection_place_weight = args.detection_place_weight;
    if args.detection_place_target != PlaceTarget::Attended && args.detection_place_weight <= 0.0 {
        bail!(
            "--detection-place-target chooses the slots of the place loss: it needs --detection-place-weight above 0"
        );
    }
    config.detection_place_target = args.detection_place_target;
    config.detection_commit_weight = attention_loss_weight("commit", args.detection_commit_weight, args.model)?;
    config.detection_association_weight =
        attention_loss_weight("association", args.detection_association_weight, args.model)?;
    if let Some(p) = args.teleport_probability {
        obm_world::sim::TeleportSchedule::random(p).map_err(anyhow::Error::msg)?;
        if !matches!(config.task, TrainTask::Household(_)) {
            bail!("--teleport-probability changes the household simulator's jumps: it needs --task household");
        }
        config.teleport_probability = Some(p);
    }
    if let Some(until) = args.detection_place_until {
        if !(until > 0.0 && until <= 1.0) {
            bail!("--detection-place-until must be a share of the run in (0, 1], got {until}");
        }
        config.detection_place_until = Some(until);
    }
    if let Some(width) = args.slot_dim {
        match &mut config.model {
            LearnedConfig::Obm(c) if width > 0 => c.slot_dim = width,
            LearnedConfig::Obm(_) => bail!("--slot-dim must be positive"),
            _ => bail!("--slot-dim sets OBM-Net's slot width; the {} has none", args.model.title()),
        }
    }
    if let Some(width) = args.width {
        match &mut config.model {
            _ if width == 0 => bail!("--width must be positive"),
            LearnedConfig::Lstm(c) => c.hidden = width,
            LearnedConfig::SetTransformer(c) if width % c.heads != 0 => {
                bail!("--width {width} is not a multiple of the Set Transformer's {} heads", c.heads)
            }
            LearnedConfig::SetTransformer(c) => c.width = width,
            LearnedConfig::Obm(_) => bail!("--width sets a baseline's width; OBM-Net's slot width is --slot-dim"),
        }
    }
    if let Some(bounded) = args.slot_update() {
        match &mut config.model {
            LearnedConfig::Obm(c) => c.bounded_update = bounded,
            _ => bail!(
                "--bounded-update and --linear-update choose OBM-Net's slot update; the {} has none",
                args.model.title()
            ),
        }
    }
    if args.attend_geometry {
        match &mut config.model {
            LearnedConfig::Obm(c) => c.attend_geometry = true,
            _ => bail!("--attend-geometry adds a term to OBM-Net's attention; the {} has none", args.model.title()),
        }
    }
    if args.paper_obj_weighting {
        config.share_cap = false;
    }
    if args.capped_obj_weighting {
        config.share_cap = true;
    }
    config.clipping = args.clipping;
    config.matching = args.object_matching;
    if let Some(share) = args.one_to_one_share {
        if config.matching != ObjectMatching::OneToOne {
            bail!("--one-to-one-share blends the one-to-one L_obj: pass --object-matching one-to-one with it");
        }
        if !(0.0..=1.0).contains(&share) {
            bail!("--one-to-one-share must be in [0, 1], got {share}");
        }
        config.one_to_one_share = share;
    }
    Ok(config)
}

fn show(figures: &[(String, f64)]) -> String {
    figures.iter().map(|(k, v)| format!("{k} {v:.3}")).collect::<Vec<_>>().join(", ")
}

/// A resumed run keeps the architecture of its checkpoint (defaults change between versions; the run
/// must not): options that would change it are refused with what the checkpoint holds.
fn keep_checkpoint_architecture(args: &TrainArgs, mut config: TrainConfig, out: &Path) -> Result<TrainConfig> {
    let meta = checkpoint::load_meta(out)?;
    if meta.model != config.model.kind().name() {
        return Ok(config); // the resume itself reports the mismatch of kinds
    }
    let cannot_resume = || format!("cannot resume {}", out.display());
    let refuse_width = |held: usize| -> Result<()> {
        match args.width {
            Some(asked) if asked != held => bail!(
                "{} is {held} wide and a resumed run keeps it: drop --width (or pass --force to start over)",
                out.display()
            ),
            _ => Ok(()),
        }
    };
    let asked = match &config.model {
        LearnedConfig::Obm(asked) => *asked,
        LearnedConfig::Lstm(_) => {
            let held = meta.config_of::<LstmNet>().with_context(cannot_resume)?;
            refuse_width(held.hidden)?;
            config.model = LearnedConfig::Lstm(held);
            return Ok(config);
        }
        LearnedConfig::SetTransformer(_) => {
            let held = meta.config_of::<SetTransformerNet>().with_context(cannot_resume)?;
            refuse_width(held.width)?;
            config.model = LearnedConfig::SetTransformer(held);
            return Ok(config);
        }
    };
    let held = meta.config_of::<ObmNet>().with_context(cannot_resume)?;
    if args.slot_dim.is_some() && asked.slot_dim != held.slot_dim {
        bail!(
            "{} has {}-wide slots and a resumed run keeps them: drop --slot-dim (or pass --force to start over)",
            out.display(),
            held.slot_dim
        );
    }
    if args.slot_update().is_some_and(|bounded| bounded != held.bounded_update) {
        bail!(
            "{} was trained with the {} slot update and a resumed run keeps it: drop --bounded-update / \
             --linear-update (or pass --force to start over)",
            out.display(),
            update_name(held.bounded_update)
        );
    }
    if held.bounded_update != asked.bounded_update {
        eprintln!(
            "resuming {} with its {} slot update (the default for a fresh run is {})",
            out.display(),
            update_name(held.bounded_update),
            update_name(asked.bounded_update)
        );
    }
    let mut kept = held;
    if args.warm_start.is_some() {
        // The one change a warm start makes: the modules it adds.
        kept.attend_geometry |= args.attend_geometry;
    } else if args.attend_geometry && !held.attend_geometry {
        bail!(
            "{} has no geometric attention term and a resumed run keeps its architecture: add it with \
             --warm-start {} --out NEW",
            out.display(),
            out.display()
        );
    }
    config.model = LearnedConfig::Obm(kept);
    Ok(config)
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let config = config_of(args)?;
    let name = config.weights_name();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("models/weights/{name}.safetensors")));
    if let Some(source) = &args.warm_start {
        if !source.exists() {
            bail!("--warm-start {}: no such checkpoint", source.display());
        }
        if source == &out {
            bail!("--warm-start {} is --out itself: pass --resume to continue it", source.display());
        }
    }
    if out.exists() && !args.resume && !args.force {
        bail!(
            "{} already holds a checkpoint (the shipped weights, perhaps): pass --resume to continue it, \
             --force to start over and overwrite it, or --out to write elsewhere",
            out.display()
        );
    }
    let start = match (&args.warm_start, args.resume) {
        (Some(source), _) => Start::WarmStart(source.clone()),
        (None, true) => Start::Resume,
        (None, false) => Start::Fresh,
    };
    let config = match &start {
        Start::WarmStart(source) => keep_checkpoint_architecture(args, config, source)?,
        Start::Resume if out.exists() => keep_checkpoint_architecture(args, config, &out)?,
        Start::Resume | Start::Fresh => config,
    };
    let command = std::env::args().collect::<Vec<_>>().join(" ");

    let bar = ProgressBar::new(config.iterations).with_style(
        ProgressStyle::with_template("{spinner} train [{bar:30}] {pos}/{len} {msg} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let recorder = args
        .record
        .as_ref()
        .map(|path| obm_viewer::TrainingRecorder::create(path, &format!("{name}-{}", args.seed)))
        .transpose()?;
    let report = train(&config, &out, &start, StopAt(args.stop_after), &command, |p| {
        if let Some(r) = &recorder {
            let mut scalars: Vec<(String, f64)> = vec![
                ("loss/total".into(), p.loss),
                ("loss/obj".into(), p.obj),
                ("loss/slot".into(), p.slot),
                ("loss/sparse".into(), p.sparse),
                ("grad_norm".into(), p.grad_norm),
                ("sequences_per_second".into(), p.sequences_per_second),
            ];
            if let Some(v) = &p.validation {
                scalars.extend(v.iter().map(|(k, x)| (format!("validation/{k}"), *x)));
            }
            let scalars: Vec<(&str, f64)> = scalars.iter().map(|(k, v)| (k.as_str(), *v)).collect();
            // A recording that cannot be written must not stop training.
            if let Err(e) = r.log(p.iteration, &scalars) {
                eprintln!("warning: training recording: {e:#}");
            }
        }
        bar.set_position(p.iteration);
        if let Some(v) = &p.validation {
            let line = format!(
                "iteration {}: loss {:.4} (obj {:.4} slot {:.4} sparse {:.3}) |g| {:.2} (max {:.2} since the last line; {}), {:.1} seq/s; validation: {}",
                p.iteration,
                p.loss,
                p.obj,
                p.slot,
                p.sparse,
                p.grad_norm,
                p.grad_norm_max,
                p.gradient_shares
                    .iter()
                    .map(|(name, share)| format!("{name} {:.0}%", share * 100.0))
                    .collect::<Vec<_>>()
                    .join(", "),
                p.sequences_per_second,
                show(v)
            );
            // A hidden bar (no terminal) swallows println: fall back to stderr so logs keep the line.
            if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) }
        }
        bar.set_message(format!("loss {:.4} {:.1} seq/s", p.loss, p.sequences_per_second));
    })?;
    bar.finish_and_clear();
    if let Some(r) = recorder {
        r.finish()?;
    }
    match &report {
        Validation::Household(r) => {
            for (steps, tally) in &r.at {
                println!(
                    "after {steps:>2} observations: table accuracy {:.3}, position error {:.3} ({} objects)",
                    tally.table_accuracy(),
                    tally.position_error(),
                    tally.objects
                );
            }
        }
        Validation::Vector(_) | Validation::Kitchen(_) => println!("validation: {}", show(&report.figures())),
    }
    println!("checkpoint: {}", out.display());
    Ok(())
}

//! `obm replay`: runs one household episode through an estimator (or two, side by side) into a Rerun
//! recording of the memory, step by step.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_models::Estimator;
use obm_models::fetch;
use obm_models::learned::{LearnedNet, TrainTask};
use obm_models::methods::{self, LearnedWeights, Method, SimulatedContext};
use obm_models::metrics;
use obm_models::shape::{self, SlotReadings};
use obm_viewer::recording::{self, DEFAULT_VIEWER_URL, Sinks};
use obm_viewer::{MemoryRecorder, memory_layout};
use obm_world::episode::{Episode, Split, Task};
use obm_world::sim::{Configuration, HouseholdConfig, household};

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Episodes written by `obm simulate` (JSON Lines); without it, the test episode `--episode` of
    /// `--seed` and `--config` is simulated on the spot.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Which episode: the line of `--input` (from 0), or the index of the simulated one.
    #[arg(long, default_value_t = 0)]
    pub episode: u64,
    /// Household class configuration of a simulated episode.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The estimator: obm, lstm, set-transformer (learned, from weights), oracle, clustering (simulated
    /// episodes only: they are given the true identities or object counts), strands, ds-slam, daf or
    /// jpda.
    #[arg(long, default_value = "obm")]
    pub model: Method,
    /// A second estimator, recorded beside the first under its own entity root.
    #[arg(long)]
    pub compare: Option<Method>,
    /// Checkpoint of `--model` when it is learned (default: the shipped weights of that model and the
    /// episode's configuration; a learned `--compare` always uses its shipped weights).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// The shape head drawing `--model`'s slots as meshes (default: the head shipped beside the
    /// model's weights, `shape-<weights>.safetensors`, when there is one; a learned `--compare` uses
    /// its shipped head).
    #[arg(long)]
    pub shape_weights: Option<PathBuf>,
    /// Record no meshes (a smaller recording, and no shape decoding).
    #[arg(long, conflicts_with = "shape_weights")]
    pub no_meshes: bool,
    /// The recording to write.
    #[arg(long, value_name = "FILE.rrd")]
    pub out: Option<PathBuf>,
    /// Also stream to a live Rerun viewer (default URL: the one `rerun` listens on). A missing viewer
    /// does not fail the run.
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_VIEWER_URL)]
    pub connect: Option<String>,
}

/// Reads episode `index` (a line number from 0) of a JSON Lines file.
fn read_episode(path: &Path, index: u64) -> Result<Episode> {
    let file = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let mut count = 0;
    while let Some(line) = lines.next().transpose().with_context(|| format!("cannot read {}", path.display()))? {
        if count == index {
            return serde_json::from_str(&line)
                .with_context(|| format!("line {} of {} is not an episode", index + 1, path.display()));
        }
        count += 1;
    }
    bail!("{} holds {count} episodes; --episode {index} is out of range", path.display())
}

/// Builds an estimator of `model` for a household episode. A learned model reads only its weights;
/// every other method is given what the simulator knows (the true models; the oracle the trace, the
/// clustering baseline the object counts), so the simulation is regenerated from the episode's seed and
/// index and must reproduce the episode's observations exactly.
fn estimator(model: Method, episode: &Episode, weights: &Path) -> Result<Box<dyn Estimator>> {
    if let Some(kind) = model.learned() {
        return Ok(LearnedNet::load(kind, weights)?.estimator()?);
    }
    let config = episode.config.with_context(|| format!("{} needs a simulated household episode", model.name()))?;
    let mut sim_config = HouseholdConfig::new(config);
    sim_config.steps = episode.steps.len();
    let sim = household::generate(&sim_config, episode.split, episode.seed, episode.episode);
    let same = sim.episode.steps.len() == episode.steps.len()
        && sim
            .episode
            .steps
            .iter()
            .zip(&episode.steps)
            .all(|(a, b)| a.obs.t() == b.obs.t() && a.observed == b.observed);
    if !same {
        bail!(
            "{} needs what the simulator knows, and episode {} of seed {} ({}) does not regenerate as written \
             (simulated with other settings?)",
            model.name(),
            episode.episode,
            episode.seed,
            episode.split
        );
    }
    let context = SimulatedContext { episode, config: &sim_config, frames: &sim.frames };
    Ok(methods::household_estimator(model, &context, &LearnedWeights::default())?)
}

pub fn run(args: &ReplayArgs) -> Result<()> {
    let episode = match &args.input {
        Some(path) => read_episode(path, args.episode)?,
        None => household::generate(&HouseholdConfig::new(args.config), Split::Test, args.seed, args.episode).episode,
    };
    if episode.task != Task::Household {
        bail!("replay records household episodes (this one is {})", episode.task);
    }
    let house = episode.house.clone().context("the episode has no house")?;
    let config = episode.config.unwrap_or(args.config);
    let task = TrainTask::Household(config);

    let mut models = vec![args.model];
    models.extend(args.compare.filter(|m| *m != args.model));
    let names: Vec<&str> = models.iter().map(|m| m.name()).collect();
    let weights: Vec<PathBuf> = models
        .iter()
        .enumerate()
        .map(|(i, &m)| {
            let shipped = || m.learned().map(|k| task.shipped_weights_of(k)).unwrap_or_default();
            args.weights.clone().filter(|_| i == 0).unwrap_or_else(shipped)
        })
        .collect();
    let mut estimators = models
        .iter()
        .zip(&weights)
        .map(|(&m, w)| estimator(m, &episode, w))
        .collect::<Result<Vec<Box<dyn Estimator>>>>()?;

    let sinks = Sinks { file: args.out.clone(), connect: args.connect.clone() };
    if sinks.file.is_none() && sinks.connect.is_none() {
        bail!("say where the recording goes: --out FILE.rrd, --connect [URL], or both");
    }
    let roots: Vec<&str> = if names.len() == 1 { vec![""] } else { names.clone() };
    let id = format!("replay-{}-{}-{}-{}", episode.split, episode.seed, episode.episode, names.join("-vs-"));
    let layout = memory_layout(&roots)?;
    let rec = recording::open(&id, &sinks, &layout)?;
    let mut recorder = MemoryRecorder::new(rec, &house)?;
    if !args.no_meshes {
        for (i, ((&m, w), est)) in models.iter().zip(&weights).zip(&estimators).enumerate() {
            let Some(kind) = m.learned() else { continue };
            let explicit = args.shape_weights.clone().filter(|_| i == 0);
            let head_path = explicit.clone().unwrap_or_else(|| shape::head_beside(w));
            if explicit.is_none() && !head_path.exists() {
                continue;
            }
            let width = est.shape_source().context("a learned model has slot features")?.slot_feature_dim();
            let head = shape::load_for(&head_path, kind, width)?;
            recorder.set_shape_head(roots[i], head);
        }
    }

    let seconds_per_step = HouseholdConfig::new(config).dynamics.seconds_per_observation();
    let started = Instant::now();
    for (i, step) in episode.steps.iter().enumerate() {
        recorder.begin_step(i as u64, step.obs.t() as f64 * seconds_per_step);
        recorder.log_observation(&step.obs)?;
        recorder.log_truth(&step.truth)?;
        for (root, est) in roots.iter().zip(estimators.iter_mut()) {
            let out = est.observe(&step.obs)?;
            let scores = metrics::score(&out.hypotheses, &step.truth);
            recorder.log_memory(root, &out, Some((&step.truth, &scores)))?;
            if let Some(slots) = SlotReadings::of(est) {
                recorder.log_shapes(root, &out, slots)?;
            }
        }
    }
    // Where each estimator would send the robot for each class, at the end (from the first table).
    let start = house.tables.first().map(|t| [t.pose.x, t.pose.y]).unwrap_or([0.0; 2]);
    for (root, est) in roots.iter().zip(&estimators) {
        for class in config.classes().map(|c| c.class) {
            recorder.log_fetch_plan(root, &fetch::plan_class(est.hypotheses(), &house, class, start))?;
        }
    }
    let steps = recorder.steps();
    let recorder_meshes = recorder.meshes_logged();
    recorder.finish();
    println!(
        "replayed episode {} ({} split, seed {}, configuration {config}) through {}: {steps} steps in {:.2} s",
        episode.episode,
        episode.split,
        episode.seed,
        names.join(" and "),
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.out {
        let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        println!(
            "wrote {} ({:.1} KB, {} meshes); open it with `rerun {}`",
            path.display(),
            size as f64 / 1e3,
            recorder_meshes,
            path.display()
        );
    }
    Ok(())
}

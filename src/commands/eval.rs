//! `obm eval`: the paper's household metrics for one estimator, printed as the paper's table and
//! optionally written as JSON.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_models::batch_clustering::{BatchClustering, BatchKind};
use obm_models::learned::{LearnedKind, LearnedNet};
use obm_models::learned::{TrainTask, Validation};
use obm_models::metrics::{HouseholdReport, REPORT_STEPS, Tally, VectorReport, evaluate_household, evaluate_vector};
use obm_models::tracker::Association;
use obm_models::tracker::constant_velocity::ConstantVelocityTracker;
use obm_world::episode::{Episode, Split};
use obm_world::sim::{ClusteringVariant, Configuration, HouseholdConfig, TaskSpec, household};
use rayon::prelude::*;

use std::time::Duration;

use obm_models::methods::{self, LearnedWeights, Method, SimulatedContext};
use obm_models::report::{GospaSettings, HouseholdComparison, MethodResult};

/// What `obm eval` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalTask {
    /// The paper's household table: table accuracy, position error, GOSPA, object recovery.
    Household,
    /// The real-robot style kitchen: object accuracy and position error per look and per table.
    Kitchen,
    /// The illustrative clustering task (error to the nearest confident slot).
    Clustering,
    /// The illustrative tracking task (matched MSE).
    Tracking,
    /// The paper's fetch task after household episodes: success within 10 visits, slots visited.
    Fetch,
    /// Parallel-gripper grasps planned on reconstructed meshes, checked on the true test shapes.
    Grasp,
    /// The shape head: voxel accuracy and IoU of each true object's matched slot (unseen meshes).
    Shape,
    /// Hand-made episodes whose answer is known (a jump, a repeat, two objects on one table, a move
    /// seen, three tables): whether the J most confident slots hold the J objects.
    KnownAnswer,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[arg(long, value_enum, default_value = "household")]
    pub task: EvalTask,
    /// Household class configuration: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// Clustering variant: normal, mixed, elongated, angular or noise.
    #[arg(long, default_value = "normal")]
    pub variant: ClusteringVariant,
    /// The methods to evaluate on the same episodes (comma-separated, or `all`: every method, the
    /// learned ones that have weights). Household: obm, lstm, set-transformer, oracle, clustering,
    /// strands, ds-slam, daf, jpda; clustering task: obm, lstm, set-transformer, kmeans, gmm; tracking
    /// task: obm, lstm, set-transformer, daf, jpda; fetch task: obm, lstm, set-transformer, oracle (the
    /// methods that predict classes); kitchen: obm, lstm, set-transformer, clustering, strands, ds-slam.
    #[arg(long, value_delimiter = ',', default_value = "obm")]
    pub model: Vec<String>,
    /// Checkpoint of the learned method evaluated (only with one learned method; default: the shipped
    /// weights of each learned method for the task and configuration).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// The shape head's checkpoint (shape and grasp tasks, one learned method; default: the shipped
    /// head of the filter's weights, `shape-<weights>.safetensors` beside them).
    #[arg(long)]
    pub shape_weights: Option<PathBuf>,
    /// Grasp task, learned models: also draw the head's grid at these occupancy levels, plan on them
    /// too (`--grasp-candidates`) and rank the grasps by how many of the readings each holds on
    /// (`grasp::rank_by_agreement`); `none` plans on the head's threshold alone (lab/NOTEBOOK.md,
    /// Grasps).
    #[arg(long, default_value_t = GraspLevels(obm_models::grasp::AGREEMENT_LEVELS.to_vec()))]
    pub grasp_levels: GraspLevels,
    /// Grasp task: which grasp of the top agreement goes first: `by-class` (plants lowest, every other
    /// class the most robust; a reconstruction goes by its slot's class), `robust` (every class the
    /// most robust) or `low` (every class the lowest).
    #[arg(long, default_value_t = obm_models::grasp::PlacementRule::ByClass)]
    pub grasp_placement: obm_models::grasp::PlacementRule,
    /// Grasp task, learned models: which of the head's readings grasps are planned on:
    /// `every-reading` (the threshold's and every `--grasp-levels` one, pooled),
    /// `nearest-with-grasps` (the threshold's; where it offers none, the nearest level that does) or
    /// `threshold` (the threshold's alone).
    #[arg(long, default_value_t = obm_models::grasp::Candidates::EveryReading)]
    pub grasp_candidates: obm_models::grasp::Candidates,
    /// Test episodes (the fetch task asks one query after each).
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Teleport probability per step of the teleporting class (default: the simulator's 0.05); for
    /// calibrating the simulator.
    #[arg(long)]
    pub teleport_probability: Option<f64>,
    /// Also write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the comparison report (household: markdown table, JSON, object-recovery plot) into this
    /// directory, as `household-CONFIG.{md,json}` and `recovery-CONFIG.png`.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

/// Occupancy levels strictly between 0 and 1, comma-separated, or `none`.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspLevels(pub Vec<f32>);

/// As parsed: the levels comma-separated, or `none` (the default shown by `--help`).
impl std::fmt::Display for GraspLevels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return f.write_str("none");
        }
        let levels: Vec<String> = self.0.iter().map(f32::to_string).collect();
        f.write_str(&levels.join(","))
    }
}

impl std::str::FromStr for GraspLevels {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "none" {
            return Ok(GraspLevels(Vec::new()));
        }
        s.split(',')
            .map(|level| match level.trim().parse::<f32>() {
                Ok(p) if p > 0.0 && p < 1.0 => Ok(p),
                _ => Err(format!("{level:?} is not an occupancy level strictly between 0 and 1 (or say none)")),
            })
            .collect::<std::result::Result<_, _>>()
            .map(GraspLevels)
    }
}

/// The methods of the vector tasks: the learned models, and the task's references.
fn vector_methods(args: &EvalArgs, task: &TrainTask) -> Result<Vec<&'static str>> {
    let known: &[&'static str] = match task {
        TrainTask::Clustering(_) => &["obm", "lstm", "set-transformer", "kmeans", "gmm"],
        TrainTask::Tracking => &["obm", "lstm", "set-transformer", "daf", "jpda"],
        TrainTask::Household(_) | TrainTask::Kitchen => &["obm"],
    };
    if args.model.iter().any(|m| m == "all") {
        Ok(known.to_vec())
    } else {
        args.model
            .iter()
            .map(|m| {
                known.iter().copied().find(|k| k == m).with_context(|| {
                    format!(
                        "method {m:?} is not evaluated on the {} task (known: {})",
                        task.weights_name(),
                        known.join(", ")
                    )
                })
            })
            .collect()
    }
}

/// The checkpoint of each learned method to evaluate. With `all`, a learned method without shipped
/// weights is left out (and said so); named explicitly, it must have them.
pub(super) fn learned_weights(
    args: &EvalArgs,
    task: TrainTask,
    learned: &[LearnedKind],
) -> Result<Vec<(LearnedKind, PathBuf)>> {
    if args.weights.is_some() && learned.len() != 1 {
        bail!("--weights names the checkpoint of one learned method, and {} are evaluated", learned.len());
    }
    let all = args.model.iter().any(|m| m == "all");
    let mut found = Vec::new();
    for &kind in learned {
        let path = args.weights.clone().unwrap_or_else(|| task.shipped_weights_of(kind));
        if all && !path.exists() {
            eprintln!("no {kind} weights at {}: evaluating the other methods", path.display());
            continue;
        }
        found.push((kind, path));
    }
    Ok(found)
}

/// The household-family methods to evaluate, with the learned ones' weights loaded once (shared by every
/// episode's fresh memory): the requested methods minus learned ones `learned_weights` left out.
pub(super) struct Loaded {
    pub methods: Vec<Method>,
    /// The checkpoint of each learned method kept.
    pub weights: Vec<(LearnedKind, PathBuf)>,
    pub nets: LearnedWeights,
}

impl Loaded {
    pub(super) fn new(args: &EvalArgs, task: TrainTask, requested: Vec<Method>) -> Result<Loaded> {
        let learned: Vec<LearnedKind> = requested.iter().filter_map(|m| m.learned()).collect();
        let weights = learned_weights(args, task, &learned)?;
        let methods =
            requested.into_iter().filter(|m| m.learned().is_none_or(|k| weights.iter().any(|w| w.0 == k))).collect();
        let mut nets = LearnedWeights::default();
        for (kind, path) in &weights {
            nets.load(*kind, path)?;
        }
        Ok(Loaded { methods, weights, nets })
    }

    /// The checkpoint `method` was evaluated with, if it is learned.
    pub(super) fn weights_of(&self, method: Method) -> Option<&PathBuf> {
        self.weights.iter().find(|w| Some(w.0) == method.learned()).map(|w| &w.1)
    }
}

/// The methods named by `--model` (`all`: every one of `allowed`); a method outside `allowed` is an
/// error saying `why_not`.
pub(super) fn methods_among(args: &EvalArgs, allowed: &[Method], why_not: &str) -> Result<Vec<Method>> {
    if args.model.iter().any(|m| m == "all") {
        return Ok(allowed.to_vec());
    }
    args.model
        .iter()
        .map(|m| {
            let method: Method = m.parse().map_err(anyhow::Error::msg)?;
            if !allowed.contains(&method) {
                bail!("{method} {why_not}");
            }
            Ok(method)
        })
        .collect()
}

/// Writes the JSON of the evaluated runs: one object for one method, an array for several.
pub(super) fn write_runs(path: &Path, mut runs: Vec<serde_json::Value>) -> Result<()> {
    let json = if runs.len() == 1 { runs.remove(0) } else { serde_json::Value::Array(runs) };
    std::fs::write(path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// A learned model's figures on a vector task.
fn validate_learned(kind: LearnedKind, weights: &Path, task: &TrainTask, episodes: &[Episode]) -> Result<VectorReport> {
    let Validation::Vector(report) = LearnedNet::load(kind, weights)?.validate(task, episodes)? else {
        bail!("{} is not a model of a vector task", weights.display());
    };
    Ok(report)
}

/// Clustering and tracking: the paper's error measures, for OBM-Net and the batch references.
fn run_vector(args: &EvalArgs, task: TrainTask) -> Result<()> {
    let requested = vector_methods(args, &task)?;
    let learned: Vec<LearnedKind> = requested.iter().filter_map(|m| m.parse().ok()).collect();
    let weights = learned_weights(args, task, &learned)?;
    let methods: Vec<&str> = requested
        .into_iter()
        .filter(|m| m.parse::<LearnedKind>().is_err() || weights.iter().any(|w| w.0.name() == *m))
        .collect();
    let weights_of = |m: &str| weights.iter().find(|w| w.0.name() == m).map(|w| w.1.clone());
    let mut spec = task.spec();
    let longest = task.report_steps().into_iter().max().unwrap_or(1);
    match &mut spec {
        TaskSpec::Clustering(c) => c.steps = longest,
        TaskSpec::Tracking(c) => c.steps = longest,
        _ => {}
    }
    let started = std::time::Instant::now();
    let episodes = spec.generate_range(Split::Test, args.seed, 0..args.episodes);
    let steps = task.report_steps();
    let mut reports = Vec::new();
    for &method in &methods {
        let report = match method {
            "obm" | "lstm" | "set-transformer" => {
                let path = weights_of(method).context("a learned method has weights")?;
                let kind = method.parse::<LearnedKind>().map_err(anyhow::Error::msg)?;
                validate_learned(kind, &path, &task, &episodes)?
            }
            "daf" | "jpda" => {
                let TaskSpec::Tracking(config) = &spec else { bail!("{method} runs on the tracking task") };
                let config = *config;
                let association =
                    if method == "daf" { Association::MaximumLikelihood } else { Association::JointProbabilistic };
                episodes
                    .par_iter()
                    .map(|ep| {
                        evaluate_vector(std::slice::from_ref(ep), &steps, |_| {
                            ConstantVelocityTracker::new(association, config, obm_world::MAX_OBJECTS_SEEN)
                        })
                    })
                    .reduce(|| Ok(VectorReport::new(&steps)), |a, b| Ok(a?.merge(&b?)))?
            }
            name => {
                let kind = if name == "kmeans" { BatchKind::KMeans } else { BatchKind::GaussianMixture };
                episodes
                    .par_iter()
                    .map(|ep| {
                        evaluate_vector(std::slice::from_ref(ep), &steps, |ep| {
                            let counts = ep.steps.iter().map(|s| s.truth.len()).collect();
                            BatchClustering::new(kind, counts, obm_world::MAX_OBJECTS_SEEN)
                        })
                    })
                    .reduce(|| Ok(VectorReport::new(&steps)), |a, b| Ok(a?.merge(&b?)))?
            }
        };
        reports.push(report);
    }
    println!(
        "{}, {} test episodes (seed {}), {:.1} s",
        task.weights_name(),
        args.episodes,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    // The standard errors treat episodes as the samples (metrics::EpisodeMean): the matched MSE is
    // heavy-tailed, and differences below two of them are not differences.
    let header = steps.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(" / ");
    println!(
        "| method | error {header} | matched error {header} | matched MSE {header} | s.e. of error {header} | s.e. of matched MSE {header} |"
    );
    println!("|---|---|---|---|---|---|");
    for (method, report) in methods.iter().zip(&reports) {
        let col = |measure: &dyn Fn(usize) -> Option<(f64, f64, f64)>, pick: fn((f64, f64, f64)) -> f64| {
            steps.iter().map(|&s| format!("{:.3}", pick(measure(s).unwrap_or_default()))).collect::<Vec<_>>().join(" ")
        };
        let (mean, se) = (|s| report.errors(s), |s| report.standard_errors(s));
        println!(
            "| {method} | {} | {} | {} | {} | {} |",
            col(&mean, |e| e.0),
            col(&mean, |e| e.1),
            col(&mean, |e| e.2),
            col(&se, |e| e.0),
            col(&se, |e| e.2)
        );
    }
    if let Some(path) = &args.json {
        let runs: Vec<serde_json::Value> = methods
            .iter()
            .zip(&reports)
            .map(|(method, report)| {
                let by = |measure: &dyn Fn(usize) -> Option<(f64, f64, f64)>, pick: fn((f64, f64, f64)) -> f64| {
                    serde_json::Value::Object(
                        steps
                            .iter()
                            .map(|&s| (s.to_string(), serde_json::json!(pick(measure(s).unwrap_or_default()))))
                            .collect(),
                    )
                };
                let (mean, se) = (|s| report.errors(s), |s| report.standard_errors(s));
                let mut json = serde_json::json!({
                    "model": method, "task": task.weights_name(), "episodes": report.episodes, "seed": args.seed,
                    "error": by(&mean, |e| e.0), "matched_error": by(&mean, |e| e.1), "matched_mse": by(&mean, |e| e.2),
                    "standard_error": {
                        "error": by(&se, |e| e.0), "matched_error": by(&se, |e| e.1), "matched_mse": by(&se, |e| e.2),
                    },
                });
                if let Some(path) = weights_of(method) {
                    json["weights"] = serde_json::json!(path.display().to_string());
                }
                json
            })
            .collect();
        write_runs(path, runs)?;
    }
    Ok(())
}

pub fn run(args: &EvalArgs) -> Result<()> {
    match args.task {
        EvalTask::Household => {}
        EvalTask::Clustering => return run_vector(args, TrainTask::Clustering(args.variant)),
        EvalTask::Tracking => return run_vector(args, TrainTask::Tracking),
        EvalTask::Fetch => return super::fetch_eval::run(args),
        EvalTask::Grasp => return super::grasp_eval::run(args),
        EvalTask::Shape => return super::shape_eval::run(args),
        EvalTask::Kitchen => return super::kitchen_eval::run(args),
        EvalTask::KnownAnswer => return super::known_answer_eval::run(args),
    }
    let mut sim_config = HouseholdConfig::new(args.config);
    if let Some(p) = args.teleport_probability {
        sim_config.dynamics.teleport = obm_world::sim::TeleportSchedule::random(p).map_err(anyhow::Error::msg)?;
    }
    let methods: Vec<Method> = if args.model.is_empty() {
        vec![Method::Obm]
    } else if args.model.iter().any(|m| m == "all") {
        Method::ALL.to_vec()
    } else {
        args.model.iter().map(|m| m.parse::<Method>().map_err(anyhow::Error::msg)).collect::<Result<_>>()?
    };
    let loaded = Loaded::new(args, TrainTask::Household(args.config), methods)?;
    let (methods, nets) = (&loaded.methods, &loaded.nets);
    let started = std::time::Instant::now();
    let empty = || methods.iter().map(|_| (HouseholdReport::new(), Duration::ZERO)).collect::<Vec<_>>();
    let results = (0..args.episodes)
        .into_par_iter()
        .map(|i| -> Result<Vec<(HouseholdReport, Duration)>> {
            let sim = household::generate(&sim_config, Split::Test, args.seed, i);
            let context = SimulatedContext { episode: &sim.episode, config: &sim_config, frames: &sim.frames };
            methods
                .iter()
                .map(|&method| {
                    let clock = std::time::Instant::now();
                    let estimator = methods::household_estimator(method, &context, nets)?;
                    let report = evaluate_household(std::slice::from_ref(&sim.episode), |_| estimator.clone())?;
                    Ok((report, clock.elapsed()))
                })
                .collect()
        })
        .reduce(
            || Ok(empty()),
            |a, b| Ok(a?.into_iter().zip(b?).map(|((ra, ta), (rb, tb))| (ra.merge(&rb), ta + tb)).collect()),
        )?;
    let elapsed = started.elapsed();
    println!(
        "household, configuration {}, {} test episodes (seed {}, unseen meshes), {:.1} s",
        args.config,
        args.episodes,
        args.seed,
        elapsed.as_secs_f64()
    );
    println!(
        "| method | table accuracy 10 / 25 / 50 | position error 10 / 25 / 50 | GOSPA 10 / 25 / 50 | \
         one-to-one 10 / 25 / 50 | idle slots 10 / 25 / 50 | objects sharing a slot 10 / 25 / 50 | \
         s.e. of table accuracy 10 / 25 / 50 | s.e. of position error 10 / 25 / 50 | time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (method, (report, time)) in methods.iter().zip(&results) {
        let three = |f: fn(&Tally) -> f64| {
            let t = |s| report.tally(s).copied().unwrap_or_default();
            REPORT_STEPS.iter().map(|&s| format!("{:.3}", f(&t(s)))).collect::<Vec<_>>().join(" ")
        };
        println!(
            "| {method} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} s |",
            three(|t| t.table_accuracy()),
            three(|t| t.position_error()),
            three(|t| t.gospa()),
            three(|t| t.table_accuracy_one_to_one()),
            three(|t| t.idle_slot_share()),
            three(|t| t.shared_slot_share()),
            three(|t| t.table_accuracy_standard_error()),
            three(|t| t.position_error_standard_error()),
            time.as_secs_f64(),
        );
    }
    if let Some(path) = &args.json {
        let runs: Vec<serde_json::Value> = methods
            .iter()
            .zip(&results)
            .map(|(method, (report, _))| {
                let mut json = report.to_json();
                json["model"] = serde_json::json!(method.name());
                json["config"] = serde_json::json!(args.config.to_string());
                json["seed"] = serde_json::json!(args.seed);
                if let Some(path) = loaded.weights_of(*method) {
                    json["weights"] = serde_json::json!(path.display().to_string());
                }
                json
            })
            .collect();
        write_runs(path, runs)?;
    }
    if let Some(dir) = &args.report {
        let comparison = HouseholdComparison {
            config: args.config.to_string(),
            episodes: args.episodes,
            seed: args.seed,
            command: command_line(),
            weights: loaded.weights.iter().map(|w| w.1.display().to_string()).collect::<Vec<_>>().join(", "),
            gospa: GospaSettings::default(),
            seconds: elapsed.as_secs_f64(),
            methods: methods
                .iter()
                .zip(&results)
                .map(|(m, (report, time))| MethodResult::from_report(m.name(), report, time.as_secs_f64()))
                .collect(),
        };
        write_report(dir, &comparison)?;
    }
    Ok(())
}

/// How this process was invoked, with the binary named `obm`.
pub(super) fn command_line() -> String {
    std::iter::once("obm".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ")
}

fn write_report(dir: &Path, comparison: &HouseholdComparison) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = format!("household-{}", comparison.config);
    let md = dir.join(format!("{stem}.md"));
    std::fs::write(&md, comparison.markdown()).with_context(|| format!("cannot write {}", md.display()))?;
    let json = dir.join(format!("{stem}.json"));
    std::fs::write(&json, serde_json::to_string_pretty(comparison)?)
        .with_context(|| format!("cannot write {}", json.display()))?;
    let png = dir.join(format!("recovery-{}.png", comparison.config));
    obm_viewer::plots::recovery_plot(
        &png,
        &format!("Object recovery, household configuration {}", comparison.config),
        &comparison.methods,
    )?;
    println!("wrote {}, {} and {}", md.display(), json.display(), png.display());
    Ok(())
}

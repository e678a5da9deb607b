//! `obm eval`: the paper's household metrics for one estimator, printed as the paper's table and
//! optionally written as JSON.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_models::metrics::{HouseholdReport, evaluate_household};
use obm_models::obm::ObmEstimator;
use obm_models::obm::checkpoint;
use obm_models::obm::train::{TrainTask, Validation, validate};
use obm_models::oracle::Oracle;
use obm_world::episode::{Split, Task};
use obm_world::sim::{HouseholdConfig, TaskSpec, household};
use rayon::prelude::*;

use super::ModelName;

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub target: super::TaskArgs,
    #[arg(long, value_enum, default_value = "obm")]
    pub model: ModelName,
    /// OBM-Net checkpoint (default: the shipped weights of the task and configuration).
    #[arg(long)]
    pub weights: Option<PathBuf>,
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
}

/// Clustering and tracking: the error measures of SPEC.md, for OBM-Net.
fn run_vector(args: &EvalArgs, task: TrainTask) -> Result<()> {
    if args.model != ModelName::Obm {
        bail!("the oracle is defined for the household task only");
    }
    let weights = args.weights.clone().unwrap_or_else(|| task.shipped_weights());
    let (net, _, _) = checkpoint::load(&weights, &candle_core::Device::Cpu)
        .with_context(|| format!("cannot load OBM-Net from {}", weights.display()))?;
    let mut spec = task.spec();
    let longest = task.report_steps().into_iter().max().unwrap_or(1);
    match &mut spec {
        TaskSpec::Clustering(c) => c.steps = longest,
        TaskSpec::Tracking(c) => c.steps = longest,
        _ => {}
    }
    let started = std::time::Instant::now();
    let episodes = spec.generate_range(Split::Test, args.seed, 0..args.episodes);
    let Validation::Vector(report) = validate(&net, &task, &episodes, &candle_core::Device::Cpu)? else {
        bail!("{} is not a model of a vector task", weights.display());
    };
    println!(
        "{}, {} test episodes (seed {}), {:.1} s",
        task.weights_name(),
        report.episodes,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    let steps = task.report_steps();
    let header: Vec<String> = steps.iter().map(|s| s.to_string()).collect();
    println!(
        "| method | error {} | matched error {} | matched MSE {} |",
        header.join(" / "),
        header.join(" / "),
        header.join(" / ")
    );
    println!("|---|---|---|---|");
    let col = |f: &dyn Fn((f64, f64, f64)) -> f64| {
        steps.iter().map(|&s| format!("{:.3}", f(report.errors(s).unwrap_or_default()))).collect::<Vec<_>>().join(" ")
    };
    println!("| obm | {} | {} | {} |", col(&|e| e.0), col(&|e| e.1), col(&|e| e.2));
    if let Some(path) = &args.json {
        let by = |f: &dyn Fn((f64, f64, f64)) -> f64| {
            serde_json::Value::Object(
                steps
                    .iter()
                    .map(|&s| (s.to_string(), serde_json::json!(f(report.errors(s).unwrap_or_default()))))
                    .collect(),
            )
        };
        let json = serde_json::json!({
            "model": "obm", "task": task.weights_name(), "episodes": report.episodes, "seed": args.seed,
            "weights": weights.display().to_string(),
            "error": by(&|e| e.0), "matched_error": by(&|e| e.1), "matched_mse": by(&|e| e.2),
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

pub fn run(args: &EvalArgs) -> Result<()> {
    match args.target.task {
        Task::Household => {}
        Task::Clustering => return run_vector(args, TrainTask::Clustering(args.target.variant)),
        Task::Tracking => return run_vector(args, TrainTask::Tracking),
        Task::Kitchen => bail!("evaluation of the kitchen scenario is not implemented yet"),
    }
    let mut sim_config = HouseholdConfig::new(args.target.config);
    if let Some(p) = args.teleport_probability {
        if !(0.0..=1.0).contains(&p) {
            bail!("--teleport-probability must be in [0, 1] (got {p})");
        }
        sim_config.dynamics.teleport = obm_world::sim::TeleportSchedule::Random { probability: p };
    }
    let weights = args.weights.clone().unwrap_or_else(|| TrainTask::Household(args.target.config).shipped_weights());
    // Loaded once; every episode gets a fresh memory over the same (shared) weights.
    let net = match args.model {
        ModelName::Obm => Some(
            ObmEstimator::from_checkpoint(&weights)
                .with_context(|| format!("cannot load OBM-Net from {}", weights.display()))?
                .net()
                .clone(),
        ),
        ModelName::Oracle => None,
    };
    let started = std::time::Instant::now();
    let report = (0..args.episodes)
        .into_par_iter()
        .map(|i| {
            let sim = household::generate(&sim_config, Split::Test, args.seed, i);
            let episodes = std::slice::from_ref(&sim.episode);
            match args.model {
                ModelName::Oracle => {
                    evaluate_household(episodes, |ep| Oracle::new(ep, &sim.frames, sim_config.dynamics, 10))
                }
                ModelName::Obm => evaluate_household(episodes, |_| {
                    let net = net.clone().expect("loaded above");
                    ObmEstimator::on_cpu(net).expect("a fresh memory")
                }),
            }
        })
        .reduce(HouseholdReport::new, |a, b| a.merge(&b));
    let model = args.model.name();
    println!(
        "household, configuration {}, {} test episodes (seed {}, unseen meshes), {:.1} s",
        args.target.config,
        report.episodes,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    println!("| method | table accuracy 10 / 25 / 50 | position error 10 / 25 / 50 |");
    println!("|---|---|---|");
    let t = |s| report.tally(s).copied().unwrap_or_default();
    println!(
        "| {model} | {:.3} {:.3} {:.3} | {:.3} {:.3} {:.3} |",
        t(10).table_accuracy(),
        t(25).table_accuracy(),
        t(50).table_accuracy(),
        t(10).position_error(),
        t(25).position_error(),
        t(50).position_error()
    );
    if let Some(path) = &args.json {
        let mut json = report.to_json();
        json["model"] = serde_json::json!(model);
        json["config"] = serde_json::json!(args.target.config.to_string());
        json["seed"] = serde_json::json!(args.seed);
        if args.model == ModelName::Obm {
            json["weights"] = serde_json::json!(weights.display().to_string());
        }
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

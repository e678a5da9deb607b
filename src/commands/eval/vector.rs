//! `obm eval --task clustering|tracking`: the paper's error measures on the illustrative vector
//! tasks, for the learned filters and the task's references (k-means and a mixture; DAF and JPDA with
//! the true models).

use std::path::Path;

use anyhow::{Context, Result, bail};
use obm_models::batch_clustering::{BatchClustering, BatchKind};
use obm_models::learned::{LearnedKind, LearnedNet, TrainTask, Validation};
use obm_models::metrics::{ByStep, VectorReport, evaluate_vector};
use obm_models::tracker::Association;
use obm_models::tracker::constant_velocity::ConstantVelocityTracker;
use obm_world::episode::{Episode, Split};
use obm_world::sim::TaskSpec;
use rayon::prelude::*;

use super::EvalArgs;
use super::common::{Run, learned_weights, write_runs};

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

/// A learned model's figures on a vector task.
fn validate_learned(kind: LearnedKind, weights: &Path, task: &TrainTask, episodes: &[Episode]) -> Result<VectorReport> {
    let Validation::Vector(report) = LearnedNet::load(kind, weights)?.validate(task, episodes)? else {
        bail!("{} is not a model of a vector task", weights.display());
    };
    Ok(report)
}

/// Clustering and tracking: the paper's error measures, for OBM-Net and the batch references.
pub(super) fn run(args: &EvalArgs, task: TrainTask) -> Result<()> {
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
    // The figures the JSON holds, by observation count (ascending, as the header).
    let col = |by_step: &ByStep| by_step.values().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(" ");
    for (method, report) in methods.iter().zip(&reports) {
        let f = report.figures(&steps);
        println!(
            "| {method} | {} | {} | {} | {} | {} |",
            col(&f.error),
            col(&f.matched_error),
            col(&f.matched_mse),
            col(&f.standard_error.error),
            col(&f.standard_error.matched_mse)
        );
    }
    if let Some(path) = &args.json {
        let runs: Vec<_> = methods
            .iter()
            .zip(&reports)
            .map(|(method, report)| {
                Run::of(*method, weights_of(method).as_ref(), report.figures(&steps))
                    .task(task.weights_name())
                    .seed(args.seed)
            })
            .collect();
        write_runs(path, &runs)?;
    }
    Ok(())
}

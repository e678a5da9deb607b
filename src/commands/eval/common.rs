//! What the evaluation tasks share: which methods `--model` names, the weights of the learned ones
//! (loaded once for every episode), and the JSON files the runs are written to.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use obm_models::learned::{LearnedKind, TrainTask};
use obm_models::methods::{LearnedWeights, Method};
use obm_world::sim::Configuration;
use serde::Serialize;

use super::EvalArgs;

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

    /// The JSON of `method`'s run: its name, the checkpoint it was evaluated with if it is learned,
    /// and `figures`.
    pub(super) fn run<F: Serialize>(&self, method: Method, figures: F) -> Run<F> {
        Run::of(method.name(), self.weights_of(method), figures)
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

/// One evaluated method as its JSON is written: what ran (the method, and as the task has them its
/// name, configuration, seed and checkpoint), then the task's figures beside them.
#[derive(Debug, Serialize)]
pub(super) struct Run<F> {
    pub model: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<String>,
    #[serde(flatten)]
    pub figures: F,
}

impl<F> Run<F> {
    /// `model`'s run with `figures`, evaluated with the checkpoint `weights` if it is learned.
    pub(super) fn of(model: impl Into<String>, weights: Option<&PathBuf>, figures: F) -> Run<F> {
        let weights = weights.map(|p| p.display().to_string());
        Run { model: model.into(), task: None, config: None, seed: None, weights, figures }
    }

    pub(super) fn task(self, task: impl Into<String>) -> Self {
        Run { task: Some(task.into()), ..self }
    }

    pub(super) fn config(self, config: Configuration) -> Self {
        Run { config: Some(config.to_string()), ..self }
    }

    pub(super) fn seed(self, seed: u64) -> Self {
        Run { seed: Some(seed), ..self }
    }
}

/// Writes the JSON of the evaluated runs: one object for one method, an array for several.
pub(super) fn write_runs<T: Serialize>(path: &Path, runs: &[T]) -> Result<()> {
    let json = match runs {
        [one] => serde_json::to_string_pretty(one)?,
        all => serde_json::to_string_pretty(all)?,
    };
    std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

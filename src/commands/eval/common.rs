//! What the evaluation tasks share: which methods `--model` names, the weights of the learned ones
//! (loaded once for every episode), and the JSON files the runs are written to.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use obm_models::learned::{LearnedKind, TrainTask};
use obm_models::methods::{LearnedWeights, Method};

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

    /// A run's JSON with the checkpoint `method` was evaluated with, if it is learned.
    pub(super) fn with_weights(&self, method: Method, json: serde_json::Value) -> serde_json::Value {
        with_weights(json, self.weights_of(method))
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

/// `json` with `"weights"`: the checkpoint it was evaluated with, if any.
pub(super) fn with_weights(mut json: serde_json::Value, weights: Option<&PathBuf>) -> serde_json::Value {
    if let Some(path) = weights {
        json["weights"] = serde_json::json!(path.display().to_string());
    }
    json
}

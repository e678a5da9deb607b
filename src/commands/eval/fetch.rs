//! `obm eval --task fetch`: the paper's fetch task after household episodes (see
//! `obm_models::fetch_trial`): one query per test episode, every method on the same queries.

use anyhow::{Context, Result};
use obm_models::fetch::MAX_VISITS;
use obm_models::fetch_trial::{FOUND_RADIUS, FetchQuery, FetchReport, play};
use obm_models::learned::TrainTask;
use obm_models::methods::{self, Method, SimulatedContext};
use obm_world::episode::Split;
use obm_world::sim::{HouseholdConfig, household};
use rayon::prelude::*;

use super::EvalArgs;
use super::common::{Loaded, methods_among, write_runs};

/// The methods that predict classes, which a fetch query needs.
const FETCHING: [Method; 4] = [Method::SetTransformer, Method::Lstm, Method::Obm, Method::Oracle];

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let requested = methods_among(
        args,
        &FETCHING,
        "predicts no classes, and a fetch query asks for a class (fetching: obm, lstm, set-transformer, oracle)",
    )?;
    let loaded = Loaded::new(args, TrainTask::Household(args.config), requested)?;
    let (methods, nets) = (&loaded.methods, &loaded.nets);

    // The memory sees the usual 50 steps; the world runs on for the visits.
    let memory_steps = HouseholdConfig::new(args.config).steps;
    let mut sim_config = HouseholdConfig::new(args.config);
    sim_config.steps = memory_steps + MAX_VISITS;
    let started = std::time::Instant::now();
    let empty = || vec![FetchReport::default(); methods.len()];
    let reports = (0..args.episodes)
        .into_par_iter()
        .map(|i| -> Result<Vec<FetchReport>> {
            let sim = household::generate(&sim_config, Split::Test, args.seed, i);
            let mut episode = sim.episode.clone();
            episode.steps.truncate(memory_steps);
            let (frames, later) = sim.frames.split_at(memory_steps);
            let house = episode.house.clone().context("a household episode has a house")?;
            let mut reports = empty();
            let Some(query) = FetchQuery::draw(&episode, frames, args.seed, i) else { return Ok(reports) };
            let context = SimulatedContext { episode: &episode, config: &sim_config, frames };
            for (&method, report) in methods.iter().zip(&mut reports) {
                let mut estimator = methods::household_estimator(method, &context, nets)?;
                for step in &episode.steps {
                    estimator.observe(&step.obs)?;
                }
                let hypotheses = estimator.hypotheses().to_vec();
                report.add(&play(&hypotheses, &house, &query, later));
            }
            Ok(reports)
        })
        .try_reduce(empty, |a, b| Ok(a.into_iter().zip(&b).map(|(a, b)| a.merge(b)).collect()))?;

    println!(
        "fetch, household configuration {}, {} queries (one after each of {} test episodes, seed {}), {:.1} s",
        args.config,
        reports.first().map_or(0, |r| r.all.queries),
        args.episodes,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    println!(
        "found: an object of the class within {FOUND_RADIUS} m of a visited slot's offset on its table, \
         within {MAX_VISITS} visits (the paper's rule); with search: then the tables no visit went to, \
         nearest first, a look at each one's middle, {MAX_VISITS} looks in all; one look per observation \
         interval while the objects keep moving"
    );
    println!(
        "| method | success | slots visited (found) | distance walked (found) | empty plans | success with search \
         | looks (found with search) | success by class |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (method, r) in methods.iter().zip(&reports) {
        let by_class: Vec<String> =
            r.by_class.iter().map(|(c, t)| format!("{c} {:.3} ({})", t.success_rate(), t.queries)).collect();
        println!(
            "| {method} | {:.3} | {:.2} | {:.2} m | {} | {:.3} | {:.2} | {} |",
            r.all.success_rate(),
            r.all.mean_visits(),
            r.all.mean_distance(),
            r.all.empty_plans,
            r.all.success_rate_with_search(),
            r.all.mean_looks_with_search(),
            by_class.join(", ")
        );
    }
    if let Some(path) = &args.json {
        let runs: Vec<_> = methods
            .iter()
            .zip(&reports)
            .map(|(method, r)| loaded.run(*method, r.figures()).task("fetch").config(args.config).seed(args.seed))
            .collect();
        write_runs(path, &runs)?;
    }
    Ok(())
}

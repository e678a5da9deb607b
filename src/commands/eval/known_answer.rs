//! `obm eval --task known-answer`: each method on the hand-made household episodes whose answer is known
//! (`obm_models::known_answer`), in `--episodes` houses: how often its J most confident slots hold the
//! episode's J objects, and by what margin. With `--episodes 1`, what those slots show.

use anyhow::{Result, bail};
use obm_models::known_answer::{self, Score};
use obm_models::learned::TrainTask;
use obm_models::methods::{self, Method};
use obm_world::sim::HouseholdConfig;

use super::EvalArgs;
use super::common::{Loaded, methods_among, write_runs};

/// What a known-answer run's JSON holds beside what ran: each episode's share of houses passed.
#[derive(serde::Serialize)]
struct KnownAnswerFigures {
    houses: u64,
    scores: Vec<Score>,
}

/// The methods that run without a simulation behind the episode.
const UNTRACED: [Method; 7] =
    [Method::Strands, Method::DsSlam, Method::Daf, Method::Jpda, Method::SetTransformer, Method::Lstm, Method::Obm];

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let requested = methods_among(
        args,
        &UNTRACED,
        "does not run on hand-made episodes (it needs the simulation behind an episode: identities or object counts)",
    )?;
    if args.episodes == 0 || args.episodes > 100_000 {
        bail!("--episodes is the number of houses to play the episodes in: 1 to 100,000 (got {})", args.episodes);
    }
    let loaded = Loaded::new(args, TrainTask::Household(args.config), requested)?;
    let config = HouseholdConfig::new(args.config);
    let started = std::time::Instant::now();
    let houses = known_answer::houses(args.config, args.seed, args.episodes as usize)?;
    println!(
        "known-answer episodes, configuration {}, in {} houses (test episodes of seed {} that show all three \
         classes, their clouds); in the first:",
        args.config, args.episodes, args.seed
    );
    for e in &houses[0] {
        println!("- {}: {}", e.name, e.story);
    }
    println!();
    let mut runs = Vec::new();
    let mut table = Vec::new();
    for &method in &loaded.methods {
        let memory = |e: &known_answer::KnownAnswer| {
            methods::untraced_household_estimator(method, &e.house, &config, &loaded.nets)
        };
        let outcomes = known_answer::play(&houses, memory)?;
        if args.episodes == 1 {
            for outcome in &outcomes[0] {
                let answer = if outcome.passed { "right" } else { "**wrong**" };
                table.push(format!(
                    "| {method} | {} | {answer} | {:+.2} | {} |",
                    outcome.episode,
                    outcome.margin(),
                    outcome.summary()
                ));
            }
        }
        let scores: Vec<Score> = known_answer::score(&outcomes);
        if args.episodes > 1 {
            let cells: Vec<String> =
                scores.iter().map(|s| format!("{:.3} ({:+.2})", s.share(), s.mean_margin)).collect();
            table.push(format!("| {method} | {} |", cells.join(" | ")));
        }
        runs.push(loaded.run(method, KnownAnswerFigures { houses: args.episodes, scores }).config(args.config));
    }
    if args.episodes == 1 {
        println!("| method | episode | answer | margin | the J most confident slots |");
        println!("|---|---|---|---|---|");
    } else {
        let names: Vec<&str> = houses[0].iter().map(|e| e.name).collect();
        println!("share of houses where the J most confident slots hold the J objects (mean margin):");
        println!("| method | {} |", names.join(" | "));
        println!("|---|{}", "---|".repeat(names.len()));
    }
    for line in &table {
        println!("{line}");
    }
    println!("({:.1} s)", started.elapsed().as_secs_f64());
    if let Some(path) = &args.json {
        write_runs(path, &runs)?;
    }
    Ok(())
}

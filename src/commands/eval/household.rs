//! `obm eval --task household`: the paper's household table (table accuracy, position error,
//! GOSPA, one to one and the paper's matching, object recovery) for every method on the same test
//! episodes, and the comparison report.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use obm_models::learned::TrainTask;
use obm_models::methods::{self, Method, SimulatedContext};
use obm_models::metrics::{HouseholdReport, REPORT_STEPS, Tally, evaluate_household};
use obm_models::report::{GospaSettings, HouseholdComparison, MethodResult};
use obm_world::episode::Split;
use obm_world::sim::{HouseholdConfig, household};
use rayon::prelude::*;

use super::EvalArgs;
use super::common::{Loaded, write_runs};
use crate::commands::command_line;

/// The household task's own options.
#[derive(Args, Debug)]
#[command(next_help_heading = "Household task")]
pub struct HouseholdArgs {
    /// Teleport probability per step of the teleporting class (default: the simulator's 0.05); for
    /// calibrating the simulator.
    #[arg(long)]
    pub teleport_probability: Option<f64>,
    /// Write the comparison report (markdown table, JSON, object-recovery plot) into this directory,
    /// as `household-CONFIG.{md,json}` and `recovery-CONFIG.png`.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
}

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let mut sim_config = HouseholdConfig::new(args.config);
    if let Some(p) = args.household.teleport_probability {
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
        let runs: Vec<_> = methods
            .iter()
            .zip(&results)
            .map(|(method, (report, _))| loaded.run(*method, report.figures()).config(args.config).seed(args.seed))
            .collect();
        write_runs(path, &runs)?;
    }
    if let Some(dir) = &args.household.report {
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

//! `obm eval --task kitchen`: the paper's real-robot style scenario (3 tables looked at in the order
//! 1, 2, 3, 2, 1; bowls shift, mugs hop tables), every method on the same test episodes: object (table)
//! accuracy and position error after each look, and per table at the end.

use anyhow::Result;
use obm_models::learned::TrainTask;
use obm_models::methods::{self, Method};
use obm_models::metrics::{KitchenReport, Tally, evaluate_kitchen};
use obm_world::episode::Split;
use obm_world::sim::{KitchenConfig, TaskSpec};
use rayon::prelude::*;

use super::EvalArgs;
use super::common::{Loaded, methods_among, write_runs};

/// The methods that run on kitchen episodes (no household simulation behind them).
const KITCHEN: [Method; 6] =
    [Method::Clustering, Method::Strands, Method::DsSlam, Method::SetTransformer, Method::Lstm, Method::Obm];

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let requested =
        methods_among(args, &KITCHEN, "does not run on the kitchen (it needs the household simulator's models)")?;
    let loaded = Loaded::new(args, TrainTask::Kitchen, requested)?;
    let (methods, nets) = (&loaded.methods, &loaded.nets);
    let started = std::time::Instant::now();
    let episodes = TaskSpec::Kitchen(KitchenConfig::default()).generate_range(Split::Test, args.seed, 0..args.episodes);
    let reports: Vec<KitchenReport> = methods
        .iter()
        .map(|&method| {
            // Fail before the parallel run if the method cannot be built.
            methods::kitchen_estimator(method, &episodes[0], nets)?;
            Ok(episodes
                .par_iter()
                .map(|ep| {
                    evaluate_kitchen(std::slice::from_ref(ep), |ep| {
                        methods::kitchen_estimator(method, ep, nets).expect("checked above")
                    })
                })
                .reduce(|| Ok(KitchenReport::default()), |a, b| Ok(a?.merge(&b?)))?)
        })
        .collect::<Result<_>>()?;

    println!(
        "kitchen, {} test episodes (seed {}, unseen meshes), {:.1} s",
        args.episodes,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    let looks = reports.iter().map(|r| r.by_look.len()).max().unwrap_or(0);
    let tables: Vec<u32> = reports
        .iter()
        .flat_map(|r| r.by_table.keys().copied())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let header: Vec<String> = (1..=looks).map(|l| l.to_string()).collect();
    let per_table: Vec<String> = tables.iter().map(|t| format!("table {}", t + 1)).collect();
    println!(
        "| method | object accuracy after look {} | position error after look {} | at the end, per table: accuracy (position error) {} |",
        header.join(" / "),
        header.join(" / "),
        per_table.join(" / ")
    );
    println!("|---|---|---|---|");
    for (method, r) in methods.iter().zip(&reports) {
        let col =
            |f: &dyn Fn(&Tally) -> f64| r.by_look.iter().map(|t| format!("{:.3}", f(t))).collect::<Vec<_>>().join(" ");
        let at_end: Vec<String> = tables
            .iter()
            .map(|t| {
                let tally = r.by_table.get(t).copied().unwrap_or_default();
                format!("{:.3} ({:.3})", tally.table_accuracy(), tally.position_error())
            })
            .collect();
        println!(
            "| {method} | {} | {} | {} |",
            col(&|t| t.table_accuracy()),
            col(&|t| t.position_error()),
            at_end.join(" ")
        );
    }
    if let Some(path) = &args.json {
        let runs: Vec<_> = methods
            .iter()
            .zip(&reports)
            .map(|(method, r)| loaded.run(*method, r.figures()).task("kitchen").seed(args.seed))
            .collect();
        write_runs(path, &runs)?;
    }
    Ok(())
}

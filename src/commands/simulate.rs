//! `obm simulate`: episodes of any task as JSON Lines, optionally with a Rerun recording of one.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_world::episode::{Split, Task};
use obm_world::sim::{ClusteringConfig, HouseholdConfig, KitchenConfig, TaskSpec, TrackingConfig, household};
use rayon::prelude::*;

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub target: super::TaskArgs,
    /// train or test (test episodes use meshes no training episode uses).
    #[arg(long, default_value = "train")]
    pub split: Split,
    #[arg(long, default_value_t = 1)]
    pub episodes: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Observations per episode (default: the task's own: household 50, clustering 30, tracking 40).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Output file (JSON Lines, one episode a line); `-` for standard output.
    #[arg(long)]
    pub out: PathBuf,
    /// Leave the point clouds out of the observations (the episodes are otherwise the same).
    #[arg(long)]
    pub no_points: bool,
    /// Also write a Rerun recording of one household episode.
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
    /// Which episode `--record` records.
    #[arg(long, default_value_t = 0)]
    pub record_episode: u64,
}

/// Episodes generated (in parallel) and written per batch: bounds memory for any `--episodes`.
const BATCH: u64 = 256;

fn spec_of(args: &SimulateArgs) -> TaskSpec {
    let spec = match args.target.task {
        Task::Household => {
            let mut c = HouseholdConfig::new(args.target.config);
            c.steps = args.steps.unwrap_or(c.steps);
            TaskSpec::Household(c)
        }
        Task::Kitchen => TaskSpec::Kitchen(KitchenConfig::default()),
        Task::Clustering => {
            let mut c = ClusteringConfig::new(args.target.variant);
            c.steps = args.steps.unwrap_or(c.steps);
            TaskSpec::Clustering(c)
        }
        Task::Tracking => {
            let mut c = TrackingConfig::default();
            c.steps = args.steps.unwrap_or(c.steps);
            TaskSpec::Tracking(c)
        }
    };
    if args.no_points { spec.without_points() } else { spec }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    if args.record.is_some() && args.target.task != Task::Household {
        bail!("--record records household episodes only (got --task {})", args.target.task);
    }
    if args.record.is_some() && args.record_episode >= args.episodes {
        bail!("--record-episode {} is out of range: there are {} episodes", args.record_episode, args.episodes);
    }
    if args.target.task == Task::Kitchen && args.steps.is_some() {
        bail!("the kitchen scenario has a fixed 5 time steps; leave out --steps");
    }
    let spec = spec_of(args);

    let mut out: Box<dyn Write> = if args.out.as_os_str() == "-" {
        Box::new(BufWriter::new(std::io::stdout().lock()))
    } else {
        let file = File::create(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
        Box::new(BufWriter::with_capacity(1 << 20, file))
    };

    let started = Instant::now();
    let progress = super::episode_bar(args.episodes, "simulate");
    let (mut steps, mut empty, mut bytes) = (0usize, 0usize, 0usize);
    let mut start = 0;
    while start < args.episodes {
        let end = (start + BATCH).min(args.episodes);
        let lines: Vec<(String, usize, usize)> = (start..end)
            .into_par_iter()
            .map(|i| {
                let episode = spec.generate(args.split, args.seed, i);
                let empties = episode.steps.iter().filter(|s| s.obs.is_empty()).count();
                let line = serde_json::to_string(&episode).expect("episodes always serialise");
                (line, episode.steps.len(), empties)
            })
            .collect();
        for (line, n, e) in lines {
            out.write_all(line.as_bytes())?;
            out.write_all(b"\n")?;
            steps += n;
            empty += e;
            bytes += line.len() + 1;
        }
        progress.inc(end - start);
        start = end;
    }
    out.flush()?;
    progress.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "wrote {} {} episodes ({} split, seed {}) to {}: {} observations, {:.1}% empty, {:.1} MB, in {:.2} s ({:.0} episodes/s)",
        args.episodes,
        args.target.task,
        args.split,
        args.seed,
        args.out.display(),
        steps,
        100.0 * empty as f64 / steps.max(1) as f64,
        bytes as f64 / 1e6,
        secs,
        args.episodes as f64 / secs.max(1e-9),
    );

    if let (Some(path), TaskSpec::Household(config)) = (&args.record, &spec) {
        let sim = household::generate(config, args.split, args.seed, args.record_episode);
        obm_viewer::record_household_episode(&sim, &config.dynamics, path)?;
        eprintln!(
            "recorded episode {} to {} (open it with `rerun {}`, after `pip install rerun-sdk==0.36.3`)",
            args.record_episode,
            path.display(),
            path.display()
        );
    }
    Ok(())
}

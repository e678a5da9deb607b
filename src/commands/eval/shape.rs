//! `obm eval --task shape`: each learned filter's shape head on household test episodes (unseen
//! meshes): voxel accuracy and IoU of the slot matched to every true object, after 10, 25 and 50
//! observations, per class after 50, beside the class template (see `obm_models::shape::eval`).

use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use obm_models::learned::TrainTask;
use obm_models::learned::{FilterFn, LearnedNet};
use obm_models::learned::{LearnedKind, SlotFilter};
use obm_models::methods::Method;
use obm_models::shape;
use obm_models::shape::eval::{ShapeReport, ShapeReportFigures, evaluate_shapes};
use obm_world::episode::{Episode, Split};
use obm_world::sim::{HouseholdConfig, TaskSpec};

use super::EvalArgs;
use super::common::{Run, learned_weights, methods_among, write_runs};
use crate::commands::command_line;
use crate::commands::episode_bar;

struct Evaluate<'a> {
    head: &'a std::path::Path,
    episodes: &'a [Episode],
    steps: &'a [usize],
    bar: indicatif::ProgressBar,
}

impl FilterFn<anyhow::Result<ShapeReport>> for Evaluate<'_> {
    fn call<M: SlotFilter>(self, net: &M) -> Result<ShapeReport> {
        let head = shape::load_for(self.head, M::KIND, net.slot_feature_dim())?;
        let report = evaluate_shapes(net, &head, self.episodes, self.steps, &candle_core::Device::Cpu, |done| {
            self.bar.set_position(done as u64)
        });
        self.bar.finish_and_clear();
        Ok(report?)
    }
}

/// The options of the tasks that read a shape head (shape and grasp).
#[derive(Args, Debug)]
#[command(next_help_heading = "Shape and grasp tasks")]
pub struct ShapeArgs {
    /// The shape head's checkpoint (one learned method; default: the shipped head of the filter's
    /// weights, `shape-<weights>.safetensors` beside them).
    #[arg(long)]
    pub shape_weights: Option<std::path::PathBuf>,
}

pub(super) fn run(args: &EvalArgs) -> Result<()> {
    let allowed = [Method::Obm, Method::Lstm, Method::SetTransformer];
    let requested =
        methods_among(args, &allowed, "has no shape head: the shape task evaluates obm, lstm, set-transformer")?;
    let task = TrainTask::Household(args.config);
    let all = args.model.iter().any(|m| m == "all");
    let learned: Vec<LearnedKind> = requested.iter().filter_map(|m| m.learned()).collect();
    let filters = learned_weights(args, task, &learned)?;
    let spec = TaskSpec::Household(HouseholdConfig::new(args.config));
    let episodes = spec.generate_range(Split::Test, args.seed, 0..args.episodes);
    let steps = task.report_steps();
    let mut runs = Vec::new();
    for (kind, filter) in filters {
        let head = args.shape.shape_weights.clone().unwrap_or_else(|| shape::head_beside(&filter));
        if !filter.exists() || !head.exists() {
            let missing = if filter.exists() { &head } else { &filter };
            if all {
                println!("{}: skipped, no weights at {}", kind.title(), missing.display());
                continue;
            }
            bail!("no {} weights at {} (train them: obm train / obm train-shape)", kind.title(), missing.display());
        }
        let started = Instant::now();
        let bar = episode_bar(episodes.len() as u64, &format!("shape, {}", kind.name()));
        let report =
            LearnedNet::load(kind, &filter)?.with(Evaluate { head: &head, episodes: &episodes, steps: &steps, bar })?;
        print_report(kind, &report, started.elapsed().as_secs_f64());
        let figures = ShapeRunFigures {
            filter_weights: filter.display().to_string(),
            shape_weights: head.display().to_string(),
            command: command_line(),
            report: report.figures(),
        };
        runs.push(Run::of(kind.name(), None, figures).task("shape").config(args.config).seed(args.seed));
    }
    if let Some(path) = &args.json {
        write_runs(path, &runs)?;
    }
    Ok(())
}

/// What a shape run's JSON holds beside what ran: the filter and head evaluated, and the report.
#[derive(serde::Serialize)]
struct ShapeRunFigures {
    filter_weights: String,
    shape_weights: String,
    command: String,
    report: ShapeReportFigures,
}

fn print_report(kind: LearnedKind, report: &ShapeReport, seconds: f64) {
    println!(
        "shape, {} on {} household test episodes (unseen meshes), {seconds:.0} s: the slot matched to each true object",
        kind.title(),
        report.episodes
    );
    println!(
        "| after | objects | voxel accuracy | IoU | class template, true pose: accuracy, IoU | class template, any pose: accuracy, IoU | matched slot's class right | IoU there |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (steps, t) in &report.at {
        println!(
            "| {steps} | {} | {:.4} | {:.3} | {:.4}, {:.3} | {:.4}, {:.3} | {:.3} | {:.3} |",
            t.objects,
            t.accuracy(),
            t.iou(),
            t.template_accuracy(),
            t.template_iou(),
            t.any_pose_accuracy(),
            t.any_pose_iou(),
            t.class_accuracy(),
            t.right_class_iou()
        );
    }
    let last = report.at.keys().next_back().copied().unwrap_or(0);
    println!("by class, after {last}:");
    println!(
        "| class | objects | voxel accuracy | IoU | class template IoU, true pose | any pose | matched slot's class right | IoU there |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (class, t) in &report.per_class {
        println!(
            "| {class} | {} | {:.4} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            t.objects,
            t.accuracy(),
            t.iou(),
            t.template_iou(),
            t.any_pose_iou(),
            t.class_accuracy(),
            t.right_class_iou()
        );
    }
}

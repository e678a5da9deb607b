//! The subcommands of `obm`, one module each: argument parsing and console output only; the work is
//! done by the library crates.

pub mod demo;
pub mod eval;
pub mod load;
pub mod replay;
pub mod serve;
pub mod simulate;
pub mod train;
pub mod train_shape;

use clap::Args;
use obm_world::episode::Task;
use obm_world::sim::{ClusteringVariant, Configuration};

/// The response when its status is a success, else an error with the status and the server's message
/// (`{"error":{"message":..}}`, or the body as it came): what `obm demo` and `obm load` show when the
/// server refuses a request. Their agents are built with `http_status_as_error(false)` for this.
pub fn accepted(mut response: ureq::http::Response<ureq::Body>) -> anyhow::Result<ureq::http::Response<ureq::Body>> {
    let status = response.status();
    if status.is_success() {
        return Ok(response);
    }
    let body = response.body_mut().read_to_string().unwrap_or_default();
    let message = serde_json::from_str::<serde_json::Value>(&body)
        .ok()
        .and_then(|v| v["error"]["message"].as_str().map(str::to_string))
        .unwrap_or(body);
    anyhow::bail!("the server answered {status}: {message}")
}

/// A progress bar over `episodes` episodes of `what` (simulating, or a shape or grasp evaluation, which
/// take tens of minutes on 1,000 episodes); hidden when stderr is not a terminal.
pub fn episode_bar(episodes: u64, what: &str) -> indicatif::ProgressBar {
    indicatif::ProgressBar::new(episodes).with_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} episodes {{per_sec}} eta {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    )
}

/// The task a command works on, shared by simulate, train and eval.
#[derive(Args, Debug, Clone, Copy)]
pub struct TaskArgs {
    /// household, kitchen, clustering or tracking.
    #[arg(long, default_value = "household")]
    pub task: Task,
    /// Household class configuration: A, B or C.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// Clustering variant: normal, mixed, elongated, angular or noise.
    #[arg(long, default_value = "normal")]
    pub variant: ClusteringVariant,
}

/// How this process was invoked, with the binary named `obm`.
pub fn command_line() -> String {
    std::iter::once("obm".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ")
}

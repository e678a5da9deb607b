//! `obm serve`: the query server, until Ctrl-C or SIGTERM.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use obm_server::store::Durability;
use obm_server::{AppState, ServerConfig};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Fsync {
    /// Commits survive the server process dying (kill -9); a power cut may lose the last ones.
    Process,
    /// Every commit is synced to disk (survives power loss; one fsync per request).
    Always,
}

#[derive(Args, Debug)]
pub struct ServeArgs {
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Where the database of sessions and observation logs lives.
    #[arg(long, default_value = "data")]
    pub data_dir: PathBuf,
    /// Where each session's recording goes (`{session}.rrd`).
    #[arg(long, default_value = "recordings/sessions")]
    pub recordings: PathBuf,
    /// Record nothing.
    #[arg(long)]
    pub no_recordings: bool,
    /// Require `Authorization: Bearer TOKEN` on every /v1 request (default: the OBM_TOKEN variable, if set).
    #[arg(long, env = "OBM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Where household-{a,b,c}.safetensors are (default: the shipped weights).
    #[arg(long)]
    pub weights_dir: Option<PathBuf>,
    /// Model work queued at most before requests get 503.
    #[arg(long, default_value_t = 256)]
    pub queue: usize,
    /// Threads that run model work, first come first served (default: one per core).
    #[arg(long)]
    pub model_threads: Option<usize>,
    #[arg(long, value_enum, default_value = "process")]
    pub fsync: Fsync,
    /// A memory snapshot every this many observations of a session bounds its replay on restart.
    #[arg(long, default_value_t = obm_server::session::SNAPSHOT_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    pub snapshot_every: u64,
    /// Test hook: abort once a session's log holds N observations, after the commit, before the answer.
    #[arg(long, hide = true, value_name = "N")]
    pub abort_after_logging: Option<u64>,
}

pub fn config_of(args: &ServeArgs) -> ServerConfig {
    let mut config = ServerConfig::new(args.addr, args.data_dir.clone());
    config.recordings = (!args.no_recordings).then(|| args.recordings.clone());
    config.token = args.token.clone().filter(|t| !t.is_empty());
    if let Some(dir) = &args.weights_dir {
        config.weights_dir = dir.clone();
    }
    config.queue = args.queue;
    config.snapshot_every = args.snapshot_every;
    config.abort_after_logging = args.abort_after_logging;
    if let Some(n) = args.model_threads {
        config.model_threads = n.max(1);
    }
    config.durability = match args.fsync {
        Fsync::Process => Durability::Process,
        Fsync::Always => Durability::Power,
    };
    config
}

pub fn run(args: &ServeArgs) -> Result<()> {
    let config = config_of(args);
    let runtime = config.runtime()?;
    runtime.block_on(async move {
        let started = std::time::Instant::now();
        let app = AppState::open(config.clone())?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .with_context(|| format!("cannot listen on {}", config.addr))?;
        eprintln!(
            "obm serve: listening on http://{} ({} sessions restored from {} in {:.2} s; recordings: {}; token: {})",
            listener.local_addr()?,
            app.session_count(),
            config.data_dir.display(),
            started.elapsed().as_secs_f64(),
            config.recordings.as_ref().map(|d| d.display().to_string()).unwrap_or_else(|| "off".into()),
            if config.token.is_some() { "required" } else { "none" },
        );
        obm_server::serve(listener, app, obm_server::shutdown_signal()).await?;
        eprintln!("obm serve: stopped; logs flushed, recordings finalised");
        Ok(())
    })
}

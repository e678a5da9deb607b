//! The OBM query server (axum + tokio): per-household OBM-Net memories over HTTP.
//!
//! - [`routes`]: the HTTP surface, small handlers over [`AppState`];
//! - [`session`]: one household's memory, stepped all-or-nothing;
//! - [`store`]: the durable SQLite log every session is rebuilt from on start;
//! - [`error`]: the JSON errors every failure answers with;
//! - [`metrics`]: Prometheus counters and latency histograms.
//!
//! Model work runs on tokio's blocking pool, never on the async threads, bounded by a semaphore of
//! [`ServerConfig::queue`] permits: beyond it a request gets 503 at once rather than a growing queue.
//! Sessions step in parallel; each one strictly in order (its own lock).

pub mod error;
pub mod metrics;
pub mod routes;
pub mod session;
pub mod store;

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::ops::Deref;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, RwLock};

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::StatusCode;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use obm_models::learned::{LearnedKind, LearnedNet, TrainTask, checkpoint};
use obm_world::sim::Configuration;
use rand::Rng;
use tokio::sync::Semaphore;

use crate::error::{ApiError, Error, Result};
use crate::session::{Session, SessionSpec};
use crate::store::{Durability, Store};
use obm_models::OnFile;

/// Largest request body accepted (413 beyond).
pub const MAX_BODY: usize = 1 << 20;

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    /// Where the database lives (`obm.sqlite3`).
    pub data_dir: PathBuf,
    /// Where session recordings go (`{session}.rrd`); none without it.
    pub recordings: Option<PathBuf>,
    /// When set, every `/v1` request needs `Authorization: Bearer TOKEN`.
    pub token: Option<String>,
    /// Where `household-{a,b,c}.safetensors` are found.
    pub weights_dir: PathBuf,
    /// Model work in flight or waiting at most; more gets 503.
    pub queue: usize,
    /// Threads that run model work (tokio's blocking pool), first come first served. One per core: more
    /// threads only share the cores by preemption, which adds context switches and cold caches to
    /// every request's latency (docs/BENCHMARKS.md).
    pub model_threads: usize,
    pub durability: Durability,
    /// A memory snapshot every this many observations of a session bounds its replay on restart.
    pub snapshot_every: u64,
    /// A test hook, `None` in service: the process aborts once a session's log holds this many
    /// observations, after the commit and before the answer (`obm serve --abort-after-logging N`,
    /// hidden). It makes "in the log, never acknowledged" happen at one exact request every run, where
    /// a SIGKILL from outside lands wherever the scheduler puts it.
    pub abort_after_logging: Option<u64>,
}

impl ServerConfig {
    /// Loopback on `addr`, data in `data_dir`, the shipped weights, no recordings, no token.
    pub fn new(addr: SocketAddr, data_dir: PathBuf) -> Self {
        ServerConfig {
            addr,
            data_dir,
            recordings: None,
            token: None,
            weights_dir: checkpoint::shipped_weights_dir(),
            queue: 256,
            model_threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
            durability: Durability::Process,
            snapshot_every: session::SNAPSHOT_EVERY,
            abort_after_logging: None,
        }
    }

    /// The async runtime this configuration serves on: I/O on tokio's workers, model work on at most
    /// [`ServerConfig::model_threads`] blocking threads.
    pub fn runtime(&self) -> std::io::Result<tokio::runtime::Runtime> {
        tokio::runtime::Builder::new_multi_thread().enable_all().max_blocking_threads(self.model_threads.max(1)).build()
    }
}

/// A session behind its lock; `None` once deleted (a request that raced the delete gets 404).
pub type SessionHandle = Arc<Mutex<Option<Session>>>;

pub struct Inner {
    pub config: ServerConfig,
    pub store: Store,
    pub metrics: metrics::Metrics,
    pub work: Arc<Semaphore>,
    sessions: RwLock<HashMap<String, SessionHandle>>,
    /// Stored sessions that could not be rebuilt on start, with why: their logs stay in the database,
    /// requests to them are answered `unrestored`, and deleting one removes its log.
    unrestored: RwLock<BTreeMap<String, String>>,
    nets: Mutex<HashMap<(LearnedKind, Configuration), LearnedNet>>,
}

/// The server's state, shared by every handler.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

impl Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

impl AppState {
    /// Opens the database and rebuilds every stored session from its log.
    pub fn open(config: ServerConfig) -> Result<AppState> {
        let store = Store::open(&config.data_dir.join("obm.sqlite3"), config.durability)?;
        if let Some(dir) = &config.recordings {
            std::fs::create_dir_all(dir).on_file("create", dir)?;
        }
        let app = AppState(Arc::new(Inner {
            work: Arc::new(Semaphore::new(config.queue.max(1))),
            config,
            store,
            metrics: metrics::Metrics::default(),
            sessions: RwLock::new(HashMap::new()),
            unrestored: RwLock::new(BTreeMap::new()),
            nets: Mutex::new(HashMap::new()),
        }));
        for stored in app.store.sessions()? {
            let restored = serde_json::from_str::<SessionSpec>(&stored.spec)
                .map_err(|e| Error::Corrupt(format!("its stored request does not parse: {e}")))
                .and_then(|spec| {
                    let kind = spec.model.parse::<LearnedKind>().map_err(Error::Invalid)?;
                    let net = app.net(kind, spec.config).map_err(|e| Error::Invalid(e.message))?;
                    Session::restore(stored.id.clone(), spec, &net, &app.store, app.recording_path(&stored.id))
                        .map(|s| s.with_snapshot_every(app.config.snapshot_every))
                });
            match restored {
                Ok(s) => {
                    app.sessions_mut().insert(stored.id, Arc::new(Mutex::new(Some(s))));
                }
                // One unreadable session must not keep the others down; its log stays in the database.
                Err(e) => {
                    tracing::error!(session = %stored.id, "not restored (its log stays in the database): {e}");
                    app.unrestored.write().unwrap_or_else(|p| p.into_inner()).insert(stored.id, e.to_string());
                }
            }
        }
        app.metrics.sessions.set(app.session_count() as i64);
        Ok(app)
    }

    fn sessions_mut(&self) -> std::sync::RwLockWriteGuard<'_, HashMap<String, SessionHandle>> {
        self.sessions.write().unwrap_or_else(|p| p.into_inner())
    }

    pub fn session(&self, id: &str) -> Result<SessionHandle, ApiError> {
        let sessions = self.sessions.read().unwrap_or_else(|p| p.into_inner());
        if let Some(handle) = sessions.get(id) {
            return Ok(handle.clone());
        }
        match self.unrestored.read().unwrap_or_else(|p| p.into_inner()).get(id) {
            Some(why) => Err(ApiError::unrestored(id, why)),
            None => Err(ApiError::not_found(format!("session {id:?}"))),
        }
    }

    /// The stored sessions that could not be rebuilt on start, and why.
    pub fn unrestored(&self) -> BTreeMap<String, String> {
        self.unrestored.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Deletes the log of a session that could not be restored; false if `id` is not one.
    fn delete_unrestored(&self, id: &str) -> Result<bool, ApiError> {
        let mut unrestored = self.unrestored.write().unwrap_or_else(|p| p.into_inner());
        if !unrestored.contains_key(id) {
            return Ok(false);
        }
        self.store.delete_session(id).map_err(ApiError::internal)?;
        unrestored.remove(id);
        Ok(true)
    }

    pub fn session_count(&self) -> usize {
        self.sessions.read().unwrap_or_else(|p| p.into_inner()).len()
    }

    fn recording_path(&self, id: &str) -> Option<PathBuf> {
        self.config.recordings.as_ref().map(|d| d.join(format!("{id}.rrd")))
    }

    /// The weights of a model and configuration, loaded once and shared by their sessions.
    pub fn net(&self, kind: LearnedKind, config: Configuration) -> Result<LearnedNet, ApiError> {
        let mut nets = self.nets.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(net) = nets.get(&(kind, config)) {
            return Ok(net.clone());
        }
        let file = format!("{}.safetensors", kind.weights_name(&TrainTask::Household(config).weights_name()));
        let path = self.config.weights_dir.join(file);
        if !path.exists() {
            return Err(ApiError::invalid(
                "no_weights",
                format!(
                    "no {} weights for configuration {config} ({} is missing; the server reads them from \
                     `obm serve --weights-dir`, else $OBM_WEIGHTS_DIR, else the checkout's models/weights)",
                    kind.title(),
                    path.display()
                ),
            ));
        }
        let net = LearnedNet::load(kind, &path).map_err(ApiError::internal)?;
        nets.insert((kind, config), net.clone());
        Ok(net)
    }

    /// Creates and stores a session; returns its (unguessable: 128 random bits) id.
    pub fn create(&self, spec: SessionSpec) -> Result<(String, SessionHandle), ApiError> {
        let kind = spec.model.parse::<LearnedKind>().map_err(|e| ApiError::invalid("unknown_model", e))?;
        let net = self.net(kind, spec.config)?;
        let id: String = format!("{:032x}", rand::rng().random::<u128>());
        let json = serde_json::to_string(&spec).map_err(ApiError::internal)?;
        let session = Session::new(id.clone(), spec, &net, self.recording_path(&id))
            .map_err(|e| match e {
                Error::Invalid(message) => ApiError::invalid("invalid_session", message),
                other => ApiError::internal(other),
            })?
            .with_snapshot_every(self.config.snapshot_every);
        if let Err(e) = self.store.create_session(&id, &json) {
            session.close();
            return Err(ApiError::internal(format!("cannot store the session: {e:#}")));
        }
        let handle = Arc::new(Mutex::new(Some(session)));
        self.sessions_mut().insert(id.clone(), handle.clone());
        self.metrics.sessions.set(self.session_count() as i64);
        Ok((id, handle))
    }

    /// Deletes a session and its log; its recording is finalised. Of a stored session that could not
    /// be restored, only the log is there to delete.
    pub fn delete(&self, id: &str) -> Result<(), ApiError> {
        if self.delete_unrestored(id)? {
            return Ok(());
        }
        let handle = self.session(id)?;
        let mut guard = handle.lock().unwrap_or_else(|p| p.into_inner());
        let session = guard.take().ok_or_else(|| ApiError::not_found(format!("session {id:?}")))?;
        self.store.delete_session(id).map_err(ApiError::internal)?;
        self.sessions_mut().remove(id);
        self.metrics.sessions.set(self.session_count() as i64);
        session.close();
        Ok(())
    }

    /// Finalises every session's recording (graceful shutdown); the logs are already durable.
    pub fn close_all(&self) {
        let sessions: Vec<SessionHandle> = self.sessions_mut().drain().map(|(_, s)| s).collect();
        for handle in sessions {
            if let Some(s) = handle.lock().unwrap_or_else(|p| p.into_inner()).take() {
                s.close();
            }
        }
    }
}

/// Compares in time independent of where the strings differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn require_token(State(app): State<AppState>, req: Request, next: Next) -> Response {
    if let Some(token) = &app.config.token {
        let given =
            req.headers().get("authorization").and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        if !given.is_some_and(|g| same_secret(g.as_bytes(), token.as_bytes())) {
            let mut refused =
                ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "send `Authorization: Bearer TOKEN`")
                    .into_response();
            // Read the body (within the usual bound) before answering: answered with its body unread,
            // the connection is closed under a keep-alive client, whose next request on it then
            // fails ("peer disconnected"; seen in the token test). Beyond the bound, say so.
            if axum::body::to_bytes(req.into_body(), MAX_BODY).await.is_err() {
                refused.headers_mut().insert(axum::http::header::CONNECTION, "close".parse().expect("a header value"));
            }
            return refused;
        }
    }
    next.run(req).await
}

/// The whole HTTP surface over `app`.
pub fn router(app: AppState) -> Router {
    let v1 = Router::new()
        .route("/v1/sessions", post(routes::create_session))
        .route("/v1/sessions/{id}", axum::routing::delete(routes::delete_session))
        .route("/v1/sessions/{id}/observations", post(routes::post_observations))
        .route("/v1/sessions/{id}/objects", get(routes::get_objects))
        .route("/v1/sessions/{id}/fetch", get(routes::get_fetch))
        .route("/v1/sessions/{id}/recording", get(routes::get_recording))
        .route_layer(middleware::from_fn_with_state(app.clone(), require_token));
    Router::new()
        .merge(v1)
        .route("/healthz", get(routes::healthz))
        .route("/metrics", get(routes::metrics))
        .fallback(routes::not_found)
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .layer(middleware::from_fn_with_state(app.clone(), metrics::track))
        .with_state(app)
}

/// Serves until `shutdown` resolves, then finishes in-flight requests and finalises the recordings.
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    axum::serve(listener, router(app.clone()))
        .with_graceful_shutdown(shutdown)
        .await
        .map_err(|cause| Error::Io { what: "the server failed", cause })?;
    tokio::task::spawn_blocking(move || app.close_all())
        .await
        .map_err(|_| Error::Thread("closing the sessions panicked"))?;
    Ok(())
}

/// Resolves on SIGINT (Ctrl-C) or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}

/// A server running on a thread of its own (for `obm demo` and tests): its address, and a way to stop it.
pub struct RunningServer {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<()>>>,
}

impl RunningServer {
    /// Opens the state (restoring stored sessions), binds `config.addr` (port 0: any free one) and serves.
    pub fn start(config: ServerConfig) -> Result<RunningServer> {
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<SocketAddr>>();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("obm-server".into())
            .spawn(move || -> Result<()> {
                let runtime =
                    config.runtime().map_err(|cause| Error::Io { what: "cannot start the runtime", cause })?;
                runtime.block_on(async move {
                    let started = async {
                        let app = AppState::open(config.clone())?;
                        let listener = tokio::net::TcpListener::bind(config.addr)
                            .await
                            .map_err(|cause| Error::Io { what: "cannot bind", cause })?;
                        Ok::<_, Error>((app, listener))
                    }
                    .await;
                    let (app, listener) = match started {
                        Ok(v) => v,
                        // The error goes to the caller of `start`, which returns it; nobody joins this thread.
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return Ok(());
                        }
                    };
                    let addr = listener.local_addr().map_err(|cause| Error::Io { what: "cannot bind", cause })?;
                    let _ = ready_tx.send(Ok(addr));
                    serve(listener, app, async {
                        let _ = stop_rx.await;
                    })
                    .await
                })
            })
            .map_err(|cause| Error::Io { what: "cannot start the server thread", cause })?;
        let addr = ready_rx.recv().map_err(|_| Error::Thread("ended before it was ready"))??;
        Ok(RunningServer { addr, stop: Some(stop_tx), thread: Some(thread) })
    }

    /// `http://127.0.0.1:PORT`
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Graceful shutdown: in-flight requests finish, recordings are finalised.
    pub fn stop(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| Error::Thread("panicked"))?,
            None => Ok(()),
        }
    }
}

impl Drop for RunningServer {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

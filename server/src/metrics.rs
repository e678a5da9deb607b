//! `GET /metrics`: Prometheus text exposition of requests, latency, sessions and steps.

use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use crate::AppState;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabels {
    pub method: String,
    /// The route's pattern (`/v1/sessions/{id}/objects`), never the raw path: bounded cardinality.
    pub route: String,
    pub status: u16,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteLabels {
    pub route: String,
}

/// Where a request's time goes on the server, so that a latency tail can be traced to its cause.
#[derive(Clone, Copy, Debug, Hash, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for a model thread (the queue of model work).
    Queue,
    /// Waiting for the session's lock (another request of the same session).
    Lock,
    /// The model's steps.
    Step,
    /// The durable log's commit.
    Log,
    /// Writing the steps to the recording.
    Record,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Queue => "queue",
            Phase::Lock => "lock",
            Phase::Step => "step",
            Phase::Log => "log",
            Phase::Record => "record",
        }
    }
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct PhaseLabels {
    /// [`Phase::name`]
    pub phase: &'static str,
}

pub struct Metrics {
    registry: Registry,
    pub requests: Family<RequestLabels, Counter>,
    pub latency: Family<RouteLabels, Histogram>,
    pub phases: Family<PhaseLabels, Histogram>,
    pub sessions: Gauge,
    pub steps: Counter,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("obm");
        let requests = Family::<RequestLabels, Counter>::default();
        // 0.25 ms .. ~1 s, doubling.
        let latency = Family::<RouteLabels, Histogram>::new_with_constructor(|| {
            Histogram::new(prometheus_client::metrics::histogram::exponential_buckets(0.00025, 2.0, 13))
        });
        // 0.01 ms .. ~80 ms, doubling.
        let phases = Family::<PhaseLabels, Histogram>::new_with_constructor(|| {
            Histogram::new(prometheus_client::metrics::histogram::exponential_buckets(0.00001, 2.0, 14))
        });
        let sessions = Gauge::default();
        let steps = Counter::default();
        registry.register("http_requests", "HTTP requests answered", requests.clone());
        registry.register("http_request_duration_seconds", "HTTP request latency", latency.clone());
        registry.register(
            "phase_duration_seconds",
            "Time of a request spent per phase (queue, lock, step, log, record)",
            phases.clone(),
        );
        registry.register("sessions", "Live sessions", sessions.clone());
        registry.register("observation_steps", "Observations stepped through a memory", steps.clone());
        Metrics { registry, requests, latency, phases, sessions, steps }
    }
}

impl Metrics {
    pub fn observe_phase(&self, phase: Phase, seconds: f64) {
        self.phases.get_or_create(&PhaseLabels { phase: phase.name() }).observe(seconds);
    }

    pub fn encode(&self) -> String {
        let mut out = String::new();
        prometheus_client::encoding::text::encode(&mut out, &self.registry).expect("writing to a String");
        out
    }
}

/// Middleware: counts every request by route and status and observes its latency.
pub async fn track(State(app): State<AppState>, req: Request, next: Next) -> Response {
    let route =
        req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string()).unwrap_or_else(|| "unmatched".into());
    let method = req.method().to_string();
    let started = Instant::now();
    let response = next.run(req).await;
    let m = &app.metrics;
    m.latency.get_or_create(&RouteLabels { route: route.clone() }).observe(started.elapsed().as_secs_f64());
    m.requests.get_or_create(&RequestLabels { method, route, status: response.status().as_u16() }).inc();
    response
}

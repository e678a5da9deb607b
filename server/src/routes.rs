//! The HTTP surface: small handlers over [`AppState`]; the work is in [`Session`].

use std::time::Instant;

use axum::Json;
use axum::body::Body;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use obm_models::estimator::{Hypothesis, Step, argmax};
use obm_world::sim::Configuration;
use obm_world::{House, ObjectClass, Observation};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::AppState;
use crate::error::ApiError;
use crate::metrics::Phase;
use crate::session::{Session, SessionSpec};

/// `POST /v1/sessions` body; every field optional, so `-d '{}'` works.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    pub house: Option<House>,
    pub model: Option<String>,
    pub config: Option<Configuration>,
    pub name: Option<String>,
}

/// One slot as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HypothesisView {
    pub slot: usize,
    pub confidence: f64,
    pub table: u32,
    pub table_probability: f64,
    pub offset: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<ObjectClass>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_probability: Option<f64>,
    /// In the world, on the table top.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
}

impl HypothesisView {
    pub fn new(h: &Hypothesis, house: &House) -> Self {
        let table = h.table();
        HypothesisView {
            slot: h.slot,
            confidence: h.confidence,
            table,
            table_probability: h.table_probs.get(table as usize).copied().unwrap_or(0.0),
            offset: h.offset,
            class: h.class(),
            class_probability: (!h.class_probs.is_empty()).then(|| h.class_probs[argmax(&h.class_probs)]),
            position: house.table(table).map(|t| t.to_world([h.offset[0], h.offset[1], 0.0])),
        }
    }
}

/// One step of the memory as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepView {
    /// The step's sequence number in the session (0 for the first observation).
    pub step: u64,
    pub t: u64,
    pub relevance: f64,
    pub attention: Vec<f64>,
    pub attention_raw: Vec<f64>,
    pub hypotheses: Vec<HypothesisView>,
}

fn step_view(step: &Step, seq: u64, t: u64, house: &House) -> StepView {
    StepView {
        step: seq,
        t,
        relevance: step.relevance,
        attention: step.attention.clone(),
        attention_raw: step.attention_raw.clone(),
        hypotheses: step.hypotheses.iter().map(|h| HypothesisView::new(h, house)).collect(),
    }
}

/// Runs model work off the async threads, within the server's bound of queued work (503 beyond it).
async fn off_runtime<T: Send + 'static>(
    app: &AppState,
    work: impl FnOnce(&AppState) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let permit = app.work.clone().try_acquire_owned().map_err(|_| ApiError::busy())?;
    let app = app.clone();
    let queued = Instant::now();
    tokio::task::spawn_blocking(move || {
        let _permit = permit;
        app.metrics.observe_phase(Phase::Queue, queued.elapsed().as_secs_f64());
        work(&app)
    })
    .await
    .map_err(ApiError::internal)?
}

/// Runs work on one session (under its lock, so each session steps strictly in order) off the runtime.
async fn with_session<T: Send + 'static>(
    app: &AppState,
    id: &str,
    work: impl FnOnce(&mut Session, &AppState) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let session = app.session(id)?;
    off_runtime(app, move |app| {
        let waited = Instant::now();
        let mut guard = session.lock().unwrap_or_else(|p| p.into_inner());
        app.metrics.observe_phase(Phase::Lock, waited.elapsed().as_secs_f64());
        let s = guard.as_mut().ok_or_else(|| ApiError::not_found("session"))?;
        work(s, app)
    })
    .await
}

pub async fn create_session(
    State(app): State<AppState>,
    body: Result<Json<CreateSession>, JsonRejection>,
) -> Result<Response, ApiError> {
    let Json(req) = body?;
    let model = req.model.unwrap_or_else(|| "obm".into());
    if model.parse::<obm_models::learned::LearnedKind>().is_err() {
        return Err(ApiError::invalid(
            "unknown_model",
            format!("model {model:?} is not served (served: obm, lstm, set-transformer)"),
        ));
    }
    let config = req.config.unwrap_or(Configuration::A);
    let house = match req.house {
        Some(h) => {
            validate_house(&h)?;
            h
        }
        None => obm_world::sim::household::default_house(),
    };
    let spec = SessionSpec { name: req.name, model: model.clone(), config, house };
    let tables = spec.house.tables.len();
    // Loading a configuration's weights the first time is model work too.
    let id = off_runtime(&app, move |app| app.create(spec).map(|(id, _)| id)).await?;
    let body = json!({ "id": id, "model": model, "config": config.to_string(), "tables": tables });
    Ok((StatusCode::CREATED, Json(body)).into_response())
}

fn validate_house(h: &House) -> Result<(), ApiError> {
    if h.tables.is_empty() {
        return Err(ApiError::invalid("invalid_house", "a house needs at least one table"));
    }
    let mut ids: Vec<u32> = h.tables.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    if ids.windows(2).any(|w| w[0] == w[1]) {
        return Err(ApiError::invalid("invalid_house", "table ids must be unique"));
    }
    for t in &h.tables {
        let finite = [t.pose.x, t.pose.y, t.pose.yaw, t.size[0], t.size[1], t.height].iter().all(|v| v.is_finite());
        if !finite || t.size[0] <= 0.0 || t.size[1] <= 0.0 {
            return Err(ApiError::invalid(
                "invalid_house",
                format!("table {} needs a finite pose and a positive size", t.id),
            ));
        }
    }
    Ok(())
}

/// `POST /v1/sessions/{id}/observations`: one observation, or a JSON array of them (all or nothing).
pub async fn post_observations(
    State(app): State<AppState>,
    Path(id): Path<String>,
    body: Result<Json<Value>, JsonRejection>,
) -> Result<Json<Value>, ApiError> {
    let Json(body) = body?;
    let batch = parse_batch(body)?;
    let n = batch.len() as u64;
    let views = with_session(&app, &id, move |s, app| {
        let first = s.accepted();
        let steps = s.observe(&batch, &app.store, &app.metrics)?;
        if app.config.abort_after_logging.is_some_and(|n| s.accepted() >= n) {
            tracing::error!(session = %s.id, "aborting after the log took observation {} (test hook)", s.accepted());
            std::process::exit(1);
        }
        Ok(steps
            .iter()
            .zip(&batch)
            .enumerate()
            .map(|(i, (step, obs))| step_view(step, first + i as u64, obs.t(), &s.spec.house))
            .collect::<Vec<_>>())
    })
    .await?;
    app.metrics.steps.inc_by(n);
    Ok(Json(json!({ "accepted": n, "steps": views })))
}

fn parse_batch(body: Value) -> Result<Vec<Observation>, ApiError> {
    let parse = |v: Value, at: Option<usize>| {
        serde_json::from_value::<Observation>(v).map_err(|e| {
            let m = e.to_string();
            ApiError::invalid("invalid_observation", at.map(|i| format!("observation {i}: {m}")).unwrap_or(m))
        })
    };
    let batch = match body {
        Value::Array(items) => {
            items.into_iter().enumerate().map(|(i, v)| parse(v, Some(i))).collect::<Result<Vec<_>, _>>()?
        }
        v => vec![parse(v, None)?],
    };
    if batch.is_empty() {
        return Err(ApiError::invalid("empty_batch", "the batch holds no observation"));
    }
    Ok(batch)
}

#[derive(Debug, Deserialize)]
pub struct ObjectsQuery {
    /// Slots below this confidence hold no object and are left out (default 0.02; 0 shows all).
    pub min_confidence: Option<f64>,
}

/// `GET /v1/sessions/{id}/objects`: what the memory believes now, most confident first.
pub async fn get_objects(
    State(app): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<ObjectsQuery>, QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let Query(q) = query?;
    let min = q.min_confidence.unwrap_or(obm_models::fetch::MIN_CONFIDENCE);
    if !(0.0..=1.0).contains(&min) {
        return Err(ApiError::invalid("invalid_query", "min_confidence must be in [0, 1]"));
    }
    with_session(&app, &id, move |s, _| {
        let mut objects: Vec<HypothesisView> = s
            .hypotheses()
            .iter()
            .filter(|h| h.confidence >= min)
            .map(|h| HypothesisView::new(h, &s.spec.house))
            .collect();
        objects.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        Ok(Json(json!({ "id": s.id, "steps": s.accepted(), "t": s.last_t(), "objects": objects })))
    })
    .await
}

#[derive(Debug, Deserialize)]
pub struct FetchQuery {
    pub class: Option<String>,
    /// Where the robot starts, on the floor: `x,y` in metres (default: the first table's position).
    pub from: Option<String>,
}

/// `GET /v1/sessions/{id}/fetch?class=plant[&from=x,y]`: an ordered plan of places to look.
pub async fn get_fetch(
    State(app): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<FetchQuery>, QueryRejection>,
) -> Result<Json<Value>, ApiError> {
    let Query(q) = query?;
    let name = q.class.ok_or_else(|| ApiError::invalid("missing_class", "say which class: ?class=plant"))?;
    let class: ObjectClass = name.parse().map_err(|e: String| ApiError::invalid("unknown_class", e))?;
    let from = match q.from {
        None => None,
        Some(s) => {
            let parts: Vec<f64> = s
                .split(',')
                .map(|p| p.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| ApiError::invalid("invalid_query", "from must be two numbers: from=x,y"))?;
            match parts[..] {
                [x, y] if x.is_finite() && y.is_finite() => Some([x, y]),
                _ => return Err(ApiError::invalid("invalid_query", "from must be two finite numbers: from=x,y")),
            }
        }
    };
    with_session(&app, &id, move |s, _| {
        let start =
            from.unwrap_or_else(|| s.spec.house.tables.first().map(|t| [t.pose.x, t.pose.y]).unwrap_or([0.0; 2]));
        Ok(Json(serde_json::to_value(s.fetch(class, start)).map_err(ApiError::internal)?))
    })
    .await
}

/// `GET /v1/sessions/{id}/recording`: the session's .rrd so far, finalised (a copy with its footer).
pub async fn get_recording(State(app): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let bytes = with_session(&app, &id, |s, _| {
        s.flush_recording();
        let path = s
            .recording_path()
            .ok_or_else(|| ApiError::not_found("recording (the server runs without --recordings)"))?;
        obm_viewer::recording::finalised_copy(path).map_err(|e| ApiError::internal(format!("{e:#}")))
    })
    .await?;
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{id}.rrd\"")),
        ],
        Body::from(bytes),
    )
        .into_response())
}

/// `DELETE /v1/sessions/{id}`: forgets the session and its log; its recording file is finalised and kept.
pub async fn delete_session(State(app): State<AppState>, Path(id): Path<String>) -> Result<StatusCode, ApiError> {
    tokio::task::spawn_blocking(move || app.delete(&id)).await.map_err(ApiError::internal)??;
    Ok(StatusCode::NO_CONTENT)
}

/// `{"status": "ok", "sessions": n}`; "degraded", with `unrestored: [{id, error}]`, while stored
/// sessions that could not be rebuilt on start remain.
pub async fn healthz(State(app): State<AppState>) -> Json<Value> {
    let unrestored: Vec<Value> =
        app.unrestored().into_iter().map(|(id, error)| json!({ "id": id, "error": error })).collect();
    if unrestored.is_empty() {
        Json(json!({ "status": "ok", "sessions": app.session_count() }))
    } else {
        Json(json!({ "status": "degraded", "sessions": app.session_count(), "unrestored": unrestored }))
    }
}

pub async fn metrics(State(app): State<AppState>) -> Response {
    ([(header::CONTENT_TYPE, "application/openmetrics-text; version=1.0.0; charset=utf-8")], app.metrics.encode())
        .into_response()
}

pub async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "no_route", "no such route (see the README's API section)")
}

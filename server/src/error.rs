//! The server's errors: [`ApiError`], every failure the API answers with (a status and
//! `{"error":{"code":..,"message":..}}`), and [`Error`], what can keep the server from starting,
//! restoring a session or storing what it accepted.

use axum::Json;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::json;

use obm_models::FileError;
use obm_models::estimator::EstimatorError;

use crate::session::SessionError;

/// Why the server could not start, restore or store something. Like the other crates' errors, each
/// message is whole on one line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The database refused a statement.
    #[error("the database failed: {0}")]
    Database(#[from] rusqlite::Error),
    /// A file or directory (the database, a recording) that cannot be opened, created or renamed.
    #[error(transparent)]
    File(#[from] FileError),
    /// What the database holds does not parse (a stored session, snapshot or observation).
    #[error("{0}")]
    Corrupt(String),
    /// A request that cannot make a session (tables the model has no channel for).
    #[error("{0}")]
    Invalid(String),
    /// Loading or building a model.
    #[error(transparent)]
    Models(#[from] obm_models::Error),
    /// Opening a session's recording.
    #[error(transparent)]
    Recording(#[from] obm_viewer::Error),
    /// The memory refused a stored snapshot or a logged observation.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// The listener, the runtime or a thread of the server.
    #[error("{what}: {cause}")]
    Io { what: &'static str, cause: std::io::Error },
    /// The server's thread ended without an answer (it panicked).
    #[error("the server thread {0}")]
    Thread(&'static str),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// An error answer. `code` is stable and machine-readable; `message` says what to fix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError { status, code, message: message.into() }
    }

    /// 422: well-formed JSON that does not make a valid request.
    pub fn invalid(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, message)
    }

    pub fn not_found(what: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", format!("{what} not found"))
    }

    /// 500: our fault; the message is logged and kept short for the client.
    pub fn internal(err: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {err}");
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", format!("internal error: {err}"))
    }

    /// 500: a stored session that the server could not rebuild on start (its log is kept).
    pub fn unrestored(id: &str, why: &str) -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "unrestored",
            format!(
                "session {id:?} is stored but could not be restored on start ({why}); its log is kept: DELETE it to drop it"
            ),
        )
    }

    /// 503: the server is at its bound of queued model work; retry later.
    pub fn busy() -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, "busy", "the server is at its bound of queued work; retry shortly")
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = Json(json!({ "error": { "code": self.code, "message": self.message } }));
        (self.status, body).into_response()
    }
}

/// A session's refusal, as its answer: 422 for what the batch got wrong, 409 for time going
/// backwards, 500 for our own failures.
impl From<SessionError> for ApiError {
    fn from(e: SessionError) -> Self {
        let message = e.to_string();
        match e {
            SessionError::Invalid { code, .. } => Self::invalid(code, message),
            SessionError::TimeWentBackwards { .. } => Self::new(StatusCode::CONFLICT, "time_went_backwards", message),
            SessionError::Internal(_) => Self::internal(message),
        }
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        match r {
            JsonRejection::JsonSyntaxError(e) => Self::new(
                StatusCode::BAD_REQUEST,
                "malformed_json",
                format!("the body is not valid JSON: {}", source(&e)),
            ),
            JsonRejection::JsonDataError(e) => Self::invalid("invalid_request", source(&e)),
            JsonRejection::MissingJsonContentType(_) => Self::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "content_type",
                "send the body as JSON with `Content-Type: application/json`",
            ),
            JsonRejection::BytesRejection(e) => {
                if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    Self::new(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "too_large",
                        format!("the body is over {} bytes", crate::MAX_BODY),
                    )
                } else {
                    Self::new(e.status(), "bad_body", e.body_text())
                }
            }
            other => Self::new(other.status(), "bad_request", other.body_text()),
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        Self::invalid("invalid_query", r.body_text())
    }
}

/// The innermost message of a serde error (axum wraps it in "Failed to deserialize ...").
fn source(e: &dyn std::error::Error) -> String {
    let mut err: &dyn std::error::Error = e;
    while let Some(next) = err.source() {
        err = next;
    }
    err.to_string()
}

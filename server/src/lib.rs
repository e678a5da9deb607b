//! The HTTP query server (axum + tokio): sessions, durable observation logs, fetch plans. Built in the
//! query-server issue; empty until then.

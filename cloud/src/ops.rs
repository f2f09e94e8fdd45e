//! Operations endpoint: `GET /healthz` (JSON) and `GET /metrics`
//! (Prometheus text), on their own port.

use std::sync::Arc;

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::json;

use crate::grounder::Grounder;

/// What the endpoint reports on.
#[derive(Debug, Clone)]
pub struct OpsState {
    /// The grounder (model, JSON mode, metrics).
    pub grounder: Arc<Grounder>,
    /// This replica's id.
    pub replica: String,
}

/// The router.
pub fn router(state: OpsState) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .fallback(|| async { (StatusCode::NOT_FOUND, "no such endpoint\n") })
        .with_state(state)
}

/// Serves on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: OpsState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await
}

async fn healthz(State(state): State<OpsState>) -> Response {
    let g = &state.grounder;
    Json(json!({
        "status": "ok",
        "replica": state.replica,
        "model": g.model(),
        "json_mode": g.json_mode().as_str(),
        "coordinates": g.profile().name(),
        "protocol_version": fly0_proto::PROTOCOL_VERSION,
    }))
    .into_response()
}

async fn metrics(State(state): State<OpsState>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        state.grounder.metrics().render(),
    )
        .into_response()
}

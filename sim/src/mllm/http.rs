//! The simulated model over HTTP, as a vLLM server: `POST
//! /v1/chat/completions`, `GET /v1/models`, `GET /health`; FastAPI-style
//! `{"detail": …}` bodies for unknown paths and methods, as vLLM sends.
//!
//! Each connection is served by hyper directly (axum routes inside it) so
//! that the `reset` fault can end *that* connection with a TCP RST: the
//! connection task keeps a duplicate of the socket, and on the handler's
//! signal sets `SO_LINGER` to zero and drops both.

use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderValue, Request, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Router};
use hyper_util::rt::TokioIo;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Notify;

use super::faults::{Fault, FaultKind, Faults};
use super::openai::{models_body, ApiError, MAX_BODY_BYTES};
use super::SimMllm;

/// Server options.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Factor on the sampled latency before sleeping it (0 = answer at once).
    pub latency_scale: f64,
    /// Fault switches.
    pub faults: Vec<Fault>,
    /// Seed of probabilistic faults.
    pub fault_seed: u64,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            latency_scale: 1.0,
            faults: Vec::new(),
            fault_seed: 0,
        }
    }
}

struct Shared {
    model: SimMllm,
    latency_scale: f64,
    faults: Faults,
}

/// Asks the connection task to reset its connection.
#[derive(Clone)]
struct ResetSignal(Arc<Notify>);

/// Serves until the listener fails. Every connection runs in its own task.
pub async fn serve(
    listener: TcpListener,
    model: SimMllm,
    options: ServeOptions,
) -> std::io::Result<()> {
    let shared = Arc::new(Shared {
        model,
        latency_scale: if options.latency_scale.is_finite() {
            options.latency_scale.max(0.0)
        } else {
            0.0
        },
        faults: Faults::new(options.faults, options.fault_seed),
    });
    let router = Router::new()
        .route(
            "/v1/chat/completions",
            post(chat).fallback(method_not_allowed),
        )
        .route("/v1/models", get(models).fallback(method_not_allowed))
        .route("/health", get(|| async { StatusCode::OK }))
        .fallback(not_found)
        .with_state(shared);
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(accepted) => accepted,
            // Out of descriptors and the like: log, back off, go on.
            Err(e) => {
                tracing::warn!("accept: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let router = router.clone();
        tokio::spawn(async move {
            if let Err(e) = connection(stream, router).await {
                tracing::debug!("connection from {peer}: {e}");
            }
        });
    }
}

async fn connection(stream: tokio::net::TcpStream, router: Router) -> std::io::Result<()> {
    let std_stream = stream.into_std()?;
    let keep = std_stream.try_clone()?;
    let stream = tokio::net::TcpStream::from_std(std_stream)?;
    let reset = Arc::new(Notify::new());
    let service = TowerToHyperService::new(router.layer(Extension(ResetSignal(reset.clone()))));
    let conn =
        hyper::server::conn::http1::Builder::new().serve_connection(TokioIo::new(stream), service);
    tokio::select! {
        result = conn => result.map_err(std::io::Error::other),
        () = reset.notified() => {
            // Linger 0: closing the socket sends RST instead of FIN.
            socket2::SockRef::from(&keep).set_linger(Some(Duration::ZERO))?;
            drop(keep);
            Ok(())
        }
    }
}

fn json_response(status: u16, body: Vec<u8>, content_type: &'static str) -> Response {
    let mut response = Response::new(Body::from(body));
    *response.status_mut() =
        StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    response
}

fn api_error(e: &ApiError) -> Response {
    json_response(e.status, e.body(), "application/json")
}

async fn not_found() -> Response {
    json_response(
        404,
        br#"{"detail":"Not Found"}"#.to_vec(),
        "application/json",
    )
}

async fn method_not_allowed() -> Response {
    json_response(
        405,
        br#"{"detail":"Method Not Allowed"}"#.to_vec(),
        "application/json",
    )
}

async fn models(State(shared): State<Arc<Shared>>) -> Response {
    json_response(200, models_body(shared.model.model()), "application/json")
}

async fn chat(
    State(shared): State<Arc<Shared>>,
    Extension(reset): Extension<ResetSignal>,
    request: Request<Body>,
) -> Response {
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    if let Some(len) = declared.filter(|len| *len > MAX_BODY_BYTES) {
        return api_error(&ApiError::too_large(len));
    }
    let body = match axum::body::to_bytes(request.into_body(), MAX_BODY_BYTES).await {
        Ok(b) => b,
        Err(_) => return api_error(&ApiError::too_large(MAX_BODY_BYTES + 1)),
    };
    let fault = shared.faults.next();
    match fault {
        Some(FaultKind::Status500) => {
            let e = ApiError {
                status: 500,
                message: "Internal server error (simulated fault)".into(),
                kind: "InternalServerError",
                param: None,
            };
            return api_error(&e);
        }
        Some(FaultKind::Status429 { retry_after_s }) => {
            let e = ApiError {
                status: 429,
                message: "Too many requests: the server is over capacity (simulated fault)".into(),
                kind: "RateLimitError",
                param: None,
            };
            let mut response = api_error(&e);
            if let Ok(v) = HeaderValue::from_str(&retry_after_s.to_string()) {
                response.headers_mut().insert(header::RETRY_AFTER, v);
            }
            return response;
        }
        Some(FaultKind::Hang) => return std::future::pending::<Response>().await,
        Some(FaultKind::Reset) => {
            reset.0.notify_one();
            return std::future::pending::<Response>().await;
        }
        _ => {}
    }
    // Inference is CPU work: off the async workers.
    let model = shared.model.clone();
    let answer = match tokio::task::spawn_blocking(move || model.respond(&body)).await {
        Ok(a) => a,
        Err(_) => {
            let e = ApiError {
                status: 500,
                message: "the simulated model failed on this request".into(),
                kind: "InternalServerError",
                param: None,
            };
            return api_error(&e);
        }
    };
    let sleep_s = answer.latency_nanos as f64 * 1e-9 * shared.latency_scale;
    if sleep_s > 0.0 {
        tokio::time::sleep(Duration::from_secs_f64(sleep_s.min(3600.0))).await;
    }
    match fault {
        Some(FaultKind::Drip { delay_ms }) => {
            let mut response = json_response(answer.status, Vec::new(), "application/json");
            *response.body_mut() = Body::new(Drip {
                data: Bytes::from(answer.body),
                pos: 0,
                delay: Duration::from_millis(delay_ms),
                sleep: None,
            });
            response
        }
        Some(FaultKind::WrongContentType) => {
            json_response(answer.status, answer.body, "text/html; charset=utf-8")
        }
        _ => json_response(answer.status, answer.body, "application/json"),
    }
    .into_response()
}

/// A body sent 16 bytes at a time with a pause between chunks.
struct Drip {
    data: Bytes,
    pos: usize,
    delay: Duration,
    sleep: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl http_body::Body for Drip {
    type Data = Bytes;
    type Error = Infallible;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Bytes>, Infallible>>> {
        if self.pos >= self.data.len() {
            return Poll::Ready(None);
        }
        if let Some(sleep) = self.sleep.as_mut() {
            if sleep.as_mut().poll(cx).is_pending() {
                return Poll::Pending;
            }
            self.sleep = None;
        }
        let end = (self.pos + 16).min(self.data.len());
        let chunk = self.data.slice(self.pos..end);
        self.pos = end;
        let delay = self.delay;
        self.sleep = Some(Box::pin(tokio::time::sleep(delay)));
        Poll::Ready(Some(Ok(http_body::Frame::data(chunk))))
    }
}

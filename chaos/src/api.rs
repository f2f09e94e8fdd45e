//! The control API: Toxiproxy's REST API (same paths, JSON shapes and status codes)
//! plus our endpoints for timelines, events and metrics.
//!
//! | method and path | does | status |
//! |---|---|---|
//! | `GET /version` | version, text | 200 |
//! | `GET /proxies` | all proxies, an object keyed by name | 200 |
//! | `POST /proxies` | create `{"name","listen","upstream","enabled","protocol"}` | 201, 409, 400 |
//! | `GET /proxies/{name}` | one proxy with its toxics | 200, 404 |
//! | `POST`/`PATCH /proxies/{name}` | update listen/upstream/enabled | 200, 404, 400 |
//! | `DELETE /proxies/{name}` | delete | 204, 404 |
//! | `GET /proxies/{name}/toxics` | toxics, an array | 200, 404 |
//! | `POST /proxies/{name}/toxics` | add `{"name","type","stream","toxicity","attributes"}` | 200, 400, 404, 409 |
//! | `GET /proxies/{name}/toxics/{toxic}` | one toxic | 200, 404 |
//! | `POST`/`PATCH /proxies/{name}/toxics/{toxic}` | update toxicity/attributes | 200, 400, 404 |
//! | `DELETE /proxies/{name}/toxics/{toxic}` | remove | 204, 404 |
//! | `POST /populate` | create or replace many, body an array (or `{"proxies":[…]}`) | 201, 400, 409 |
//! | `POST /reset` | enable all proxies, remove all toxics, stop timelines | 204 |
//! | `POST /proxies/{name}/timeline` | play a scenario (JSON body) | 201, 400, 404 |
//! | `GET /proxies/{name}/timeline` | where it is | 200, 404 |
//! | `DELETE /proxies/{name}/timeline` | stop it, remove its toxics | 204, 404 |
//! | `GET /proxies/{name}/metrics` | counters, JSON | 200, 404 |
//! | `GET /events?since=N&proxy=NAME&limit=M` | event log page | 200, 400 |
//! | `GET /metrics` | Prometheus text of all counters | 200 |
//!
//! Errors are `{"error": "...", "status": N}`.

use axum::body::Bytes;
use axum::extract::{Path, RawQuery, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::de::DeserializeOwned;
use serde_json::{json, Map, Value};

use crate::error::Error;
use crate::server::{Chaos, ProxyPatch, ProxySpec};
use crate::timeline::Scenario;
use crate::toxic::{Toxic, ToxicPatch};

/// Largest `limit` of `GET /events`.
pub const MAX_EVENTS_PAGE: usize = 10_000;

/// An error as the API reports it.
#[derive(Debug)]
pub struct ApiError(pub Error);

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        Self(e)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.0.status();
        let code = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        if status >= 500 {
            tracing::warn!(error = %self.0, "api error");
        } else {
            tracing::debug!(error = %self.0, status, "api request refused");
        }
        (
            code,
            Json(json!({"error": self.0.to_string(), "status": status})),
        )
            .into_response()
    }
}

type ApiResult = Result<Response, ApiError>;

fn parse<T: DeserializeOwned>(body: &[u8], what: &str) -> Result<T, Error> {
    if body.iter().all(u8::is_ascii_whitespace) {
        return Err(Error::BadRequest(format!("{what}: empty body")));
    }
    serde_json::from_slice(body).map_err(|e| Error::BadRequest(format!("{what}: {e}")))
}

/// The API's router over `chaos`.
pub fn router(chaos: Chaos) -> Router {
    Router::new()
        .route("/version", get(version))
        .route("/proxies", get(list_proxies).post(create_proxy))
        .route(
            "/proxies/{proxy}",
            get(show_proxy)
                .post(update_proxy)
                .patch(update_proxy)
                .delete(delete_proxy),
        )
        .route("/proxies/{proxy}/toxics", get(list_toxics).post(add_toxic))
        .route(
            "/proxies/{proxy}/toxics/{toxic}",
            get(show_toxic)
                .post(update_toxic)
                .patch(update_toxic)
                .delete(remove_toxic),
        )
        .route(
            "/proxies/{proxy}/timeline",
            get(timeline_status)
                .post(start_timeline)
                .delete(stop_timeline),
        )
        .route("/proxies/{proxy}/metrics", get(proxy_metrics))
        .route("/populate", axum::routing::post(populate))
        .route("/reset", axum::routing::post(reset))
        .route("/events", get(events))
        .route("/metrics", get(prometheus))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .with_state(chaos)
}

/// Serve the API on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    chaos: Chaos,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(chaos))
        .with_graceful_shutdown(shutdown)
        .await
}

fn error_body(status: StatusCode, msg: &str) -> Response {
    (
        status,
        Json(json!({"error": msg, "status": status.as_u16()})),
    )
        .into_response()
}

async fn not_found() -> Response {
    error_body(StatusCode::NOT_FOUND, "no such endpoint")
}

async fn method_not_allowed() -> Response {
    error_body(StatusCode::METHOD_NOT_ALLOWED, "method not allowed")
}

async fn version() -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain;charset=utf-8")],
        concat!("fly0-chaos ", env!("CARGO_PKG_VERSION")),
    )
        .into_response()
}

async fn list_proxies(State(c): State<Chaos>) -> Json<Value> {
    let mut map = Map::new();
    for p in c.proxies().await {
        map.insert(p.name.clone(), json!(p));
    }
    Json(Value::Object(map))
}

async fn create_proxy(State(c): State<Chaos>, body: Bytes) -> ApiResult {
    let spec: ProxySpec = parse(&body, "proxy")?;
    let view = c.create_proxy(spec).await?;
    Ok((StatusCode::CREATED, Json(view)).into_response())
}

async fn show_proxy(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    Ok(Json(c.proxy(&proxy).await?).into_response())
}

async fn update_proxy(State(c): State<Chaos>, Path(proxy): Path<String>, body: Bytes) -> ApiResult {
    let patch: ProxyPatch = parse(&body, "proxy update")?;
    Ok(Json(c.update_proxy(&proxy, patch).await?).into_response())
}

async fn delete_proxy(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    c.delete_proxy(&proxy).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn list_toxics(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    let toxics: Vec<Value> = c.toxics(&proxy).await?.iter().map(Toxic::to_json).collect();
    Ok(Json(Value::Array(toxics)).into_response())
}

async fn add_toxic(State(c): State<Chaos>, Path(proxy): Path<String>, body: Bytes) -> ApiResult {
    // 404 for an unknown proxy takes precedence over a bad body, as in Toxiproxy.
    c.proxy(&proxy).await?;
    let toxic = Toxic::from_json(&body)?;
    let toxic = c.add_toxic(&proxy, toxic).await?;
    Ok(Json(toxic.to_json()).into_response())
}

async fn show_toxic(
    State(c): State<Chaos>,
    Path((proxy, toxic)): Path<(String, String)>,
) -> ApiResult {
    Ok(Json(c.toxic(&proxy, &toxic).await?.to_json()).into_response())
}

async fn update_toxic(
    State(c): State<Chaos>,
    Path((proxy, toxic)): Path<(String, String)>,
    body: Bytes,
) -> ApiResult {
    let patch: ToxicPatch = serde_json::from_slice(&body)
        .map_err(|e| Error::InvalidToxic(format!("malformed toxic update: {e}")))?;
    Ok(Json(c.update_toxic(&proxy, &toxic, &patch).await?.to_json()).into_response())
}

async fn remove_toxic(
    State(c): State<Chaos>,
    Path((proxy, toxic)): Path<(String, String)>,
) -> ApiResult {
    c.remove_toxic(&proxy, &toxic).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn populate(State(c): State<Chaos>, body: Bytes) -> ApiResult {
    let v: Value = parse(&body, "populate")?;
    let list = match v {
        Value::Object(mut m) if m.contains_key("proxies") && m.len() == 1 => {
            m.remove("proxies").unwrap_or(Value::Null)
        }
        other => other,
    };
    let specs: Vec<ProxySpec> = serde_json::from_value(list)
        .map_err(|e| Error::BadRequest(format!("populate: expected an array of proxies: {e}")))?;
    let views = c.populate(specs).await?;
    Ok((StatusCode::CREATED, Json(json!({"proxies": views}))).into_response())
}

async fn reset(State(c): State<Chaos>) -> ApiResult {
    c.reset().await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn start_timeline(
    State(c): State<Chaos>,
    Path(proxy): Path<String>,
    body: Bytes,
) -> ApiResult {
    c.proxy(&proxy).await?;
    let text = std::str::from_utf8(&body)
        .map_err(|_| Error::BadRequest("timeline: body is not UTF-8".into()))?;
    let scenario = Scenario::parse(text)?;
    let status = c.start_timeline(&proxy, scenario).await?;
    Ok((StatusCode::CREATED, Json(status)).into_response())
}

async fn timeline_status(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    Ok(Json(c.timeline_status(&proxy).await?).into_response())
}

async fn stop_timeline(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    c.stop_timeline(&proxy).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn proxy_metrics(State(c): State<Chaos>, Path(proxy): Path<String>) -> ApiResult {
    Ok(Json(c.metrics(&proxy).await?).into_response())
}

async fn prometheus(State(c): State<Chaos>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        c.prometheus().await,
    )
        .into_response()
}

/// Decode `%XX` and `+` in a query component.
fn percent_decode(s: &str) -> Result<String, Error> {
    let bad = || Error::BadRequest(format!("query: bad percent-encoding in `{s}`"));
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' => {
                let hex = bytes.get(i + 1..i + 3).ok_or_else(bad)?;
                let hex = std::str::from_utf8(hex).map_err(|_| bad())?;
                out.push(u8::from_str_radix(hex, 16).map_err(|_| bad())?);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8(out).map_err(|_| bad())
}

async fn events(State(c): State<Chaos>, RawQuery(q): RawQuery) -> ApiResult {
    let mut since = 0u64;
    let mut proxy = None;
    let mut limit = 1000usize;
    for pair in q
        .as_deref()
        .unwrap_or("")
        .split('&')
        .filter(|p| !p.is_empty())
    {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        let v = percent_decode(v)?;
        let num = |what: &str| {
            v.parse::<u64>().map_err(|_| {
                Error::BadRequest(format!(
                    "query: {what} = `{v}` is not a non-negative integer"
                ))
            })
        };
        match k {
            "since" => since = num("since")?,
            "limit" => {
                limit = usize::try_from(num("limit")?)
                    .unwrap_or(usize::MAX)
                    .clamp(1, MAX_EVENTS_PAGE)
            }
            "proxy" => proxy = Some(v),
            other => {
                return Err(Error::BadRequest(format!("query: unknown parameter `{other}`")).into())
            }
        }
    }
    Ok(Json(c.event_page(since, proxy.as_deref(), limit)).into_response())
}

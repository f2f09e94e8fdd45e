//! `GET /healthz` and `GET /metrics` over HTTP.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use common::*;
use fly0_cloud::ops::{self, OpsState};

#[tokio::test]
async fn health_and_metrics_are_served() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let grounder = Arc::new(grounder(&config(
        &server.url(),
        "Qwen/Qwen3-VL-8B-Instruct",
    )));
    within!(T, grounder.ground(&query(1, 5000), grounder.now_nanos()));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let state = OpsState {
        grounder: grounder.clone(),
        replica: "cloud-a".into(),
    };
    tokio::spawn(ops::serve(listener, state, std::future::pending()));
    let http = reqwest::Client::builder().no_proxy().build().unwrap();

    let health = within!(T, http.get(format!("http://{addr}/healthz")).send()).unwrap();
    assert_eq!(health.status().as_u16(), 200);
    let body: serde_json::Value =
        serde_json::from_slice(&within!(T, health.bytes()).unwrap()).unwrap();
    assert_eq!(body["status"], "ok");
    assert_eq!(body["replica"], "cloud-a");
    assert_eq!(body["model"], "Qwen/Qwen3-VL-8B-Instruct");
    assert_eq!(body["json_mode"], "json_schema");
    assert_eq!(body["coordinates"], "norm1000");

    let metrics = within!(T, http.get(format!("http://{addr}/metrics")).send()).unwrap();
    assert_eq!(metrics.status().as_u16(), 200);
    let content_type = metrics.headers()["content-type"]
        .to_str()
        .unwrap()
        .to_owned();
    assert!(
        content_type.starts_with("text/plain; version=0.0.4"),
        "{content_type}"
    );
    let text = String::from_utf8(within!(T, metrics.bytes()).unwrap().to_vec()).unwrap();
    // The 0–1000 answer of the fixture (VALID's numbers) converts to pixels fine.
    assert!(text.contains("fly0_cloud_queries_total 1\n"), "{text}");
    assert!(
        text.contains("fly0_cloud_outcomes_total{outcome=\"grounded\"} 1\n"),
        "{text}"
    );
    assert!(text.contains("# TYPE fly0_cloud_total_seconds histogram"));

    let missing = within!(T, http.get(format!("http://{addr}/nope")).send()).unwrap();
    assert_eq!(missing.status().as_u16(), 404);
}

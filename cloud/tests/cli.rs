//! The one-shot CLI (`fly0-cloud ground`) as a user runs it: the reply JSON
//! on stdout, exit 0 for a grounding, 3 for a rejection, 2 for usage errors
//! and an unreachable server.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::PathBuf;
use std::process::Output;

use common::*;
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};
use fly0_proto::jpeg::header_only_jpeg_for_tests;

fn image_file(name: &str) -> PathBuf {
    let path =
        std::env::temp_dir().join(format!("fly0-cloud-cli-{}-{name}.jpg", std::process::id()));
    std::fs::write(&path, header_only_jpeg_for_tests(896, 896)).unwrap();
    path
}

async fn run(args: Vec<String>) -> Output {
    let mut cmd = tokio::process::Command::new(env!("CARGO_BIN_EXE_fly0-cloud"));
    cmd.args(args)
        .env_remove("FLY0_MLLM_URL")
        .env_remove("FLY0_MLLM_MODEL")
        .env_remove("FLY0_MLLM_API_KEY")
        .env("RUST_LOG", "warn")
        .kill_on_drop(true);
    within!(T, cmd.output()).unwrap()
}

fn ground_args(url: &str, image: &std::path::Path) -> Vec<String> {
    [
        "ground",
        "--mllm-url",
        url,
        "--model",
        "Qwen/Qwen2.5-VL-7B-Instruct",
        "--image",
        image.to_str().unwrap(),
        "--clause",
        "fly to the front of the red car",
        "--budget-ms",
        "5000",
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect()
}

fn reply(out: &Output) -> GroundingReply {
    let stdout = String::from_utf8(out.stdout.clone()).unwrap();
    GroundingReply::decode(stdout.trim().as_bytes()).unwrap_or_else(|e| panic!("{e}: {stdout:?}"))
}

#[tokio::test]
async fn a_grounding_exits_0_with_the_reply_on_stdout() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let image = image_file("ok");
    let mut args = ground_args(&server.url(), &image);
    args.extend(["--relation-hint".to_owned(), "behind".to_owned()]);
    let out = run(args).await;
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(matches!(reply(&out).outcome, Outcome::Grounded { .. }));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("expected behind, the model said front"),
        "{stderr}"
    );
    let _ = std::fs::remove_file(image);
}

#[tokio::test]
async fn a_rejection_exits_3_with_its_reason() {
    let server = Fixture::start(vec![Script::ok(vllm_ok("I cannot see a car."))]).await;
    let image = image_file("rejected");
    let out = run(ground_args(&server.url(), &image)).await;
    assert_eq!(out.status.code(), Some(3));
    match reply(&out).outcome {
        Outcome::Rejected { reason, .. } => assert_eq!(reason, RejectionReason::InvalidOutput),
        other => panic!("{other:?}"),
    }
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid_output"));
    let _ = std::fs::remove_file(image);
}

#[tokio::test]
async fn usage_errors_and_unreachable_servers_exit_2() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let image = image_file("unreachable");
    let out = run(ground_args(&format!("http://127.0.0.1:{port}/v1"), &image)).await;
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot reach the model server"));
    // Missing flag, unreadable image, not a JPEG, bad URL.
    let out = run(vec!["ground".into(), "--clause".into(), "x".into()]).await;
    assert_eq!(out.status.code(), Some(2));
    let out = run(ground_args(
        "http://127.0.0.1:1/v1",
        std::path::Path::new("/nonexistent/x.jpg"),
    ))
    .await;
    assert_eq!(out.status.code(), Some(2));
    let not_jpeg =
        std::env::temp_dir().join(format!("fly0-cloud-cli-{}-png.jpg", std::process::id()));
    std::fs::write(&not_jpeg, b"\x89PNG\r\n\x1a\n").unwrap();
    let out = run(ground_args("http://127.0.0.1:1/v1", &not_jpeg)).await;
    assert_eq!(out.status.code(), Some(2));
    let out = run(ground_args("ftp://example.invalid", &image)).await;
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_file(image);
    let _ = std::fs::remove_file(not_jpeg);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_answers_over_zenoh_reports_health_and_stops_on_sigterm() {
    use fly0_cloud::config::ZenohSettings;
    use fly0_proto::keys::KeyId;
    use std::time::{Duration, Instant};

    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let free = || {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let (zenoh_port, ops_port) = (free(), free());
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_fly0-cloud"))
        .args([
            "serve",
            "--mllm-url",
            &server.url(),
            "--model",
            "Qwen/Qwen3-VL-8B-Instruct",
        ])
        .args([
            "--replica",
            "cli-test",
            "--listen",
            &format!("tcp/127.0.0.1:{zenoh_port}"),
        ])
        .args(["--ops", &format!("127.0.0.1:{ops_port}")])
        .env("RUST_LOG", "warn")
        .env_remove("FLY0_MLLM_URL")
        .env_remove("FLY0_ZENOH_LISTEN")
        .stdout(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();

    // Health, once it is up.
    let http = reqwest::Client::builder().no_proxy().build().unwrap();
    let start = Instant::now();
    let health = loop {
        if let Ok(r) = http
            .get(format!("http://127.0.0.1:{ops_port}/healthz"))
            .send()
            .await
        {
            break r;
        }
        assert!(start.elapsed() < T, "no /healthz");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let body: serde_json::Value = serde_json::from_slice(&health.bytes().await.unwrap()).unwrap();
    assert_eq!(body["replica"], "cli-test");
    assert_eq!(body["coordinates"], "norm1000");

    // A query over zenoh.
    let edge_config = ZenohSettings::peer_connecting_to(format!("tcp/127.0.0.1:{zenoh_port}"));
    let edge = within!(T, zenoh::open(edge_config.to_zenoh().unwrap())).unwrap();
    let q = query(5, 3000);
    let (payload, attachment) = q.encode();
    let uav = KeyId::new("uav-1").unwrap();
    let start = Instant::now();
    let reply = loop {
        let got = fly0_cloud::service::ask(
            &edge,
            &uav,
            payload.to_vec(),
            attachment.clone(),
            Duration::from_secs(3),
        )
        .await;
        match got {
            Ok(reply) => break reply,
            Err(_) if start.elapsed() < T => tokio::time::sleep(Duration::from_millis(100)).await,
            Err(e) => panic!("{e}"),
        }
    };
    assert_eq!(reply.request_id, 5);
    assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
    let metrics = within!(
        T,
        http.get(format!("http://127.0.0.1:{ops_port}/metrics"))
            .send()
    )
    .unwrap()
    .text()
    .await
    .unwrap();
    assert!(
        metrics.contains("fly0_cloud_outcomes_total{outcome=\"grounded\"} 1\n"),
        "{metrics}"
    );
    within!(T, edge.close()).unwrap();

    // SIGTERM: a clean exit.
    let pid = child.id().unwrap().to_string();
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = within!(T, child.wait()).unwrap();
    assert!(status.success(), "{status:?}");
}

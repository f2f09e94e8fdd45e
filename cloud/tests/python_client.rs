//! A real client nobody here wrote: the PyPI `eclipse-zenoh` package sends a
//! query exactly as `proto/README.md` documents and gets the reply.
//!
//! Needs `FLY0_PYTHON`, a python with `eclipse-zenoh` (`./ci.sh` sets it up;
//! by hand: `~/.cache/fly0-venv/bin/pip install -r tools/python-requirements.txt`).
//! Without it the test fails.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use common::*;
use fly0_cloud::{Grounder, Metrics, Service};
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};
use fly0_proto::jpeg::header_only_jpeg_for_tests;

async fn run_client(
    python: &str,
    port: u16,
    jpeg: &std::path::Path,
    attachment: Option<&str>,
) -> GroundingReply {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/grounding_client.py"
    );
    let mut cmd = tokio::process::Command::new(python);
    cmd.arg(script)
        .arg(port.to_string())
        .arg(jpeg)
        .kill_on_drop(true);
    if let Some(a) = attachment {
        cmd.arg(a);
    }
    let out = within!(T, cmd.output()).unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "python client failed: {stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    GroundingReply::decode(stdout.trim().as_bytes()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_zenoh_client_gets_a_reply() {
    let python = python();
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let mut config = config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct");
    config.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    let grounder = Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
    let service = within!(T, Service::open(&config, grounder)).unwrap();
    let jpeg = std::env::temp_dir().join(format!("fly0-cloud-py-{}.jpg", std::process::id()));
    std::fs::write(&jpeg, header_only_jpeg_for_tests(896, 896)).unwrap();

    let reply = run_client(&python, port, &jpeg, None).await;
    assert_eq!(reply.request_id, 7);
    match reply.outcome {
        Outcome::Grounded { grounding, .. } => assert_eq!(grounding.bbox().x1, 400.0),
        other => panic!("{other:?}"),
    }
    let v9 = r#"{"v": 9, "request_id": 8}"#;
    let reply = run_client(&python, port, &jpeg, Some(v9)).await;
    assert_eq!(reply.request_id, 8);
    assert!(matches!(
        reply.outcome,
        Outcome::Rejected {
            reason: RejectionReason::UnsupportedVersion,
            ..
        }
    ));

    let _ = std::fs::remove_file(jpeg);
    within!(T, service.close());
}

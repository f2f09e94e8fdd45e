//! Toxiproxy compatibility with a client nobody here wrote: the PyPI
//! `toxiproxy-python` package (tools/python-requirements.txt) creates a proxy and a
//! latency toxic on our API; we check the latency on the wire, then the client reads
//! the toxic back and tears everything down.
//!
//! Needs `FLY0_PYTHON` (set by ./ci.sh): without it the test fails, it does not skip.
// Test helpers outside #[test] functions unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::*;

async fn run_client(python: &str, s: &Server, upstream: &str, mode: &str) -> serde_json::Value {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/toxiproxy_client.py"
    );
    let child = tokio::process::Command::new(python)
        .arg(script)
        .arg(s.api_addr.ip().to_string())
        .arg(s.api_addr.port().to_string())
        .arg(upstream)
        .arg(mode)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run FLY0_PYTHON={python}: {e}"));
    let out = within!(Duration::from_secs(60), child.wait_with_output()).unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "toxiproxy-python {mode} failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim().lines().last().unwrap_or("")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn toxiproxy_python_client_drives_our_api() {
    let python = std::env::var("FLY0_PYTHON").unwrap_or_else(|_| {
        panic!(
            "FLY0_PYTHON is not set: this test needs a python with tools/python-requirements.txt \
             installed (./ci.sh sets it up; locally: python3 -m venv ~/.cache/fly0-venv && \
             ~/.cache/fly0-venv/bin/pip install -r tools/python-requirements.txt && \
             export FLY0_PYTHON=~/.cache/fly0-venv/bin/python)"
        )
    });
    let s = server(51).await;
    let (echo, _) = tcp_echo().await;
    let upstream = echo.to_string();

    let v = run_client(&python, &s, &upstream, "setup").await;
    let listen = v["listen"].as_str().unwrap().parse().unwrap();
    // The toxic the Python client added is on the wire: ≥ 200 ms per round trip.
    let mut p = Pinger::connect(listen).await;
    for _ in 0..5 {
        let rtt = ms(within!(T, p.ping(T)).expect("echo"));
        assert!(
            (199.0..400.0).contains(&rtt),
            "rtt {rtt:.1} ms with a 200 ms toxic"
        );
    }
    drop(p);

    let v = run_client(&python, &s, &upstream, "teardown").await;
    assert_eq!(v["ok"], true);
    assert!(s.chaos.proxies().await.is_empty());
}

//! Timelines: steps are applied at their times (read back from the event log) and
//! traffic sees each step's faults; the shipped scenario files are valid.

mod common;

use std::time::Duration;

use common::*;
use fly0_chaos::timeline::Timeline;
use fly0_chaos::{Protocol, Scenario};
use serde_json::{json, Value};

const SCENARIO: &str = r#"
name = "short"
seed = 5

[[steps]]
name = "clean"
duration_ms = 600

[[steps]]
name = "slow"
duration_ms = 900
[[steps.toxics]]
type = "latency"
stream = "downstream"
attributes = { latency = 200 }

[[steps]]
name = "dark"
duration_ms = 700
[[steps.toxics]]
type = "blackhole"
stream = "upstream"

[[steps]]
name = "recovered"
duration_ms = 500
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn steps_apply_at_their_times() {
    let s = server(31).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("tl", echo, false).await;
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());

    let scenario = Scenario::parse(SCENARIO).unwrap();
    let status = s
        .api
        .post(
            "/proxies/tl/timeline",
            &serde_json::to_value(&scenario).unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(status["state"], "running");
    assert_eq!(status["step_name"], "clean");

    // Ping continuously, stamping each ping with the proxy's clock.
    let clock = s.chaos.clock();
    let mut pings: Vec<(f64, Option<f64>)> = Vec::new();
    let end = clock.now() + 2_900_000_000;
    while clock.now() < end {
        let sent = clock.now() as f64 / 1e6;
        let rtt = p.ping(Duration::from_millis(1500)).await.map(ms);
        pings.push((sent, rtt));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Let the timeline finish.
    within!(T, async {
        loop {
            let st = s.api.get("/proxies/tl/timeline").await.unwrap();
            if st["state"] == "finished" {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });

    let events = s.events("tl").await;
    let at = |kind: &str, step: Option<usize>| -> f64 {
        events
            .iter()
            .find(|e| e["kind"] == kind && step.is_none_or(|i| e["step"] == json!(i)))
            .and_then(|e| e["t_ms"].as_f64())
            .unwrap_or_else(|| panic!("no {kind} event for step {step:?} in {events:#?}"))
    };
    let t0 = at("timeline_started", None);
    let steps: Vec<f64> = (0..4).map(|i| at("timeline_step", Some(i)) - t0).collect();
    for (got, want) in steps.iter().zip([0.0, 600.0, 1500.0, 2200.0]) {
        assert!(
            (*got - want).abs() <= 100.0,
            "step at {got:.0} ms, scheduled {want} ms: {steps:?}"
        );
    }
    let finished = at("timeline_finished", None) - t0;
    assert!(
        (finished - 2700.0).abs() <= 100.0,
        "finished at {finished:.0} ms"
    );
    let step_events: Vec<&Value> = events
        .iter()
        .filter(|e| e["kind"] == "toxic_added")
        .collect();
    assert_eq!(step_events.len(), 2);
    assert_eq!(step_events[0]["timeline"], "short");
    assert_eq!(step_events[0]["step_name"], "slow");
    assert_eq!(step_events[0]["toxic"], "timeline:latency_downstream");

    // Correlate what the pings saw with the step boundaries (±50 ms margins).
    let (slow, dark, back) = (t0 + steps[1], t0 + steps[2], t0 + steps[3]);
    for (sent, rtt) in &pings {
        let (sent, rtt) = (*sent, *rtt);
        if sent < slow - 250.0 {
            assert!(
                rtt.is_some_and(|r| r < 150.0),
                "clean ping at {sent:.0}: {rtt:?}"
            );
        } else if sent > slow + 50.0 && sent + 400.0 < dark {
            assert!(
                rtt.is_some_and(|r| r >= 195.0),
                "slow ping at {sent:.0}: {rtt:?}"
            );
        } else if sent > dark + 50.0 && sent + 50.0 < back {
            // Held until the blackhole lifts, then delivered.
            let r = rtt.unwrap_or(f64::INFINITY);
            assert!(
                sent + r >= back - 50.0,
                "dark ping at {sent:.0} answered after {r:.0} ms"
            );
        }
    }
    // After the end, no timeline toxic is left.
    let toxics = s.api.get("/proxies/tl/toxics").await.unwrap();
    assert_eq!(toxics, json!([]));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_and_replace_and_errors() {
    let s = server(32).await;
    let (echo, _) = tcp_echo().await;
    s.proxy("tl2", echo, false).await;
    let long = json!({"name": "long", "steps": [
        {"name": "a", "duration_ms": 60000, "toxics": [{"type": "latency", "attributes": {"latency": 10}}]}
    ]});
    s.api.post("/proxies/tl2/timeline", &long).await.unwrap();
    within!(T, async {
        while s.chaos.toxics("tl2").await.unwrap().is_empty() {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    // A user toxic is not touched by the timeline.
    s.toxic(
        "tl2",
        r#"{"type":"latency","name":"mine","attributes":{"latency":1}}"#,
    )
    .await;
    let r = s
        .api
        .raw("DELETE", "/proxies/tl2/timeline", None)
        .await
        .unwrap();
    assert_eq!(r.status, 204);
    let names: Vec<String> = s
        .chaos
        .toxics("tl2")
        .await
        .unwrap()
        .into_iter()
        .map(|t| t.name)
        .collect();
    assert_eq!(names, vec!["mine".to_owned()]);
    let st = s.api.get("/proxies/tl2/timeline").await.unwrap();
    assert_eq!(st["state"], "stopped");

    for (path, body, status) in [
        (
            "/proxies/nope/timeline",
            r#"{"name":"x","steps":[{"duration_ms":1}]}"#,
            404,
        ),
        ("/proxies/tl2/timeline", r#"{"name":"x","steps":[]}"#, 400),
        (
            "/proxies/tl2/timeline",
            r#"{"name":"x","steps":[{"duration_ms":1,"toxics":[{"type":"warp"}]}]}"#,
            400,
        ),
        ("/proxies/tl2/timeline", r#"not a scenario"#, 400),
    ] {
        let r = s
            .api
            .raw("POST", path, Some(body.as_bytes()))
            .await
            .unwrap();
        assert_eq!(r.status, status, "{path} {body}: {}", r.text());
        assert_eq!(r.json().unwrap()["status"], status);
    }
}

#[test]
fn shipped_scenarios_are_valid_for_tcp_and_udp() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let sc = Scenario::load(&path).unwrap();
            for proto in [Protocol::Tcp, Protocol::Udp] {
                Timeline::new(sc.clone(), proto)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            }
            names.push(sc.name);
        }
    }
    names.sort();
    // One per row of the paper's network table, plus variants.
    for row in [
        "normal",
        "delay-100ms",
        "delay-300ms",
        "delay-1s",
        "loss-5pct",
        "outage-10s",
    ] {
        assert!(
            names.iter().any(|n| n == row),
            "no scenario {row} in {names:?}"
        );
    }
}

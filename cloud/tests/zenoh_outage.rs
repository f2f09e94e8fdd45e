//! A 10 s outage between the edge and a real `zenohd`: `fly0-chaos` (in
//! process) sits between them and blackholes both directions for 10 s —
//! the paper's "cloud outage" row, connections kept, TCP holding the bytes
//! — while the edge asks a replica twice a second.
//!
//! Checked, with zenoh's lease (10 s, 4 keep-alives) and with a 3 s lease:
//! * no query outlives its timeout, during the outage or after it;
//! * queries are answered again after the outage, within a bound; how long
//!   after its end is printed (the figures in `bench/RESULTS.md` come from
//!   this output).
#![allow(clippy::unwrap_used)]

mod common;

use std::time::{Duration, Instant};

use common::routed::{plain_zenohd, stand_in_replica};
use common::*;
use fly0_chaos::{Chaos, ProxySpec, Toxic};
use fly0_proto::keys::{self, KeyId};
use fly0_proto::{ZenohMode, ZenohSettings};
use fly0_tests::{free_tcp_port, wait_until_async};

const QUERY_TIMEOUT: Duration = Duration::from_millis(2000);
const OUTAGE: Duration = Duration::from_secs(10);

fn id(s: &str) -> KeyId {
    KeyId::new(s).unwrap()
}

/// One get: answered or not, and how long it took to end.
async fn ask(edge: &zenoh::Session, key: &str) -> (bool, Duration) {
    let t = Instant::now();
    let replies = within!(T, edge.get(key).timeout(QUERY_TIMEOUT)).unwrap();
    let mut answered = false;
    while let Ok(reply) = within!(T, replies.recv_async()) {
        answered |= reply.result().is_ok();
    }
    (answered, t.elapsed())
}

/// One outage with `lease_ms`; seconds from its end to the first answer.
async fn outage(lease_ms: Option<u64>) -> f64 {
    let port = free_tcp_port().unwrap();
    let _router = plain_zenohd(port).await;
    let chaos = Chaos::new(1);
    let proxy = chaos
        .create_proxy(ProxySpec {
            name: "uplink".into(),
            listen: Some("127.0.0.1:0".into()),
            upstream: format!("127.0.0.1:{port}"),
            ..ProxySpec::default()
        })
        .await
        .unwrap();
    let client = |endpoint: String| ZenohSettings {
        mode: ZenohMode::Client,
        connect: vec![endpoint],
        retry_period_init_ms: Some(250),
        retry_period_max_ms: Some(1000),
        lease_ms,
        ..ZenohSettings::default()
    };
    // The replica on the router directly; the edge through the proxy.
    let replica = within!(
        T,
        zenoh::open(client(format!("tcp/127.0.0.1:{port}")).to_zenoh().unwrap())
    )
    .unwrap();
    let cloud_a = id("cloud-a");
    let _replica = stand_in_replica(&replica, &cloud_a).await;
    let edge = within!(
        T,
        zenoh::open(client(format!("tcp/{}", proxy.listen)).to_zenoh().unwrap())
    )
    .unwrap();
    let key = keys::grounding_at_replica(&id("uav-1"), &cloud_a);
    wait_until_async("a first answer", T, Duration::from_millis(20), || async {
        ask(&edge, &key).await.0.then_some(()).ok_or("unanswered")
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));

    let blackhole = |stream: &str| {
        let json =
            format!(r#"{{"name":"outage_{stream}","type":"blackhole","stream":"{stream}"}}"#);
        Toxic::from_json(json.as_bytes()).unwrap()
    };
    for stream in ["upstream", "downstream"] {
        chaos.add_toxic("uplink", blackhole(stream)).await.unwrap();
    }
    let cut = Instant::now();
    let mut ended = None;
    let mut longest = Duration::ZERO;
    loop {
        if ended.is_none() && cut.elapsed() >= OUTAGE {
            for stream in ["upstream", "downstream"] {
                chaos
                    .remove_toxic("uplink", &format!("outage_{stream}"))
                    .await
                    .unwrap();
            }
            ended = Some(Instant::now());
        }
        let (answered, took) = ask(&edge, &key).await;
        longest = longest.max(took);
        assert!(
            took <= QUERY_TIMEOUT + Duration::from_millis(500),
            "a query outlived its timeout: {took:?}"
        );
        if let (Some(end), true) = (ended, answered) {
            let back = end.elapsed().as_secs_f64();
            eprintln!(
                "lease {lease_ms:?} ms: answered {back:.2} s after the outage's end \
                 (longest query {longest:?})"
            );
            within!(T, edge.close()).unwrap();
            within!(T, replica.close()).unwrap();
            chaos.shutdown().await;
            return back;
        }
        assert!(
            ended.is_none_or(|end| end.elapsed() < T),
            "no answer within {T:?} of the outage's end"
        );
        // Twice a second, as the edge asks; every 50 ms once the link is
        // back, to time the recovery.
        let pause = if ended.is_some() { 50 } else { 500 };
        tokio::time::sleep(Duration::from_millis(pause)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_10_s_outage_queries_are_answered_again_and_none_hangs() {
    for lease_ms in [None, Some(3000)] {
        outage(lease_ms).await;
    }
}

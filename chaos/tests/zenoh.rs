//! A real zenoh session pair (crates.io `zenoh` 1.x, TCP transport) through the
//! proxy: edge = client, cloud = router. Pub/sub and query/reply work under
//! latency, stall under a blackhole and resume after it, and the edge reconnects
//! after a reset. The settings that make recovery fast are in chaos/README.md.
// Test helpers outside #[test] functions unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use common::*;
use fly0_tests::free_tcp_port;

fn base_config(mode: &str) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", format!("\"{mode}\"")),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        // Recovery: retry the connect quickly (defaults 1000 ms doubling up to 4000 ms).
        (
            "connect/retry",
            "{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 1.5 }".into(),
        ),
        // A silent link is declared dead after the lease (default 10 s); keep-alives
        // are sent lease/keep_alive apart. Longer than every blackhole below.
        ("transport/link/tx/lease", "5000".into()),
        ("transport/link/tx/keep_alive", "4".into()),
    ] {
        c.insert_json5(k, &v).unwrap_or_else(|e| panic!("{k}: {e}"));
    }
    c
}

fn cloud_config(port: u16) -> zenoh::Config {
    let mut c = base_config("router");
    c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c
}

fn edge_config(proxy: SocketAddr) -> zenoh::Config {
    let mut c = base_config("client");
    c.insert_json5("connect/endpoints", &format!("[\"tcp/{proxy}\"]"))
        .unwrap();
    c
}

/// One query/reply; the reply text, or `None` if none within `wait`.
async fn query(edge: &zenoh::Session, wait: Duration) -> Option<String> {
    let replies = edge.get("fly0/chaos/ground").timeout(wait).await.ok()?;
    let reply = tokio::time::timeout(wait + Duration::from_millis(500), replies.recv_async())
        .await
        .ok()?
        .ok()?;
    let sample = reply.result().ok()?;
    sample
        .payload()
        .try_to_string()
        .ok()
        .map(|s| s.into_owned())
}

type Sub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// The next sample's text, or `None` if none within `wait`.
async fn recv(sub: &Sub, wait: Duration) -> Option<String> {
    let sample = tokio::time::timeout(wait, sub.recv_async())
        .await
        .ok()?
        .ok()?;
    sample
        .payload()
        .try_to_string()
        .ok()
        .map(|s| s.into_owned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn zenoh_pubsub_and_query_through_faults() {
    let s = server(61).await;
    let port = free_tcp_port().unwrap();
    let listen = s
        .proxy("zenoh", SocketAddr::from(([127, 0, 0, 1], port)), false)
        .await;
    let cloud = within!(T, zenoh::open(cloud_config(port))).unwrap();
    let queryable = within!(T, cloud.declare_queryable("fly0/chaos/ground")).unwrap();
    tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let _ = q.reply(q.key_expr().clone(), "anchor").await;
        }
    });
    let edge = within!(T, zenoh::open(edge_config(listen))).unwrap();
    let sub = within!(T, edge.declare_subscriber("fly0/chaos/down")).unwrap();

    // Normal.
    let t0 = Instant::now();
    let mut ok = None;
    while ok.is_none() && t0.elapsed() < Duration::from_secs(10) {
        ok = query(&edge, Duration::from_secs(1)).await;
    }
    assert_eq!(ok.as_deref(), Some("anchor"));
    within!(T, cloud.put("fly0/chaos/down", "m0")).unwrap();
    assert_eq!(recv(&sub, T).await.as_deref(), Some("m0"));

    // Latency: 150 ms each way; a query takes ≥ 300 ms and still succeeds.
    s.toxic(
        "zenoh",
        r#"{"type":"latency","name":"up","stream":"upstream","attributes":{"latency":150}}"#,
    )
    .await;
    s.toxic(
        "zenoh",
        r#"{"type":"latency","name":"down","stream":"downstream","attributes":{"latency":150}}"#,
    )
    .await;
    for _ in 0..3 {
        let t = Instant::now();
        assert_eq!(
            query(&edge, Duration::from_secs(3)).await.as_deref(),
            Some("anchor")
        );
        let rtt = ms(t.elapsed());
        assert!(rtt >= 295.0, "query took {rtt:.0} ms under 2 × 150 ms");
    }
    within!(T, cloud.put("fly0/chaos/down", "m1")).unwrap();
    assert_eq!(recv(&sub, T).await.as_deref(), Some("m1"));
    s.chaos.remove_toxic("zenoh", "up").await.unwrap();
    s.chaos.remove_toxic("zenoh", "down").await.unwrap();

    // Blackhole both ways for ~1.5 s: stalls, then the held sample arrives.
    s.toxic(
        "zenoh",
        r#"{"type":"blackhole","name":"bh_up","stream":"upstream"}"#,
    )
    .await;
    s.toxic(
        "zenoh",
        r#"{"type":"blackhole","name":"bh_down","stream":"downstream"}"#,
    )
    .await;
    within!(T, cloud.put("fly0/chaos/down", "m2")).unwrap();
    assert_eq!(
        recv(&sub, Duration::from_millis(700)).await,
        None,
        "sample crossed a blackhole"
    );
    assert_eq!(
        query(&edge, Duration::from_millis(700)).await,
        None,
        "query crossed a blackhole"
    );
    s.chaos.remove_toxic("zenoh", "bh_up").await.unwrap();
    s.chaos.remove_toxic("zenoh", "bh_down").await.unwrap();
    assert_eq!(recv(&sub, T).await.as_deref(), Some("m2"));
    assert_eq!(
        query(&edge, Duration::from_secs(3)).await.as_deref(),
        Some("anchor")
    );
    let m = s.chaos.metrics("zenoh").await.unwrap();
    assert_eq!(
        m.connections_total, 1,
        "the session survived the blackhole on one link"
    );

    // Reset: the link is torn down, reconnects are refused while it lasts, then the
    // client reconnects on its own and both directions work again.
    s.toxic("zenoh", r#"{"type":"reset","stream":"upstream"}"#)
        .await;
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert_eq!(query(&edge, Duration::from_millis(500)).await, None);
    s.chaos
        .remove_toxic("zenoh", "reset_upstream")
        .await
        .unwrap();
    let t = Instant::now();
    let mut back = None;
    while back.is_none() && t.elapsed() < Duration::from_secs(15) {
        back = query(&edge, Duration::from_millis(500)).await;
    }
    assert_eq!(back.as_deref(), Some("anchor"), "edge did not reconnect");
    let reconnect_ms = ms(t.elapsed());
    // The subscription is re-declared on the new session.
    let t = Instant::now();
    let mut got = None;
    while got.is_none() && t.elapsed() < Duration::from_secs(10) {
        within!(T, cloud.put("fly0/chaos/down", "m3")).unwrap();
        got = recv(&sub, Duration::from_millis(300)).await;
    }
    assert_eq!(got.as_deref(), Some("m3"));
    let m = s.chaos.metrics("zenoh").await.unwrap();
    assert!(m.connections_reset >= 1);
    assert!(m.connections_total >= 2);
    eprintln!(
        "zenoh: reconnected {reconnect_ms:.0} ms after the reset toxic was removed; \
         {} reconnect attempts refused meanwhile",
        m.connections_refused
    );

    within!(T, edge.close()).unwrap();
    within!(T, cloud.close()).unwrap();
}

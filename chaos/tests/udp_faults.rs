//! UDP faults measured over many datagrams on loopback.
// Test helpers outside #[test] functions unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::HashSet;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use common::*;
use tokio::net::UdpSocket;

async fn client(proxy: SocketAddr) -> UdpSocket {
    let c = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    c.connect(proxy).await.unwrap();
    c
}

/// One datagram round trip; `None` if nothing came back within `wait`.
async fn ping(c: &UdpSocket, seq: u64, wait: Duration) -> Option<Duration> {
    let t0 = Instant::now();
    c.send(&seq.to_le_bytes()).await.unwrap();
    let mut buf = [0u8; 64];
    let deadline = t0 + wait;
    loop {
        let left = deadline.checked_duration_since(Instant::now())?;
        match tokio::time::timeout(left, c.recv(&mut buf)).await {
            Ok(Ok(8)) if buf[..8] == seq.to_le_bytes() => return Some(t0.elapsed()),
            Ok(Ok(_)) => continue, // a late echo of an earlier datagram
            Ok(Err(_)) | Err(_) => return None,
        }
    }
}

/// Send `n` datagrams in windows of 50 and return the set of sequence numbers echoed.
async fn burst(c: &UdpSocket, n: u64) -> HashSet<u64> {
    let mut got = HashSet::new();
    let mut buf = [0u8; 64];
    for window in 0..n.div_ceil(50) {
        for i in window * 50..((window + 1) * 50).min(n) {
            c.send(&i.to_le_bytes()).await.unwrap();
        }
        while let Ok(Ok(k)) =
            tokio::time::timeout(Duration::from_millis(150), c.recv(&mut buf)).await
        {
            if k == 8 {
                got.insert(u64::from_le_bytes(buf[..8].try_into().unwrap()));
            }
        }
    }
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn latency_with_normal_jitter() {
    let s = server(21).await;
    let echo = udp_echo().await;
    let listen = s.proxy("ulat", echo, true).await;
    s.toxic(
        "ulat",
        r#"{"type":"latency","stream":"upstream","attributes":{"latency":60,"jitter":10,"distribution":"normal"}}"#,
    )
    .await;
    let c = client(listen).await;
    let mut rtts = Vec::new();
    for seq in 0..80 {
        rtts.push(ms(
            within!(T, ping(&c, seq, Duration::from_secs(2))).expect("echo")
        ));
    }
    let (m, sdev) = (mean(&rtts), sd(&rtts));
    // N(60, 10²) plus a loopback round trip and < 1 ms of timer rounding.
    assert!((56.0..=75.0).contains(&m), "mean {m:.1} ms");
    assert!((5.0..=18.0).contains(&sdev), "sd {sdev:.1} ms");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn loss_rate_within_confidence_interval() {
    let s = server(22).await;
    let echo = udp_echo().await;
    let listen = s.proxy("uloss", echo, true).await;
    s.toxic(
        "uloss",
        r#"{"type":"loss","stream":"upstream","attributes":{"probability":0.1}}"#,
    )
    .await;
    let c = client(listen).await;
    let n = 2000;
    let got = burst(&c, n).await;
    let lost = n as usize - got.len();
    // Binomial(2000, 0.1): mean 200, sd 13.4; ±5 sd.
    assert!(
        (133..=267).contains(&lost),
        "{lost} of {n} lost, expected ~200"
    );
    let m = s.chaos.metrics("uloss").await.unwrap();
    assert_eq!(
        m.upstream.dropped as usize, lost,
        "loopback itself lost datagrams"
    );
    assert_eq!(m.downstream.dropped, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn blackhole_drops_then_flows_and_reset_discards_session() {
    let s = server(23).await;
    let echo = udp_echo().await;
    let listen = s.proxy("ubh", echo, true).await;
    let c = client(listen).await;
    assert!(within!(T, ping(&c, 1, T)).is_some());

    s.toxic("ubh", r#"{"type":"blackhole","stream":"downstream"}"#)
        .await;
    let got = burst(&c, 100).await;
    assert!(
        got.is_empty(),
        "{} datagrams leaked through a blackhole",
        got.len()
    );
    s.chaos
        .remove_toxic("ubh", "blackhole_downstream")
        .await
        .unwrap();
    assert!(within!(T, ping(&c, 2, T)).is_some());
    let m = s.chaos.metrics("ubh").await.unwrap();
    assert_eq!(m.downstream.dropped, 100);

    // reset: the session is discarded; the next datagram opens a new one.
    s.toxic("ubh", r#"{"type":"reset","stream":"upstream"}"#)
        .await;
    assert!(ping(&c, 3, Duration::from_millis(300)).await.is_none());
    s.chaos.remove_toxic("ubh", "reset_upstream").await.unwrap();
    assert!(within!(T, ping(&c, 4, T)).is_some());
    let m = s.chaos.metrics("ubh").await.unwrap();
    assert_eq!(m.connections_reset, 1);
    assert_eq!(m.connections_total, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bandwidth_paces_datagrams() {
    let s = server(24).await;
    let echo = udp_echo().await;
    let listen = s.proxy("ubw", echo, true).await;
    // 100 KB/s with a 5 s queue: 200 datagrams of 1000 bytes take 2 s.
    s.toxic(
        "ubw",
        r#"{"type":"bandwidth","stream":"upstream","attributes":{"rate":100,"queue":5000}}"#,
    )
    .await;
    let c = client(listen).await;
    // Offer 500 KB/s (one datagram every 2 ms) so the queue builds in the proxy, not
    // in a socket buffer; receive concurrently.
    let sender = {
        let c = std::sync::Arc::new(c);
        let tx = std::sync::Arc::clone(&c);
        let h = tokio::spawn(async move {
            let payload = vec![3u8; 1000];
            for _ in 0..200 {
                tx.send(&payload).await.unwrap();
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        });
        (c, h)
    };
    let (c, h) = sender;
    let mut buf = [0u8; 2000];
    let mut times = Vec::new();
    while times.len() < 200 {
        match tokio::time::timeout(Duration::from_secs(3), c.recv(&mut buf)).await {
            Ok(Ok(_)) => times.push(Instant::now()),
            _ => break,
        }
    }
    within!(T, h).unwrap();
    assert_eq!(times.len(), 200);
    let span = (times[199] - times[0]).as_secs_f64();
    let rate = 199_000.0 / span;
    assert!(
        (80_000.0..=120_000.0).contains(&rate),
        "{rate:.0} B/s for 100 000"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udp_refuses_stream_toxics() {
    let s = server(25).await;
    let echo = udp_echo().await;
    s.proxy("uref", echo, true).await;
    for t in [
        r#"{"type":"slicer","attributes":{"average_size":10}}"#,
        r#"{"type":"limit_data","attributes":{"bytes":10}}"#,
    ] {
        let r = s
            .api
            .raw("POST", "/proxies/uref/toxics", Some(t.as_bytes()))
            .await
            .unwrap();
        assert_eq!(r.status, 400, "{}", r.text());
    }
}

//! Each TCP fault, measured over many messages on loopback. The quantities asserted
//! are the injected faults themselves, with generous statistical bands.

mod common;

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use common::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn latency_with_uniform_jitter() {
    let s = server(11).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("lat", echo, false).await;
    let mut base = Pinger::connect(listen).await;
    let mut clean = Vec::new();
    for _ in 0..20 {
        clean.push(ms(within!(T, base.ping(T)).expect("echo")));
    }
    s.toxic(
        "lat",
        r#"{"type":"latency","stream":"downstream","attributes":{"latency":100,"jitter":20}}"#,
    )
    .await;
    let mut p = Pinger::connect(listen).await;
    let mut rtts = Vec::new();
    for _ in 0..60 {
        rtts.push(ms(within!(T, p.ping(T)).expect("echo")));
    }
    let added: Vec<f64> = rtts.iter().map(|r| r - percentile(&clean, 50.0)).collect();
    let (m, sdev) = (mean(&added), sd(&added));
    // Uniform ±20 ms: mean 100, sd 20/√3 = 11.5; timers round up by < 1 ms and a busy
    // 2-core machine adds a few ms.
    assert!((95.0..=120.0).contains(&m), "mean added latency {m:.1} ms");
    assert!((6.0..=20.0).contains(&sdev), "jitter sd {sdev:.1} ms");
    let lo = added.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(lo >= 79.0, "min added latency {lo:.1} ms");
    let metrics = s.chaos.metrics("lat").await.unwrap();
    assert!(metrics.downstream.delayed >= 60);
    assert_eq!(metrics.upstream.delayed, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bandwidth_caps_throughput() {
    let s = server(12).await;
    let total = 1_500_000;
    let src = tcp_source(total).await;
    let listen = s.proxy("bw", src, false).await;
    // 500 KB/s = 500 000 bytes/s; 1.5 MB takes 3 s.
    s.toxic(
        "bw",
        r#"{"type":"bandwidth","stream":"downstream","attributes":{"rate":500}}"#,
    )
    .await;
    let mut c = within!(T, TcpStream::connect(listen)).unwrap();
    let mut buf = vec![0u8; 64 * 1024];
    let mut got = 0usize;
    let mut first: Option<(Instant, usize)> = None;
    let mut last = Instant::now();
    loop {
        let n = within!(T, c.read(&mut buf)).unwrap();
        if n == 0 {
            break;
        }
        got += n;
        last = Instant::now();
        if first.is_none() {
            first = Some((last, got));
        }
    }
    assert_eq!(got, total);
    let (t0, b0) = first.unwrap();
    let rate = (got - b0) as f64 / (last - t0).as_secs_f64();
    assert!(
        (400_000.0..=600_000.0).contains(&rate),
        "throughput {rate:.0} B/s for 500 000"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn blackhole_holds_then_releases_and_back_pressures() {
    let s = server(13).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("bh", echo, false).await;
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());

    s.toxic("bh", r#"{"type":"blackhole","stream":"upstream"}"#)
        .await;
    // Nothing is delivered, but the connection stays open (no EOF, no reset).
    assert!(p.ping(Duration::from_millis(600)).await.is_none());
    let mut probe = [0u8; 1];
    let r = tokio::time::timeout(Duration::from_millis(200), p.s.peek(&mut probe)).await;
    assert!(
        r.is_err(),
        "connection closed or data leaked under blackhole: {r:?}"
    );

    // Back-pressure: a writer that tries to push 64 MiB gets stuck after the socket
    // buffers fill; the proxy reads nothing more.
    let before = s.chaos.metrics("bh").await.unwrap().upstream.bytes_in;
    let mut w = Pinger::connect(listen).await;
    let big = vec![1u8; 1 << 20];
    let mut written = 0usize;
    let deadline = Instant::now() + Duration::from_secs(2);
    while Instant::now() < deadline && written < 64 << 20 {
        match tokio::time::timeout(Duration::from_millis(200), w.s.write(&big)).await {
            Ok(Ok(n)) => written += n,
            Ok(Err(e)) => panic!("write failed: {e}"),
            Err(_) => {}
        }
    }
    assert!(
        written < 48 << 20,
        "{written} bytes accepted: no back-pressure"
    );
    let after = s.chaos.metrics("bh").await.unwrap().upstream.bytes_in;
    assert_eq!(
        before, after,
        "the proxy kept reading a blackholed direction"
    );
    drop(w);

    s.chaos
        .remove_toxic("bh", "blackhole_upstream")
        .await
        .unwrap();
    // The held message is delivered, then traffic flows again.
    let mut back = [0u8; 16];
    within!(T, p.s.read_exact(&mut back)).unwrap();
    assert!(within!(T, p.ping(T)).is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_closes_existing_and_refuses_new() {
    let s = server(14).await;
    let (echo, accepted) = tcp_echo().await;
    let listen = s.proxy("rst", echo, false).await;
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());
    assert_eq!(accepted.load(std::sync::atomic::Ordering::SeqCst), 1);

    s.toxic("rst", r#"{"type":"reset","stream":"upstream"}"#)
        .await;
    let mut buf = [0u8; 16];
    let r = within!(T, p.s.read(&mut buf));
    assert!(
        matches!(&r, Err(e) if e.kind() == ErrorKind::ConnectionReset) || matches!(r, Ok(0)),
        "existing connection not reset: {r:?}"
    );
    for _ in 0..5 {
        // The proxy accepts and resets at once: connect itself may already fail.
        if let Ok(mut c) = within!(T, TcpStream::connect(listen)) {
            let _ = c.write_all(b"hello").await;
            let r = within!(T, c.read(&mut buf));
            assert!(
                !matches!(r, Ok(n) if n > 0),
                "new connection served under reset: {r:?}"
            );
        }
    }
    // Each refusal is counted before the reset reaches the client.
    within!(T, async {
        while s.chaos.metrics("rst").await.unwrap().connections_refused < 5 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    assert_eq!(
        accepted.load(std::sync::atomic::Ordering::SeqCst),
        1,
        "upstream dialled"
    );
    let m = s.chaos.metrics("rst").await.unwrap();
    assert_eq!(m.connections_reset, 1);
    assert_eq!(m.connections_refused, 5);

    s.chaos.remove_toxic("rst", "reset_upstream").await.unwrap();
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());
    let kinds: Vec<String> = s
        .events("rst")
        .await
        .iter()
        .map(|e| e["kind"].as_str().unwrap_or("").to_owned())
        .collect();
    assert!(kinds.iter().any(|k| k == "connection_reset"));
    assert_eq!(
        kinds.iter().filter(|k| *k == "connection_refused").count(),
        5
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn timeout_drops_then_closes() {
    let s = server(15).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("to", echo, false).await;
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());
    let t0 = Instant::now();
    s.toxic(
        "to",
        r#"{"type":"timeout","stream":"upstream","attributes":{"timeout":300}}"#,
    )
    .await;
    p.s.write_all(b"dropped").await.unwrap();
    let mut buf = [0u8; 16];
    let r = within!(T, p.s.read(&mut buf));
    let waited = ms(t0.elapsed());
    assert!(matches!(r, Ok(0)), "expected EOF, got {r:?}");
    assert!(
        (280.0..=600.0).contains(&waited),
        "closed after {waited:.0} ms, not 300"
    );
    let m = s.chaos.metrics("to").await.unwrap();
    assert_eq!(m.upstream.dropped_bytes, 7);
    assert_eq!(m.connections_closed_by_toxic, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn limit_data_slicer_slow_close_reset_peer() {
    let s = server(16).await;
    let (echo, _) = tcp_echo().await;

    // limit_data: exactly 1000 bytes come back, then EOF.
    let listen = s.proxy("limit", echo, false).await;
    s.toxic(
        "limit",
        r#"{"type":"limit_data","stream":"downstream","attributes":{"bytes":1000}}"#,
    )
    .await;
    let mut c = within!(T, TcpStream::connect(listen)).unwrap();
    c.write_all(&[5u8; 3000]).await.unwrap();
    let mut got = Vec::new();
    within!(T, c.read_to_end(&mut got)).unwrap();
    assert_eq!(got.len(), 1000);

    // slicer: 100-byte pieces 2 ms apart.
    let listen = s.proxy("slice", echo, false).await;
    s.toxic(
        "slice",
        r#"{"type":"slicer","stream":"downstream","attributes":{"average_size":100,"size_variation":0,"delay":2000}}"#,
    )
    .await;
    let mut c = within!(T, TcpStream::connect(listen)).unwrap();
    c.set_nodelay(true).unwrap();
    let t0 = Instant::now();
    c.write_all(&[9u8; 5000]).await.unwrap();
    let (mut got, mut reads) = (0, 0);
    let mut buf = [0u8; 8192];
    while got < 5000 {
        let n = within!(T, c.read(&mut buf)).unwrap();
        assert!(n > 0);
        got += n;
        reads += 1;
    }
    assert!(reads >= 5, "{reads} reads: not sliced");
    assert!(
        ms(t0.elapsed()) >= 80.0,
        "49 gaps of 2 ms took {:.0} ms",
        ms(t0.elapsed())
    );

    // slow_close: the server's close reaches the client ≥ 300 ms later.
    let src = tcp_source(10).await;
    let listen = s.proxy("slow", src, false).await;
    s.toxic(
        "slow",
        r#"{"type":"slow_close","stream":"downstream","attributes":{"delay":300}}"#,
    )
    .await;
    let mut c = within!(T, TcpStream::connect(listen)).unwrap();
    let mut data = [0u8; 10];
    within!(T, c.read_exact(&mut data)).unwrap();
    let t0 = Instant::now();
    assert_eq!(within!(T, c.read(&mut data)).unwrap(), 0);
    assert!(
        ms(t0.elapsed()) >= 250.0,
        "close after {:.0} ms",
        ms(t0.elapsed())
    );

    // reset_peer: first data, then 200 ms, then RST.
    let listen = s.proxy("rp", echo, false).await;
    s.toxic(
        "rp",
        r#"{"type":"reset_peer","stream":"upstream","attributes":{"timeout":200}}"#,
    )
    .await;
    let mut c = within!(T, TcpStream::connect(listen)).unwrap();
    let t0 = Instant::now();
    c.write_all(b"x").await.unwrap();
    let r = within!(T, c.read(&mut data));
    assert!(
        matches!(&r, Err(e) if e.kind() == ErrorKind::ConnectionReset),
        "expected a reset, got {r:?}"
    );
    assert!(ms(t0.elapsed()) >= 180.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn loss_is_retransmission_delay_without_data_loss() {
    let s = server(17).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("loss", echo, false).await;
    s.toxic(
        "loss",
        r#"{"type":"loss","stream":"downstream","attributes":{"probability":0.2,"rto":100}}"#,
    )
    .await;
    let mut p = Pinger::connect(listen).await;
    let n = 150;
    let mut late = 0;
    for _ in 0..n {
        // Every echo arrives, intact and in order (asserted by ping).
        let rtt = ms(within!(T, p.ping(T)).expect("echo lost on a TCP stream"));
        if rtt >= 90.0 {
            late += 1;
        }
    }
    // P(one segment lost at least once) = 0.2: 30 of 150 expected, sd 4.9.
    assert!(
        (12..=50).contains(&late),
        "{late} of {n} pings delayed by an RTO"
    );
    let m = s.chaos.metrics("loss").await.unwrap();
    assert!(m.downstream.lost_segments >= late as u64);
    assert_eq!(m.downstream.dropped_bytes, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn toxicity_is_rolled_per_connection() {
    let s = server(18).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("half", echo, false).await;
    s.toxic(
        "half",
        r#"{"type":"latency","toxicity":0.5,"attributes":{"latency":150}}"#,
    )
    .await;
    let mut slow_conns = 0;
    for _ in 0..30 {
        let mut p = Pinger::connect(listen).await;
        let a = ms(within!(T, p.ping(T)).unwrap()) >= 140.0;
        let b = ms(within!(T, p.ping(T)).unwrap()) >= 140.0;
        assert_eq!(a, b, "toxicity changed within a connection");
        slow_conns += usize::from(a);
    }
    // Binomial(30, 0.5): sd 2.7.
    assert!(
        (6..=24).contains(&slow_conns),
        "{slow_conns} of 30 connections slowed"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upstream_that_refuses_is_reported_and_proxy_survives() {
    let s = server(19).await;
    // A port with nothing listening.
    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    let listen = s.proxy("dead", dead, false).await;
    for _ in 0..3 {
        // The client is reset once the dial fails; connect itself may see it.
        if let Ok(mut c) = within!(T, TcpStream::connect(listen)) {
            let mut buf = [0u8; 4];
            let r = within!(T, c.read(&mut buf));
            assert!(!matches!(r, Ok(n) if n > 0));
        }
    }
    within!(T, async {
        while s.chaos.metrics("dead").await.unwrap().upstream_errors < 3 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    let m = s.chaos.metrics("dead").await.unwrap();
    assert_eq!(m.upstream_errors, 3);
    let errs = s
        .events("dead")
        .await
        .iter()
        .filter(|e| e["kind"] == "upstream_error")
        .count();
    assert_eq!(errs, 3);
    // Point it at a live upstream: it works.
    let (echo, _) = tcp_echo().await;
    let v = s
        .chaos
        .update_proxy(
            "dead",
            fly0_chaos::ProxyPatch {
                upstream: Some(echo.to_string()),
                ..Default::default()
            },
        )
        .await
        .unwrap();
    let mut p = Pinger::connect(v.listen.parse().unwrap()).await;
    assert!(within!(T, p.ping(T)).is_some());
}

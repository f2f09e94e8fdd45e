//! Service overhead against a zero-latency local model endpoint.
//!
//! `cargo bench -p fly0-cloud --bench service` first prints a report, then
//! runs criterion micro-benchmarks:
//!
//! * **overhead**: query in → reply out excluding the model, i.e.
//!   `total_us − model_us` of the replies (decode, prompt, base64, request
//!   body, parse, reply encode), P50 and P95 over 896×896 JPEGs of 86 KB;
//! * **sustained**: queries per second through zenoh (edge and service peers
//!   on loopback) with 32 in flight, in five rounds of 10 000, and the
//!   process's resident memory before and after each round;
//! * **zenoh round trip** of an 86 KB query on loopback, median and P95
//!   (the model answers at once, so this is zenoh plus the service).
//!
//! Without `--bench` (as `cargo test --benches` runs it) the report is a
//! short smoke run.
#![allow(missing_docs, clippy::unwrap_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion};
use fly0_cloud::config::{Config, ZenohSettings};
use fly0_cloud::service::{ask, Service};
use fly0_cloud::{Grounder, Metrics};
use fly0_proto::cloud_to_edge::Outcome;
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::keys::KeyId;
use fly0_tests::free_tcp_port;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

const JPEG_BYTES: usize = 86 * 1024;

/// A model server that answers every request at once with a valid grounding
/// (HTTP/1.1 keep-alive, content-length bodies).
async fn zero_latency_endpoint() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let content =
        r#"{"point":[448,512],"box":[400,470,500,560],"relation":"front","confidence":0.82}"#;
    let body = serde_json::json!({
        "id": "x", "object": "chat.completion", "created": 0, "model": "m",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}]
    })
    .to_string();
    let response = Arc::new(
        format!(
            "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        )
        .into_bytes(),
    );
    tokio::spawn(async move {
        while let Ok((mut stream, _)) = listener.accept().await {
            let response = response.clone();
            let _ = stream.set_nodelay(true);
            tokio::spawn(async move {
                let mut buf: Vec<u8> = Vec::with_capacity(256 * 1024);
                let mut chunk = vec![0u8; 256 * 1024];
                loop {
                    // Head, then content-length bytes of body.
                    let head_end = loop {
                        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                            break i + 4;
                        }
                        match stream.read(&mut chunk).await {
                            Ok(0) | Err(_) => return,
                            Ok(n) => buf.extend_from_slice(&chunk[..n]),
                        }
                    };
                    let head = String::from_utf8_lossy(&buf[..head_end]).to_ascii_lowercase();
                    let length: usize = head
                        .lines()
                        .find_map(|l| l.strip_prefix("content-length:"))
                        .and_then(|v| v.trim().parse().ok())
                        .unwrap_or(0);
                    while buf.len() < head_end + length {
                        match stream.read(&mut chunk).await {
                            Ok(0) | Err(_) => return,
                            Ok(n) => buf.extend_from_slice(&chunk[..n]),
                        }
                    }
                    buf.drain(..head_end + length);
                    if stream.write_all(&response).await.is_err() {
                        return;
                    }
                }
            });
        }
    });
    format!("http://{addr}/v1")
}

fn jpeg() -> Vec<u8> {
    let mut jpeg = header_only_jpeg_for_tests(896, 896);
    let eoi = jpeg.split_off(jpeg.len() - 2);
    let mut x: u32 = 7;
    while jpeg.len() + 2 < JPEG_BYTES {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        jpeg.push((x >> 16) as u8);
    }
    jpeg.extend_from_slice(&eoi);
    jpeg
}

fn query(request_id: u64) -> GroundingQuery {
    GroundingQuery::new(
        QueryRequest {
            uav: KeyId::new("uav-1").unwrap(),
            request_id,
            clause: "fly to the front of the red car".into(),
            between: None,
            capture_stamp_nanos: 0,
            budget_ms: 5000,
        },
        jpeg(),
    )
    .unwrap()
}

fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse::<u64>().ok())
        .map_or(0, |pages| pages * 4)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

struct Setup {
    grounder: Arc<Grounder>,
    service: Service,
    edge: zenoh::Session,
}

async fn setup() -> Setup {
    let url = zero_latency_endpoint().await;
    let port = free_tcp_port().unwrap();
    let mut config = Config::default();
    config.mllm.url = url;
    config.mllm.model = "Qwen/Qwen2.5-VL-7B-Instruct".into();
    config.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    config.service.max_concurrency = 64;
    config.service.queue_capacity = 256;
    let grounder = Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
    let service = Service::open(&config, grounder.clone()).await.unwrap();
    let edge_config = ZenohSettings::peer_connecting_to(format!("tcp/127.0.0.1:{port}"));
    let edge = zenoh::open(edge_config.to_zenoh().unwrap()).await.unwrap();
    // Wait until routing is up.
    let uav = KeyId::new("uav-1").unwrap();
    let q = query(0);
    let (payload, attachment) = q.encode();
    let start = Instant::now();
    while ask(
        &edge,
        &uav,
        payload.to_vec(),
        attachment.clone(),
        Duration::from_secs(2),
    )
    .await
    .is_err()
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no route to the service"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Setup {
        grounder,
        service,
        edge,
    }
}

async fn report(full: bool) -> String {
    let s = setup().await;
    let n = if full { 2000 } else { 50 };
    let uav = KeyId::new("uav-1").unwrap();
    let q = query(1);
    let (payload, attachment) = q.encode();
    let key = fly0_proto::keys::grounding(&uav);

    // Overhead, direct (no zenoh): total − model of each reply.
    let mut overhead_ms = Vec::with_capacity(n);
    for _ in 0..n {
        let got = s
            .grounder
            .answer(
                &key,
                payload,
                Some(attachment.as_slice()),
                s.grounder.now_nanos(),
            )
            .await;
        assert!(matches!(got.reply.outcome, Outcome::Grounded { .. }));
        let t = got.reply.timings;
        overhead_ms.push(t.total_us.saturating_sub(t.model_us) as f64 / 1000.0);
    }
    overhead_ms.sort_by(f64::total_cmp);

    // Zenoh round trips, one at a time.
    let mut rtt_ms = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        let reply = ask(
            &s.edge,
            &uav,
            payload.to_vec(),
            attachment.clone(),
            Duration::from_secs(5),
        )
        .await
        .unwrap();
        rtt_ms.push(t.elapsed().as_secs_f64() * 1000.0);
        assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
    }
    rtt_ms.sort_by(f64::total_cmp);

    // Sustained: rounds of `per_round` queries, 32 in flight; the resident
    // memory after each round shows whether it levels off.
    let (rounds, per_round) = if full { (5, 10_000) } else { (2, 100) };
    let total = rounds * per_round;
    let in_flight = 32;
    let rss_before = rss_kib();
    let mut rss_rounds = Vec::with_capacity(rounds);
    let t = Instant::now();
    let mut ok = 0;
    for _ in 0..rounds {
        ok += sustained_round(&s.edge, &uav, payload, &attachment, per_round, in_flight).await;
        rss_rounds.push(rss_kib().to_string());
    }
    let elapsed = t.elapsed().as_secs_f64();

    let text = format!(
        "fly0-cloud service (zero-latency local model, {JPEG_BYTES} B 896x896 JPEGs)\n\
         overhead excl. model, direct   P50 {:.3} ms  P95 {:.3} ms  ({n} queries)\n\
         zenoh round trip, loopback     P50 {:.3} ms  P95 {:.3} ms  ({n} queries)\n\
         sustained through zenoh        {:.0} queries/s  ({ok}/{total} grounded, {in_flight} in flight)\n\
         resident memory                {} KiB before; after each {per_round}: {} KiB",
        percentile(&overhead_ms, 0.5),
        percentile(&overhead_ms, 0.95),
        percentile(&rtt_ms, 0.5),
        percentile(&rtt_ms, 0.95),
        ok as f64 / elapsed,
        rss_before,
        rss_rounds.join(", "),
    );
    let _ = s.edge.close().await;
    s.service.close().await;
    text
}

/// `count` queries through zenoh, `in_flight` at a time; how many grounded.
async fn sustained_round(
    edge: &zenoh::Session,
    uav: &KeyId,
    payload: &[u8],
    attachment: &[u8],
    count: usize,
    in_flight: usize,
) -> usize {
    let mut tasks = Vec::with_capacity(in_flight);
    for worker in 0..in_flight {
        let edge = edge.clone();
        let (uav, payload, attachment) = (uav.clone(), payload.to_vec(), attachment.to_vec());
        tasks.push(tokio::spawn(async move {
            let mut ok = 0usize;
            for _ in (worker..count).step_by(in_flight) {
                if let Ok(reply) = ask(
                    &edge,
                    &uav,
                    payload.clone(),
                    attachment.clone(),
                    Duration::from_secs(10),
                )
                .await
                {
                    ok += usize::from(matches!(reply.outcome, Outcome::Grounded { .. }));
                }
            }
            ok
        }));
    }
    let mut ok = 0;
    for task in tasks {
        ok += task.await.unwrap_or(0);
    }
    ok
}

fn micro(c: &mut Criterion) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let s = runtime.block_on(setup());
    let uav = KeyId::new("uav-1").unwrap();
    let q = query(1);
    let (payload, attachment) = q.encode();
    let key = fly0_proto::keys::grounding(&uav);
    c.bench_function("answer_86KB_direct", |b| {
        b.iter(|| {
            runtime.block_on(s.grounder.answer(
                &key,
                payload,
                Some(attachment.as_slice()),
                s.grounder.now_nanos(),
            ))
        })
    });
    c.bench_function("zenoh_round_trip_86KB", |b| {
        b.iter(|| {
            runtime
                .block_on(ask(
                    &s.edge,
                    &uav,
                    payload.to_vec(),
                    attachment.clone(),
                    Duration::from_secs(5),
                ))
                .unwrap()
        })
    });
    runtime.block_on(async move {
        let _ = s.edge.close().await;
        s.service.close().await;
    });
}

criterion_group!(benches, micro);

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    println!("\n{}\n", runtime.block_on(report(full)));
    drop(runtime);
    if full {
        benches();
        Criterion::default().configure_from_args().final_summary();
    }
}

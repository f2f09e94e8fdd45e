//! Proxy overhead and fault-model cost.
//!
//! `cargo bench -p fly0-chaos --bench proxy` first prints the overhead table of
//! [`fly0_chaos::bench::overhead`] (no fault active, against a direct connection in
//! the same run: RTT P50/P99 and throughput, TCP and UDP; the same as
//! `fly0-chaos bench`), then runs criterion micro-benchmarks of the sans-I/O link.

use std::sync::Arc;

use criterion::{criterion_group, Criterion, Throughput};
use fly0_chaos::bench::{overhead, BenchConfig};
use fly0_chaos::link::{Link, Published};
use fly0_chaos::rng::Rng;
use fly0_chaos::{Protocol, Stream, Toxic};

fn published(json: &str) -> Vec<Published> {
    vec![Published {
        revision: 1,
        toxic: Arc::new(Toxic::from_json(json.as_bytes()).expect("toxic")),
    }]
}

fn link_benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("link_on_data_16KiB");
    g.throughput(Throughput::Bytes(16 * 1024));
    for (name, toxics) in [
        ("none", Vec::new()),
        (
            "latency_jitter",
            published(r#"{"type":"latency","attributes":{"latency":100,"jitter":10}}"#),
        ),
        (
            "bandwidth",
            published(r#"{"type":"bandwidth","attributes":{"rate":10000}}"#),
        ),
        (
            "tcp_loss_5pct",
            published(r#"{"type":"loss","attributes":{"probability":0.05}}"#),
        ),
    ] {
        let mut link = Link::new(Protocol::Tcp, Stream::Downstream, Rng::new(1));
        link.configure(&toxics, 0);
        let mut pieces = Vec::new();
        let mut now = 0i64;
        g.bench_function(name, |b| {
            b.iter(|| {
                now += 1000;
                std::hint::black_box(link.on_data(now, 16 * 1024, &mut pieces));
            })
        });
    }
    g.finish();
}

criterion_group!(benches, link_benches);

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` does not: run a smoke test.
    let cfg = if std::env::args().any(|a| a == "--bench") {
        BenchConfig::FULL
    } else {
        BenchConfig::QUICK
    };
    match overhead(cfg) {
        Ok(report) => println!("\n{report}"),
        Err(e) => eprintln!("overhead measurement failed: {e}"),
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

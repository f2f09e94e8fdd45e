//! Counters per proxy and direction, as JSON (`GET /proxies/{name}/metrics`) and as
//! Prometheus text (`GET /metrics`).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use serde::Serialize;

/// Counters of one direction.
#[derive(Debug, Default)]
pub struct DirectionCounters {
    /// Bytes read from the source.
    pub bytes_in: AtomicU64,
    /// Bytes written to the destination.
    pub bytes_out: AtomicU64,
    /// Chunks (TCP reads) or datagrams read.
    pub chunks_in: AtomicU64,
    /// Chunks or datagrams written.
    pub chunks_out: AtomicU64,
    /// Chunks or datagrams of which some bytes were dropped.
    pub dropped: AtomicU64,
    /// Bytes dropped.
    pub dropped_bytes: AtomicU64,
    /// Chunks or datagrams delivered later than they arrived.
    pub delayed: AtomicU64,
    /// Modelled TCP segment losses (each adds an RTO).
    pub lost_segments: AtomicU64,
}

/// A snapshot of [`DirectionCounters`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DirectionSnapshot {
    /// Bytes read from the source.
    pub bytes_in: u64,
    /// Bytes written to the destination.
    pub bytes_out: u64,
    /// Chunks/datagrams read.
    pub chunks_in: u64,
    /// Chunks/datagrams written.
    pub chunks_out: u64,
    /// Chunks/datagrams with dropped bytes.
    pub dropped: u64,
    /// Bytes dropped.
    pub dropped_bytes: u64,
    /// Chunks/datagrams delayed.
    pub delayed: u64,
    /// TCP segment losses modelled.
    pub lost_segments: u64,
}

impl DirectionCounters {
    fn snapshot(&self) -> DirectionSnapshot {
        DirectionSnapshot {
            bytes_in: self.bytes_in.load(Relaxed),
            bytes_out: self.bytes_out.load(Relaxed),
            chunks_in: self.chunks_in.load(Relaxed),
            chunks_out: self.chunks_out.load(Relaxed),
            dropped: self.dropped.load(Relaxed),
            dropped_bytes: self.dropped_bytes.load(Relaxed),
            delayed: self.delayed.load(Relaxed),
            lost_segments: self.lost_segments.load(Relaxed),
        }
    }

    /// Count `n` bytes read as one chunk.
    pub fn read(&self, n: usize) {
        self.chunks_in.fetch_add(1, Relaxed);
        self.bytes_in.fetch_add(n as u64, Relaxed);
    }

    /// Count `n` bytes written as one chunk.
    pub fn wrote(&self, n: usize) {
        self.chunks_out.fetch_add(1, Relaxed);
        self.bytes_out.fetch_add(n as u64, Relaxed);
    }

    /// Count a link outcome.
    pub fn outcome(&self, o: &crate::link::Outcome) {
        if o.dropped_bytes > 0 {
            self.dropped.fetch_add(1, Relaxed);
            self.dropped_bytes
                .fetch_add(o.dropped_bytes as u64, Relaxed);
        }
        if o.delayed {
            self.delayed.fetch_add(1, Relaxed);
        }
        if o.lost_segments > 0 {
            self.lost_segments
                .fetch_add(u64::from(o.lost_segments), Relaxed);
        }
    }

    /// Count a whole chunk/datagram dropped without a link decision (queue full).
    pub fn dropped_whole(&self, n: usize) {
        self.dropped.fetch_add(1, Relaxed);
        self.dropped_bytes.fetch_add(n as u64, Relaxed);
    }
}

/// Counters of one proxy.
#[derive(Debug, Default)]
pub struct ProxyMetrics {
    /// Client → server.
    pub upstream: DirectionCounters,
    /// Server → client.
    pub downstream: DirectionCounters,
    /// Connections (UDP: sessions) accepted and connected upstream.
    pub connections_total: AtomicU64,
    /// Currently open.
    pub connections_active: AtomicU64,
    /// Reset by a toxic (reset, reset_peer).
    pub connections_reset: AtomicU64,
    /// Closed by a toxic (timeout, limit_data).
    pub connections_closed_by_toxic: AtomicU64,
    /// New connections refused by a `reset` toxic.
    pub connections_refused: AtomicU64,
    /// Upstream dials that failed.
    pub upstream_errors: AtomicU64,
}

/// A snapshot of [`ProxyMetrics`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ProxySnapshot {
    /// Client → server.
    pub upstream: DirectionSnapshot,
    /// Server → client.
    pub downstream: DirectionSnapshot,
    /// Connections accepted and connected upstream.
    pub connections_total: u64,
    /// Open now.
    pub connections_active: u64,
    /// Reset by a toxic.
    pub connections_reset: u64,
    /// Closed by a toxic.
    pub connections_closed_by_toxic: u64,
    /// Refused by a `reset` toxic.
    pub connections_refused: u64,
    /// Failed upstream dials.
    pub upstream_errors: u64,
}

impl ProxyMetrics {
    /// Counters of one direction.
    pub fn direction(&self, s: crate::toxic::Stream) -> &DirectionCounters {
        match s {
            crate::toxic::Stream::Upstream => &self.upstream,
            crate::toxic::Stream::Downstream => &self.downstream,
        }
    }

    /// Read all counters.
    pub fn snapshot(&self) -> ProxySnapshot {
        ProxySnapshot {
            upstream: self.upstream.snapshot(),
            downstream: self.downstream.snapshot(),
            connections_total: self.connections_total.load(Relaxed),
            connections_active: self.connections_active.load(Relaxed),
            connections_reset: self.connections_reset.load(Relaxed),
            connections_closed_by_toxic: self.connections_closed_by_toxic.load(Relaxed),
            connections_refused: self.connections_refused.load(Relaxed),
            upstream_errors: self.upstream_errors.load(Relaxed),
        }
    }
}

fn escape(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Prometheus text exposition (format 0.0.4) of every proxy's counters.
pub fn render_prometheus(proxies: &[(String, &'static str, ProxySnapshot)]) -> String {
    type DirField = fn(&DirectionSnapshot) -> u64;
    type ProxyField = fn(&ProxySnapshot) -> u64;
    let dir_metrics: [(&str, &str, DirField); 8] = [
        ("bytes_in_total", "Bytes read from the source", |d| {
            d.bytes_in
        }),
        ("bytes_out_total", "Bytes written to the destination", |d| {
            d.bytes_out
        }),
        ("chunks_in_total", "TCP chunks or UDP datagrams read", |d| {
            d.chunks_in
        }),
        (
            "chunks_out_total",
            "TCP chunks or UDP datagrams written",
            |d| d.chunks_out,
        ),
        (
            "dropped_total",
            "Chunks or datagrams with dropped bytes",
            |d| d.dropped,
        ),
        ("dropped_bytes_total", "Bytes dropped", |d| d.dropped_bytes),
        ("delayed_total", "Chunks or datagrams delivered late", |d| {
            d.delayed
        }),
        ("lost_segments_total", "Modelled TCP segment losses", |d| {
            d.lost_segments
        }),
    ];
    let proxy_metrics: [(&str, &str, &str, ProxyField); 6] = [
        (
            "connections_total",
            "counter",
            "Connections or UDP sessions opened",
            |p| p.connections_total,
        ),
        (
            "connections_active",
            "gauge",
            "Connections or UDP sessions open",
            |p| p.connections_active,
        ),
        (
            "connections_reset_total",
            "counter",
            "Connections reset by a toxic",
            |p| p.connections_reset,
        ),
        (
            "connections_closed_by_toxic_total",
            "counter",
            "Connections closed by a toxic",
            |p| p.connections_closed_by_toxic,
        ),
        (
            "connections_refused_total",
            "counter",
            "New connections refused by a reset toxic",
            |p| p.connections_refused,
        ),
        (
            "upstream_errors_total",
            "counter",
            "Failed upstream dials",
            |p| p.upstream_errors,
        ),
    ];
    let mut out = String::new();
    for (name, help, f) in dir_metrics {
        let _ = writeln!(out, "# HELP fly0_chaos_{name} {help}.");
        let _ = writeln!(out, "# TYPE fly0_chaos_{name} counter");
        for (proxy, protocol, snap) in proxies {
            for (dir, d) in [
                ("upstream", &snap.upstream),
                ("downstream", &snap.downstream),
            ] {
                let _ = writeln!(
                    out,
                    "fly0_chaos_{name}{{proxy=\"{}\",protocol=\"{protocol}\",direction=\"{dir}\"}} {}",
                    escape(proxy),
                    f(d)
                );
            }
        }
    }
    for (name, kind, help, f) in proxy_metrics {
        let _ = writeln!(out, "# HELP fly0_chaos_{name} {help}.");
        let _ = writeln!(out, "# TYPE fly0_chaos_{name} {kind}");
        for (proxy, protocol, snap) in proxies {
            let _ = writeln!(
                out,
                "fly0_chaos_{name}{{proxy=\"{}\",protocol=\"{protocol}\"}} {}",
                escape(proxy),
                f(snap)
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prometheus_text() {
        let m = ProxyMetrics::default();
        m.upstream.read(10);
        m.downstream.wrote(7);
        let text = render_prometheus(&[("z\"x".into(), "tcp", m.snapshot())]);
        assert!(text.contains(
            "fly0_chaos_bytes_in_total{proxy=\"z\\\"x\",protocol=\"tcp\",direction=\"upstream\"} 10"
        ));
        assert!(text.contains(
            "fly0_chaos_bytes_out_total{proxy=\"z\\\"x\",protocol=\"tcp\",direction=\"downstream\"} 7"
        ));
        assert!(text.contains("# TYPE fly0_chaos_connections_active gauge"));
    }
}

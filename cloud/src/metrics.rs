//! Counters, gauges and latency histograms, rendered as Prometheus text
//! (`GET /metrics`).
//!
//! | metric | type | labels |
//! |---|---|---|
//! | `fly0_cloud_queries_total` | counter | |
//! | `fly0_cloud_outcomes_total` | counter | `outcome` (`grounded` or a rejection reason) |
//! | `fly0_cloud_invalid_output_total` | counter | `kind` (the parser's error kind) |
//! | `fly0_cloud_repair_retries_total` | counter | |
//! | `fly0_cloud_model_calls_total` | counter | `result` (`ok`, `http_error`, `transport_error`, `abandoned`) |
//! | `fly0_cloud_model_retries_total` | counter | |
//! | `fly0_cloud_json_mode_fallbacks_total` | counter | |
//! | `fly0_cloud_json_mode` | gauge | `mode`: 1 for the mode in use |
//! | `fly0_cloud_in_flight` | gauge | queries holding a slot |
//! | `fly0_cloud_queued` | gauge | queries waiting for a slot |
//! | `fly0_cloud_{queue,model,total}_seconds` | histogram | |

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicI64, AtomicU64, AtomicU8, Ordering::Relaxed};
use std::sync::Mutex;

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};

use crate::json_mode::JsonMode;

/// Every rejection reason, in a fixed order (metric rows).
pub const REASONS: [RejectionReason; 6] = [
    RejectionReason::InvalidOutput,
    RejectionReason::DeadlineExceeded,
    RejectionReason::ModelError,
    RejectionReason::BadQuery,
    RejectionReason::Overloaded,
    RejectionReason::UnsupportedVersion,
];

/// Bucket upper bounds in seconds: 1 ms … 30 s.
const BUCKETS_S: [f64; 14] = [
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// A fixed-bucket histogram of microsecond observations.
#[derive(Debug, Default)]
pub struct Histogram {
    buckets: [AtomicU64; BUCKETS_S.len()],
    count: AtomicU64,
    sum_us: AtomicU64,
}

impl Histogram {
    /// Records one observation.
    pub fn observe_us(&self, us: u64) {
        let seconds = us as f64 / 1e6;
        for (bucket, bound) in self.buckets.iter().zip(BUCKETS_S) {
            if seconds <= bound {
                bucket.fetch_add(1, Relaxed);
            }
        }
        self.count.fetch_add(1, Relaxed);
        self.sum_us.fetch_add(us, Relaxed);
    }

    /// Observations so far.
    pub fn count(&self) -> u64 {
        self.count.load(Relaxed)
    }

    fn render(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        for (bucket, bound) in self.buckets.iter().zip(BUCKETS_S) {
            let _ = writeln!(
                out,
                "{name}_bucket{{le=\"{bound}\"}} {}",
                bucket.load(Relaxed)
            );
        }
        let count = self.count.load(Relaxed);
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {count}");
        let _ = writeln!(out, "{name}_sum {}", self.sum_us.load(Relaxed) as f64 / 1e6);
        let _ = writeln!(out, "{name}_count {count}");
    }
}

/// Result of one model call, for `fly0_cloud_model_calls_total`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CallResult {
    /// A 200 answer.
    Ok,
    /// A non-2xx answer.
    HttpError,
    /// Connection refused, reset, truncated or unreadable body.
    TransportError,
    /// Abandoned at the deadline.
    Abandoned,
}

/// Everything the service counts.
#[derive(Debug, Default)]
pub struct Metrics {
    queries: AtomicU64,
    grounded: AtomicU64,
    rejected: [AtomicU64; REASONS.len()],
    invalid_output: Mutex<BTreeMap<&'static str, u64>>,
    repair_retries: AtomicU64,
    calls: [AtomicU64; 4],
    retries: AtomicU64,
    fallbacks: AtomicU64,
    json_mode: AtomicU8,
    in_flight: AtomicI64,
    queued: AtomicI64,
    /// Receipt to the first model call.
    pub queue: Histogram,
    /// Time inside model calls per query.
    pub model: Histogram,
    /// Receipt to reply.
    pub total: Histogram,
}

impl Metrics {
    /// A query arrived.
    pub fn query(&self) {
        self.queries.fetch_add(1, Relaxed);
    }

    /// A reply is about to be sent: counts its outcome and timings.
    pub fn reply(&self, reply: &GroundingReply) {
        match &reply.outcome {
            Outcome::Grounded { .. } => {
                self.grounded.fetch_add(1, Relaxed);
            }
            Outcome::Rejected { reason, .. } => {
                if let Some(i) = REASONS.iter().position(|r| r == reason) {
                    self.rejected[i].fetch_add(1, Relaxed);
                }
            }
        }
        if reply.attempts > 0 {
            self.queue.observe_us(reply.timings.queue_us);
            self.model.observe_us(reply.timings.model_us);
        }
        self.total.observe_us(reply.timings.total_us);
    }

    /// Rejections counted for `reason`.
    pub fn rejected(&self, reason: RejectionReason) -> u64 {
        REASONS
            .iter()
            .position(|r| *r == reason)
            .map_or(0, |i| self.rejected[i].load(Relaxed))
    }

    /// Groundings counted.
    pub fn grounded(&self) -> u64 {
        self.grounded.load(Relaxed)
    }

    /// A model answer broke the contract (`kind` from the parser).
    pub fn invalid_output(&self, kind: &'static str) {
        if let Ok(mut map) = self.invalid_output.lock() {
            *map.entry(kind).or_insert(0) += 1;
        }
    }

    /// A schema-repair retry was made.
    pub fn repair_retry(&self) {
        self.repair_retries.fetch_add(1, Relaxed);
    }

    /// Repair retries so far.
    pub fn repair_retries(&self) -> u64 {
        self.repair_retries.load(Relaxed)
    }

    /// A model call ended.
    pub fn call(&self, result: CallResult) {
        self.calls[result as usize].fetch_add(1, Relaxed);
    }

    /// A transient failure is retried.
    pub fn retry(&self) {
        self.retries.fetch_add(1, Relaxed);
    }

    /// Transient-failure retries so far.
    pub fn retries(&self) -> u64 {
        self.retries.load(Relaxed)
    }

    /// The JSON mode stepped down.
    pub fn fallback(&self) {
        self.fallbacks.fetch_add(1, Relaxed);
    }

    /// The JSON mode now in use.
    pub fn set_json_mode(&self, mode: JsonMode) {
        let i = JsonMode::ALL.iter().position(|m| *m == mode).unwrap_or(0);
        self.json_mode.store(i as u8, Relaxed);
    }

    /// Queries waiting / in flight change by `delta`.
    pub fn queued_add(&self, delta: i64) {
        self.queued.fetch_add(delta, Relaxed);
    }

    /// Queries holding a slot change by `delta`.
    pub fn in_flight_add(&self, delta: i64) {
        self.in_flight.fetch_add(delta, Relaxed);
    }

    /// Prometheus text exposition (format 0.0.4).
    pub fn render(&self) -> String {
        let mut out = String::with_capacity(4096);
        let counter = |out: &mut String, name: &str, help: &str| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter");
        };
        counter(
            &mut out,
            "fly0_cloud_queries_total",
            "Grounding queries received.",
        );
        let _ = writeln!(
            out,
            "fly0_cloud_queries_total {}",
            self.queries.load(Relaxed)
        );
        counter(
            &mut out,
            "fly0_cloud_outcomes_total",
            "Replies by outcome: grounded or the rejection reason.",
        );
        let _ = writeln!(
            out,
            "fly0_cloud_outcomes_total{{outcome=\"grounded\"}} {}",
            self.grounded()
        );
        for (reason, n) in REASONS.iter().zip(&self.rejected) {
            let _ = writeln!(
                out,
                "fly0_cloud_outcomes_total{{outcome=\"{}\"}} {}",
                reason.as_str(),
                n.load(Relaxed)
            );
        }
        counter(
            &mut out,
            "fly0_cloud_invalid_output_total",
            "Model answers that broke the contract, by parser error kind.",
        );
        if let Ok(map) = self.invalid_output.lock() {
            for (kind, n) in map.iter() {
                let _ = writeln!(
                    out,
                    "fly0_cloud_invalid_output_total{{kind=\"{kind}\"}} {n}"
                );
            }
        }
        counter(
            &mut out,
            "fly0_cloud_repair_retries_total",
            "Schema-repair retries made.",
        );
        let _ = writeln!(
            out,
            "fly0_cloud_repair_retries_total {}",
            self.repair_retries()
        );
        counter(
            &mut out,
            "fly0_cloud_model_calls_total",
            "Model calls by result.",
        );
        for (label, n) in ["ok", "http_error", "transport_error", "abandoned"]
            .iter()
            .zip(&self.calls)
        {
            let _ = writeln!(
                out,
                "fly0_cloud_model_calls_total{{result=\"{label}\"}} {}",
                n.load(Relaxed)
            );
        }
        counter(
            &mut out,
            "fly0_cloud_model_retries_total",
            "Retries of transient model-server failures.",
        );
        let _ = writeln!(
            out,
            "fly0_cloud_model_retries_total {}",
            self.retries.load(Relaxed)
        );
        counter(
            &mut out,
            "fly0_cloud_json_mode_fallbacks_total",
            "JSON-mode fallbacks after an unsupported-mode answer.",
        );
        let _ = writeln!(
            out,
            "fly0_cloud_json_mode_fallbacks_total {}",
            self.fallbacks.load(Relaxed)
        );
        let _ = writeln!(out, "# HELP fly0_cloud_json_mode JSON mode in use (1) per mode.\n# TYPE fly0_cloud_json_mode gauge");
        let current = usize::from(self.json_mode.load(Relaxed));
        for (i, mode) in JsonMode::ALL.iter().enumerate() {
            let _ = writeln!(
                out,
                "fly0_cloud_json_mode{{mode=\"{}\"}} {}",
                mode.as_str(),
                u8::from(i == current)
            );
        }
        let _ = writeln!(out, "# HELP fly0_cloud_in_flight Queries holding a processing slot.\n# TYPE fly0_cloud_in_flight gauge");
        let _ = writeln!(out, "fly0_cloud_in_flight {}", self.in_flight.load(Relaxed));
        let _ = writeln!(
            out,
            "# HELP fly0_cloud_queued Queries waiting for a slot.\n# TYPE fly0_cloud_queued gauge"
        );
        let _ = writeln!(out, "fly0_cloud_queued {}", self.queued.load(Relaxed));
        self.queue.render(
            &mut out,
            "fly0_cloud_queue_seconds",
            "Receipt to the first model call.",
        );
        self.model.render(
            &mut out,
            "fly0_cloud_model_seconds",
            "Time inside model calls per query.",
        );
        self.total
            .render(&mut out, "fly0_cloud_total_seconds", "Receipt to reply.");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_proto::cloud_to_edge::Timings;

    #[test]
    fn outcomes_and_histograms_render() {
        let m = Metrics::default();
        m.query();
        m.reply(&GroundingReply {
            request_id: 1,
            model: "m".into(),
            attempts: 2,
            timings: Timings {
                queue_us: 100,
                model_us: 3000,
                total_us: 3200,
            },
            outcome: Outcome::Rejected {
                reason: RejectionReason::InvalidOutput,
                detail: String::new(),
            },
        });
        m.invalid_output("box_too_small");
        m.repair_retry();
        m.call(CallResult::Ok);
        m.set_json_mode(JsonMode::JsonObject);
        let text = m.render();
        assert!(text.contains("fly0_cloud_queries_total 1\n"));
        assert!(text.contains("fly0_cloud_outcomes_total{outcome=\"invalid_output\"} 1\n"));
        assert!(text.contains("fly0_cloud_outcomes_total{outcome=\"grounded\"} 0\n"));
        assert!(text.contains("fly0_cloud_invalid_output_total{kind=\"box_too_small\"} 1\n"));
        assert!(text.contains("fly0_cloud_repair_retries_total 1\n"));
        assert!(text.contains("fly0_cloud_model_calls_total{result=\"ok\"} 1\n"));
        assert!(text.contains("fly0_cloud_json_mode{mode=\"json_object\"} 1\n"));
        assert!(text.contains("fly0_cloud_json_mode{mode=\"json_schema\"} 0\n"));
        // 3.2 ms falls in the 5 ms bucket, not the 2.5 ms one.
        assert!(text.contains("fly0_cloud_total_seconds_bucket{le=\"0.0025\"} 0\n"));
        assert!(text.contains("fly0_cloud_total_seconds_bucket{le=\"0.005\"} 1\n"));
        assert!(text.contains("fly0_cloud_total_seconds_bucket{le=\"+Inf\"} 1\n"));
        assert!(text.contains("fly0_cloud_total_seconds_sum 0.0032\n"));
        assert_eq!(m.rejected(RejectionReason::InvalidOutput), 1);
    }
}

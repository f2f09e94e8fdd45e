//! Deadline and retry arithmetic. Sans-I/O: every function takes `now` in
//! nanoseconds of the service's monotonic clock.
//!
//! A query's deadline is the cloud's receipt time plus the query's
//! `budget_ms` (DESIGN: clocks differ across machines, so the deadline
//! crosses the link as a budget). The edge's capture stamp is never compared
//! with this clock.

use std::time::Duration;

const NANOS_PER_MS: i64 = 1_000_000;

/// When the work on one query must be over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Deadline {
    /// Receipt of the query, service clock.
    pub receipt_nanos: i64,
    /// Receipt plus the budget.
    pub expires_nanos: i64,
}

impl Deadline {
    /// The deadline of a query received at `receipt_nanos` with `budget_ms`.
    pub fn from_budget(receipt_nanos: i64, budget_ms: u32) -> Self {
        Deadline {
            receipt_nanos,
            expires_nanos: receipt_nanos.saturating_add(i64::from(budget_ms) * NANOS_PER_MS),
        }
    }

    /// Time left at `now` (zero once passed).
    pub fn remaining(&self, now_nanos: i64) -> Duration {
        nanos_to_duration(self.expires_nanos.saturating_sub(now_nanos))
    }

    /// Whether less than `min` is left at `now`: too little for a model call.
    pub fn too_late_for(&self, now_nanos: i64, min: Duration) -> bool {
        self.remaining(now_nanos) < min.max(Duration::from_nanos(1))
    }

    /// Time since receipt at `now`, in microseconds (for reply timings).
    pub fn elapsed_us(&self, now_nanos: i64) -> u64 {
        nanos_to_us(now_nanos.saturating_sub(self.receipt_nanos))
    }
}

/// Non-negative nanoseconds as a duration (negative → zero).
pub fn nanos_to_duration(nanos: i64) -> Duration {
    Duration::from_nanos(u64::try_from(nanos).unwrap_or(0))
}

/// Non-negative nanoseconds as microseconds (negative → zero).
pub fn nanos_to_us(nanos: i64) -> u64 {
    u64::try_from(nanos).unwrap_or(0) / 1000
}

/// Retries of transient model-server failures (429, 5xx, connection errors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    /// Model calls at most for one prompt, the first included.
    pub max_attempts: u32,
    /// Wait before the first retry.
    pub initial_backoff: Duration,
    /// Longest wait between two calls.
    pub max_backoff: Duration,
    /// Growth of the wait from one retry to the next.
    pub multiplier: f64,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            max_attempts: 3,
            initial_backoff: Duration::from_millis(50),
            max_backoff: Duration::from_secs(1),
            multiplier: 2.0,
        }
    }
}

impl RetryPolicy {
    /// The wait before the next call after `failed` transient failures of the
    /// same prompt, or `None` to give up: the attempts are used up, or the
    /// wait plus `min_call` (the least time worth giving a model call) would
    /// end after the deadline. A server's `Retry-After` lengthens the wait,
    /// never shortens it.
    pub fn next_delay(
        &self,
        failed: u32,
        retry_after: Option<Duration>,
        now_nanos: i64,
        deadline: &Deadline,
        min_call: Duration,
    ) -> Option<Duration> {
        if failed == 0 || failed >= self.max_attempts {
            return None;
        }
        let exponent = i32::try_from(failed - 1).unwrap_or(i32::MAX);
        let grown = self.initial_backoff.as_secs_f64() * self.multiplier.max(1.0).powi(exponent);
        let backoff = Duration::from_secs_f64(grown.min(self.max_backoff.as_secs_f64()).max(0.0));
        let delay = retry_after.map_or(backoff, |server| server.max(backoff));
        (delay + min_call <= deadline.remaining(now_nanos)).then_some(delay)
    }
}

/// A `Retry-After` header value in seconds (integer or decimal). HTTP dates
/// are not used by model servers and are ignored.
pub fn parse_retry_after(value: &str) -> Option<Duration> {
    let seconds: f64 = value.trim().parse().ok()?;
    (seconds.is_finite() && (0.0..=3600.0).contains(&seconds))
        .then(|| Duration::from_secs_f64(seconds))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    #[test]
    fn deadline_is_receipt_plus_budget() {
        let d = Deadline::from_budget(5 * MS, 1500);
        assert_eq!(d.expires_nanos, 1505 * MS);
        assert_eq!(d.remaining(5 * MS), Duration::from_millis(1500));
        assert_eq!(d.remaining(1000 * MS), Duration::from_millis(505));
        assert_eq!(d.remaining(2000 * MS), Duration::ZERO);
        assert!(!d.too_late_for(1000 * MS, Duration::from_millis(20)));
        assert!(d.too_late_for(1490 * MS, Duration::from_millis(20)));
        assert!(d.too_late_for(1505 * MS, Duration::ZERO));
        assert_eq!(d.elapsed_us(6 * MS), 1000);
        assert_eq!(d.elapsed_us(0), 0);
        let far = Deadline::from_budget(i64::MAX - 1, 60_000);
        assert_eq!(far.expires_nanos, i64::MAX);
    }

    #[test]
    fn backoff_doubles_and_is_capped() {
        let p = RetryPolicy {
            max_attempts: 10,
            initial_backoff: Duration::from_millis(50),
            max_backoff: Duration::from_millis(300),
            multiplier: 2.0,
        };
        let d = Deadline::from_budget(0, 60_000);
        let delay = |failed| p.next_delay(failed, None, 0, &d, Duration::ZERO);
        assert_eq!(delay(0), None);
        assert_eq!(delay(1), Some(Duration::from_millis(50)));
        assert_eq!(delay(2), Some(Duration::from_millis(100)));
        assert_eq!(delay(3), Some(Duration::from_millis(200)));
        assert_eq!(delay(4), Some(Duration::from_millis(300)));
        assert_eq!(delay(9), Some(Duration::from_millis(300)));
        assert_eq!(delay(10), None, "attempts used up");
    }

    #[test]
    fn retries_only_within_the_deadline() {
        let p = RetryPolicy::default();
        let d = Deadline::from_budget(0, 1000);
        let min_call = Duration::from_millis(20);
        // 50 ms + 20 ms fits in 1000 ms; at 940 ms it no longer does.
        assert_eq!(
            p.next_delay(1, None, 0, &d, min_call),
            Some(Duration::from_millis(50))
        );
        assert_eq!(
            p.next_delay(1, None, 930 * MS, &d, min_call),
            Some(Duration::from_millis(50))
        );
        assert_eq!(p.next_delay(1, None, 940 * MS, &d, min_call), None);
        // Retry-After lengthens the wait, and then may not fit.
        let server = Some(Duration::from_millis(500));
        assert_eq!(
            p.next_delay(1, server, 0, &d, min_call),
            Some(Duration::from_millis(500))
        );
        assert_eq!(p.next_delay(1, server, 600 * MS, &d, min_call), None);
        let short = Some(Duration::from_millis(1));
        assert_eq!(
            p.next_delay(1, short, 0, &d, min_call),
            Some(Duration::from_millis(50))
        );
    }

    #[test]
    fn retry_after_values() {
        assert_eq!(parse_retry_after("2"), Some(Duration::from_secs(2)));
        assert_eq!(parse_retry_after(" 0.5 "), Some(Duration::from_millis(500)));
        assert_eq!(parse_retry_after("0"), Some(Duration::ZERO));
        assert_eq!(parse_retry_after("-1"), None);
        assert_eq!(parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"), None);
        assert_eq!(parse_retry_after("1e9"), None);
    }
}

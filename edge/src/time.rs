//! Time as an input: the core never reads a clock, it is handed `now`.

/// A monotonic timestamp or a duration in nanoseconds, as supplied by the
/// caller (wall clock in adapters, virtual time in the simulator).
pub type Nanos = i64;

/// Nanoseconds in one second.
pub const NANOS_PER_SEC: Nanos = 1_000_000_000;

/// Converts seconds to nanoseconds, rounding to the nearest nanosecond.
pub fn secs(seconds: f64) -> Nanos {
    (seconds * NANOS_PER_SEC as f64).round() as Nanos
}

/// Converts a nanosecond duration to seconds.
pub fn to_secs(nanos: Nanos) -> f64 {
    nanos as f64 / NANOS_PER_SEC as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_trip() {
        assert_eq!(secs(4.0), 4 * NANOS_PER_SEC);
        assert_eq!(secs(0.5), NANOS_PER_SEC / 2);
        assert!((to_secs(secs(10.25)) - 10.25).abs() < 1e-12);
    }
}

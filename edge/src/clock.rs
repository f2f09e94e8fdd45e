//! The service's clock: the process-wide monotonic time every input is
//! stamped with and the flight loop is polled at. The only clock of the
//! edge; the sans-I/O core takes time as an argument.

use std::sync::OnceLock;
use std::time::Instant;

use crate::time::Nanos;

/// Nanoseconds since the first call in the process (monotonic).
pub fn monotonic_now() -> Nanos {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    let epoch = *EPOCH.get_or_init(Instant::now);
    Nanos::try_from(epoch.elapsed().as_nanos()).unwrap_or(Nanos::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_does_not_go_back() {
        let a = monotonic_now();
        let b = monotonic_now();
        assert!(b >= a);
    }
}

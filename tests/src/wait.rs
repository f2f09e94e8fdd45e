//! Bounded waits.
//!
//! Tests wait for other processes, sessions and threads: a route to come
//! up, a port to listen, a child to exit. Each wait has a bound, so that a
//! broken build fails in seconds instead of hanging CI, and a wait that runs
//! out is an error that says what it waited for (and what it saw last), so
//! that the failure message is worth reading. Nothing here passes a test
//! that did not get what it waited for: the caller gets the value the
//! condition produced, or the error.

use std::fmt;
use std::future::IntoFuture;
use std::time::{Duration, Instant};

/// A bounded wait ran out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("timed out after {waited:?} waiting for {what}{}", last_seen(.last))]
pub struct TimedOut {
    /// What was awaited, in the caller's words.
    pub what: String,
    /// How long it waited.
    pub waited: Duration,
    /// Why the condition said "not yet" the last time it was checked,
    /// where it said (a condition that returns `Result`).
    pub last: Option<String>,
}

fn last_seen(last: &Option<String>) -> String {
    last.as_ref()
        .map_or_else(String::new, |l| format!(" (last: {l})"))
}

/// The answer of a condition polled by [`wait_until`]: done with a value, or
/// not yet (with a reason, where the condition can say).
///
/// `bool`, `Option` and `Result` answer it, so that a condition is written
/// the way the code under test already speaks.
pub trait Check {
    /// What the wait returns once the condition holds.
    type Output;
    /// `Ok` when done; `Err` with why not, if known, otherwise.
    fn check(self) -> Result<Self::Output, Option<String>>;
}

impl Check for bool {
    type Output = ();
    fn check(self) -> Result<(), Option<String>> {
        if self {
            Ok(())
        } else {
            Err(None)
        }
    }
}

impl<T> Check for Option<T> {
    type Output = T;
    fn check(self) -> Result<T, Option<String>> {
        self.ok_or(None)
    }
}

impl<T, E: fmt::Display> Check for Result<T, E> {
    type Output = T;
    fn check(self) -> Result<T, Option<String>> {
        self.map_err(|e| Some(e.to_string()))
    }
}

/// The clock of one bounded wait, shared by the loops below.
struct Deadline<'a> {
    what: &'a str,
    start: Instant,
    timeout: Duration,
}

impl<'a> Deadline<'a> {
    fn new(what: &'a str, timeout: Duration) -> Self {
        Deadline {
            what,
            start: Instant::now(),
            timeout,
        }
    }

    fn left(&self) -> Duration {
        self.timeout.saturating_sub(self.start.elapsed())
    }

    fn timed_out(&self, last: Option<String>) -> TimedOut {
        TimedOut {
            what: self.what.to_owned(),
            waited: self.start.elapsed(),
            last,
        }
    }

    /// After a check that said "not yet": the pause before the next check
    /// (no longer than the time left, so that the last check falls at the
    /// deadline), or the error once the time is up.
    fn pause(&self, poll: Duration, last: Option<String>) -> Result<Duration, TimedOut> {
        let left = self.left();
        if left.is_zero() {
            Err(self.timed_out(last))
        } else {
            Ok(poll.min(left))
        }
    }
}

/// Checks `condition` every `poll` until it holds, for at most `timeout`;
/// `what` names it in the error. The condition is checked once more at the
/// deadline, so a wait never fails without looking at the end of its time.
///
/// Blocks the thread: in async code use [`wait_until_async`].
pub fn wait_until<C: Check>(
    what: &str,
    timeout: Duration,
    poll: Duration,
    mut condition: impl FnMut() -> C,
) -> Result<C::Output, TimedOut> {
    let deadline = Deadline::new(what, timeout);
    loop {
        match condition().check() {
            Ok(value) => return Ok(value),
            Err(last) => std::thread::sleep(deadline.pause(poll, last)?),
        }
    }
}

/// [`wait_until`] for async code: the condition is a future (a connect, a
/// query), and the pause between checks is tokio's, so other tasks run.
pub async fn wait_until_async<C: Check, F: IntoFuture<Output = C>>(
    what: &str,
    timeout: Duration,
    poll: Duration,
    mut condition: impl FnMut() -> F,
) -> Result<C::Output, TimedOut> {
    let deadline = Deadline::new(what, timeout);
    loop {
        // A check that itself hangs is cut at the deadline too.
        let last = match tokio::time::timeout(deadline.left(), condition()).await {
            Ok(answer) => match answer.check() {
                Ok(value) => return Ok(value),
                Err(last) => last,
            },
            Err(_) => Some("the last check did not finish".to_owned()),
        };
        tokio::time::sleep(deadline.pause(poll, last)?).await;
    }
}

/// Awaits `future` for at most `timeout`; `what` names it in the error.
/// Anything `.await` takes will do (zenoh's builders are `IntoFuture`).
pub async fn within<F: IntoFuture>(
    what: &str,
    timeout: Duration,
    future: F,
) -> Result<F::Output, TimedOut> {
    let deadline = Deadline::new(what, timeout);
    tokio::time::timeout(timeout, future)
        .await
        .map_err(|_| deadline.timed_out(None))
}

/// `within!(timeout, future)`: awaits the future for at most `timeout`, or
/// fails the test with a message that quotes the awaited expression.
///
/// A test assertion (it panics): use [`within()`] where the caller handles
/// the timeout.
#[macro_export]
macro_rules! within {
    ($timeout:expr, $future:expr $(,)?) => {
        match $crate::wait::within(::core::stringify!($future), $timeout, $future).await {
            ::core::result::Result::Ok(value) => value,
            ::core::result::Result::Err(timed_out) => ::core::panic!("{timed_out}"),
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    const POLL: Duration = Duration::from_millis(1);

    #[test]
    fn a_condition_that_holds_returns_its_value() {
        let calls = Cell::new(0);
        let got = wait_until("the third call", Duration::from_secs(5), POLL, || {
            calls.set(calls.get() + 1);
            (calls.get() == 3).then_some(calls.get())
        });
        assert_eq!(got, Ok(3));
    }

    #[test]
    fn a_wait_that_runs_out_names_what_it_waited_for_and_what_it_saw() {
        let e = wait_until("the answer", Duration::from_millis(20), POLL, || {
            Err::<(), _>("still 41")
        })
        .unwrap_err();
        assert!(e.waited >= Duration::from_millis(20), "{e:?}");
        let message = e.to_string();
        assert!(message.contains("waiting for the answer"), "{message}");
        assert!(message.contains("(last: still 41)"), "{message}");
        let e = wait_until("a flag", Duration::ZERO, POLL, || false).unwrap_err();
        assert_eq!(e.last, None);
        assert!(e.to_string().ends_with("waiting for a flag"), "{e}");
    }

    #[tokio::test]
    async fn the_async_wait_polls_a_future_and_cuts_one_that_hangs() {
        let calls = Cell::new(0);
        let got = wait_until_async("two calls", Duration::from_secs(5), POLL, || {
            calls.set(calls.get() + 1);
            let n = calls.get();
            async move { (n == 2).then_some(n) }
        })
        .await;
        assert_eq!(got, Ok(2));
        let e = wait_until_async("a hang", Duration::from_millis(20), POLL, || {
            std::future::pending::<bool>()
        })
        .await
        .unwrap_err();
        assert_eq!(e.last.as_deref(), Some("the last check did not finish"));
    }

    #[tokio::test]
    async fn within_returns_the_output_or_names_the_expression() {
        assert_eq!(crate::within!(Duration::from_secs(5), async { 7 }), 7);
        let e = within("a pending future", Duration::from_millis(10), async {
            std::future::pending::<()>().await
        })
        .await
        .unwrap_err();
        assert!(
            e.to_string().contains("waiting for a pending future"),
            "{e}"
        );
    }

    #[tokio::test]
    #[should_panic(expected = "waiting for std::future::pending")]
    async fn within_fails_the_test_when_it_runs_out() {
        crate::within!(Duration::from_millis(10), std::future::pending::<()>());
    }
}

//! Fault switches of the HTTP server, for tests of clients.
//!
//! Syntax (`--fault`, repeatable; the first that fires wins):
//!
//! ```text
//! KIND[:OPTION,OPTION…]
//! KIND     500 | 429 | hang | drip | reset | content-type
//! OPTION   every=N         fire on requests N, 2N, 3N … (1-based)
//!          p=P             fire with probability P (seeded by request number)
//!          retry-after=S   429 only: the Retry-After header (s, default 1)
//!          delay-ms=M      drip only: pause between body chunks (default 200)
//! ```
//!
//! Without `every` or `p` a fault fires on every request. `hang` never
//! answers (the connection stays open until the client gives up); `drip`
//! sends the normal answer 16 bytes at a time; `reset` drops the connection
//! with a TCP RST after reading the request; `content-type` sends the
//! normal answer labelled `text/html`.

use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use thiserror::Error;

use crate::rng::{hash3, unit_f64};

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// HTTP 500 with an OpenAI-style error body.
    Status500,
    /// HTTP 429 with `Retry-After`.
    Status429 {
        /// Seconds in `Retry-After`.
        retry_after_s: u64,
    },
    /// No answer at all.
    Hang,
    /// The answer, slowly.
    Drip {
        /// Pause between chunks (ms).
        delay_ms: u64,
    },
    /// TCP reset.
    Reset,
    /// The answer with `Content-Type: text/html`.
    WrongContentType,
}

/// When a fault fires.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// Every request.
    Always,
    /// Requests N, 2N, …
    EveryNth(u64),
    /// With this probability.
    Probability(f64),
}

/// One fault switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// What it does.
    pub kind: FaultKind,
    /// When.
    pub trigger: Trigger,
}

/// A `--fault` value that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("bad fault {spec:?}: {reason}")]
pub struct FaultParseError {
    /// The text.
    pub spec: String,
    /// Why.
    pub reason: String,
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let fail = |reason: String| FaultParseError {
            spec: spec.to_owned(),
            reason,
        };
        let (kind, options) = spec.split_once(':').unwrap_or((spec, ""));
        let mut trigger = Trigger::Always;
        let mut retry_after_s = 1;
        let mut delay_ms = 200;
        for option in options.split(',').filter(|o| !o.is_empty()) {
            let (name, value) = option
                .split_once('=')
                .ok_or_else(|| fail(format!("option {option:?} needs NAME=VALUE")))?;
            let int = || {
                value
                    .parse::<u64>()
                    .map_err(|_| fail(format!("{name} needs a whole number, got {value:?}")))
            };
            match name {
                "every" => {
                    let n = int()?;
                    if n == 0 {
                        return Err(fail("every must be at least 1".into()));
                    }
                    trigger = Trigger::EveryNth(n);
                }
                "p" => {
                    let p: f64 = value
                        .parse()
                        .map_err(|_| fail(format!("p needs a number, got {value:?}")))?;
                    if !(0.0..=1.0).contains(&p) {
                        return Err(fail(format!("p must be in [0, 1], got {p}")));
                    }
                    trigger = Trigger::Probability(p);
                }
                "retry-after" => retry_after_s = int()?,
                "delay-ms" => delay_ms = int()?,
                other => return Err(fail(format!("unknown option {other:?}"))),
            }
        }
        let kind = match kind {
            "500" => FaultKind::Status500,
            "429" => FaultKind::Status429 { retry_after_s },
            "hang" => FaultKind::Hang,
            "drip" => FaultKind::Drip { delay_ms },
            "reset" => FaultKind::Reset,
            "content-type" => FaultKind::WrongContentType,
            other => {
                return Err(fail(format!(
                    "unknown kind {other:?} (500, 429, hang, drip, reset, content-type)"
                )))
            }
        };
        Ok(Fault { kind, trigger })
    }
}

/// The server's fault switches and its request counter.
#[derive(Debug, Default)]
pub struct Faults {
    list: Vec<Fault>,
    seed: u64,
    requests: AtomicU64,
}

impl Faults {
    /// Switches drawn with `seed`.
    pub fn new(list: Vec<Fault>, seed: u64) -> Self {
        Faults {
            list,
            seed,
            requests: AtomicU64::new(0),
        }
    }

    /// The fault for the next request, if one fires. Counts the request.
    pub fn next(&self) -> Option<FaultKind> {
        let n = self.requests.fetch_add(1, Ordering::Relaxed) + 1;
        self.list.iter().enumerate().find_map(|(i, f)| {
            let fires = match f.trigger {
                Trigger::Always => true,
                Trigger::EveryNth(k) => n % k == 0,
                Trigger::Probability(p) => unit_f64(hash3(self.seed, n, i as u64, 0xFA17)) < p,
            };
            fires.then_some(f.kind)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_say_why() {
        assert_eq!(
            "429:every=2,retry-after=3".parse::<Fault>(),
            Ok(Fault {
                kind: FaultKind::Status429 { retry_after_s: 3 },
                trigger: Trigger::EveryNth(2)
            })
        );
        assert_eq!(
            "drip:delay-ms=50,p=0.5".parse::<Fault>().map(|f| f.kind),
            Ok(FaultKind::Drip { delay_ms: 50 })
        );
        for bad in [
            "teapot",
            "500:every=0",
            "500:p=2",
            "hang:often",
            "reset:x=1",
        ] {
            let e = bad.parse::<Fault>().expect_err(bad);
            assert!(!e.reason.is_empty());
        }
    }

    #[test]
    fn every_nth_fires_on_schedule() {
        let faults = Faults::new(vec!["500:every=3".parse().expect("fault")], 0);
        let fired: Vec<bool> = (0..6).map(|_| faults.next().is_some()).collect();
        assert_eq!(fired, [false, false, true, false, false, true]);
        let rare = Faults::new(vec!["reset:p=0.25".parse().expect("fault")], 9);
        let count = (0..2000).filter(|_| rare.next().is_some()).count();
        assert!((400..600).contains(&count), "{count}");
    }
}

//! Timelines (scenarios): timed steps of toxics that a proxy plays on its own.
//!
//! A scenario is a TOML or JSON document:
//!
//! ```toml
//! name = "outage-10s"
//! description = "10 s cloud outage"
//! seed = 7                 # seeds jitter, loss and toxicity rolls of new connections
//! repeat = false           # start again after the last step
//!
//! [[steps]]
//! name = "normal"
//! duration_ms = 10000      # no toxics: the link is clean
//!
//! [[steps]]
//! name = "outage"
//! duration_ms = 10000
//! [[steps.toxics]]         # same shape as the API's toxic
//! type = "blackhole"
//! stream = "downstream"
//! ```
//!
//! When a step begins, the toxics of the previous step are removed and the step's
//! toxics are added (named `timeline:<name>`, so they never clash with toxics added
//! through the API); when the last step ends, its toxics are removed. Step times are
//! absolute offsets from the start, so steps do not drift.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::link::Nanos;
use crate::toxic::{Protocol, Toxic, ToxicSpec};

/// Prefix of the names of toxics applied by a timeline.
pub const TIMELINE_TOXIC_PREFIX: &str = "timeline:";
/// Longest total scenario duration accepted (one day).
pub const MAX_TOTAL_MS: u64 = 86_400_000;
/// Most steps accepted in one scenario.
pub const MAX_STEPS: usize = 10_000;

/// A scenario document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (appears in events).
    pub name: String,
    /// What it models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Seed for the proxy's new connections while the timeline runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Play again from the first step after the last.
    #[serde(default)]
    pub repeat: bool,
    /// The steps, in order.
    pub steps: Vec<Step>,
}

/// One step of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Name (appears in events); default `step<i>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// How long the step lasts, ms (≥ 1).
    pub duration_ms: u64,
    /// Toxics active during the step; none is a clean link.
    #[serde(default)]
    pub toxics: Vec<ToxicSpec>,
}

/// A validated scenario with its schedule.
#[derive(Clone, Debug)]
pub struct Timeline {
    /// The scenario as given.
    pub scenario: Scenario,
    /// Per step: its name and the toxics (already named with the prefix).
    pub steps: Vec<(String, Vec<Toxic>)>,
    /// Per step: start offset from the timeline's start, ns.
    pub starts: Vec<Nanos>,
    /// Total duration of one pass, ns.
    pub total: Nanos,
}

/// Where a timeline is at a given offset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Position {
    /// In step `index`, which ends at `ends_at` (offset from start, ns).
    Step {
        /// Step index.
        index: usize,
        /// Pass number (0 unless `repeat`).
        pass: u64,
        /// Offset at which this step ends.
        ends_at: Nanos,
    },
    /// Past the end.
    Finished,
}

impl Scenario {
    /// Parse a scenario from TOML or JSON text (JSON if it starts with `{`).
    pub fn parse(text: &str) -> Result<Self> {
        if text.trim_start().starts_with('{') {
            serde_json::from_str(text).map_err(|e| Error::Config(format!("scenario JSON: {e}")))
        } else {
            toml::from_str(text).map_err(|e| Error::Config(format!("scenario TOML: {e}")))
        }
    }

    /// Read and parse a scenario file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        Self::parse(&text)
            .map_err(|e| Error::Config(format!("{}: {}", path.display(), crate::error::inner(e))))
    }
}

impl Timeline {
    /// Validate a scenario for a proxy of `protocol`.
    pub fn new(scenario: Scenario, protocol: Protocol) -> Result<Self> {
        let bad = |m: String| Err(Error::Config(format!("scenario `{}`: {m}", scenario.name)));
        if scenario.name.is_empty() {
            return bad("name is empty".into());
        }
        if scenario.steps.is_empty() {
            return bad("it has no step".into());
        }
        if scenario.steps.len() > MAX_STEPS {
            return bad(format!("more than {MAX_STEPS} steps"));
        }
        let mut steps = Vec::with_capacity(scenario.steps.len());
        let mut starts = Vec::with_capacity(scenario.steps.len());
        let mut t: u64 = 0;
        for (i, step) in scenario.steps.iter().enumerate() {
            let name = step.name.clone().unwrap_or_else(|| format!("step{i}"));
            if step.duration_ms == 0 {
                return bad(format!("step `{name}` has duration_ms = 0"));
            }
            starts.push((t as i64).saturating_mul(1_000_000));
            t = t.saturating_add(step.duration_ms);
            if t > MAX_TOTAL_MS {
                return bad(format!("longer than {MAX_TOTAL_MS} ms in total"));
            }
            let mut toxics: Vec<Toxic> = Vec::with_capacity(step.toxics.len());
            for spec in &step.toxics {
                let mut toxic = Toxic::from_spec(spec).map_err(|e| {
                    Error::Config(format!("scenario `{}` step `{name}`: {e}", scenario.name))
                })?;
                if !toxic.kind.supports(protocol) {
                    return bad(format!(
                        "step `{name}`: toxic type `{}` is not supported on {} proxies",
                        toxic.kind.type_name(),
                        protocol.as_str()
                    ));
                }
                toxic.name = format!("{TIMELINE_TOXIC_PREFIX}{}", toxic.name);
                if toxics.iter().any(|o| o.name == toxic.name) {
                    return bad(format!("step `{name}`: two toxics named `{}`", toxic.name));
                }
                toxics.push(toxic);
            }
            steps.push((name, toxics));
        }
        Ok(Self {
            scenario,
            steps,
            starts,
            total: (t as i64).saturating_mul(1_000_000),
        })
    }

    /// The step playing at `offset` ns after the start.
    pub fn position(&self, offset: Nanos) -> Position {
        if offset < 0 {
            return Position::Step {
                index: 0,
                pass: 0,
                ends_at: self.end_of(0),
            };
        }
        let (pass, within) = if self.scenario.repeat {
            ((offset / self.total) as u64, offset % self.total)
        } else if offset >= self.total {
            return Position::Finished;
        } else {
            (0, offset)
        };
        let index = match self.starts.binary_search(&within) {
            Ok(i) => i,
            Err(i) => i - 1,
        };
        Position::Step {
            index,
            pass,
            ends_at: (pass as i64).saturating_mul(self.total) + self.end_of(index),
        }
    }

    fn end_of(&self, index: usize) -> Nanos {
        self.starts.get(index + 1).copied().unwrap_or(self.total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn scenario(repeat: bool) -> Scenario {
        Scenario::parse(&format!(
            r#"
name = "t"
repeat = {repeat}
[[steps]]
name = "normal"
duration_ms = 100
[[steps]]
name = "slow"
duration_ms = 200
[[steps.toxics]]
type = "latency"
stream = "upstream"
attributes = {{ latency = 1000 }}
[[steps]]
duration_ms = 50
"#
        ))
        .unwrap()
    }

    #[test]
    fn schedule() {
        let t = Timeline::new(scenario(false), Protocol::Tcp).unwrap();
        assert_eq!(t.starts, vec![0, 100 * MS, 300 * MS]);
        assert_eq!(t.total, 350 * MS);
        assert_eq!(t.steps[1].1[0].name, "timeline:latency_upstream");
        assert_eq!(t.steps[2].0, "step2");
        assert_eq!(
            t.position(0),
            Position::Step {
                index: 0,
                pass: 0,
                ends_at: 100 * MS
            }
        );
        assert_eq!(
            t.position(100 * MS),
            Position::Step {
                index: 1,
                pass: 0,
                ends_at: 300 * MS
            }
        );
        assert_eq!(
            t.position(349 * MS),
            Position::Step {
                index: 2,
                pass: 0,
                ends_at: 350 * MS
            }
        );
        assert_eq!(t.position(350 * MS), Position::Finished);
    }

    #[test]
    fn repeating_schedule() {
        let t = Timeline::new(scenario(true), Protocol::Tcp).unwrap();
        assert_eq!(
            t.position(350 * MS + 120 * MS),
            Position::Step {
                index: 1,
                pass: 1,
                ends_at: 650 * MS
            }
        );
    }

    #[test]
    fn json_and_errors() {
        let s = Scenario::parse(r#"{"name":"j","steps":[{"duration_ms":5}]}"#).unwrap();
        assert!(Timeline::new(s, Protocol::Udp).is_ok());
        for bad in [
            r#"{"name":"j","steps":[]}"#,
            r#"{"name":"j","steps":[{"duration_ms":0}]}"#,
            r#"{"name":"j","steps":[{"duration_ms":5,"toxics":[{"type":"nope"}]}]}"#,
            r#"{"name":"j","steps":[{"duration_ms":5,"toxics":[{"type":"slicer","attributes":{"average_size":3}}]}]}"#,
            r#"{"name":"j","steps":[{"duration_ms":5,"toxics":[{"type":"blackhole"},{"type":"blackhole"}]}]}"#,
            r#"{"name":"j","steps":[{"duration_ms":99999999999}]}"#,
        ] {
            let r = Scenario::parse(bad).and_then(|s| Timeline::new(s, Protocol::Udp));
            assert!(r.is_err(), "{bad}");
        }
        assert!(Scenario::parse(r#"{"name":"j","steps":[],"extra":1}"#).is_err());
    }
}

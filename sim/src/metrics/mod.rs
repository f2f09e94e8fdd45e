//! Flight metrics from ground truth (paper, *Evaluation Metrics*), never
//! from what the edge believes: the runner records the vehicle's *true*
//! state in a [`FlightRecord`], [`evaluate`] scores it against the
//! [`Episode`](crate::episode::Episode), and [`summary`] aggregates per
//! instruction type and relation, mean ± standard deviation over seeds.
//!
//! * [`episode`]: the per-episode definitions ([`evaluate`]);
//! * [`summary`]: aggregation and the Markdown tables.
//!
//! Every definition is written out in `sim/README.md` (section *Metrics*).

pub mod episode;
pub mod summary;

#[cfg(test)]
mod tests;

pub use episode::{evaluate, EpisodeMetrics};
pub use summary::{summarize, to_markdown, GroupSummary, Stat, Summary};

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Clearance below which an episode counts as a near miss (m).
pub const NEAR_MISS_CLEARANCE_M: f64 = 0.5;

/// Clearance below which the paper's safety pilot intervenes (m): a
/// clearance violation, counted as a safety abort.
pub const SAFETY_CLEARANCE_M: f64 = 0.3;

/// An anchor farther than this from its clause's true endpoint is wrong (m).
pub const FALSE_LOCK_DISTANCE_M: f64 = 5.0;

/// A wrong anchor active for longer than this is a false lock (s).
pub const FALSE_LOCK_MIN_S: f64 = 3.0;

/// One sample of the vehicle's true state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthSample {
    /// Virtual time (ns).
    pub t_nanos: i64,
    /// True position of the body centre, world ENU (m).
    pub position_m: [f64; 3],
    /// Distance from the body (a ball of the vehicle radius) to the nearest
    /// obstacle surface (m), 0 when touching: `CollisionWorld::clearance`'s
    /// `obstacle_m`, moving objects included. Use a large finite number
    /// (e.g. 1e6) when nothing is near; JSON has no infinity.
    pub clearance_m: f64,
}

/// The active anchor from `t_nanos` until the next sample (or the end).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorSample {
    /// Virtual time (ns).
    pub t_nanos: i64,
    /// The active clause (index into the episode's clauses).
    pub clause: usize,
    /// The anchor the planner tracks, already in the *true* world frame
    /// (the runner removes the VIO drift); `None` while there is none.
    pub anchor_m: Option<[f64; 3]>,
}

/// What the runner records of one flight of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightRecord {
    /// The episode flown.
    pub episode_id: String,
    /// The run's seed (noise, MLLM): metrics aggregate over seeds.
    pub seed: u64,
    /// True state, strictly increasing in time, from the start pose on (the
    /// path length includes the take-off climb, as the reference does).
    pub samples: Vec<TruthSample>,
    /// The body intersected an obstacle.
    pub collided: bool,
    /// A safety monitor or emergency stop intervened (the paper's
    /// safety-pilot intervention). Failsafes (hover, return-to-home) are
    /// `fallback_events`, not aborts.
    pub safety_abort: bool,
    /// The runner stopped the episode at its time budget.
    pub timed_out: bool,
    /// The active anchor over time, non-decreasing in time.
    #[serde(default)]
    pub anchors: Vec<AnchorSample>,
    /// Age of the active anchor at each control tick (s).
    #[serde(default)]
    pub goal_age_s: Vec<f64>,
    /// Hold/hover/return-to-home transitions of the mission state machine.
    #[serde(default)]
    pub fallback_events: u32,
    /// Semantic queries sent to the cloud.
    #[serde(default)]
    pub semantic_queries: u32,
    /// Queries the edge gave up on: no reply by its deadline, or the
    /// query ended with none (`PilotCounters::deadline_misses`).
    #[serde(default)]
    pub queries_given_up: u32,
    /// Replies the edge discarded: late, unknown, or for an ended clause.
    #[serde(default)]
    pub replies_discarded: u32,
    /// Queries the network path lost; `None` where the path is not
    /// observed (a clean lock-step link, a live flight).
    #[serde(default)]
    pub queries_lost: Option<u32>,
    /// Replies the network path lost; `None` where it is not observed.
    #[serde(default)]
    pub replies_lost: Option<u32>,
    /// Planner replans.
    #[serde(default)]
    pub replans: u32,
    /// Time the mission spent hovering (s), take-off's first hover
    /// included; `None` where the modes are not known.
    #[serde(default)]
    pub hover_s: Option<f64>,
    /// Times the mission began a return home.
    #[serde(default)]
    pub return_home_count: Option<u32>,
    /// When the episode ended (ns), not before the last sample.
    pub end_t_nanos: i64,
}

/// The time spent in `mode` (s) and the times it was entered, from the
/// mission's mode changes `(at ns, new mode)` in time order, up to `end`.
pub fn mode_time(
    changes: &[(i64, fly0_edge::mission::Mode)],
    end: i64,
    mode: fly0_edge::mission::Mode,
) -> (f64, u32) {
    let mut nanos = 0i64;
    let mut entered = 0;
    for (i, &(at, to)) in changes.iter().enumerate() {
        if to != mode {
            continue;
        }
        entered += 1;
        let until = changes.get(i + 1).map_or(end, |&(next, _)| next).min(end);
        nanos += (until - at).max(0);
    }
    (nanos as f64 / 1e9, entered)
}

/// Why a record cannot be scored or a metrics file read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MetricsError {
    /// The record has no samples.
    #[error("the flight record has no samples")]
    NoSamples,
    /// The record belongs to another episode.
    #[error("record of episode {record:?} scored against episode {episode:?}")]
    WrongEpisode {
        /// The episode's id.
        episode: String,
        /// The record's id.
        record: String,
    },
    /// Sample times do not increase.
    #[error("samples[{0}].t_nanos does not increase")]
    TimeNotIncreasing(usize),
    /// Anchor times decrease.
    #[error("anchors[{0}].t_nanos decreases")]
    AnchorTimeDecreasing(usize),
    /// The end is before the last sample.
    #[error("end_t_nanos is before the last sample")]
    EndBeforeLastSample,
    /// A number is NaN or infinite where it must not be.
    #[error("{0}: must be a finite number")]
    NonFinite(String),
    /// An anchor names a clause the episode does not have.
    #[error("anchors[{index}].clause = {clause}, the episode has {clauses}")]
    NoSuchClause {
        /// Index of the anchor sample.
        index: usize,
        /// The clause it names.
        clause: usize,
        /// How many the episode has.
        clauses: usize,
    },
    /// The episode has no clause.
    #[error("the episode has no clause")]
    NoClause,
    /// A metrics line is not valid.
    #[error("line {line}: {message}")]
    Line {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Serialisation failed.
    #[error("cannot serialise: {0}")]
    Serialize(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, MetricsError>;

/// Per-episode metrics as JSON Lines, one episode a line.
pub fn to_jsonl(metrics: &[EpisodeMetrics]) -> Result<String> {
    let mut out = String::new();
    for m in metrics {
        let line = serde_json::to_string(m).map_err(|e| MetricsError::Serialize(e.to_string()))?;
        // Writing to a String cannot fail.
        let _ = writeln!(out, "{line}");
    }
    Ok(out)
}

/// Reads per-episode metrics written by [`to_jsonl`]; blank lines ignored.
pub fn parse_jsonl(text: &str) -> Result<Vec<EpisodeMetrics>> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| MetricsError::Line {
                line: i + 1,
                message: e.to_string(),
            })
        })
        .collect()
}

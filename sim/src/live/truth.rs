//! The world's ground-truth log (`fly0-sim world --truth-log FILE.jsonl`):
//! what the metrics need and the edge never sees.
//!
//! One JSON line per [`SAMPLE_PERIOD_NANOS`] of virtual time:
//!
//! ```json
//! {"t_nanos":20000000,"wall_unix_nanos":1734230000123456789,"position_m":[0.0,0.0,0.0],"clearance_m":3.2}
//! ```
//!
//! and, at every flush and once more at the end, a running summary:
//!
//! ```json
//! {"summary":{"t_nanos":…,"collision_steps":0,"first_collision_nanos":null,"min_clearance_m":0.9,"path_length_m":31.4}}
//! ```
//!
//! The file is flushed every [`FLUSH_EVERY`] samples so that a killed world
//! leaves a usable file; the last summary line is the one that counts.
//! `wall_unix_nanos` lets a reader in another process (the live demo) put
//! its own wall-clock observations on the world's virtual time axis.

use fly0_edge::geometry::Componentwise;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::realtime::SensorSink;
use crate::world::{StepOutput, World};

/// Virtual time between two samples (ns): the runner's 50 Hz.
pub const SAMPLE_PERIOD_NANOS: i64 = 20_000_000;
/// Samples between flushes (0.5 s of virtual time).
pub const FLUSH_EVERY: u64 = 25;
/// Clearance written when nothing is near (JSON has no infinity).
pub const FAR_CLEARANCE_M: f64 = 1e6;

/// Why the truth log could not be written or read.
#[derive(Debug, Error)]
pub enum TruthError {
    /// File I/O failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line is not a sample or a summary.
    #[error("{path} line {line}: {detail}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        detail: String,
    },
}

/// One sample of the vehicle's true state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthLine {
    /// Virtual time (ns since the world started).
    pub t_nanos: i64,
    /// Wall clock when the sample was written (ns since the Unix epoch).
    pub wall_unix_nanos: i64,
    /// True body position, world ENU (m).
    pub position_m: [f64; 3],
    /// True clearance to the nearest obstacle (m), [`FAR_CLEARANCE_M`] when far.
    pub clearance_m: f64,
}

/// The world's safety figures up to `t_nanos`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthSummary {
    /// Virtual time of the summary (ns).
    pub t_nanos: i64,
    /// Physics steps with the body inside an obstacle.
    pub collision_steps: u64,
    /// Virtual time of the first of them (ns).
    pub first_collision_nanos: Option<i64>,
    /// Smallest clearance so far (m), [`FAR_CLEARANCE_M`] when never near.
    pub min_clearance_m: f64,
    /// True path length so far (m).
    pub path_length_m: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SummaryLine {
    summary: TruthSummary,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum AnyLine {
    Sample(TruthLine),
    Summary(SummaryLine),
}

/// A truth log read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TruthLog {
    /// The samples, in file order.
    pub samples: Vec<TruthLine>,
    /// The last summary, if any was written.
    pub summary: Option<TruthSummary>,
}

fn finite_or_far(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        FAR_CLEARANCE_M
    }
}

fn wall_now_nanos() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Writes the truth log as a [`SensorSink`] of the real-time loop.
pub struct TruthWriter {
    path: PathBuf,
    out: BufWriter<File>,
    next_t_nanos: i64,
    written: u64,
    last: Option<TruthSummary>,
    /// The first write error; later steps stop writing (the world goes on).
    failed: Option<std::io::Error>,
}

impl TruthWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, TruthError> {
        let file = File::create(path).map_err(|source| TruthError::Io {
            path: path.to_owned(),
            source,
        })?;
        Ok(TruthWriter {
            path: path.to_owned(),
            out: BufWriter::new(file),
            next_t_nanos: 0,
            written: 0,
            last: None,
            failed: None,
        })
    }

    fn summary_of(world: &World) -> TruthSummary {
        let m = world.metrics();
        TruthSummary {
            t_nanos: world.now(),
            collision_steps: m.collision_steps,
            first_collision_nanos: m.first_collision,
            min_clearance_m: finite_or_far(m.min_clearance_m),
            path_length_m: m.path_length_m,
        }
    }

    fn write_json(&mut self, value: &impl Serialize) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, value).map_err(std::io::Error::other)?;
        self.out.write_all(b"\n")
    }

    fn write_summary(&mut self, summary: TruthSummary) -> std::io::Result<()> {
        self.write_json(&SummaryLine { summary })?;
        self.out.flush()
    }

    fn record(&mut self, world: &World) -> std::io::Result<()> {
        let line = TruthLine {
            t_nanos: world.now(),
            wall_unix_nanos: wall_now_nanos(),
            position_m: world.vehicle().position.to_array(),
            clearance_m: finite_or_far(world.clearance().obstacle_m),
        };
        self.write_json(&line)?;
        self.written += 1;
        let summary = Self::summary_of(world);
        self.last = Some(summary);
        if self.written % FLUSH_EVERY == 0 {
            self.write_summary(summary)?;
        }
        Ok(())
    }

    /// Writes the final summary and flushes; returns the first write error.
    pub fn finish(mut self, world: &World) -> Result<(), TruthError> {
        let result = match self.failed.take() {
            Some(e) => Err(e),
            None => self.write_summary(Self::summary_of(world)),
        };
        result.map_err(|source| TruthError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

impl SensorSink for TruthWriter {
    fn on_step(&mut self, world: &World, _out: &StepOutput) {
        if self.failed.is_some() || world.now() < self.next_t_nanos {
            return;
        }
        // Sample on the 20 ms grid whatever the physics rate.
        self.next_t_nanos = (world.now() / SAMPLE_PERIOD_NANOS + 1) * SAMPLE_PERIOD_NANOS;
        if let Err(e) = self.record(world) {
            tracing::warn!("truth log {}: {e}; no more samples", self.path.display());
            self.failed = Some(e);
        }
    }
}

/// Hands every step to two sinks (the zenoh publisher and the truth log).
pub struct Both<'a>(
    pub Option<&'a mut dyn SensorSink>,
    pub Option<&'a mut dyn SensorSink>,
);

impl SensorSink for Both<'_> {
    fn on_step(&mut self, world: &World, out: &StepOutput) {
        if let Some(a) = self.0.as_deref_mut() {
            a.on_step(world, out);
        }
        if let Some(b) = self.1.as_deref_mut() {
            b.on_step(world, out);
        }
    }
}

/// Reads a truth log. A last line cut off by a kill is ignored; any other
/// bad line is an error.
pub fn read(path: &Path) -> Result<TruthLog, TruthError> {
    let io = |source| TruthError::Io {
        path: path.to_owned(),
        source,
    };
    let file = File::open(path).map_err(io)?;
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .map_err(io)?;
    let mut log = TruthLog::default();
    let last = lines.len();
    for (i, text) in lines.iter().enumerate() {
        if text.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<AnyLine>(text) {
            Ok(AnyLine::Sample(s)) => log.samples.push(s),
            Ok(AnyLine::Summary(s)) => log.summary = Some(s.summary),
            // A process killed mid-write leaves a partial last line.
            Err(_) if i + 1 == last && !text.ends_with('}') => {}
            Err(e) => {
                return Err(TruthError::Parse {
                    path: path.to_owned(),
                    line: i + 1,
                    detail: e.to_string(),
                })
            }
        }
    }
    Ok(log)
}

impl TruthLog {
    /// The world's virtual time at wall time `wall_unix_nanos`: the last
    /// sample written at or before it, plus the wall time since (the world
    /// runs at speed 1; a lagging world re-anchors at every sample).
    pub fn virtual_at(&self, wall_unix_nanos: i64) -> Option<i64> {
        let i = self
            .samples
            .partition_point(|s| s.wall_unix_nanos <= wall_unix_nanos);
        let s = self.samples.get(i.checked_sub(1)?)?;
        Some(s.t_nanos + (wall_unix_nanos - s.wall_unix_nanos))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn samples_and_the_last_summary_survive_a_cut_last_line() {
        let dir = std::env::temp_dir().join(format!("fly0-truth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("truth.jsonl");
        std::fs::write(
            &path,
            concat!(
                r#"{"t_nanos":0,"wall_unix_nanos":100,"position_m":[0,0,0],"clearance_m":1000000.0}"#,
                "\n",
                r#"{"summary":{"t_nanos":0,"collision_steps":0,"first_collision_nanos":null,"min_clearance_m":2.0,"path_length_m":0.0}}"#,
                "\n",
                r#"{"t_nanos":20000000,"wall_unix_nanos":20000100,"position_m":[0,0,1],"clearance_m":2.5}"#,
                "\n",
                r#"{"t_nanos":40000000,"wall_unix_na"#
            ),
        )
        .unwrap();
        let log = read(&path).unwrap();
        assert_eq!(log.samples.len(), 2);
        assert_eq!(log.summary.unwrap().min_clearance_m, 2.0);
        assert_eq!(log.virtual_at(20_000_150), Some(20_000_050));
        assert_eq!(log.virtual_at(50), None);
        std::fs::write(&path, "{\"nonsense\":1}\n{}\n").unwrap();
        assert!(matches!(
            read(&path),
            Err(TruthError::Parse { line: 1, .. })
        ));
    }
}

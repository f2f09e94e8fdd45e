//! The flight recorder: one MCAP file per flight, in Foxglove's JSON
//! schemas, so that a flight opens in Foxglove (or any MCAP reader) as is.
//!
//! An adapter (it writes a file), but time is still an input: every record
//! takes the stamp it describes, and chunks are closed by stamp, never by a
//! clock read.
//!
//! # Topics
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/fly0/grounding/image` | `foxglove.CompressedImage` | the 896×896 grounding JPEG sent to the cloud |
//! | `/fly0/grounding/annotations` | `foxglove.ImageAnnotations` | the returned box (and the second referent's), point, relation and confidence |
//! | `/fly0/grounding/outcome` | `fly0.SemanticOutcome` | each update's outcome with its reason, referents, raw target, goal, anchor |
//! | `/fly0/markers` | `foxglove.SceneUpdate` | anchor, goal, raw target and referents as spheres in `world` |
//! | `/fly0/trajectory` | `foxglove.SceneUpdate` | the planned trajectory as a line strip in `world` |
//! | `/fly0/pose` | `foxglove.PoseInFrame` | the body pose in `world` |
//! | `/fly0/map` | `foxglove.PointCloud` | occupied voxel centres (low rate) |
//! | `/fly0/mission` | `fly0.ModeTransition` | mission mode transitions with their reasons |
//! | `/fly0/log` | `foxglove.Log` | log lines |
//! | `/fly0/core/start` | `fly0.CoreStart` | a mission's interface core: its id, instruction and config (for the replay) |
//! | `/fly0/core/input` | `fly0.CoreInput` | everything one update read and decided (for the replay, [`crate::replay`]) |
//!
//! `world` is Fly0's ENU world frame (x east, y north, z up, metres).
//!
//! # Crash safety
//!
//! Messages go into MCAP chunks. A chunk is closed and the file flushed to
//! the OS when a message's stamp is `flush_period_s` past the last flush (1 s
//! by default) or the chunk exceeds `chunk_size_bytes`, so a process killed
//! with SIGKILL leaves a file that a streaming reader reads up to the last
//! closed chunk: at most about one second of the flight is lost. The summary
//! section (indexes, statistics) is written by [`Recorder::finish`].
//!
//! # Failures
//!
//! Nothing here panics. The first write error (disk full, file gone) is
//! returned and the recorder turns [`RecorderError::Failed`]; later records
//! are refused and counted in [`RecorderCounters::dropped`]; the flight goes
//! on without its recorder.

pub mod foxglove;

#[cfg(test)]
mod tests;

use crate::geometry::Componentwise;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use base64::Engine;
use fly0_proto::Grounding;
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::{json, Value};
use thiserror::Error;

use crate::anchor::AnchorDecision;
use crate::geometry::Pose;
use crate::interface::{UpdateOutcome, UpdateReport};
use crate::mission::Transition;
use crate::projection::Projected;
use crate::replay::{CoreInput, CoreStart};
use crate::time::{secs, Nanos};

use foxglove as fg;

/// Frame of every world-frame record.
pub const WORLD_FRAME: &str = "world";
/// Frame of the grounding image.
pub const CAMERA_FRAME: &str = "camera";

/// One recorder channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// The grounding JPEG.
    GroundingImage,
    /// Box, point, relation, confidence over the image.
    GroundingAnnotations,
    /// Each semantic update's outcome.
    Outcome,
    /// Anchor, goal, raw target and referents in 3D.
    Markers,
    /// The planned trajectory.
    Trajectory,
    /// The body pose.
    Pose,
    /// Occupied voxels.
    Map,
    /// Mission mode transitions.
    Mission,
    /// Log lines.
    Log,
    /// A mission's interface core starts.
    CoreStart,
    /// One update's inputs and decision.
    CoreInput,
}

impl Topic {
    /// Every topic, in channel-id order.
    pub const ALL: [Topic; 11] = [
        Topic::GroundingImage,
        Topic::GroundingAnnotations,
        Topic::Outcome,
        Topic::Markers,
        Topic::Trajectory,
        Topic::Pose,
        Topic::Map,
        Topic::Mission,
        Topic::Log,
        Topic::CoreStart,
        Topic::CoreInput,
    ];

    /// The MCAP topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::GroundingImage => "/fly0/grounding/image",
            Topic::GroundingAnnotations => "/fly0/grounding/annotations",
            Topic::Outcome => "/fly0/grounding/outcome",
            Topic::Markers => "/fly0/markers",
            Topic::Trajectory => "/fly0/trajectory",
            Topic::Pose => "/fly0/pose",
            Topic::Map => "/fly0/map",
            Topic::Mission => "/fly0/mission",
            Topic::Log => "/fly0/log",
            Topic::CoreStart => crate::replay::START_TOPIC,
            Topic::CoreInput => crate::replay::INPUT_TOPIC,
        }
    }

    /// The schema name (Foxglove's where one fits).
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::GroundingImage => "foxglove.CompressedImage",
            Topic::GroundingAnnotations => "foxglove.ImageAnnotations",
            Topic::Outcome => "fly0.SemanticOutcome",
            Topic::Markers | Topic::Trajectory => "foxglove.SceneUpdate",
            Topic::Pose => "foxglove.PoseInFrame",
            Topic::Map => "foxglove.PointCloud",
            Topic::Mission => "fly0.ModeTransition",
            Topic::Log => "foxglove.Log",
            Topic::CoreStart => "fly0.CoreStart",
            Topic::CoreInput => "fly0.CoreInput",
        }
    }

    fn index(self) -> usize {
        Topic::ALL.iter().position(|t| *t == self).unwrap_or(0)
    }
}

/// JSON Schema of a schema name the recorder writes.
fn schema_of(name: &str) -> Option<Value> {
    let custom = |title: &str, properties: Value| json!({"title": title, "type": "object", "properties": properties});
    let vec3 = || json!({"type": ["array", "null"], "items": {"type": "number"}});
    match name {
        "fly0.SemanticOutcome" => Some(custom(
            name,
            json!({
                "timestamp": {"type": "object"},
                "kind": {"type": "string"},
                "detail": {"type": "string"},
                "rejected": {"type": "boolean"},
                "regrounding_requested": {"type": "boolean"},
                "referents": {"type": "array", "items": {"type": "object"}},
                "raw_target": vec3(),
                "goal": vec3(),
                "goal_observed": {"type": ["boolean", "null"]},
                "anchor": vec3(),
                "anchor_refreshed_at_nanos": {"type": ["integer", "null"]},
            }),
        )),
        "fly0.ModeTransition" => Some(custom(
            name,
            json!({
                "timestamp": {"type": "object"},
                "from": {"type": "string"},
                "to": {"type": "string"},
                "clause_index": {"type": "integer"},
                "reason": {},
            }),
        )),
        "fly0.CoreStart" => Some(custom(
            name,
            json!({
                "mission_id": {"type": "integer"},
                "instruction": {"type": "string"},
                "config": {"type": "object"},
            }),
        )),
        "fly0.CoreInput" => Some(custom(
            name,
            json!({
                "request_id": {"type": "integer"},
                "clause_reset": {"type": "boolean"},
                "reply": {"type": "string"},
                "capture": {"type": "object"},
                "free_space": {"type": "array"},
                "decision": {"type": "object"},
            }),
        )),
        _ => fg::schema(name),
    }
}

/// Chunking of the file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderConfig {
    /// Close the chunk and flush the file when a record's stamp is this far
    /// past the last flush (s). What a SIGKILL can lose.
    pub flush_period_s: f64,
    /// Close the chunk when it grows past this size (bytes).
    pub chunk_size_bytes: u64,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        RecorderConfig {
            flush_period_s: 1.0,
            chunk_size_bytes: 4 << 20,
        }
    }
}

/// Why a record was not written.
#[derive(Debug, Error)]
pub enum RecorderError {
    /// The file could not be created or written.
    #[error("recorder I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The MCAP writer refused (its message; I/O errors included).
    #[error("recorder MCAP: {0}")]
    Mcap(String),
    /// The stamp is before the recording's epoch (MCAP times are unsigned).
    #[error("stamp {0} ns is before the epoch")]
    NegativeStamp(Nanos),
    /// A record could not be encoded (a bug, never bad data).
    #[error("recorder encoding: {0}")]
    Encode(#[from] serde_json::Error),
    /// An earlier write failed; the recorder writes nothing more.
    #[error("recorder failed earlier and is closed")]
    Failed,
    /// The configuration cannot work.
    #[error("recorder config: {0}")]
    Config(&'static str),
}

impl From<mcap::McapError> for RecorderError {
    fn from(e: mcap::McapError) -> Self {
        RecorderError::Mcap(e.to_string())
    }
}

/// What the recorder did, for the status and metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderCounters {
    /// Messages written.
    pub messages: u64,
    /// Message payload bytes written.
    pub payload_bytes: u64,
    /// Chunks closed by the flush period (not counting size-closed ones).
    pub flushes: u64,
    /// Records refused (write failures and everything after one, bad stamps).
    pub dropped: u64,
}

/// `foxglove.LogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    /// Debug.
    Debug = 1,
    /// Info.
    Info = 2,
    /// Warning.
    Warning = 3,
    /// Error.
    Error = 4,
    /// Fatal.
    Fatal = 5,
}

/// The flight recorder over any seekable sink (a file, or memory in tests).
pub struct Recorder<W: Write + Seek> {
    writer: Option<mcap::Writer<W>>,
    channels: [u16; Topic::ALL.len()],
    flush_period: Nanos,
    last_flush: Option<Nanos>,
    sequence: u32,
    counters: RecorderCounters,
}

impl Recorder<BufWriter<File>> {
    /// Creates (truncates) the MCAP file at `path`.
    pub fn create(path: &Path, config: RecorderConfig) -> Result<Self, RecorderError> {
        Recorder::new(BufWriter::new(File::create(path)?), config)
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts a recording into `sink`: header, schemas and channels.
    pub fn new(sink: W, config: RecorderConfig) -> Result<Self, RecorderError> {
        if !(config.flush_period_s.is_finite() && config.flush_period_s > 0.0) {
            return Err(RecorderError::Config(
                "flush_period_s must be finite and > 0",
            ));
        }
        if config.chunk_size_bytes == 0 {
            return Err(RecorderError::Config("chunk_size_bytes must be > 0"));
        }
        let options = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("fly0-edge ", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .chunk_size(Some(config.chunk_size_bytes));
        let mut writer = options.create(sink)?;
        let mut channels = [0u16; Topic::ALL.len()];
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        for topic in Topic::ALL {
            let name = topic.schema_name();
            let schema_id = match schemas.get(name) {
                Some(id) => *id,
                None => {
                    let text = schema_of(name)
                        .ok_or(RecorderError::Config("a topic without a schema"))?
                        .to_string();
                    let id = writer.add_schema(name, "jsonschema", text.as_bytes())?;
                    schemas.insert(name, id);
                    id
                }
            };
            channels[topic.index()] =
                writer.add_channel(schema_id, topic.name(), "json", &BTreeMap::new())?;
        }
        Ok(Recorder {
            writer: Some(writer),
            channels,
            flush_period: secs(config.flush_period_s),
            last_flush: None,
            sequence: 0,
            counters: RecorderCounters::default(),
        })
    }

    /// What has been written and refused so far.
    pub fn counters(&self) -> RecorderCounters {
        self.counters
    }

    /// The grounding image sent to the cloud (JPEG bytes).
    pub fn grounding_image(&mut self, stamp: Nanos, jpeg: &[u8]) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let message = fg::CompressedImage {
            timestamp,
            frame_id: CAMERA_FRAME.into(),
            data: base64::engine::general_purpose::STANDARD.encode(jpeg),
            format: "jpeg".into(),
        };
        self.write(Topic::GroundingImage, stamp, &message)
    }

    /// The returned grounding(s) over the image of `stamp`.
    pub fn grounding(
        &mut self,
        stamp: Nanos,
        grounding: &Grounding,
        second: Option<&Grounding>,
    ) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let mut annotations = fg::ImageAnnotations {
            circles: Vec::new(),
            points: Vec::new(),
            texts: Vec::new(),
        };
        for (g, colour) in
            std::iter::once((grounding, GROUNDING)).chain(second.map(|g| (g, SECOND)))
        {
            annotate(&mut annotations, timestamp, g, colour);
        }
        self.write(Topic::GroundingAnnotations, stamp, &annotations)
    }

    /// One semantic update's outcome (at its capture stamp), and its 3D
    /// markers.
    pub fn outcome(&mut self, stamp: Nanos, report: &UpdateReport) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let referents: Vec<Value> = report
            .lifted
            .iter()
            .map(|l| {
                json!({
                    "object": xyz(l.object_world),
                    "camera": xyz(l.camera_world),
                    "confidence": l.confidence,
                    "weight": l.weight,
                    "patch_side_px": l.patch_side_px,
                    "half_width_m": l.half_width_m,
                })
            })
            .collect();
        let outcome = json!({
            "timestamp": timestamp,
            "kind": report.outcome.kind(),
            "detail": describe(&report.outcome),
            "rejected": matches!(report.outcome, UpdateOutcome::Rejected(_)),
            "regrounding_requested": report.regrounding_requested,
            "referents": referents,
            "raw_target": report.raw_target.map(xyz),
            "goal": report.goal.map(|g| xyz(g.position())),
            "goal_observed": report.goal.map(|g| matches!(g, Projected::Free(_))),
            "anchor": report.anchor.map(|a| xyz(a.position)),
            "anchor_refreshed_at_nanos": report.anchor.map(|a| a.refreshed_at),
        });
        self.write(Topic::Outcome, stamp, &outcome)?;
        let mut spheres = Vec::new();
        for l in &report.lifted {
            spheres.push(sphere(l.object_world, 0.5, REFERENT));
        }
        if let Some(p) = report.raw_target {
            spheres.push(sphere(p, 0.3, RAW_TARGET));
        }
        if let Some(g) = report.goal {
            spheres.push(sphere(g.position(), 0.35, GOAL));
        }
        if let Some(a) = report.anchor {
            spheres.push(sphere(a.position, 0.6, ANCHOR));
        }
        let update = scene(timestamp, "semantic", spheres, Vec::new());
        self.write(Topic::Markers, stamp, &update)
    }

    /// The trajectory planned at `stamp`, as sampled points in `world`.
    pub fn trajectory(
        &mut self,
        stamp: Nanos,
        points: &[Vector3<f64>],
    ) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let line = fg::LinePrimitive {
            kind: fg::LINE_STRIP,
            pose: identity(),
            thickness: 0.08,
            scale_invariant: false,
            points: points.iter().map(|p| vector(*p)).collect(),
            color: TRAJECTORY,
        };
        let update = scene(timestamp, "trajectory", Vec::new(), vec![line]);
        self.write(Topic::Trajectory, stamp, &update)
    }

    /// The body pose in `world`.
    pub fn pose(&mut self, stamp: Nanos, pose: &Pose) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let message = fg::PoseInFrame {
            timestamp,
            frame_id: WORLD_FRAME.into(),
            pose: to_pose(pose),
        };
        self.write(Topic::Pose, stamp, &message)
    }

    /// Occupied voxel centres in `world` (call it at a low rate).
    pub fn map(
        &mut self,
        stamp: Nanos,
        points: impl IntoIterator<Item = Vector3<f64>>,
    ) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let mut data = Vec::new();
        for p in points {
            for c in p.map(|c| c as f32).to_array() {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        let fields = ["x", "y", "z"]
            .iter()
            .zip([0u32, 4, 8])
            .map(|(name, offset)| fg::PackedElementField {
                name: (*name).into(),
                offset,
                kind: fg::FLOAT32,
            })
            .collect();
        let message = fg::PointCloud {
            timestamp,
            frame_id: WORLD_FRAME.into(),
            pose: identity(),
            point_stride: 12,
            fields,
            data: base64::engine::general_purpose::STANDARD.encode(&data),
        };
        self.write(Topic::Map, stamp, &message)
    }

    /// A mission mode transition (at its own stamp).
    pub fn transition(&mut self, transition: &Transition) -> Result<(), RecorderError> {
        let timestamp = self.time(transition.at)?;
        let message = json!({
            "timestamp": timestamp,
            "from": format!("{:?}", transition.from),
            "to": format!("{:?}", transition.to),
            "clause_index": transition.clause_index,
            "reason": transition.reason,
        });
        self.write(Topic::Mission, transition.at, &message)
    }

    /// A log line from `name` (a module).
    pub fn log(
        &mut self,
        stamp: Nanos,
        level: LogLevel,
        name: &str,
        message: &str,
    ) -> Result<(), RecorderError> {
        let timestamp = self.time(stamp)?;
        let line = fg::Log {
            timestamp,
            level: level as u8,
            message: message.into(),
            name: name.into(),
            file: String::new(),
            line: 0,
        };
        self.write(Topic::Log, stamp, &line)
    }

    /// A mission's interface core starts (the replay rebuilds it from this).
    pub fn core_start(&mut self, stamp: Nanos, start: &CoreStart) -> Result<(), RecorderError> {
        self.time(stamp)?;
        self.write(Topic::CoreStart, stamp, start)
    }

    /// One update's inputs and decision (the replay re-runs it).
    pub fn core_input(&mut self, stamp: Nanos, input: &CoreInput) -> Result<(), RecorderError> {
        self.time(stamp)?;
        self.write(Topic::CoreInput, stamp, input)
    }

    /// Writes the summary section and returns the sink.
    pub fn finish(mut self) -> Result<W, RecorderError> {
        let mut writer = self.writer.take().ok_or(RecorderError::Failed)?;
        writer.finish()?;
        Ok(writer.into_inner())
    }

    fn time(&mut self, stamp: Nanos) -> Result<fg::Time, RecorderError> {
        fg::Time::from_nanos(stamp).ok_or_else(|| {
            self.counters.dropped += 1;
            RecorderError::NegativeStamp(stamp)
        })
    }

    fn write<T: Serialize>(
        &mut self,
        topic: Topic,
        stamp: Nanos,
        message: &T,
    ) -> Result<(), RecorderError> {
        let Some(writer) = self.writer.as_mut() else {
            self.counters.dropped += 1;
            return Err(RecorderError::Failed);
        };
        let data = serde_json::to_vec(message)?;
        // Checked by `time` before every call; MCAP times are unsigned.
        let log_time = u64::try_from(stamp).map_err(|_| RecorderError::NegativeStamp(stamp))?;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic.index()],
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        let due = self
            .last_flush
            .is_none_or(|last| stamp.saturating_sub(last) >= self.flush_period);
        let result = writer
            .write_to_known_channel(&header, &data)
            .and_then(|()| if due { writer.flush() } else { Ok(()) });
        match result {
            Ok(()) => {
                self.sequence = self.sequence.wrapping_add(1);
                self.counters.messages += 1;
                self.counters.payload_bytes += data.len() as u64;
                if due {
                    self.last_flush = Some(stamp);
                    self.counters.flushes += 1;
                }
                Ok(())
            }
            Err(e) => {
                // Closed for good: dropping the writer tries to finish the
                // file once more (its error ignored); what was flushed stays.
                self.writer = None;
                self.counters.dropped += 1;
                Err(e.into())
            }
        }
    }
}

const GROUNDING: fg::Color = rgba(1.0, 0.85, 0.0, 1.0);
const SECOND: fg::Color = rgba(0.0, 0.9, 1.0, 1.0);
const REFERENT: fg::Color = rgba(0.9, 0.2, 0.2, 0.9);
const RAW_TARGET: fg::Color = rgba(0.6, 0.6, 0.6, 0.8);
const GOAL: fg::Color = rgba(0.2, 0.4, 1.0, 0.9);
const ANCHOR: fg::Color = rgba(0.1, 0.9, 0.3, 0.8);
const TRAJECTORY: fg::Color = rgba(1.0, 0.5, 0.0, 1.0);
const TRANSPARENT: fg::Color = rgba(0.0, 0.0, 0.0, 0.0);
const LABEL_BACKGROUND: fg::Color = rgba(0.0, 0.0, 0.0, 0.6);

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> fg::Color {
    fg::Color { r, g, b, a }
}

fn annotate(out: &mut fg::ImageAnnotations, timestamp: fg::Time, g: &Grounding, colour: fg::Color) {
    let b = g.bbox();
    let corner = |x, y| fg::Point2 { x, y };
    out.points.push(fg::PointsAnnotation {
        timestamp,
        kind: fg::POINTS_LINE_LOOP,
        points: vec![
            corner(b.x1, b.y1),
            corner(b.x2, b.y1),
            corner(b.x2, b.y2),
            corner(b.x1, b.y2),
        ],
        outline_color: colour,
        fill_color: TRANSPARENT,
        thickness: 3.0,
    });
    let p = g.point();
    out.circles.push(fg::CircleAnnotation {
        timestamp,
        position: fg::Point2 { x: p.x, y: p.y },
        diameter: 12.0,
        thickness: 3.0,
        fill_color: colour,
        outline_color: colour,
    });
    out.texts.push(fg::TextAnnotation {
        timestamp,
        position: fg::Point2 {
            x: b.x1,
            y: (b.y1 - 6.0).max(16.0),
        },
        text: format!("{} c={:.2}", g.relation(), g.confidence()),
        font_size: 16.0,
        text_color: colour,
        background_color: LABEL_BACKGROUND,
    });
}

/// A human-readable account of an outcome (the kind is a separate field).
fn describe(outcome: &UpdateOutcome) -> String {
    match outcome {
        UpdateOutcome::Rejected(reason) => reason.to_string(),
        UpdateOutcome::Anchor(AnchorDecision::Accepted) => "first anchor of the clause".into(),
        UpdateOutcome::Anchor(AnchorDecision::Fused { alpha, residual_m }) => {
            format!("fused with alpha {alpha:.2}, residual {residual_m:.2} m")
        }
        UpdateOutcome::Anchor(AnchorDecision::Tentative {
            residual_m,
            repeated,
            near_boundary,
        }) => format!(
            "held back: jump of {residual_m:.2} m (repeated object: {repeated}, confidence near the boundary: {near_boundary})"
        ),
        UpdateOutcome::Anchor(AnchorDecision::Confirmed { by }) => format!("confirmed by {by:?}"),
    }
}

fn xyz(p: Vector3<f64>) -> [f64; 3] {
    p.to_array()
}

fn vector(p: Vector3<f64>) -> fg::Vector3 {
    fg::Vector3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn identity() -> fg::Pose {
    fg::Pose {
        position: vector(Vector3::zeros()),
        orientation: fg::Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    }
}

fn to_pose(pose: &Pose) -> fg::Pose {
    let [x, y, z, w] = pose.rotation_xyzw();
    fg::Pose {
        position: vector(pose.translation()),
        orientation: fg::Quaternion { x, y, z, w },
    }
}

fn sphere(centre: Vector3<f64>, diameter: f64, color: fg::Color) -> fg::SpherePrimitive {
    fg::SpherePrimitive {
        pose: fg::Pose {
            position: vector(centre),
            ..identity()
        },
        size: vector(Vector3::repeat(diameter)),
        color,
    }
}

fn scene(
    timestamp: fg::Time,
    id: &str,
    spheres: Vec<fg::SpherePrimitive>,
    lines: Vec<fg::LinePrimitive>,
) -> fg::SceneUpdate {
    fg::SceneUpdate {
        deletions: Vec::new(),
        entities: vec![fg::SceneEntity {
            timestamp,
            frame_id: WORLD_FRAME.into(),
            id: id.into(),
            lifetime: fg::Time { sec: 0, nsec: 0 },
            frame_locked: false,
            spheres,
            lines,
        }],
    }
}

//! Record → replay of the interface core's anchor decisions.
//!
//! Every semantic update is a pure function of the core's state, the reply,
//! the capture it is lifted with and what the occupancy map answered. The
//! pilot records all of it with each update ([`CoreInput`]): the reply as
//! it came over the wire, the capture's intrinsics, framing and poses, the
//! depth pixels the lifting can read (those under the returned boxes, see
//! [`crate::lift::depth_pixels_of_box`]), every free-space question the
//! projection asked with its answer (a tape, so the map itself need not be
//! stored), and the decision taken. [`Replayer`] rebuilds the core from the
//! recorded config ([`CoreStart`]), feeds it the recorded inputs and checks
//! that every decision comes out the same, bit for bit.
//!
//! Sans-I/O: the flight recorder writes these records to MCAP
//! (`/fly0/core/start`, `/fly0/core/input`) and [`read_mcap`] reads them
//! back; `fly0-edge replay FLIGHT.mcap` prints the comparison.

use crate::geometry::Componentwise;
use std::cell::{Cell, RefCell};
use std::collections::HashMap;

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome};
use fly0_proto::ImageSize;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::camera::{GroundingFraming, Intrinsics};
use crate::config::CoreConfig;
use crate::geometry::Pose;
use crate::interface::{InterfaceCore, UpdateReport};
use crate::lift::{depth_pixels_of_box, Capture, DepthFrame, PixelRect};
use crate::projection::FreeSpace;
use crate::time::Nanos;

/// A new interface core: one per mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoreStart {
    /// The mission it serves.
    pub mission_id: u64,
    /// The instruction flown.
    pub instruction: String,
    /// The core's configuration.
    pub config: CoreConfig,
}

/// Everything one semantic update read, and what it decided.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoreInput {
    /// The query's request id.
    pub request_id: u64,
    /// The clause changed (the core's clause memory was reset) since the
    /// previous update.
    pub clause_reset: bool,
    /// The reply as it came over the wire (its JSON).
    pub reply: String,
    /// The capture it was lifted with.
    pub capture: RecordedCapture,
    /// Every free-space question of the update, in order, with its answer.
    pub free_space: Vec<FreeSpaceAnswer>,
    /// Every "has the map seen this point" question, in order (absent in
    /// recordings made before the question existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub observed: Vec<FreeSpaceAnswer>,
    /// What the core decided.
    pub decision: Decision,
}

/// One map question: `[x, y, z]` in the world frame, and the answer
/// (navigable, or observed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FreeSpaceAnswer(pub [f64; 3], pub bool);

/// The parts of a capture the core reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordedCapture {
    /// Capture time.
    pub stamp: Nanos,
    /// Camera (and aligned depth) intrinsics.
    pub intrinsics: Intrinsics,
    /// The grounding image's size (the framing follows from it and K).
    pub grounding_size: [u32; 2],
    /// Camera-to-body extrinsic.
    pub body_from_camera: RecordedPose,
    /// Body pose at capture time.
    pub world_from_body: RecordedPose,
    /// The depth under each returned box.
    pub depth: Vec<DepthCrop>,
}

/// A pose as `[x, y, z]` and a quaternion `[x, y, z, w]`, exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecordedPose {
    /// Translation.
    pub translation: [f64; 3],
    /// Rotation quaternion.
    pub rotation: [f64; 4],
}

/// A rectangle of depth samples, as base64 of the `f32` little-endian bytes
/// (exact, NaN and infinities included, and a third the size of JSON
/// numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthCrop {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Row-major samples: base64 of `f32::to_le_bytes` each.
    pub depth_f32_le: String,
}

/// A decision, in a form compared exactly: the outcome with every number in
/// it (`Debug` prints floats so they read back to the same bits), the goal,
/// and the anchor after the update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// `accepted`, `fused`, … or the rejection's kind.
    pub kind: String,
    /// The full outcome.
    pub outcome: String,
    /// g_nav, when projection succeeded.
    pub goal: Option<[f64; 3]>,
    /// The anchor after the update.
    pub anchor: Option<[f64; 3]>,
    /// Whether a new grounding was requested.
    pub regrounding_requested: bool,
}

impl Decision {
    /// The decision of `report`.
    pub fn of(report: &UpdateReport) -> Self {
        Decision {
            kind: report.outcome.kind().to_owned(),
            outcome: format!("{:?}", report.outcome),
            goal: report.goal.map(|g| g.position().to_array()),
            anchor: report.anchor.map(|a| a.position.to_array()),
            regrounding_requested: report.regrounding_requested,
        }
    }
}

impl RecordedPose {
    fn of(pose: &Pose) -> Self {
        RecordedPose {
            translation: pose.translation().to_array(),
            rotation: pose.rotation_xyzw(),
        }
    }

    fn pose(&self) -> Result<Pose, ReplayError> {
        Pose::from_recorded(Vector3::from(self.translation), self.rotation)
            .map_err(|e| ReplayError::BadInput(format!("pose: {e}")))
    }
}

/// The map seen through a tape: answers as the map does and remembers every
/// question. `is_navigable` takes `&self`, hence the `RefCell`.
pub struct Taped<'a, M: FreeSpace> {
    map: &'a M,
    tape: RefCell<Tape>,
}

/// The questions one update asked of the map, with their answers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tape {
    /// `is_navigable`, in order.
    pub navigable: Vec<FreeSpaceAnswer>,
    /// `is_observed`, in order.
    pub observed: Vec<FreeSpaceAnswer>,
}

impl<'a, M: FreeSpace> Taped<'a, M> {
    /// Tapes the questions asked of `map`.
    pub fn new(map: &'a M) -> Self {
        Taped {
            map,
            tape: RefCell::new(Tape::default()),
        }
    }

    /// The questions and answers, in order.
    pub fn into_tape(self) -> Tape {
        self.tape.into_inner()
    }
}

impl<M: FreeSpace> FreeSpace for Taped<'_, M> {
    fn is_navigable(&self, p_world: Vector3<f64>) -> bool {
        let answer = self.map.is_navigable(p_world);
        self.tape
            .borrow_mut()
            .navigable
            .push(FreeSpaceAnswer(p_world.to_array(), answer));
        answer
    }

    fn is_observed(&self, p_world: Vector3<f64>) -> bool {
        let answer = self.map.is_observed(p_world);
        self.tape
            .borrow_mut()
            .observed
            .push(FreeSpaceAnswer(p_world.to_array(), answer));
        answer
    }
}

/// The map of a replay: answers from the tape; a question the recording
/// does not hold is answered "not navigable" (or "observed": the answer that
/// keeps the old rejection) and counted.
struct Played {
    navigable: HashMap<[u64; 3], bool>,
    observed: HashMap<[u64; 3], bool>,
    unrecorded: Cell<usize>,
}

impl Played {
    fn new(input: &CoreInput) -> Self {
        let table = |tape: &[FreeSpaceAnswer]| tape.iter().map(|a| (bits(a.0), a.1)).collect();
        Played {
            navigable: table(&input.free_space),
            observed: table(&input.observed),
            unrecorded: Cell::new(0),
        }
    }

    fn answer(&self, table: &HashMap<[u64; 3], bool>, p: Vector3<f64>, unrecorded: bool) -> bool {
        table.get(&bits(p.to_array())).copied().unwrap_or_else(|| {
            self.unrecorded.set(self.unrecorded.get() + 1);
            unrecorded
        })
    }
}

fn bits(p: [f64; 3]) -> [u64; 3] {
    p.map(f64::to_bits)
}

impl FreeSpace for Played {
    fn is_navigable(&self, p_world: Vector3<f64>) -> bool {
        self.answer(&self.navigable, p_world, false)
    }

    fn is_observed(&self, p_world: Vector3<f64>) -> bool {
        self.answer(&self.observed, p_world, true)
    }
}

impl CoreInput {
    /// The record of one update: `reply` lifted with `capture`, the
    /// projection's `tape` and the `report` it produced.
    pub fn record(
        reply: &GroundingReply,
        clause_reset: bool,
        capture: &Capture<'_>,
        tape: Tape,
        report: &UpdateReport,
    ) -> Self {
        let grounding = capture.framing.grounding_size();
        CoreInput {
            request_id: reply.request_id,
            clause_reset,
            reply: String::from_utf8_lossy(&reply.encode()).into_owned(),
            capture: RecordedCapture {
                stamp: capture.stamp,
                intrinsics: capture.intrinsics,
                grounding_size: [grounding.width, grounding.height],
                body_from_camera: RecordedPose::of(&capture.body_from_camera),
                world_from_body: RecordedPose::of(&capture.world_from_body),
                depth: depth_under_boxes(&reply.outcome, capture),
            },
            free_space: tape.navigable,
            observed: tape.observed,
            decision: Decision::of(report),
        }
    }
}

/// The depth pixels under each returned box (none for a rejection).
fn depth_under_boxes(outcome: &Outcome, capture: &Capture<'_>) -> Vec<DepthCrop> {
    let Outcome::Grounded {
        grounding, second, ..
    } = outcome
    else {
        return Vec::new();
    };
    std::iter::once(grounding)
        .chain(second.as_ref())
        .filter_map(|g| depth_pixels_of_box(&capture.framing, g.bbox()))
        .map(|rect| crop(capture.depth, rect))
        .collect()
}

fn crop(depth: &DepthFrame, rect: PixelRect) -> DepthCrop {
    let (width, height) = (rect.x1 - rect.x0, rect.y1 - rect.y0);
    let samples = depth.samples();
    let mut bytes = Vec::with_capacity(4 * rect.area());
    for row in rect.y0..rect.y1 {
        let start = row as usize * depth.width() as usize + rect.x0 as usize;
        for d in &samples[start..start + width as usize] {
            bytes.extend_from_slice(&d.to_le_bytes());
        }
    }
    DepthCrop {
        x0: rect.x0,
        y0: rect.y0,
        width,
        height,
        depth_f32_le: BASE64.encode(bytes),
    }
}

/// Why a recording cannot be replayed.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// An update before any core start.
    #[error("an update (request {0}) before any core start")]
    NoStart(u64),
    /// The recorded config is refused.
    #[error("the recorded core config is refused: {0}")]
    Config(String),
    /// A recorded input does not decode or does not fit together.
    #[error("recorded input: {0}")]
    BadInput(String),
    /// The MCAP file cannot be read at all.
    #[error("MCAP: {0}")]
    Mcap(String),
}

/// One replayed update against its recording.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateCheck {
    /// The query's request id.
    pub request_id: u64,
    /// The mission it belongs to.
    pub mission_id: u64,
    /// What the flight decided.
    pub recorded: Decision,
    /// What the replay decided.
    pub replayed: Decision,
    /// Free-space questions the recording had no answer for (a replay that
    /// asks something new has diverged).
    pub unrecorded_questions: usize,
}

impl UpdateCheck {
    /// Whether the replay decided exactly as the flight did.
    pub fn matches(&self) -> bool {
        self.recorded == self.replayed && self.unrecorded_questions == 0
    }
}

/// Replays core starts and inputs in recording order.
#[derive(Debug, Default)]
pub struct Replayer {
    core: Option<(u64, InterfaceCore)>,
}

impl Replayer {
    /// An empty replayer (it needs a [`CoreStart`] first).
    pub fn new() -> Self {
        Replayer::default()
    }

    /// A new mission's core.
    pub fn start(&mut self, start: &CoreStart) -> Result<(), ReplayError> {
        let core =
            InterfaceCore::new(&start.config).map_err(|e| ReplayError::Config(e.to_string()))?;
        self.core = Some((start.mission_id, core));
        Ok(())
    }

    /// Replays one update and compares its decision with the recorded one.
    pub fn input(&mut self, input: &CoreInput) -> Result<UpdateCheck, ReplayError> {
        let (mission_id, core) = self
            .core
            .as_mut()
            .ok_or(ReplayError::NoStart(input.request_id))?;
        let reply = GroundingReply::decode(input.reply.as_bytes())
            .map_err(|e| ReplayError::BadInput(format!("reply {}: {e}", input.request_id)))?;
        let c = &input.capture;
        let depth = depth_frame(&c.intrinsics, &c.depth)?;
        let grounding = ImageSize {
            width: c.grounding_size[0],
            height: c.grounding_size[1],
        };
        let framing = GroundingFraming::with_grounding_size(c.intrinsics.size(), grounding)
            .map_err(|e| ReplayError::BadInput(format!("framing: {e}")))?;
        let capture = Capture {
            depth: &depth,
            intrinsics: c.intrinsics,
            framing,
            body_from_camera: c.body_from_camera.pose()?,
            world_from_body: c.world_from_body.pose()?,
            stamp: c.stamp,
        };
        if input.clause_reset {
            core.reset_clause();
        }
        let map = Played::new(input);
        let report = core.process(&reply.outcome, &capture, &map);
        Ok(UpdateCheck {
            request_id: input.request_id,
            mission_id: *mission_id,
            recorded: input.decision.clone(),
            replayed: Decision::of(&report),
            unrecorded_questions: map.unrecorded.get(),
        })
    }
}

/// A full-size depth frame with the recorded crops and NaN (no depth)
/// everywhere else, which the lifting never reads.
fn depth_frame(k: &Intrinsics, crops: &[DepthCrop]) -> Result<DepthFrame, ReplayError> {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut samples = vec![f32::NAN; w * h];
    for c in crops {
        let bytes = BASE64
            .decode(&c.depth_f32_le)
            .map_err(|e| ReplayError::BadInput(format!("depth crop: {e}")))?;
        let fits = c.x0 as usize + c.width as usize <= w
            && c.y0 as usize + c.height as usize <= h
            && bytes.len() == 4 * c.width as usize * c.height as usize;
        if !fits {
            return Err(ReplayError::BadInput(format!(
                "a {}x{} depth crop of {} bytes at ({}, {}) does not fit a {w}x{h} frame",
                c.width,
                c.height,
                bytes.len(),
                c.x0,
                c.y0
            )));
        }
        if c.width == 0 {
            continue;
        }
        let values = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        for (i, d) in values.enumerate() {
            let (row, col) = (i / c.width as usize, i % c.width as usize);
            samples[(c.y0 as usize + row) * w + c.x0 as usize + col] = d;
        }
    }
    DepthFrame::new(k.width, k.height, samples)
        .map_err(|e| ReplayError::BadInput(format!("depth frame: {e}")))
}

/// What a recording holds for the replay, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum CoreRecord {
    /// A mission's core was created.
    Start(Box<CoreStart>),
    /// One update.
    Input(Box<CoreInput>),
}

/// The core records of an MCAP flight log, in order, and whether the file
/// ended early (a killed flight: everything before the cut is kept).
pub fn read_mcap(bytes: &[u8]) -> Result<(Vec<CoreRecord>, Option<String>), ReplayError> {
    let stream = mcap::MessageStream::new(bytes).map_err(|e| ReplayError::Mcap(e.to_string()))?;
    let mut records = Vec::new();
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) if records.is_empty() => return Err(ReplayError::Mcap(e.to_string())),
            Err(e) => return Ok((records, Some(e.to_string()))),
        };
        let bad =
            |e: serde_json::Error| ReplayError::BadInput(format!("{}: {e}", message.channel.topic));
        match message.channel.topic.as_str() {
            START_TOPIC => records.push(CoreRecord::Start(Box::new(
                serde_json::from_slice(&message.data).map_err(bad)?,
            ))),
            INPUT_TOPIC => records.push(CoreRecord::Input(Box::new(
                serde_json::from_slice(&message.data).map_err(bad)?,
            ))),
            _ => {}
        }
    }
    Ok((records, None))
}

/// The MCAP topic of [`CoreStart`] records.
pub const START_TOPIC: &str = "/fly0/core/start";
/// The MCAP topic of [`CoreInput`] records.
pub const INPUT_TOPIC: &str = "/fly0/core/input";

/// Replays every record; the checks in order.
pub fn replay_all(records: &[CoreRecord]) -> Result<Vec<UpdateCheck>, ReplayError> {
    let mut replayer = Replayer::new();
    let mut checks = Vec::new();
    for record in records {
        match record {
            CoreRecord::Start(start) => replayer.start(start)?,
            CoreRecord::Input(input) => checks.push(replayer.input(input)?),
        }
    }
    Ok(checks)
}

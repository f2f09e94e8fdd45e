//! A flight's inputs to the edge's [`FlightLoop`], kept as the bytes that
//! would have crossed the wire, with what the loop answered at each poll.
//!
//! Replaying a tape into a fresh loop, through the decoders the service
//! uses, must give the same MAVLink bytes, queries and reply decisions: the
//! proof that the lock-step flight fed the loop exactly what the service
//! would have received (no in-process shortcut), and that the loop is a
//! function of its inputs and their times.

use fly0_edge::flight_loop::{Decision, FlightLoop, LoopInput, LoopOutput};
use fly0_edge::time::Nanos;
use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::sensors::{CameraMessage, LidarMessage, PoseMessage};
use thiserror::Error;

/// One input as wire bytes.
#[derive(Debug, Clone, PartialEq)]
pub enum TapeInput {
    /// A MAVLink datagram from PX4.
    Datagram(Vec<u8>),
    /// An encoded camera message.
    Camera(Vec<u8>),
    /// An encoded LiDAR message.
    Lidar(Vec<u8>),
    /// An encoded VIO pose message.
    Vio(Vec<u8>),
    /// A grounding reply's payload for query `request_id`.
    Reply {
        /// The query's request id.
        request_id: u64,
        /// The encoded reply.
        payload: Vec<u8>,
    },
}

/// What the loop produced at one poll, in comparable form.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TapeOutput {
    /// MAVLink frames, in order.
    pub mavlink: Vec<Vec<u8>>,
    /// Grounding queries: payload, then attachment (the JPEG).
    pub queries: Vec<(Vec<u8>, Vec<u8>)>,
    /// Reply decisions.
    pub decisions: Vec<Decision>,
}

impl TapeOutput {
    fn of(output: &LoopOutput) -> Self {
        TapeOutput {
            mavlink: output.mavlink.clone(),
            queries: output
                .queries
                .iter()
                .map(|q| {
                    let (jpeg, payload) = q.encode();
                    (payload, jpeg.to_vec())
                })
                .collect(),
            decisions: output.decisions.clone(),
        }
    }
}

/// The inputs handled at one instant, then the poll and what it produced.
#[derive(Debug, Clone, PartialEq)]
pub struct TapeStep {
    /// The instant (virtual edge clock, ns).
    pub at: Nanos,
    /// The inputs, in the order handled.
    pub inputs: Vec<TapeInput>,
    /// What the loop produced by the end of the poll.
    pub output: TapeOutput,
}

/// Why a tape cannot be replayed.
#[derive(Debug, Error)]
pub enum TapeError {
    /// An input could not be kept as bytes (a serial line's reassembled
    /// frames); the tape would not be the whole input.
    #[error("{0} inputs could not be taped")]
    Incomplete(usize),
    /// A taped message does not decode.
    #[error("step at {at} ns: {detail}")]
    Decode {
        /// The step.
        at: Nanos,
        /// The decoder's error.
        detail: String,
    },
    /// The mission the tape starts with was refused on replay.
    #[error("mission: {0}")]
    Mission(#[from] fly0_edge::flight_loop::MissionRefusal),
}

/// A flight's inputs and outputs, step by step.
#[derive(Debug, Clone, Default)]
pub struct Tape {
    /// The mission started before the first step: when, and its instruction.
    pub mission: Option<(Nanos, String)>,
    /// Every poll, with the inputs handled just before it.
    pub steps: Vec<TapeStep>,
    pending: Vec<TapeInput>,
    untaped: usize,
}

impl Tape {
    /// The mission the flight starts with.
    pub(super) fn start(&mut self, at: Nanos, instruction: &str) {
        self.mission = Some((at, instruction.to_owned()));
    }

    /// An input about to be handled at `at`.
    pub(super) fn input(&mut self, input: &LoopInput) {
        let taped = match input {
            LoopInput::Datagram(bytes) => TapeInput::Datagram(bytes.clone()),
            LoopInput::Camera(message) => TapeInput::Camera(message.encode()),
            LoopInput::Lidar(message) => TapeInput::Lidar(message.encode()),
            LoopInput::Vio(message) => TapeInput::Vio(message.encode()),
            LoopInput::Reply {
                request_id,
                result: Ok(reply),
            } => TapeInput::Reply {
                request_id: *request_id,
                payload: reply.encode(),
            },
            LoopInput::Frames(_) | LoopInput::Reply { result: Err(_), .. } => {
                self.untaped += 1;
                return;
            }
        };
        self.pending.push(taped);
    }

    /// The poll at `at` and what the loop produced since the last one.
    pub(super) fn poll(&mut self, at: Nanos, output: &LoopOutput) {
        self.steps.push(TapeStep {
            at,
            inputs: std::mem::take(&mut self.pending),
            output: TapeOutput::of(output),
        });
    }

    /// Feeds the tape into `flight_loop` (a fresh one, configured as the
    /// taped one was) through the wire decoders and returns what it
    /// produced at each step, to compare with [`TapeStep::output`].
    pub fn replay(&self, flight_loop: &mut FlightLoop) -> Result<Vec<TapeOutput>, TapeError> {
        if self.untaped > 0 {
            return Err(TapeError::Incomplete(self.untaped));
        }
        if let Some((at, instruction)) = &self.mission {
            flight_loop.start_mission(*at, instruction)?;
        }
        let mut outputs = Vec::with_capacity(self.steps.len());
        for step in &self.steps {
            for input in &step.inputs {
                let decoded = decode(input).map_err(|detail| TapeError::Decode {
                    at: step.at,
                    detail,
                })?;
                flight_loop.handle(step.at, decoded);
            }
            flight_loop.poll(step.at);
            outputs.push(TapeOutput::of(&flight_loop.take_output()));
        }
        Ok(outputs)
    }
}

fn decode(input: &TapeInput) -> Result<LoopInput, String> {
    let text = |e: &dyn std::fmt::Display| e.to_string();
    Ok(match input {
        TapeInput::Datagram(bytes) => LoopInput::Datagram(bytes.clone()),
        TapeInput::Camera(bytes) => LoopInput::Camera(Box::new(
            CameraMessage::decode(bytes).map_err(|e| text(&e))?,
        )),
        TapeInput::Lidar(bytes) => {
            LoopInput::Lidar(LidarMessage::decode(bytes).map_err(|e| text(&e))?)
        }
        TapeInput::Vio(bytes) => LoopInput::Vio(PoseMessage::decode(bytes).map_err(|e| text(&e))?),
        TapeInput::Reply {
            request_id,
            payload,
        } => LoopInput::Reply {
            request_id: *request_id,
            result: Ok(GroundingReply::decode(payload).map_err(|e| text(&e))?),
        },
    })
}

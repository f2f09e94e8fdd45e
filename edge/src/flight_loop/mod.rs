//! The one flight loop: the [`Pilot`] of the current mission, the PX4
//! [`OffboardSession`] and its MAVLink encoder, sensor intake, the mission
//! requests, the status and the recorder's records, as one sans-I/O type.
//! The `fly0-edge` service is a thin shell around it (zenoh, UDP or serial,
//! the wall clock, signals); the simulator's lock-step runner drives the same
//! type in virtual time. The glue between pilot and autopilot exists here
//! only.
//!
//! ```text
//!  handle(received, input)                          poll(now)
//!   Datagram / Frames ─▶ OffboardSession ─┐          ├─ PX4 events ─▶ pilot (refused start)
//!   Camera / Lidar / Vio ─▶ sensor intake ─┼─▶ Pilot  ├─ 50 Hz: Pilot.tick ─▶ setpoint, commands ─▶ session
//!   Reply ─▶ Pilot.on_reply ─▶ decision ───┘          │                     └▶ grounding query
//!                                                     ├─ session.poll ─▶ MAVLink bytes
//!                                                     └─ status (≥ 5 Hz), records
//!  take_output() ─▶ LoopOutput { mavlink, queries, status, records, ticks, decisions }
//! ```
//!
//! # Rules
//!
//! * Time is an input: `handle` takes the receive time (the edge's clock),
//!   `poll` the current time. Nothing here reads a clock or does I/O.
//! * Sensor intake: a sensor message's pose is the one in its header, else
//!   the newest estimate (VIO or PX4 telemetry) no older than
//!   `max_estimate_age_s`, else it is refused and counted. Stamps are the
//!   receive times, never the sender's clock.
//! * The pilot ticks at 50 Hz. A poll a whole period late skips the missed
//!   ticks (counted as `tick_overruns`) instead of running them back to back
//!   on stale inputs.
//! * The exit action (hover or land) is a command like any other: it is
//!   sent through the session and confirmed by PX4's acknowledgement or
//!   not, within `exit_timeout_s` of loop time.
//!
//! * [`sensors`]: sensor messages into pilot inputs (units, poses, stamps);
//! * [`mission`]: the mission request and its answer;
//! * [`status`]: the status and the counters behind it;
//! * [`records`]: what the loop hands to the flight recorder.

pub mod mission;
pub mod records;
pub mod sensors;
pub mod status;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::KeyId;
use fly0_proto::sensors::{CameraMessage, LidarMessage, PoseMessage};
use fly0_proto::ConfigError;
use nalgebra::Vector3;
use serde::Deserialize;

use crate::mission::Mode;
use crate::pilot::{Pilot, PilotCommand, PilotConfig, ReplyHandling, Tick};
use crate::px4::wire::{Decoded, Encoder};
use crate::px4::{
    AutoSubMode, Command, CommandOutcome, CommandTicket, Event, FlightMode, OffboardSession,
    Px4Config, Sequence, Setpoint, StartOrder, VehicleState,
};
use crate::recorder::LogLevel;
use crate::replay::CoreStart;
use crate::time::{secs, Nanos};

pub use mission::{parse_request, MissionAccepted, MissionRefusal};
pub use records::Record;
pub use sensors::{LatestEstimate, SensorInputError};
pub use status::{bump, CounterSnapshot, LatencySummary, LoopCounters, ServiceStatus};

/// The loop period: the planner's 50 Hz.
pub const TICK: Nanos = 20_000_000;

/// What the edge does with the vehicle when it is told to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[cfg_attr(feature = "service", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum OnExit {
    /// Switch PX4 to its own position hold (AUTO.LOITER) at the current
    /// position before the setpoint stream stops, so that the vehicle hovers
    /// under PX4's control, not under the offboard-loss failsafe.
    #[default]
    Hover,
    /// Hand over to PX4's landing (AUTO.LAND) where the vehicle is.
    Land,
}

/// How the exit ended.
#[derive(Debug, Clone, PartialEq)]
pub enum ExitAction {
    /// The vehicle was not flying under our control: nothing to hand over.
    NotNeeded,
    /// PX4 accepted the exit command (position hold or landing).
    Accepted(OnExit),
    /// PX4 did not accept it in time; what happened instead.
    NotConfirmed(OnExit, String),
}

/// Why a grounding query produced no usable reply (the transport's words
/// for it; the loop decides what each means for the pilot).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReplyFailure {
    /// The transport's own timeout (the pilot's deadline has passed too).
    Timeout,
    /// An error reply (its payload as text).
    Error(String),
    /// A reply whose payload is not a `GroundingReply`.
    Malformed(String),
    /// A reply on another key than the one asked: not from the replica the
    /// query was addressed to.
    Refused(String),
    /// The query ended with no reply at all: the replica serving it went
    /// away, or none was reachable.
    Unanswered,
    /// The query could not be sent.
    NotSent(String),
}

/// One input, stamped by the caller with its receive time.
#[derive(Debug)]
pub enum LoopInput {
    /// One UDP datagram from PX4 (whole frames).
    Datagram(Vec<u8>),
    /// Frames a stream decoder reassembled (a serial line).
    Frames(Decoded),
    /// A decoded camera message.
    Camera(Box<CameraMessage>),
    /// A decoded LiDAR message.
    Lidar(LidarMessage),
    /// A decoded VIO pose.
    Vio(PoseMessage),
    /// The answer to grounding query `request_id`, or why there is none.
    Reply {
        /// The query's request id.
        request_id: u64,
        /// The reply, or the failure.
        result: Result<GroundingReply, ReplyFailure>,
    },
}

/// What a grounding reply became.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// When the loop handled it (edge clock).
    pub at: Nanos,
    /// The reply's request id.
    pub request_id: u64,
    /// Applied or discarded.
    pub handling: ReplyHandling,
}

/// What the loop wants done since the last [`FlightLoop::take_output`].
#[derive(Debug, Default)]
pub struct LoopOutput {
    /// MAVLink 2 frames for PX4, in order, one datagram each.
    pub mavlink: Vec<Vec<u8>>,
    /// Grounding queries to send.
    pub queries: Vec<GroundingQuery>,
    /// A status to publish.
    pub status: Option<ServiceStatus>,
    /// Records for the flight recorder (empty unless recording).
    pub records: Vec<Record>,
    /// The pilot ticks that ran (setpoints, commands, mission steps).
    pub ticks: Vec<Tick>,
    /// The grounding replies handled.
    pub decisions: Vec<Decision>,
}

/// The loop's settings (the service's config file sections, or the
/// simulator's defaults).
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// The UAV id on the wire.
    pub uav: KeyId,
    /// The pilot of each mission.
    pub pilot: PilotConfig,
    /// The PX4 session (its `connection` is the shell's business).
    pub px4: Px4Config,
    /// Oldest pose estimate a header-less sensor message may use (s).
    pub max_estimate_age_s: f64,
    /// Status publications per second (at most 50, the tick rate).
    pub status_rate_hz: f64,
    /// Longest wait for PX4's acknowledgement of the exit command (s).
    pub exit_timeout_s: f64,
    /// Period of the recorded pose (s).
    pub pose_period_s: f64,
    /// Period of the recorded map (s).
    pub map_period_s: f64,
    /// Whether records are produced at all.
    pub recording: bool,
}

impl LoopConfig {
    /// The defaults the service's configuration file starts from.
    pub const DEFAULT_MAX_ESTIMATE_AGE_S: f64 = 0.2;
    /// Default status rate (Hz).
    pub const DEFAULT_STATUS_RATE_HZ: f64 = 10.0;
    /// Default wait for the exit command's acknowledgement (s).
    pub const DEFAULT_EXIT_TIMEOUT_S: f64 = 3.0;
    /// Default period of the recorded pose (s).
    pub const DEFAULT_POSE_PERIOD_S: f64 = 0.1;
    /// Default period of the recorded map (s).
    pub const DEFAULT_MAP_PERIOD_S: f64 = 2.0;

    /// A loop for `uav` with `pilot`, PX4's default session and the
    /// defaults above, not recording.
    pub fn new(uav: KeyId, pilot: PilotConfig) -> Self {
        LoopConfig {
            uav,
            pilot,
            px4: Px4Config::default(),
            max_estimate_age_s: Self::DEFAULT_MAX_ESTIMATE_AGE_S,
            status_rate_hz: Self::DEFAULT_STATUS_RATE_HZ,
            exit_timeout_s: Self::DEFAULT_EXIT_TIMEOUT_S,
            pose_period_s: Self::DEFAULT_POSE_PERIOD_S,
            map_period_s: Self::DEFAULT_MAP_PERIOD_S,
            recording: false,
        }
    }
}

/// A mission and its pilot.
#[derive(Debug)]
struct ActiveMission {
    id: u64,
    pilot: Pilot,
}

/// The query whose reply is awaited: its request id and capture stamp, for
/// the records (stamped with the capture they describe).
#[derive(Debug, Clone, Copy)]
struct Asked {
    request_id: u64,
    capture_stamp: Nanos,
}

/// The exit under way.
#[derive(Debug, Clone)]
enum Exit {
    Waiting {
        on_exit: OnExit,
        ticket: CommandTicket,
        give_up_at: Nanos,
    },
    Done(ExitAction),
}

/// The flight loop (see the module documentation).
#[derive(Debug)]
pub struct FlightLoop {
    config: LoopConfig,
    max_estimate_age: Nanos,
    status_every: u64,
    session: OffboardSession,
    encoder: Encoder,
    counters: Arc<LoopCounters>,
    /// The last refused mission request, for the status.
    last_refusal: Option<status::RefusalStatus>,
    mission: Option<ActiveMission>,
    next_mission_id: u64,
    estimate: LatestEstimate,
    telemetry_stamp: Option<Nanos>,
    asked: Option<Asked>,
    ticks: u64,
    next_tick: Option<Nanos>,
    next_pose_record: Nanos,
    next_map_record: Nanos,
    last_planned_at: Option<Nanos>,
    exit: Option<Exit>,
    out: LoopOutput,
}

impl FlightLoop {
    /// A loop with no mission yet. `counters` may be shared with the
    /// shell's callbacks (decode failures, backlog drops). A refused PX4
    /// section names its fields under `px4`.
    pub fn new(config: LoopConfig, counters: Arc<LoopCounters>) -> Result<Self, ConfigError> {
        let session = OffboardSession::new(config.px4.clone()).map_err(|e| e.within("px4"))?;
        let encoder = Encoder::new(config.px4.system_id, config.px4.component_id);
        // Ticks per status publication: at least the configured rate.
        let status_every = (50.0 / config.status_rate_hz).floor().clamp(1.0, 50.0) as u64;
        Ok(FlightLoop {
            max_estimate_age: secs(config.max_estimate_age_s),
            status_every,
            session,
            encoder,
            counters,
            last_refusal: None,
            mission: None,
            next_mission_id: 1,
            estimate: LatestEstimate::default(),
            telemetry_stamp: None,
            asked: None,
            ticks: 0,
            next_tick: None,
            next_pose_record: 0,
            next_map_record: 0,
            last_planned_at: None,
            exit: None,
            out: LoopOutput::default(),
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &LoopConfig {
        &self.config
    }

    /// The counters.
    pub fn counters(&self) -> &Arc<LoopCounters> {
        &self.counters
    }

    /// The PX4 session.
    pub fn session(&self) -> &OffboardSession {
        &self.session
    }

    /// The current (or last) mission's pilot.
    pub fn pilot(&self) -> Option<&Pilot> {
        self.mission.as_ref().map(|m| &m.pilot)
    }

    /// The current (or last) mission's id.
    pub fn mission_id(&self) -> Option<u64> {
        self.mission.as_ref().map(|m| m.id)
    }

    /// When the loop next has work to do without any input: the next tick
    /// or the session's next send, whichever is first.
    pub fn next_deadline(&self) -> Nanos {
        let tick = self.next_tick.unwrap_or(Nanos::MIN);
        tick.min(self.session.next_deadline())
    }

    /// Whether a camera frame received at `now` would be used by the tick
    /// due at `now` (lets a simulator render on demand).
    pub fn capture_wanted(&self, now: Nanos) -> bool {
        self.tick_due(now)
            && self.exit.is_none()
            && self.session.vehicle_state().is_some()
            && self
                .mission
                .as_ref()
                .is_some_and(|m| m.pilot.capture_wanted(now))
    }

    fn tick_due(&self, now: Nanos) -> bool {
        self.next_tick.is_none_or(|t| now >= t)
    }

    /// Starts a mission for `instruction` at `now` (the launch instruction,
    /// or a mission request). Refused while another one flies.
    pub fn start_mission(
        &mut self,
        now: Nanos,
        instruction: &str,
    ) -> Result<MissionAccepted, MissionRefusal> {
        let refused = |loop_: &mut Self, refusal: MissionRefusal| loop_.refuse(now, refusal);
        if self.exit.is_some() {
            return refused(self, MissionRefusal::ShuttingDown);
        }
        if let Some(m) = &self.mission {
            let mode = m.pilot.mode();
            if !(mode == Mode::Idle || mode.is_terminal()) {
                let busy = MissionRefusal::Busy {
                    mission_id: m.id,
                    mode: format!("{mode:?}"),
                };
                return refused(self, busy);
            }
        }
        let pilot = match Pilot::new(
            instruction,
            self.config.uav.clone(),
            self.config.pilot.clone(),
        ) {
            Ok(pilot) => pilot,
            Err(e) => return refused(self, MissionRefusal::Instruction(e.to_string())),
        };
        let id = self.next_mission_id;
        self.next_mission_id += 1;
        let clauses: Vec<String> = pilot
            .mission()
            .clauses()
            .clauses()
            .iter()
            .map(|c| c.text.clone())
            .collect();
        tracing::info!(mission_id = id, instruction, ?clauses, "mission started");
        self.log(
            now,
            LogLevel::Info,
            format!("mission {id} started: {instruction:?} → {clauses:?}"),
        );
        bump(&self.counters.missions_started);
        if self.config.recording {
            let start = CoreStart {
                mission_id: id,
                instruction: instruction.to_owned(),
                config: pilot.config().core.clone(),
            };
            self.out.records.push(Record::CoreStart {
                stamp: now,
                start: Box::new(start),
            });
        }
        self.mission = Some(ActiveMission { id, pilot });
        self.asked = None;
        self.last_planned_at = None;
        Ok(MissionAccepted {
            mission_id: id,
            clauses,
        })
    }

    /// A mission request's payload (the instruction as UTF-8 text) at
    /// `now`: parsed, then started as [`FlightLoop::start_mission`] does.
    pub fn mission_request(
        &mut self,
        now: Nanos,
        payload: &[u8],
    ) -> Result<MissionAccepted, MissionRefusal> {
        match parse_request(payload) {
            Ok(instruction) => self.start_mission(now, &instruction),
            Err(refusal) => self.refuse(now, refusal),
        }
    }

    /// Counts, logs and keeps (for the status) a refused mission request.
    fn refuse(
        &mut self,
        now: Nanos,
        refusal: MissionRefusal,
    ) -> Result<MissionAccepted, MissionRefusal> {
        bump(&self.counters.missions_refused);
        tracing::warn!(error = refusal.kind(), %refusal, "mission request refused");
        self.log(
            now,
            LogLevel::Warning,
            format!("mission refused: {refusal}"),
        );
        self.last_refusal = Some(status::RefusalStatus {
            stamp_nanos: now,
            error: refusal.kind().to_owned(),
            detail: refusal.to_string(),
        });
        Err(refusal)
    }

    /// Handles one input received at `received` (edge clock).
    pub fn handle(&mut self, received: Nanos, input: LoopInput) {
        match input {
            LoopInput::Datagram(bytes) => {
                self.session.handle_datagram(received, &bytes);
                self.take_telemetry();
            }
            LoopInput::Frames(decoded) => {
                self.session.handle_decoded(received, decoded);
                self.take_telemetry();
            }
            LoopInput::Camera(message) => self.on_camera(*message, received),
            LoopInput::Lidar(message) => self.on_lidar(message, received),
            LoopInput::Vio(message) => match sensors::pose_of(&message.world_from_body) {
                Ok(pose) => self.estimate.offer(received, pose),
                Err(error) => self.sensor_refused("VIO", &error),
            },
            LoopInput::Reply { request_id, result } => self.on_reply(received, request_id, result),
        }
    }

    /// Does what is due at `now`: PX4 events, the 50 Hz tick, the session's
    /// sends. Call it after the inputs of `now` and whenever
    /// [`FlightLoop::next_deadline`] has passed.
    pub fn poll(&mut self, now: Nanos) {
        self.drain_events(now);
        if self.tick_due(now) {
            self.tick(now);
            let next = self.next_tick.map_or(now, |t| t) + TICK;
            self.next_tick = Some(if next <= now {
                // Behind by a whole period: skip the missed ticks rather
                // than run them back to back with stale inputs.
                bump(&self.counters.tick_overruns);
                now + TICK
            } else {
                next
            });
        }
        self.check_exit(now);
        for message in self.session.poll(now) {
            self.out.mavlink.push(self.encoder.encode(&message));
        }
    }

    /// Everything produced since the last call.
    pub fn take_output(&mut self) -> LoopOutput {
        std::mem::take(&mut self.out)
    }

    /// `inputs` received at `now`, then [`FlightLoop::poll`]: the step of a
    /// driver that gathers inputs per instant.
    pub fn step(&mut self, now: Nanos, inputs: impl IntoIterator<Item = LoopInput>) -> LoopOutput {
        for input in inputs {
            self.handle(now, input);
        }
        self.poll(now);
        self.take_output()
    }

    /// The status at `now` (the shell adds what only it can measure).
    pub fn status(&self, now: Nanos) -> ServiceStatus {
        ServiceStatus {
            uav: self.config.uav.as_str().to_owned(),
            stamp_nanos: now,
            mission_id: self.mission_id(),
            pilot: self.mission.as_ref().map(|m| m.pilot.status(now)),
            vehicle: self
                .session
                .vehicle_state()
                .as_ref()
                .map(status::VehicleSummary::from),
            link: status::link_word(self.session.link_status()).to_owned(),
            counters: self.counters.snapshot(),
            reply_to_decision: None,
            last_mission_refusal: self.last_refusal.clone(),
        }
    }

    /// Begins the exit at `now`: hover or land, but only if the vehicle
    /// flies under our setpoints (armed in OFFBOARD); a vehicle already in
    /// PX4's landing, RTL or hold keeps what it is doing. The pilot ticks no
    /// more. Poll on until [`FlightLoop::exit_action`] answers.
    pub fn begin_exit(&mut self, now: Nanos, on_exit: OnExit) {
        if self.exit.is_some() {
            return;
        }
        tracing::info!(?on_exit, "exit requested");
        let vehicle = self
            .session
            .vehicle_state()
            .filter(|v| v.armed && v.mode == FlightMode::Offboard);
        let Some(vehicle) = vehicle else {
            self.exit = Some(Exit::Done(ExitAction::NotNeeded));
            return;
        };
        let command = match on_exit {
            OnExit::Hover => {
                // Keep streaming a hold at the current position until PX4
                // has switched, so nothing moves during the hand-over.
                if let Ok(hold) =
                    Setpoint::hold(vehicle.position_enu, vehicle.world_from_body.yaw_rad())
                {
                    self.session.set_setpoint(now, hold);
                }
                Command::SetMode(FlightMode::Auto(AutoSubMode::Loiter))
            }
            OnExit::Land => Command::Land,
        };
        let ticket = self.session.send_command(now, command);
        self.exit = Some(Exit::Waiting {
            on_exit,
            ticket,
            give_up_at: now + secs(self.config.exit_timeout_s),
        });
    }

    /// How the exit ended, once it has.
    pub fn exit_action(&self) -> Option<&ExitAction> {
        match &self.exit {
            Some(Exit::Done(action)) => Some(action),
            _ => None,
        }
    }

    /// Closes the loop at `now` after the exit: the setpoint stream stops,
    /// a last log record and status are produced.
    pub fn close(&mut self, now: Nanos) -> LoopOutput {
        let action = self.exit_action().cloned();
        self.log(now, LogLevel::Info, format!("shutdown: {action:?}"));
        self.session.stop_setpoints();
        self.out.status = Some(self.status(now));
        self.take_output()
    }

    fn take_telemetry(&mut self) {
        if let Some(v) = self.session.vehicle_state() {
            if self.telemetry_stamp != Some(v.stamp) {
                self.telemetry_stamp = Some(v.stamp);
                self.estimate.offer(v.stamp, v.world_from_body);
            }
        }
    }

    fn on_camera(&mut self, message: CameraMessage, received: Nanos) {
        let fallback = self.estimate.at(received, self.max_estimate_age);
        let frame = match sensors::camera_frame(
            message,
            received,
            fallback,
            self.config.max_estimate_age_s,
        ) {
            Ok(frame) => frame,
            Err(error) => return self.sensor_refused("camera", &error),
        };
        if let Some(m) = &mut self.mission {
            if let Err(error) = m.pilot.on_camera(frame) {
                tracing::debug!(%error, "frame refused by the pilot (counted)");
            }
        }
    }

    fn on_lidar(&mut self, message: LidarMessage, received: Nanos) {
        let fallback = self.estimate.at(received, self.max_estimate_age);
        match sensors::lidar_input(message, received, fallback, self.config.max_estimate_age_s) {
            Ok(scan) => {
                if let Some(m) = &mut self.mission {
                    if let Err(error) =
                        m.pilot
                            .on_lidar(&scan.points_in_lidar, &scan.world_from_body, scan.stamp)
                    {
                        tracing::debug!(%error, "scan refused by the pilot (counted)");
                    }
                }
            }
            Err(error) => self.sensor_refused("LiDAR", &error),
        }
    }

    fn sensor_refused(&self, sensor: &str, error: &SensorInputError) {
        if bump(&self.counters.sensor_refused) == 0 {
            tracing::warn!(%error, "{sensor} input refused (later ones are counted, logged at debug)");
        } else {
            tracing::debug!(%error, "{sensor} input refused");
        }
    }

    fn on_reply(
        &mut self,
        now: Nanos,
        request_id: u64,
        result: Result<GroundingReply, ReplyFailure>,
    ) {
        let reply = match result {
            Ok(reply) => reply,
            Err(failure) => return self.on_reply_failure(now, request_id, &failure),
        };
        bump(&self.counters.replies_received);
        let Some(m) = &mut self.mission else {
            tracing::debug!(request_id, "reply with no mission: discarded");
            return;
        };
        let handling = m.pilot.on_reply(now, &reply);
        let core_input = m.pilot.take_core_input();
        let stamp = match self.asked {
            Some(a) if a.request_id == reply.request_id => a.capture_stamp,
            _ => now,
        };
        match &handling {
            ReplyHandling::Applied(report) => {
                tracing::info!(
                    request_id,
                    outcome = report.outcome.kind(),
                    attempts = reply.attempts,
                    model_us = reply.timings.model_us,
                    "grounding applied"
                );
                if self.config.recording {
                    if let Outcome::Grounded {
                        grounding, second, ..
                    } = &reply.outcome
                    {
                        self.out.records.push(Record::Grounding {
                            stamp,
                            grounding: *grounding,
                            second: *second,
                        });
                    }
                    self.out.records.push(Record::Outcome {
                        stamp,
                        report: report.clone(),
                    });
                    if let Some(input) = core_input {
                        self.out.records.push(Record::CoreInput {
                            stamp: now,
                            input: Box::new(input),
                        });
                    }
                }
            }
            ReplyHandling::Discarded(reason) => {
                tracing::info!(request_id, ?reason, "grounding reply discarded");
                self.log(
                    now,
                    LogLevel::Warning,
                    format!("reply {request_id} discarded: {reason:?}"),
                );
            }
        }
        self.out.decisions.push(Decision {
            at: now,
            request_id,
            handling,
        });
    }

    fn on_reply_failure(&mut self, now: Nanos, request_id: u64, failure: &ReplyFailure) {
        // Malformed and refused replies have counters of their own (the
        // shell's), and the right reply may still come: only the deadline
        // gives up on them.
        if !matches!(
            failure,
            ReplyFailure::Malformed(_) | ReplyFailure::Refused(_)
        ) {
            bump(&self.counters.reply_errors);
        }
        match failure {
            ReplyFailure::Timeout => {
                tracing::debug!(request_id, "grounding query timed out in transport");
            }
            other => tracing::warn!(request_id, failure = ?other, "grounding query failed"),
        }
        // With no reply coming, the next query need not wait for this
        // one's deadline (a timeout is past it already).
        if matches!(
            failure,
            ReplyFailure::Unanswered | ReplyFailure::Error(_) | ReplyFailure::NotSent(_)
        ) {
            if let Some(m) = &mut self.mission {
                m.pilot.on_query_unanswered(now, request_id);
            }
        }
    }

    fn tick(&mut self, now: Nanos) {
        self.ticks += 1;
        let vehicle = self.session.vehicle_state();
        if let Some(v) = &vehicle {
            self.estimate.offer(v.stamp, v.world_from_body);
        }
        let link_status = self.session.link_status();
        if self.exit.is_none() {
            if let Some(m) = &mut self.mission {
                let tick = m.pilot.tick(now, vehicle.as_ref(), link_status);
                self.apply(now, &tick);
                if let Some(query) = &tick.query {
                    self.ask(query);
                }
                self.record_tick(now, &tick);
                self.out.ticks.push(tick);
            }
        }
        if let Some(v) = &vehicle {
            if self.config.recording && now >= self.next_pose_record {
                self.next_pose_record = now + secs(self.config.pose_period_s);
                self.out.records.push(Record::Pose {
                    stamp: now,
                    world_from_body: v.world_from_body,
                });
            }
        }
        if self.ticks % self.status_every == 0 {
            self.out.status = Some(self.status(now));
        }
    }

    fn apply(&mut self, now: Nanos, tick: &Tick) {
        match tick.setpoint {
            Some(setpoint) => self.session.set_setpoint(now, setpoint),
            None => self.session.stop_setpoints(),
        }
        for command in &tick.commands {
            match command {
                PilotCommand::StartOffboard => {
                    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
                    match self.session.start_sequence(now, start) {
                        Ok(()) => tracing::info!("asking PX4 for OFFBOARD, then arming"),
                        Err(error) => {
                            tracing::warn!(%error, "offboard start refused");
                            if let Some(m) = &mut self.mission {
                                m.pilot.on_start_refused(now);
                            }
                        }
                    }
                }
                PilotCommand::Land => {
                    tracing::info!("handing over to PX4's landing");
                    self.session.send_command(now, Command::Land);
                }
            }
        }
    }

    fn ask(&mut self, query: &GroundingQuery) {
        let stamp = query.capture_stamp_nanos();
        self.asked = Some(Asked {
            request_id: query.request_id(),
            capture_stamp: stamp,
        });
        if self.config.recording {
            self.out.records.push(Record::GroundingImage {
                stamp,
                jpeg: query.jpeg().to_vec(),
            });
        }
        self.out.queries.push(query.clone());
    }

    fn drain_events(&mut self, now: Nanos) {
        for event in self.session.take_events() {
            if let (
                Some(Exit::Waiting {
                    on_exit, ticket, ..
                }),
                Event::CommandFinished {
                    ticket: t, outcome, ..
                },
            ) = (&self.exit, &event)
            {
                if t == ticket {
                    let action = match outcome {
                        CommandOutcome::Accepted => ExitAction::Accepted(*on_exit),
                        other => ExitAction::NotConfirmed(*on_exit, format!("{other:?}")),
                    };
                    self.exit = Some(Exit::Done(action));
                }
            }
            match event {
                Event::LinkLost { .. } | Event::SequenceFinished { result: Err(_), .. } => {
                    tracing::warn!(?event, "PX4 link");
                    self.log(now, LogLevel::Warning, format!("PX4: {event:?}"));
                    if let Event::SequenceFinished {
                        sequence: Sequence::StartOffboard(_),
                        ..
                    } = event
                    {
                        // A refused start is asked again later.
                        if let Some(m) = &mut self.mission {
                            m.pilot.on_start_refused(now);
                        }
                    }
                }
                Event::SetpointStale => tracing::debug!(?event, "PX4 link"),
                _ => {
                    tracing::info!(?event, "PX4 link");
                    self.log(now, LogLevel::Info, format!("PX4: {event:?}"));
                }
            }
        }
    }

    fn check_exit(&mut self, now: Nanos) {
        if let Some(Exit::Waiting {
            on_exit,
            give_up_at,
            ..
        }) = &self.exit
        {
            if now >= *give_up_at {
                let action =
                    ExitAction::NotConfirmed(*on_exit, "no acknowledgement in time".into());
                self.exit = Some(Exit::Done(action));
            }
        }
    }

    fn record_tick(&mut self, now: Nanos, tick: &Tick) {
        if !self.config.recording {
            return;
        }
        if let Some(transition) = tick.mission.as_ref().and_then(|o| o.transition) {
            self.out.records.push(Record::Transition(transition));
        }
        let Some(m) = &self.mission else { return };
        if let Some(trajectory) = m.pilot.planner().active() {
            if self.last_planned_at != Some(trajectory.planned_at()) {
                self.last_planned_at = Some(trajectory.planned_at());
                // Sampled every 0.1 s: enough for a line in Foxglove.
                let (start, end) = (trajectory.start(), trajectory.end());
                let points: Vec<Vector3<f64>> = (0..2000)
                    .map(|i| start + i * 100_000_000)
                    .take_while(|t| *t <= end)
                    .map(|t| trajectory.sample(t).position)
                    .collect();
                self.out
                    .records
                    .push(Record::Trajectory { stamp: now, points });
            }
        }
        if now >= self.next_map_record {
            self.next_map_record = now + secs(self.config.map_period_s);
            let map = m.pilot.map();
            let points = map.occupied_voxels().map(|v| map.voxel_center(v)).collect();
            self.out.records.push(Record::Map { stamp: now, points });
        }
    }

    fn log(&mut self, now: Nanos, level: LogLevel, message: String) {
        if self.config.recording {
            self.out.records.push(Record::Log {
                stamp: now,
                level,
                message,
            });
        }
    }

    /// The vehicle as the session last decoded it.
    pub fn vehicle_state(&self) -> Option<VehicleState> {
        self.session.vehicle_state()
    }
}

//! The sans-I/O offboard protocol: feed it what arrived and the time, take
//! the messages it wants sent and the events it saw.
//!
//! ```text
//!   handle_datagram(now, bytes) ─┐            ┌─▶ poll(now) -> Vec<MavMessage>   (to send)
//!   handle_frame(now, hdr, msg) ─┼─▶ session ─┼─▶ take_events() -> Vec<Event>
//!   set_setpoint / send_command ─┘            └─▶ vehicle_state(), counters(), link_status()
//! ```
//!
//! # Rules
//!
//! * **Heartbeat** out every `heartbeat_period_s` from the first `poll`,
//!   whatever the link state (a `udpout` autopilot learns our address from
//!   it).
//! * **Setpoints** stream at `setpoint_rate_hz` once a setpoint has been set
//!   and the vehicle has been heard at least once; the schedule is
//!   drift-free. A setpoint older than `setpoint_stale_s` is streamed with
//!   its feed-forward zeroed (hold at its position) and
//!   [`Event::SetpointStale`] is raised once. Non-finite setpoints are
//!   refused with a typed error and the last valid one keeps streaming.
//! * **OFFBOARD gate**: a `SetMode(Offboard)` command is not transmitted —
//!   first send or retry — before the stream has run `offboard_warmup_s`;
//!   without a stream it ends `Aborted(NoSetpointStream)`.
//! * **Commands** run one at a time in FIFO order. Each send waits
//!   `ack_timeout_s` for a `COMMAND_ACK` with the same command id from the
//!   target; then it is sent again with `confirmation` + 1, up to
//!   `command_retries` times, then ends `Timeout`. `IN_PROGRESS` stops the
//!   retries and waits `in_progress_timeout_s` for the final result.
//! * **Link**: no vehicle heartbeat for more than `link_timeout_s` →
//!   [`Event::LinkLost`]; the next heartbeat → [`Event::LinkRegained`]. Only
//!   heartbeats from the target system and component count.
//! * **Input hygiene**: frames from other systems or components, or
//!   addressed to someone else, are ignored and counted; undecodable bytes
//!   are counted by reason. Time that goes backwards is clamped to the last
//!   `now`. Nothing panics.

use std::collections::VecDeque;

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, COMMAND_ACK_DATA, HEARTBEAT_DATA,
};
use mavlink::{MavHeader, Message};
use nalgebra::Vector3;
use thiserror::Error;

use super::command::{ack_meaning, AbortReason, AckMeaning, Command, CommandOutcome};
use super::config::{Px4Config, Timing};
use super::mode::FlightMode;
use super::setpoint::{Setpoint, SetpointError};
use super::state::{StateTracker, VehicleState};
use super::wire::{decode, Decoded, FrameError};
use crate::time::Nanos;
use fly0_proto::ConfigError;

/// Identifies one command sent through [`OffboardSession::send_command`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CommandTicket(pub u64);

/// Whether the autopilot is being heard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkStatus {
    /// No vehicle heartbeat yet.
    Waiting,
    /// Heartbeats arrive.
    Up,
    /// No heartbeat for longer than `link_timeout_s`.
    Lost,
}

/// The order in which [`Sequence::StartOffboard`] arms and switches mode.
///
/// PX4 accepts both as long as the setpoint stream is live: OFFBOARD can be
/// engaged while disarmed and the vehicle then arms into it (the order of
/// PX4's ROS 2 and MAVROS offboard examples), or an armed vehicle (e.g.
/// hovering after an auto take-off) switches to OFFBOARD.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartOrder {
    /// `SetMode(Offboard)` then `Arm` (default: nothing spins before PX4
    /// has accepted our stream).
    OffboardThenArm,
    /// `Arm` then `SetMode(Offboard)`.
    ArmThenOffboard,
}

/// A multi-command procedure; each step must be `Accepted` before the next
/// is sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sequence {
    /// Enter OFFBOARD, armed. Needs a setpoint; the OFFBOARD step waits for
    /// the stream warm-up.
    StartOffboard(StartOrder),
    /// PX4 auto take-off: `Arm` then `Takeoff`.
    TakeOff {
        /// See [`Command::Takeoff`].
        altitude_amsl_m: Option<f32>,
    },
}

impl Sequence {
    fn commands(&self) -> VecDeque<Command> {
        let offboard = Command::SetMode(FlightMode::Offboard);
        match *self {
            Sequence::StartOffboard(StartOrder::OffboardThenArm) => {
                VecDeque::from([offboard, Command::Arm])
            }
            Sequence::StartOffboard(StartOrder::ArmThenOffboard) => {
                VecDeque::from([Command::Arm, offboard])
            }
            Sequence::TakeOff { altitude_amsl_m } => {
                VecDeque::from([Command::Arm, Command::Takeoff { altitude_amsl_m }])
            }
        }
    }
}

/// The step at which a sequence stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceFailure {
    /// The command that did not succeed.
    pub command: Command,
    /// How it ended.
    pub outcome: CommandOutcome,
}

/// Why a sequence could not start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SequenceError {
    /// Another sequence is running.
    #[error("another sequence is running")]
    Busy,
    /// OFFBOARD needs a setpoint stream: set a setpoint first.
    #[error("no setpoint: set one before starting offboard")]
    NoSetpoint,
}

/// Something the mission state machine may want to react to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The first vehicle heartbeat.
    LinkEstablished,
    /// No vehicle heartbeat for longer than `link_timeout_s`.
    LinkLost {
        /// Time since the last heartbeat when the loss was declared (ns).
        silent_for: Nanos,
    },
    /// A heartbeat after a loss.
    LinkRegained {
        /// Time between the last heartbeat before and the first after (ns).
        outage: Nanos,
    },
    /// The armed flag changed (or was seen for the first time).
    ArmedChanged {
        /// Now armed.
        armed: bool,
    },
    /// The flight mode changed (or was seen for the first time).
    ModeChanged {
        /// Previous mode, `None` on the first heartbeat.
        from: Option<FlightMode>,
        /// New mode.
        to: FlightMode,
    },
    /// The first setpoint of a stream went out.
    SetpointStreamStarted,
    /// The planner's setpoint is older than `setpoint_stale_s`: holding.
    SetpointStale,
    /// A command ended.
    CommandFinished {
        /// Its ticket.
        ticket: CommandTicket,
        /// The command.
        command: Command,
        /// How it ended.
        outcome: CommandOutcome,
    },
    /// A sequence ended.
    SequenceFinished {
        /// Which one.
        sequence: Sequence,
        /// `Ok` when every step was accepted.
        result: Result<(), SequenceFailure>,
    },
}

/// What was received, sent, ignored or refused. `dropped()` sums every
/// reason a received byte or frame was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkCounters {
    /// Frames decoded and accepted for processing.
    pub frames_received: u64,
    /// Bytes outside any frame.
    pub garbage_bytes: u64,
    /// Frames cut short.
    pub truncated: u64,
    /// Frames with a wrong checksum.
    pub bad_crc: u64,
    /// Frames with unknown MAVLink 2 incompatibility flags.
    pub unsupported_flags: u64,
    /// Frames whose message id is not in the `common` dialect.
    pub unknown_messages: u64,
    /// Frames whose payload does not parse.
    pub malformed: u64,
    /// Frames from a system or component other than the target autopilot.
    pub foreign_source: u64,
    /// Frames addressed to another system or component.
    pub not_for_us: u64,
    /// Telemetry refused (non-finite, non-unit quaternion, unsupported
    /// frame).
    pub rejected_telemetry: u64,
    /// `COMMAND_ACK`s that match no command in flight.
    pub unexpected_acks: u64,
    /// Valid frames from the vehicle that this adapter does not use.
    pub ignored: u64,
    /// Heartbeats handed out for sending.
    pub heartbeats_sent: u64,
    /// Setpoints handed out for sending.
    pub setpoints_sent: u64,
    /// Setpoints refused (non-finite).
    pub setpoints_refused: u64,
    /// Command transmissions handed out, retries included.
    pub command_transmissions: u64,
}

impl LinkCounters {
    /// Every received frame or byte that was not used, whatever the reason.
    pub fn dropped(&self) -> u64 {
        self.garbage_bytes
            + self.truncated
            + self.bad_crc
            + self.unsupported_flags
            + self.unknown_messages
            + self.malformed
            + self.foreign_source
            + self.not_for_us
            + self.rejected_telemetry
            + self.unexpected_acks
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Queued,
    Sent { attempts: u8, deadline: Nanos },
    InProgress { attempts: u8, deadline: Nanos },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    ticket: CommandTicket,
    command: Command,
    phase: Phase,
}

#[derive(Debug, Clone, PartialEq)]
struct ActiveSequence {
    sequence: Sequence,
    remaining: VecDeque<Command>,
    current: CommandTicket,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct CurrentSetpoint {
    setpoint: Setpoint,
    updated_at: Nanos,
    stale_reported: bool,
}

/// The offboard protocol state machine (see the module doc).
#[derive(Debug, Clone)]
pub struct OffboardSession {
    config: Px4Config,
    timing: Timing,
    epoch: Option<Nanos>,
    last_now: Nanos,
    link: LinkStatus,
    last_heartbeat: Option<Nanos>,
    next_heartbeat_at: Option<Nanos>,
    setpoint: Option<CurrentSetpoint>,
    stream_started_at: Option<Nanos>,
    next_setpoint_at: Nanos,
    queue: VecDeque<Pending>,
    next_ticket: u64,
    sequence: Option<ActiveSequence>,
    tracker: StateTracker,
    counters: LinkCounters,
    events: VecDeque<Event>,
}

impl OffboardSession {
    /// A session with a validated configuration.
    pub fn new(config: Px4Config) -> Result<Self, ConfigError> {
        let timing = config.timing()?;
        Ok(OffboardSession {
            config,
            timing,
            epoch: None,
            last_now: Nanos::MIN,
            link: LinkStatus::Waiting,
            last_heartbeat: None,
            next_heartbeat_at: None,
            setpoint: None,
            stream_started_at: None,
            next_setpoint_at: 0,
            queue: VecDeque::new(),
            next_ticket: 0,
            sequence: None,
            tracker: StateTracker::default(),
            counters: LinkCounters::default(),
            events: VecDeque::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Px4Config {
        &self.config
    }

    fn clock(&mut self, now: Nanos) -> Nanos {
        let now = now.max(self.last_now);
        self.last_now = now;
        self.epoch.get_or_insert(now);
        now
    }

    // ----------------------------------------------------------------- input

    /// Decodes one received datagram and handles every frame in it.
    pub fn handle_datagram(&mut self, now: Nanos, bytes: &[u8]) {
        self.handle_decoded(now, decode(bytes));
    }

    /// Handles what a decoder found: counts every error, handles every frame
    /// (a serial line's [`StreamDecoder`](super::wire::StreamDecoder) output).
    pub fn handle_decoded(&mut self, now: Nanos, decoded: Decoded) {
        self.counters.garbage_bytes += decoded.garbage_bytes as u64;
        for error in decoded.errors {
            let counter = match error {
                FrameError::Truncated => &mut self.counters.truncated,
                FrameError::UnsupportedFlags { .. } => &mut self.counters.unsupported_flags,
                FrameError::BadCrc { .. } => &mut self.counters.bad_crc,
                FrameError::UnknownMessage { .. } => &mut self.counters.unknown_messages,
                FrameError::Malformed { .. } => &mut self.counters.malformed,
            };
            *counter += 1;
        }
        for frame in decoded.frames {
            self.handle_frame(now, frame.header, &frame.message);
        }
    }

    /// Handles one decoded message.
    pub fn handle_frame(&mut self, now: Nanos, header: MavHeader, message: &MavMessage) {
        let now = self.clock(now);
        let from_target = header.system_id == self.config.target_system_id
            && (self.config.target_component_id == 0
                || header.component_id == self.config.target_component_id);
        if !from_target {
            self.counters.foreign_source += 1;
            return;
        }
        let for_other_system = message
            .target_system_id()
            .is_some_and(|t| t != 0 && t != self.config.system_id);
        let for_other_component = message
            .target_component_id()
            .is_some_and(|t| t != 0 && t != self.config.component_id);
        if for_other_system || for_other_component {
            self.counters.not_for_us += 1;
            return;
        }
        self.counters.frames_received += 1;
        let accepted = match message {
            MavMessage::HEARTBEAT(heartbeat) => {
                self.on_heartbeat(now, heartbeat);
                Ok(())
            }
            MavMessage::COMMAND_ACK(ack) => {
                self.on_ack(now, ack);
                Ok(())
            }
            MavMessage::LOCAL_POSITION_NED(m) => self.tracker.on_local_position(m, now),
            MavMessage::ATTITUDE_QUATERNION(m) => self.tracker.on_attitude(m, now),
            MavMessage::ODOMETRY(m) => self.tracker.on_odometry(m, now),
            _ => {
                self.counters.ignored += 1;
                Ok(())
            }
        };
        if accepted.is_err() {
            self.counters.rejected_telemetry += 1;
        }
    }

    fn on_heartbeat(&mut self, now: Nanos, heartbeat: &HEARTBEAT_DATA) {
        match self.link {
            LinkStatus::Waiting => self.events.push_back(Event::LinkEstablished),
            LinkStatus::Lost => {
                let outage = self
                    .last_heartbeat
                    .map_or(0, |last| now.saturating_sub(last));
                self.events.push_back(Event::LinkRegained { outage });
            }
            LinkStatus::Up => {}
        }
        self.link = LinkStatus::Up;
        self.last_heartbeat = Some(now);
        let changes = self.tracker.on_heartbeat(heartbeat);
        if let Some(armed) = changes.armed {
            self.events.push_back(Event::ArmedChanged { armed });
        }
        if let Some((from, to)) = changes.mode {
            self.events.push_back(Event::ModeChanged { from, to });
        }
    }

    fn on_ack(&mut self, now: Nanos, ack: &COMMAND_ACK_DATA) {
        let Some(head) = self.queue.front_mut() else {
            self.counters.unexpected_acks += 1;
            return;
        };
        let attempts = match head.phase {
            Phase::Sent { attempts, .. } | Phase::InProgress { attempts, .. }
                if head.command.mav_cmd() == ack.command =>
            {
                attempts
            }
            _ => {
                self.counters.unexpected_acks += 1;
                return;
            }
        };
        match ack_meaning(ack.result) {
            AckMeaning::Final(outcome) => self.finish_head(outcome),
            AckMeaning::InProgress => {
                head.phase = Phase::InProgress {
                    attempts,
                    deadline: now.saturating_add(self.timing.in_progress_timeout),
                };
            }
        }
    }

    // -------------------------------------------------------------- controls

    /// Sets the setpoint to stream (already validated by its type).
    pub fn set_setpoint(&mut self, now: Nanos, setpoint: Setpoint) {
        let now = self.clock(now);
        self.setpoint = Some(CurrentSetpoint {
            setpoint,
            updated_at: now,
            stale_reported: false,
        });
    }

    /// Validates and sets a setpoint. On error nothing changes: the last
    /// valid setpoint keeps streaming, and the refusal is counted.
    pub fn update_setpoint(
        &mut self,
        now: Nanos,
        position_enu: Vector3<f64>,
        velocity_enu: Vector3<f64>,
        acceleration_enu: Vector3<f64>,
        yaw_rad: f64,
    ) -> Result<(), SetpointError> {
        match Setpoint::new(position_enu, velocity_enu, acceleration_enu, yaw_rad) {
            Ok(setpoint) => {
                self.set_setpoint(now, setpoint);
                Ok(())
            }
            Err(error) => {
                self.counters.setpoints_refused += 1;
                Err(error)
            }
        }
    }

    /// Stops the setpoint stream (PX4 leaves OFFBOARD by its own failsafe).
    pub fn stop_setpoints(&mut self) {
        self.setpoint = None;
        self.stream_started_at = None;
    }

    /// Queues a command; its end is reported as [`Event::CommandFinished`].
    pub fn send_command(&mut self, now: Nanos, command: Command) -> CommandTicket {
        self.clock(now);
        let ticket = CommandTicket(self.next_ticket);
        self.next_ticket += 1;
        self.queue.push_back(Pending {
            ticket,
            command,
            phase: Phase::Queued,
        });
        ticket
    }

    /// Starts a sequence; its end is reported as [`Event::SequenceFinished`]
    /// (each step also as [`Event::CommandFinished`]).
    pub fn start_sequence(&mut self, now: Nanos, sequence: Sequence) -> Result<(), SequenceError> {
        if self.sequence.is_some() {
            return Err(SequenceError::Busy);
        }
        if matches!(sequence, Sequence::StartOffboard(_)) && self.setpoint.is_none() {
            return Err(SequenceError::NoSetpoint);
        }
        let mut remaining = sequence.commands();
        let Some(first) = remaining.pop_front() else {
            return Ok(());
        };
        let current = self.send_command(now, first);
        self.sequence = Some(ActiveSequence {
            sequence,
            remaining,
            current,
        });
        Ok(())
    }

    /// Abandons every queued and in-flight command (each ends
    /// `Aborted(Cancelled)`) and the running sequence.
    pub fn cancel_commands(&mut self) {
        while !self.queue.is_empty() {
            self.finish_head(CommandOutcome::Aborted(AbortReason::Cancelled));
        }
    }

    // ---------------------------------------------------------------- output

    /// Advances timers and returns the messages to send now, in order.
    pub fn poll(&mut self, now: Nanos) -> Vec<MavMessage> {
        let now = self.clock(now);
        let mut out = Vec::new();
        self.check_link(now);
        self.poll_heartbeat(now, &mut out);
        self.poll_setpoint(now, &mut out);
        self.poll_commands(now, &mut out);
        out
    }

    /// The earliest time at which [`poll`](Self::poll) has something to do
    /// (absent new input).
    pub fn next_deadline(&self) -> Nanos {
        let mut deadline = self.next_heartbeat_at.unwrap_or(self.last_now);
        if self.setpoint.is_some() && self.link != LinkStatus::Waiting {
            deadline = deadline.min(self.next_setpoint_at);
        }
        if let (LinkStatus::Up, Some(last)) = (self.link, self.last_heartbeat) {
            deadline = deadline.min(last.saturating_add(self.timing.link_timeout + 1));
        }
        if let Some(head) = self.queue.front() {
            let at = match head.phase {
                Phase::Queued => self
                    .stream_started_at
                    .filter(|_| head.command.requests_offboard())
                    .map_or(self.last_now, |start| {
                        start.saturating_add(self.timing.offboard_warmup)
                    }),
                Phase::Sent { deadline, .. } | Phase::InProgress { deadline, .. } => deadline,
            };
            deadline = deadline.min(at);
        }
        deadline
    }

    /// Takes the events seen since the last call, oldest first.
    pub fn take_events(&mut self) -> Vec<Event> {
        self.events.drain(..).collect()
    }

    /// Whether events are waiting.
    pub fn has_events(&self) -> bool {
        !self.events.is_empty()
    }

    /// The vehicle state, once heartbeat, position and attitude have all
    /// been received.
    pub fn vehicle_state(&self) -> Option<VehicleState> {
        self.tracker.state()
    }

    /// The armed flag from the last vehicle heartbeat.
    pub fn armed(&self) -> Option<bool> {
        self.tracker.armed()
    }

    /// The flight mode from the last vehicle heartbeat.
    pub fn mode(&self) -> Option<FlightMode> {
        self.tracker.mode()
    }

    /// Whether the autopilot is heard.
    pub fn link_status(&self) -> LinkStatus {
        self.link
    }

    /// How long the current setpoint stream has run at `now`.
    pub fn stream_age(&self, now: Nanos) -> Option<Nanos> {
        self.stream_started_at
            .map(|start| now.max(self.last_now).saturating_sub(start))
    }

    /// The setpoint currently streamed (before any stale hold).
    pub fn setpoint(&self) -> Option<Setpoint> {
        self.setpoint.map(|current| current.setpoint)
    }

    /// Commands queued or in flight.
    pub fn pending_commands(&self) -> usize {
        self.queue.len()
    }

    /// The counters.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    // -------------------------------------------------------------- internal

    fn check_link(&mut self, now: Nanos) {
        if let (LinkStatus::Up, Some(last)) = (self.link, self.last_heartbeat) {
            let silent_for = now.saturating_sub(last);
            if silent_for > self.timing.link_timeout {
                self.link = LinkStatus::Lost;
                self.events.push_back(Event::LinkLost { silent_for });
            }
        }
    }

    fn poll_heartbeat(&mut self, now: Nanos, out: &mut Vec<MavMessage>) {
        let due = self.next_heartbeat_at.unwrap_or(now);
        if now < due {
            return;
        }
        out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
        self.counters.heartbeats_sent += 1;
        self.next_heartbeat_at = Some(next_tick(due, now, self.timing.heartbeat_period));
    }

    fn poll_setpoint(&mut self, now: Nanos, out: &mut Vec<MavMessage>) {
        if self.link == LinkStatus::Waiting {
            return;
        }
        let Some(current) = self.setpoint.as_mut() else {
            return;
        };
        if self.stream_started_at.is_some() && now < self.next_setpoint_at {
            return;
        }
        let stale = now.saturating_sub(current.updated_at) > self.timing.setpoint_stale;
        let setpoint = if stale {
            if !current.stale_reported {
                current.stale_reported = true;
                self.events.push_back(Event::SetpointStale);
            }
            current.setpoint.held()
        } else {
            current.setpoint
        };
        let time_boot_ms = (now.saturating_sub(self.epoch.unwrap_or(now)) / 1_000_000) as u32;
        out.push(setpoint.to_message(
            time_boot_ms,
            self.config.target_system_id,
            self.config.target_component_id,
        ));
        self.counters.setpoints_sent += 1;
        match self.stream_started_at {
            None => {
                self.stream_started_at = Some(now);
                self.next_setpoint_at = now.saturating_add(self.timing.setpoint_period);
                self.events.push_back(Event::SetpointStreamStarted);
            }
            Some(_) => {
                self.next_setpoint_at =
                    next_tick(self.next_setpoint_at, now, self.timing.setpoint_period);
            }
        }
    }

    fn stream_warm(&self, now: Nanos) -> Option<bool> {
        self.stream_started_at
            .map(|start| now.saturating_sub(start) >= self.timing.offboard_warmup)
    }

    fn poll_commands(&mut self, now: Nanos, out: &mut Vec<MavMessage>) {
        while let Some(head) = self.queue.front().copied() {
            let attempts = match head.phase {
                Phase::Queued => 0,
                Phase::Sent { attempts, deadline } if now >= deadline => {
                    if attempts > self.config.command_retries {
                        self.finish_head(CommandOutcome::Timeout { attempts });
                        continue;
                    }
                    attempts
                }
                Phase::InProgress { attempts, deadline } if now >= deadline => {
                    self.finish_head(CommandOutcome::Timeout { attempts });
                    continue;
                }
                Phase::Sent { .. } | Phase::InProgress { .. } => return,
            };
            if head.command.requests_offboard() {
                match self.stream_warm(now) {
                    None => {
                        self.finish_head(CommandOutcome::Aborted(AbortReason::NoSetpointStream));
                        continue;
                    }
                    Some(false) => return,
                    Some(true) => {}
                }
            }
            out.push(head.command.to_message(
                self.config.target_system_id,
                self.config.target_component_id,
                attempts,
            ));
            self.counters.command_transmissions += 1;
            if let Some(pending) = self.queue.front_mut() {
                pending.phase = Phase::Sent {
                    attempts: attempts + 1,
                    deadline: now.saturating_add(self.timing.ack_timeout),
                };
            }
            return;
        }
    }

    fn finish_head(&mut self, outcome: CommandOutcome) {
        let Some(done) = self.queue.pop_front() else {
            return;
        };
        self.events.push_back(Event::CommandFinished {
            ticket: done.ticket,
            command: done.command,
            outcome,
        });
        let Some(active) = self.sequence.as_mut() else {
            return;
        };
        if active.current != done.ticket {
            return;
        }
        let next = if outcome == CommandOutcome::Accepted {
            active.remaining.pop_front()
        } else {
            None
        };
        match next {
            Some(command) => {
                let ticket = CommandTicket(self.next_ticket);
                self.next_ticket += 1;
                // Jump the queue: a sequence's next step follows its previous
                // one directly.
                self.queue.push_front(Pending {
                    ticket,
                    command,
                    phase: Phase::Queued,
                });
                if let Some(active) = self.sequence.as_mut() {
                    active.current = ticket;
                }
            }
            None => {
                let sequence = active.sequence;
                let result = if outcome == CommandOutcome::Accepted {
                    Ok(())
                } else {
                    Err(SequenceFailure {
                        command: done.command,
                        outcome,
                    })
                };
                self.sequence = None;
                self.events
                    .push_back(Event::SequenceFinished { sequence, result });
            }
        }
    }
}

/// The next tick of a drift-free schedule: `due + period`, or `now + period`
/// when more than one period behind.
fn next_tick(due: Nanos, now: Nanos, period: Nanos) -> Nanos {
    let next = due.saturating_add(period);
    if next <= now {
        now.saturating_add(period)
    } else {
        next
    }
}

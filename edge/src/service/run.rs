//! The flight loop of the service: one thread that owns the [`Pilot`],
//! takes the inputs the zenoh callbacks hand it, ticks at 50 Hz, applies
//! setpoints and commands to the [`Px4Link`], sends grounding queries,
//! publishes the status and writes the recorder.
//!
//! **Why a dedicated thread and not a tokio interval.** A tick is
//! CPU-bound and occasionally long: the planner's L-BFGS solve, a LiDAR
//! insert with its ray casts, and the JPEG encoding of the grounding image
//! when a query goes out. On an async executor these would stall every
//! task sharing the worker; on their own thread they delay only the next
//! tick, which the loop detects (`tick_overruns`). One owner also means the
//! pilot needs no lock, and inputs and ticks are handled in one order. The
//! wait between ticks is `recv_timeout` on the input channel up to the
//! next deadline, so an input is handled as soon as it arrives and the tick
//! schedule stays drift-free.

use std::fs::File;
use std::io::BufWriter;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::KeyId;
use glam::DVec3;
use zenoh::Wait;

use super::config::{OnExit, Settings};
use super::mission::{parse_request, MissionAccepted, MissionRefusal};
use super::sensors::{camera_frame, lidar_input, pose_of, LatestEstimate, SensorInputError};
use super::status::{
    bump, link_word, LatencyWindow, ServiceCounters, ServiceStatus, VehicleSummary,
};
use super::zenoh_io::{Input, ReplyFailure, ZenohIo};
use crate::mission::Mode;
use crate::pilot::{Pilot, PilotCommand, PilotConfig, ReplyHandling, Tick};
use crate::px4::{
    monotonic_now, AutoSubMode, Command, CommandOutcome, Event, FlightMode, Px4Link, Sequence,
    Setpoint, StartOrder,
};
use crate::recorder::{LogLevel, Recorder, RecorderError};
use crate::replay::CoreStart;
use crate::time::{secs, Nanos};

/// The loop period: the planner's 50 Hz.
pub const TICK: Nanos = 20_000_000;

/// Log name of the service's own records.
const LOG_NAME: &str = "fly0_edge::service";

/// How the run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum ExitAction {
    /// The vehicle was not flying under our control: nothing to hand over.
    NotNeeded,
    /// PX4 accepted the exit command (position hold or landing).
    Accepted(OnExit),
    /// PX4 did not accept it in time; what happened instead.
    NotConfirmed(OnExit, String),
}

/// A mission and its pilot.
struct ActiveMission {
    id: u64,
    pilot: Pilot,
}

/// The query whose reply is awaited: its request id and capture stamp, for
/// the recorder (records are stamped with the capture they describe).
#[derive(Clone, Copy)]
struct Asked {
    request_id: u64,
    capture_stamp: Nanos,
}

/// The running service.
pub struct Service {
    uav: KeyId,
    on_exit: OnExit,
    pilot_config: PilotConfig,
    max_estimate_age: Nanos,
    max_estimate_age_s: f64,
    status_every: u64,
    exit_timeout: Duration,
    pose_period: Nanos,
    map_period: Nanos,
    link: Px4Link,
    io: ZenohIo,
    rx: Receiver<Input>,
    counters: Arc<ServiceCounters>,
    recorder: Option<Recorder<BufWriter<File>>>,
    mission: Option<ActiveMission>,
    next_mission_id: u64,
    estimate: LatestEstimate,
    asked: Option<Asked>,
    ticks: u64,
    next_pose_record: Nanos,
    next_map_record: Nanos,
    last_planned_at: Option<Nanos>,
    reply_to_decision: LatencyWindow,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("uav", &self.uav)
            .field("mission", &self.mission.as_ref().map(|m| m.id))
            .finish_non_exhaustive()
    }
}

impl Service {
    /// Assembles a service from its open parts.
    pub fn new(
        settings: &Settings,
        link: Px4Link,
        io: ZenohIo,
        rx: Receiver<Input>,
        counters: Arc<ServiceCounters>,
        recorder: Option<Recorder<BufWriter<File>>>,
    ) -> Self {
        let c = &settings.config;
        // Ticks per status publication: at least the configured rate.
        let status_every = (50.0 / c.timing.status_rate_hz).floor().clamp(1.0, 50.0) as u64;
        Service {
            uav: settings.uav.clone(),
            on_exit: c.on_exit,
            pilot_config: settings.pilot.clone(),
            max_estimate_age: secs(c.sensors.max_estimate_age_s),
            max_estimate_age_s: c.sensors.max_estimate_age_s,
            status_every,
            exit_timeout: Duration::from_secs_f64(c.timing.exit_timeout_s),
            pose_period: secs(c.recorder.pose_period_s),
            map_period: secs(c.recorder.map_period_s),
            link,
            io,
            rx,
            counters,
            recorder,
            mission: None,
            next_mission_id: 1,
            estimate: LatestEstimate::default(),
            asked: None,
            ticks: 0,
            next_pose_record: 0,
            next_map_record: 0,
            last_planned_at: None,
            reply_to_decision: LatencyWindow::default(),
        }
    }

    /// Starts a mission for `instruction` (the launch instruction, or a
    /// request on the mission key). Refused while another one flies.
    pub fn start_mission(&mut self, instruction: &str) -> Result<MissionAccepted, MissionRefusal> {
        if let Some(m) = &self.mission {
            let mode = m.pilot.mode();
            if !(mode == Mode::Idle || mode.is_terminal()) {
                return Err(MissionRefusal::Busy {
                    mission_id: m.id,
                    mode: format!("{mode:?}"),
                });
            }
        }
        let pilot = Pilot::new(instruction, self.uav.clone(), self.pilot_config.clone())
            .map_err(|e| MissionRefusal::Instruction(e.to_string()))?;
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
        self.record_log(
            LogLevel::Info,
            &format!("mission {id} started: {instruction:?} → {clauses:?}"),
        );
        bump(&self.counters.missions_started);
        let start = CoreStart {
            mission_id: id,
            instruction: instruction.to_owned(),
            config: pilot.config().core.clone(),
        };
        self.record(|r| r.core_start(monotonic_now(), &start));
        self.mission = Some(ActiveMission { id, pilot });
        self.asked = None;
        self.last_planned_at = None;
        Ok(MissionAccepted {
            mission_id: id,
            clauses,
        })
    }

    /// Runs until [`Input::Shutdown`], then performs the exit action.
    pub fn run(mut self) -> ExitAction {
        let mut next_tick = monotonic_now() + TICK;
        loop {
            let now = monotonic_now();
            if now >= next_tick {
                self.tick(now);
                next_tick += TICK;
                let after = monotonic_now();
                if next_tick <= after {
                    // Behind by a whole period: skip the missed ticks rather
                    // than run them back to back with stale inputs.
                    bump(&self.counters.tick_overruns);
                    next_tick = after + TICK;
                }
                continue;
            }
            let wait = Duration::from_nanos(u64::try_from(next_tick - now).unwrap_or(0));
            match self.rx.recv_timeout(wait) {
                Ok(Input::Shutdown) => break,
                Ok(input) => {
                    self.io.inbox().taken(&input);
                    self.handle(input);
                }
                Err(RecvTimeoutError::Timeout) => {}
                // The inbox holds a sender as long as the service lives;
                // this only happens if every sender is gone: stop cleanly.
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        self.shutdown()
    }

    fn handle(&mut self, input: Input) {
        match input {
            Input::Camera(message, received) => self.on_camera(*message, received),
            Input::Lidar(message, received) => {
                let fallback = self.estimate.at(received, self.max_estimate_age);
                match lidar_input(message, received, fallback, self.max_estimate_age_s) {
                    Ok(scan) => {
                        if let Some(m) = &mut self.mission {
                            if let Err(error) = m.pilot.on_lidar(
                                &scan.points_in_lidar,
                                &scan.world_from_body,
                                scan.stamp,
                            ) {
                                tracing::debug!(%error, "scan refused by the pilot (counted)");
                            }
                        }
                    }
                    Err(error) => self.sensor_refused("LiDAR", &error),
                }
            }
            Input::Vio(message, received) => match pose_of(&message.world_from_body) {
                Ok(pose) => self.estimate.offer(received, pose),
                Err(error) => self.sensor_refused("VIO", &error),
            },
            Input::Reply {
                request_id,
                result,
                received,
            } => self.on_reply(request_id, result, received),
            Input::Mission(query) => self.on_mission(&query),
            Input::Shutdown => {}
        }
    }

    fn on_camera(&mut self, message: fly0_proto::sensors::CameraMessage, received: Nanos) {
        let fallback = self.estimate.at(received, self.max_estimate_age);
        let frame = match camera_frame(message, received, fallback, self.max_estimate_age_s) {
            Ok(frame) => frame,
            Err(error) => return self.sensor_refused("camera", &error),
        };
        if let Some(m) = &mut self.mission {
            if let Err(error) = m.pilot.on_camera(frame) {
                tracing::debug!(%error, "frame refused by the pilot (counted)");
            }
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
        request_id: u64,
        result: Result<GroundingReply, ReplyFailure>,
        received: Nanos,
    ) {
        let reply = match result {
            Ok(reply) => reply,
            Err(failure) => {
                if !matches!(failure, ReplyFailure::Malformed(_)) {
                    bump(&self.counters.reply_errors);
                }
                match &failure {
                    ReplyFailure::Timeout => {
                        tracing::debug!(request_id, "grounding query timed out in zenoh");
                    }
                    other => tracing::warn!(request_id, failure = ?other, "grounding query failed"),
                }
                // With no reply coming, the next query need not wait for
                // this one's deadline (a timeout is past it already).
                if matches!(failure, ReplyFailure::Unanswered | ReplyFailure::Error(_)) {
                    if let Some(m) = &mut self.mission {
                        m.pilot.on_query_unanswered(monotonic_now(), request_id);
                    }
                }
                return;
            }
        };
        bump(&self.counters.replies_received);
        let Some(m) = &mut self.mission else {
            tracing::debug!(request_id, "reply with no mission: discarded");
            return;
        };
        let now = monotonic_now();
        let handling = m.pilot.on_reply(now, &reply);
        if matches!(handling, ReplyHandling::Applied(_)) {
            self.reply_to_decision.push(monotonic_now() - received);
        }
        let core_input = m.pilot.take_core_input();
        let stamp = match self.asked {
            Some(a) if a.request_id == reply.request_id => a.capture_stamp,
            _ => now,
        };
        match handling {
            ReplyHandling::Applied(report) => {
                tracing::info!(
                    request_id,
                    outcome = report.outcome.kind(),
                    attempts = reply.attempts,
                    model_us = reply.timings.model_us,
                    "grounding applied"
                );
                if let Outcome::Grounded {
                    grounding, second, ..
                } = &reply.outcome
                {
                    let g = *grounding;
                    let s = *second;
                    self.record(|r| r.grounding(stamp, &g, s.as_ref()));
                }
                self.record(|r| r.outcome(stamp, &report));
                if let Some(input) = core_input {
                    self.record(|r| r.core_input(now, &input));
                }
            }
            ReplyHandling::Discarded(reason) => {
                tracing::info!(request_id, ?reason, "grounding reply discarded");
                self.record_log(
                    LogLevel::Warning,
                    &format!("reply {request_id} discarded: {reason:?}"),
                );
            }
        }
    }

    fn on_mission(&mut self, query: &zenoh::query::Query) {
        let payload = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let result = parse_request(&payload).and_then(|text| self.start_mission(&text));
        let sent = match &result {
            Ok(accepted) => query
                .reply(query.key_expr().clone(), accepted.to_json())
                .wait(),
            Err(refusal) => {
                bump(&self.counters.missions_refused);
                tracing::warn!(error = refusal.kind(), %refusal, "mission request refused");
                self.record_log(LogLevel::Warning, &format!("mission refused: {refusal}"));
                query.reply_err(refusal.to_json()).wait()
            }
        };
        if let Err(error) = sent {
            tracing::warn!(%error, "cannot answer the mission request");
        }
    }

    fn tick(&mut self, now: Nanos) {
        self.ticks += 1;
        let vehicle = self.link.vehicle_state();
        if let Some(v) = &vehicle {
            self.estimate.offer(v.stamp, v.world_from_body);
        }
        self.drain_link_events();
        let link_status = self.link.link_status();
        if let Some(m) = &mut self.mission {
            let tick = m.pilot.tick(now, vehicle.as_ref(), link_status);
            self.apply(&tick);
            if let Some(query) = &tick.query {
                self.send_query(query);
            }
            self.record_tick(now, &tick);
        }
        if let Some(v) = &vehicle {
            if now >= self.next_pose_record {
                self.next_pose_record = now + self.pose_period;
                let pose = v.world_from_body;
                self.record(|r| r.pose(now, &pose));
            }
        }
        if self.ticks % self.status_every == 0 {
            self.publish_status(now, vehicle.as_ref());
        }
    }

    fn apply(&mut self, tick: &Tick) {
        match tick.setpoint {
            Some(setpoint) => self.link.set_setpoint(setpoint),
            None => self.link.stop_setpoints(),
        }
        for command in &tick.commands {
            match command {
                PilotCommand::StartOffboard => {
                    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
                    match self.link.start_sequence(start) {
                        Ok(()) => tracing::info!("asking PX4 for OFFBOARD, then arming"),
                        Err(error) => {
                            tracing::warn!(%error, "offboard start refused");
                            if let Some(m) = &mut self.mission {
                                m.pilot.on_start_refused(monotonic_now());
                            }
                        }
                    }
                }
                PilotCommand::Land => {
                    tracing::info!("handing over to PX4's landing");
                    self.link.send_command(Command::Land);
                }
            }
        }
    }

    fn send_query(&mut self, query: &GroundingQuery) {
        let wait_ms = u64::from(self.pilot_config.query_budget_ms)
            + u64::from(self.pilot_config.link_allowance_ms);
        let stamp = query.capture_stamp_nanos();
        match self.io.ask(query, Duration::from_millis(wait_ms)) {
            Ok(()) => {
                bump(&self.counters.queries_sent);
                tracing::debug!(
                    request_id = query.request_id(),
                    clause = query.clause(),
                    jpeg_bytes = query.jpeg().len(),
                    "grounding query sent"
                );
                self.asked = Some(Asked {
                    request_id: query.request_id(),
                    capture_stamp: stamp,
                });
                let jpeg = query.jpeg().to_vec();
                self.record(|r| r.grounding_image(stamp, &jpeg));
            }
            Err(error) => {
                // The pilot's deadline turns this into a missed update.
                if bump(&self.counters.query_send_failed) == 0 {
                    tracing::warn!(%error, "grounding query not sent");
                } else {
                    tracing::debug!(%error, "grounding query not sent");
                }
            }
        }
    }

    fn drain_link_events(&mut self) {
        while let Some(event) = self.link.next_event(Duration::ZERO) {
            match event {
                Event::LinkLost { .. } | Event::SequenceFinished { result: Err(_), .. } => {
                    tracing::warn!(?event, "PX4 link");
                    self.record_log(LogLevel::Warning, &format!("PX4: {event:?}"));
                    if let Event::SequenceFinished {
                        sequence: Sequence::StartOffboard(_),
                        ..
                    } = event
                    {
                        if let Some(m) = &mut self.mission {
                            m.pilot.on_start_refused(monotonic_now());
                        }
                    }
                }
                Event::SetpointStale => tracing::debug!(?event, "PX4 link"),
                _ => {
                    tracing::info!(?event, "PX4 link");
                    self.record_log(LogLevel::Info, &format!("PX4: {event:?}"));
                }
            }
        }
    }

    fn publish_status(&self, now: Nanos, vehicle: Option<&crate::px4::VehicleState>) {
        let status = ServiceStatus {
            uav: self.uav.as_str().to_owned(),
            stamp_nanos: now,
            mission_id: self.mission.as_ref().map(|m| m.id),
            pilot: self.mission.as_ref().map(|m| m.pilot.status(now)),
            vehicle: vehicle.map(VehicleSummary::from),
            link: link_word(self.link.link_status()).to_owned(),
            counters: self.counters.snapshot(),
            reply_to_decision: self.reply_to_decision.summary(),
        };
        let json = match serde_json::to_vec(&status) {
            Ok(json) => json,
            Err(error) => {
                tracing::warn!(%error, "status not serialisable");
                return;
            }
        };
        if let Err(error) = self.io.publish_status(json) {
            if bump(&self.counters.status_failed) == 0 {
                tracing::warn!(%error, "status not published");
            }
        }
    }

    fn record_tick(&mut self, now: Nanos, tick: &Tick) {
        if self.recorder.is_none() {
            return;
        }
        if let Some(transition) = tick.mission.as_ref().and_then(|o| o.transition) {
            self.record(|r| r.transition(&transition));
        }
        let Some(m) = &self.mission else { return };
        let trajectory = m.pilot.planner().active().and_then(|trajectory| {
            if self.last_planned_at == Some(trajectory.planned_at()) {
                return None;
            }
            // Sampled every 0.1 s: enough for a line in Foxglove.
            let (start, end) = (trajectory.start(), trajectory.end());
            let points: Vec<DVec3> = (0..2000)
                .map(|i| start + i * 100_000_000)
                .take_while(|t| *t <= end)
                .map(|t| trajectory.sample(t).position)
                .collect();
            Some((trajectory.planned_at(), points))
        });
        let map = (now >= self.next_map_record).then(|| {
            let map = m.pilot.map();
            map.occupied_voxels()
                .map(|v| map.voxel_center(v))
                .collect::<Vec<DVec3>>()
        });
        if let Some((planned_at, points)) = trajectory {
            self.last_planned_at = Some(planned_at);
            self.record(|r| r.trajectory(now, &points));
        }
        if let Some(points) = map {
            self.next_map_record = now + self.map_period;
            self.record(|r| r.map(now, points));
        }
    }

    /// Writes one record; the first failure closes the recorder (logged
    /// once), the flight goes on without it.
    fn record(
        &mut self,
        write: impl FnOnce(&mut Recorder<BufWriter<File>>) -> Result<(), RecorderError>,
    ) {
        let Some(recorder) = self.recorder.as_mut() else {
            return;
        };
        if let Err(error) = write(recorder) {
            bump(&self.counters.recorder_failed);
            if matches!(error, RecorderError::NegativeStamp(_)) {
                tracing::debug!(%error, "record refused");
                return;
            }
            tracing::error!(%error, "flight recorder failed; flying on without it");
            self.recorder = None;
        }
    }

    fn record_log(&mut self, level: LogLevel, message: &str) {
        let now = monotonic_now();
        self.record(|r| r.log(now, level, LOG_NAME, message));
    }

    /// The exit action, then everything closed.
    fn shutdown(mut self) -> ExitAction {
        tracing::info!(on_exit = ?self.on_exit, "shutting down");
        let action = self.exit_action();
        match &action {
            ExitAction::NotConfirmed(what, why) => {
                tracing::error!(on_exit = ?what, %why, "exit action not confirmed by PX4");
            }
            other => tracing::info!(action = ?other, "exit action"),
        }
        self.record_log(LogLevel::Info, &format!("shutdown: {action:?}"));
        self.link.stop_setpoints();
        if let Some(recorder) = self.recorder.take() {
            match recorder.finish() {
                Ok(_) => tracing::info!("flight recorder closed"),
                Err(error) => tracing::error!(%error, "flight recorder not finished cleanly"),
            }
        }
        self.publish_status(monotonic_now(), self.link.vehicle_state().as_ref());
        let Service { link, io, .. } = self;
        link.close();
        io.close();
        action
    }

    /// Hover or land, but only if the vehicle flies under our setpoints
    /// (armed in OFFBOARD): a vehicle already in PX4's landing, RTL or hold
    /// keeps what it is doing.
    fn exit_action(&mut self) -> ExitAction {
        let Some(vehicle) = self.link.vehicle_state() else {
            return ExitAction::NotNeeded;
        };
        if !(vehicle.armed && vehicle.mode == FlightMode::Offboard) {
            return ExitAction::NotNeeded;
        }
        let command = match self.on_exit {
            OnExit::Hover => {
                // Keep streaming a hold at the current position until PX4
                // has switched, so nothing moves during the hand-over.
                if let Ok(hold) =
                    Setpoint::hold(vehicle.position_enu, vehicle.world_from_body.yaw_rad())
                {
                    self.link.set_setpoint(hold);
                }
                Command::SetMode(FlightMode::Auto(AutoSubMode::Loiter))
            }
            OnExit::Land => Command::Land,
        };
        let ticket = self.link.send_command(command);
        let deadline = std::time::Instant::now() + self.exit_timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return ExitAction::NotConfirmed(self.on_exit, "no acknowledgement in time".into());
            }
            match self.link.next_event(left) {
                Some(Event::CommandFinished {
                    ticket: t, outcome, ..
                }) if t == ticket => {
                    return match outcome {
                        CommandOutcome::Accepted => ExitAction::Accepted(self.on_exit),
                        other => ExitAction::NotConfirmed(self.on_exit, format!("{other:?}")),
                    };
                }
                Some(_) | None => {}
            }
        }
    }
}

//! The flight loop: the interface core, the mission state machine, the
//! semantic scheduler, the occupancy map and the planner strung together
//! into one sans-I/O component that the `fly0-edge` service and the
//! simulator's lock-step runner both drive.
//!
//! ```text
//!  on_lidar(scan) ─▶ map (10 Hz)
//!  on_camera(frame) ─▶ latest capture
//!  tick(now, vehicle) ── 50 Hz ──▶ deadline check ─▶ mission step ─▶ planner step
//!        │                                   └─▶ commands (start offboard, land)
//!        └─▶ query (capture kept as pending) ──▶ cloud ──▶ on_reply(now, reply)
//!                                                          └─▶ lift with the pending capture
//! ```
//!
//! # Rules
//!
//! * At most one query is outstanding. Its capture (depth, intrinsics,
//!   pose at `t_s`) is kept until the reply or the edge's own deadline
//!   (`query_budget_ms + link_allowance_ms` after sending); the reply is
//!   lifted with that capture, never with the newest frame.
//! * A reply that does not match the outstanding request (unknown id, the
//!   clause it was asked for has ended, or it came after the deadline) is
//!   discarded with a [`DiscardReason`] and counted.
//! * The mission sees each reply as one [`SemanticEvent`] on the next tick,
//!   a missed deadline as [`SemanticEvent::DeadlineMissed`].
//! * Until the vehicle is armed in OFFBOARD the pilot streams a hold
//!   setpoint at the vehicle's position and asks once for the offboard
//!   start; a `Land` request is handed to PX4's own landing and the stream
//!   stops. PX4 disarms on touch-down, which is how landing is detected.
//! * Time is an input: nothing here reads a clock.

mod capture;
mod config;
mod status;
#[cfg(test)]
mod tests;

pub use capture::{encode_jpeg, CameraFrame, CaptureError, StoredCapture};
pub use config::PilotConfig;
pub use status::{PilotCounters, PilotStatus};

use crate::geometry::Componentwise;
use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::keys::KeyId;
use fly0_proto::ConfigError;
use nalgebra::Vector3;
use thiserror::Error;

use crate::clause::{ClauseError, Instruction};
use crate::geometry::Pose;
use crate::interface::{InterfaceCore, UpdateReport};
use crate::mission::{
    AnchorInput, Mission, Mode, SemanticEvent, StepInput, StepOutput, TrajectoryRequest,
};
use crate::occupancy::{OccupancyMap, RecenterError, ScanError, ScanReport};
use crate::planner::{PlanError, PlanOutcome, Planner, VehicleState as PlanState};
use crate::projection::Projected;
use crate::px4::{FlightMode, LinkStatus, Setpoint, VehicleState};
use crate::replay::{CoreInput, Taped};
use crate::schedule::{ScheduleInputs, SemanticScheduler};
use crate::time::{secs, to_secs, Nanos};

/// Why a pilot could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PilotError {
    /// The instruction does not parse into clauses.
    #[error("instruction: {0}")]
    Instruction(#[from] ClauseError),
    /// The configuration cannot work; the field is named as in the
    /// service's file (`core.mission.hold_s`, `planner.horizon_m`).
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Why a LiDAR scan was not inserted (the map is unchanged).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MapInputError {
    /// The map window could not follow the UAV (non-finite pose).
    #[error(transparent)]
    Recenter(#[from] RecenterError),
    /// The scan itself was refused.
    #[error(transparent)]
    Scan(#[from] ScanError),
}

/// What the pilot asks of the autopilot beyond the setpoint stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum PilotCommand {
    /// Enter OFFBOARD and arm (the setpoint stream is already live).
    StartOffboard,
    /// Land where the vehicle is (PX4 AUTO.LAND).
    Land,
}

/// Why a reply was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum DiscardReason {
    /// No query is outstanding (its clause ended, or it already timed out).
    NotPending {
        /// The reply's request id.
        request_id: u64,
    },
    /// Another query is outstanding.
    WrongRequest {
        /// The outstanding request id.
        expected: u64,
        /// The reply's request id.
        got: u64,
    },
    /// The reply came after the edge's deadline for it.
    Late {
        /// The request id.
        request_id: u64,
        /// How late (ns).
        by_nanos: Nanos,
    },
}

/// What became of a reply.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplyHandling {
    /// Lifted with its capture and applied to the anchor memory.
    Applied(Box<UpdateReport>),
    /// Discarded, and why.
    Discarded(DiscardReason),
}

/// One tick's outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// The setpoint to stream; `None` stops the stream.
    pub setpoint: Option<Setpoint>,
    /// Commands to send now.
    pub commands: Vec<PilotCommand>,
    /// A grounding query to send now.
    pub query: Option<GroundingQuery>,
    /// The mission step (absent before the first vehicle state, or when the
    /// step was refused as bad input).
    pub mission: Option<StepOutput>,
    /// The planner step, when one ran.
    pub plan: Option<PlanOutcome>,
    /// The outstanding query timed out in this tick (its request id).
    pub deadline_missed: Option<u64>,
}

impl Tick {
    fn empty() -> Self {
        Tick {
            setpoint: None,
            commands: Vec::new(),
            query: None,
            mission: None,
            plan: None,
            deadline_missed: None,
        }
    }
}

/// A query on its way: the capture it was made from and when to give up.
#[derive(Debug, Clone)]
struct Pending {
    request_id: u64,
    capture: StoredCapture,
    give_up_at: Nanos,
}

/// Wait before asking PX4 again for the start sequence it refused (s).
pub const START_RETRY_S: f64 = 2.0;

/// The flight loop of one mission.
#[derive(Debug)]
pub struct Pilot {
    config: PilotConfig,
    uav: KeyId,
    instruction: String,
    core: InterfaceCore,
    mission: Mission,
    scheduler: SemanticScheduler,
    planner: Planner,
    map: OccupancyMap,
    latest: Option<StoredCapture>,
    pending: Option<Pending>,
    next_request_id: u64,
    event: Option<SemanticEvent>,
    regrounding: bool,
    high_depth_uncertainty: bool,
    map_updated: bool,
    last_output: Option<StepOutput>,
    position: Option<Vector3<f64>>,
    offboard_requested: bool,
    offboard_retry_at: Option<Nanos>,
    land_sent: bool,
    was_armed: bool,
    last_outcome: Option<(String, String)>,
    clause_reset_unrecorded: bool,
    last_core_input: Option<CoreInput>,
    counters: PilotCounters,
}

impl Pilot {
    /// A pilot for `instruction`, flown by UAV `uav`.
    pub fn new(instruction: &str, uav: KeyId, config: PilotConfig) -> Result<Pilot, PilotError> {
        config.validate()?;
        let core = InterfaceCore::new(&config.core).map_err(|e| e.within("core"))?;
        let planner = Planner::new(config.planner.clone()).map_err(|e| e.within("planner"))?;
        let parsed = Instruction::parse(instruction)?;
        let mission = Mission::new(parsed, config.core.mission.clone())
            .map_err(|e| e.within("core.mission"))?;
        let scheduler = SemanticScheduler::new(config.core.schedule.clone())
            .map_err(|e| e.within("core.schedule"))?;
        let map = OccupancyMap::new(config.core.occupancy.clone())
            .map_err(|e| e.within("core.occupancy"))?;
        Ok(Pilot {
            uav,
            instruction: instruction.to_owned(),
            core,
            mission,
            scheduler,
            planner,
            map,
            latest: None,
            pending: None,
            next_request_id: 1,
            event: None,
            regrounding: true,
            high_depth_uncertainty: false,
            map_updated: false,
            last_output: None,
            position: None,
            offboard_requested: false,
            offboard_retry_at: None,
            land_sent: false,
            was_armed: false,
            last_outcome: None,
            clause_reset_unrecorded: false,
            last_core_input: None,
            counters: PilotCounters::default(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PilotConfig {
        &self.config
    }

    /// The mission state machine.
    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// The interface core (anchor memory).
    pub fn core(&self) -> &InterfaceCore {
        &self.core
    }

    /// The occupancy map.
    pub fn map(&self) -> &OccupancyMap {
        &self.map
    }

    /// The planner.
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// Counters since construction.
    pub fn counters(&self) -> PilotCounters {
        self.counters
    }

    /// The mode after the last tick.
    pub fn mode(&self) -> Mode {
        self.mission.mode()
    }

    /// True once the mission can change no more.
    pub fn is_finished(&self) -> bool {
        self.mission.mode().is_terminal()
    }

    /// Everything the last applied reply's update read and decided, for the
    /// flight recorder (taken once; the replay needs every one of them).
    pub fn take_core_input(&mut self) -> Option<CoreInput> {
        self.last_core_input.take()
    }

    /// The outstanding query's request id.
    pub fn pending_request(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.request_id)
    }

    /// Inserts a LiDAR scan taken at `stamp` from the body pose the edge
    /// believed then. The map window follows the UAV.
    pub fn on_lidar(
        &mut self,
        points_in_lidar: &[Vector3<f32>],
        world_from_body: &Pose,
        stamp: Nanos,
    ) -> Result<ScanReport, MapInputError> {
        let world_from_lidar = world_from_body.compose(&self.config.body_from_lidar);
        if let Err(error) = self.map.recenter(world_from_body.translation()) {
            self.counters.scans_refused += 1;
            return Err(error.into());
        }
        match self
            .map
            .insert_scan(points_in_lidar, &world_from_lidar, stamp)
        {
            Ok(report) => {
                self.counters.scans += 1;
                self.map_updated = true;
                Ok(report)
            }
            Err(error) => {
                self.counters.scans_refused += 1;
                Err(error.into())
            }
        }
    }

    /// Keeps a camera frame as the latest capture. A refused frame leaves
    /// the previous capture in place.
    pub fn on_camera(&mut self, frame: CameraFrame) -> Result<(), CaptureError> {
        if let Some(held) = &self.latest {
            if frame.stamp < held.stamp() {
                self.counters.frames_refused += 1;
                return Err(CaptureError::OutOfOrder {
                    stamp: frame.stamp,
                    held: held.stamp(),
                });
            }
        }
        match StoredCapture::new(frame, self.config.body_from_camera) {
            Ok(capture) => {
                self.counters.frames += 1;
                self.latest = Some(capture);
                Ok(())
            }
            Err(error) => {
                self.counters.frames_refused += 1;
                Err(error)
            }
        }
    }

    /// Whether the next tick at `now` would send a query if it had a fresh
    /// frame: lets a simulator render on demand instead of at a fixed rate.
    pub fn capture_wanted(&self, now: Nanos) -> bool {
        let wanted = self
            .last_output
            .as_ref()
            .is_some_and(|out| out.grounding_wanted);
        wanted && self.pending.is_none() && self.scheduler.due(now, &self.schedule_inputs())
    }

    /// Applies a grounding reply received at `now`.
    pub fn on_reply(&mut self, now: Nanos, reply: &GroundingReply) -> ReplyHandling {
        let discard = match &self.pending {
            None => Some(DiscardReason::NotPending {
                request_id: reply.request_id,
            }),
            Some(p) if p.request_id != reply.request_id => Some(DiscardReason::WrongRequest {
                expected: p.request_id,
                got: reply.request_id,
            }),
            Some(p) if now > p.give_up_at => Some(DiscardReason::Late {
                request_id: p.request_id,
                by_nanos: now - p.give_up_at,
            }),
            Some(_) => None,
        };
        if let Some(reason) = discard {
            self.counters.replies_discarded += 1;
            if matches!(reason, DiscardReason::Late { .. }) {
                self.time_out(now);
            }
            return ReplyHandling::Discarded(reason);
        }
        let Some(pending) = self.pending.take() else {
            // Unreachable: `discard` is `None` only with a pending query.
            return ReplyHandling::Discarded(DiscardReason::NotPending {
                request_id: reply.request_id,
            });
        };
        self.finish_query(now);
        self.counters.replies += 1;
        let capture = pending.capture.as_capture();
        let map = Taped::new(&self.map);
        let report = self.core.process(&reply.outcome, &capture, &map);
        self.last_core_input = Some(CoreInput::record(
            reply,
            std::mem::take(&mut self.clause_reset_unrecorded),
            &capture,
            map.into_tape(),
            &report,
        ));
        if let Some(Projected::Unobserved(goal)) = report.goal {
            self.counters.goals_unobserved += 1;
            tracing::debug!(?goal, "target beyond the map's evidence: flown towards");
        }
        self.event = Some(report.outcome.semantic_event());
        self.regrounding |= report.regrounding_requested;
        let tau = self.config.core.lift.tau_sigma_m;
        self.high_depth_uncertainty = report
            .lifted
            .iter()
            .any(|l| l.stats.variance_m2 > tau * tau);
        self.last_outcome = Some((report.outcome.kind().to_owned(), outcome_detail(&report)));
        ReplyHandling::Applied(Box::new(report))
    }

    /// PX4 refused the start sequence (OFFBOARD or arming denied, or not
    /// acknowledged) at `now`: it is asked again [`START_RETRY_S`] later,
    /// while the mission still waits for the vehicle. PX4 denies OFFBOARD
    /// until it has seen a setpoint stream for a while, and a busy
    /// autopilot may take longer than the link's wait.
    pub fn on_start_refused(&mut self, now: Nanos) {
        self.counters.start_refusals += 1;
        self.offboard_requested = false;
        self.offboard_retry_at = Some(now + secs(START_RETRY_S));
    }

    /// The outstanding query `request_id` ended at `now` with no reply (the
    /// replica serving it went away, or zenoh answered an error): it counts
    /// as missed at once instead of at its deadline, so the next query can go
    /// out now. False, and nothing changes, when it is not the pending one.
    pub fn on_query_unanswered(&mut self, now: Nanos, request_id: u64) -> bool {
        if self.pending_request() != Some(request_id) {
            return false;
        }
        self.counters.queries_unanswered += 1;
        self.time_out(now);
        true
    }

    /// One cycle of the flight loop at `now` with the autopilot's latest
    /// state (`None` before its first telemetry).
    pub fn tick(&mut self, now: Nanos, vehicle: Option<&VehicleState>, link: LinkStatus) -> Tick {
        let mut tick = Tick::empty();
        if let Some(p) = &self.pending {
            if now > p.give_up_at {
                tick.deadline_missed = Some(p.request_id);
                self.time_out(now);
            }
        }
        let Some(vehicle) = vehicle else {
            return tick;
        };
        self.was_armed |= vehicle.armed;
        self.position = Some(vehicle.position_enu);
        let step = StepInput {
            now,
            position: vehicle.position_enu,
            anchor: self.core.anchor().map(|a| AnchorInput {
                goal: a.position,
                stamp: a.refreshed_at,
            }),
            event: self.event.take(),
            vehicle_ready: vehicle.armed && vehicle.mode == FlightMode::Offboard,
            vehicle_link_ok: link != LinkStatus::Lost,
            landed: self.was_armed && !vehicle.armed,
        };
        let out = match self.mission.step(&step) {
            Ok(out) => out,
            Err(error) => {
                self.counters.steps_refused += 1;
                tracing::warn!(%error, "mission step refused; keeping the previous request");
                tick.setpoint = self.planner.setpoint(now).and_then(|s| to_px4(&s).ok());
                return tick;
            }
        };
        self.on_clause_change(&out);
        self.regrounding |= out.refresh_requested;
        self.drive(now, vehicle, &out, &mut tick);
        if out.grounding_wanted {
            tick.query = self.maybe_query(now);
        }
        self.last_output = Some(out);
        tick.mission = Some(out);
        tick
    }

    /// A snapshot for status publication.
    pub fn status(&self, now: Nanos) -> PilotStatus {
        let clauses = self.mission.clauses();
        let anchor = self.core.anchor();
        PilotStatus {
            stamp_nanos: now,
            instruction: self.instruction.clone(),
            mode: self.mission.mode(),
            clause_index: clauses.index(),
            clause_count: clauses.clauses().len(),
            clause: clauses.active().map(|c| c.text.clone()),
            anchor_m: anchor.map(|a| a.position.to_array()),
            anchor_age_s: anchor.map(|a| to_secs(a.age(now))),
            last_outcome: self.last_outcome.as_ref().map(|(kind, _)| kind.clone()),
            last_detail: self.last_outcome.as_ref().map(|(_, detail)| detail.clone()),
            pending_request: self.pending_request(),
            counters: self.counters,
        }
    }

    fn on_clause_change(&mut self, out: &StepOutput) {
        let previous = self.last_output.as_ref().map_or(0, |o| o.clause_index);
        if out.clause_index == previous {
            return;
        }
        self.core.reset_clause();
        self.clause_reset_unrecorded = true;
        self.regrounding = true;
        self.high_depth_uncertainty = false;
        if self.pending.take().is_some() {
            // The reply would belong to the finished clause; it will be
            // discarded as not pending. The scheduler is free again.
            self.finish_query(out.transition.map_or(0, |t| t.at));
        }
    }

    /// Setpoint and commands for the mission's request.
    fn drive(&mut self, now: Nanos, vehicle: &VehicleState, out: &StepOutput, tick: &mut Tick) {
        let hold_here = || Setpoint::hold(vehicle.position_enu, vehicle.world_from_body.yaw_rad());
        match out.request {
            TrajectoryRequest::Idle if out.mode == Mode::Idle => {
                // Warm-up stream: OFFBOARD needs live setpoints before it
                // may be entered, and they must not move the vehicle.
                tick.setpoint = hold_here().ok();
                let retry_due = self.offboard_retry_at.is_none_or(|at| now >= at);
                if !self.offboard_requested && !vehicle.armed && retry_due {
                    self.offboard_requested = true;
                    tick.commands.push(PilotCommand::StartOffboard);
                }
            }
            TrajectoryRequest::Idle => {}
            TrajectoryRequest::Land => {
                if !self.land_sent {
                    self.land_sent = true;
                    tick.commands.push(PilotCommand::Land);
                }
            }
            request => {
                let state = PlanState {
                    position: vehicle.position_enu,
                    velocity: vehicle.velocity_enu,
                    yaw_rad: vehicle.world_from_body.yaw_rad(),
                };
                let map_updated = std::mem::take(&mut self.map_updated);
                match self
                    .planner
                    .step(now, &state, &request, &self.map, map_updated)
                {
                    Ok(plan) => tick.plan = Some(plan),
                    Err(error) => {
                        self.counters.plans_refused += 1;
                        log_plan_error(&error);
                    }
                }
                tick.setpoint = match self.planner.setpoint(now).map(|s| to_px4(&s)) {
                    Some(Ok(setpoint)) => Some(setpoint),
                    // A trajectory that cannot be put on the wire, or none
                    // yet: hold where the vehicle is.
                    Some(Err(_)) | None => hold_here().ok(),
                };
            }
        }
    }

    fn schedule_inputs(&self) -> ScheduleInputs {
        ScheduleInputs {
            distance_to_anchor_m: match (self.core.anchor(), self.position) {
                (Some(anchor), Some(p)) => Some(anchor.position.metric_distance(&p)),
                _ => None,
            },
            high_depth_uncertainty: self.high_depth_uncertainty,
            repeated_object: self.core.repeated_object(),
            regrounding_requested: self.regrounding,
        }
    }

    /// Sends a query from the latest capture when one is due.
    fn maybe_query(&mut self, now: Nanos) -> Option<GroundingQuery> {
        if self.pending.is_some() || !self.scheduler.due(now, &self.schedule_inputs()) {
            return None;
        }
        let capture = self.latest.as_ref()?;
        if now - capture.stamp() > secs(self.config.max_capture_age_s) {
            return None;
        }
        let clause = self.mission.clauses().active()?;
        let target = clause.target()?;
        let request_id = self.next_request_id;
        let request = QueryRequest {
            uav: self.uav.clone(),
            request_id,
            clause: clause.text.clone(),
            between: target.between.clone(),
            capture_stamp_nanos: capture.stamp(),
            budget_ms: self.config.query_budget_ms,
        };
        let query = capture
            .grounding_jpeg(self.config.jpeg_quality)
            .map_err(|e| e.to_string())
            .and_then(|jpeg| GroundingQuery::new(request, jpeg).map_err(|e| e.to_string()));
        let query = match query {
            Ok(query) => query,
            Err(error) => {
                self.counters.queries_failed += 1;
                tracing::warn!(%error, "could not build a grounding query");
                return None;
            }
        };
        if let Err(error) = self.scheduler.on_sent(now) {
            self.counters.queries_failed += 1;
            tracing::warn!(%error, "scheduler refused the send");
            return None;
        }
        let wait_ms = self.config.query_budget_ms + self.config.link_allowance_ms;
        self.pending = Some(Pending {
            request_id,
            capture: capture.clone(),
            give_up_at: now + secs(f64::from(wait_ms) / 1000.0),
        });
        self.next_request_id += 1;
        self.regrounding = false;
        self.counters.queries += 1;
        Some(query)
    }

    fn time_out(&mut self, now: Nanos) {
        self.pending = None;
        self.finish_query(now);
        self.counters.deadline_misses += 1;
        self.event = Some(SemanticEvent::DeadlineMissed);
        self.regrounding = true;
    }

    fn finish_query(&mut self, now: Nanos) {
        if let Err(error) = self.scheduler.on_reply_or_deadline(now) {
            tracing::debug!(%error, "scheduler had no query in flight");
        }
    }
}

fn to_px4(s: &crate::planner::Setpoint) -> Result<Setpoint, crate::px4::SetpointError> {
    Setpoint::new(s.position, s.velocity, s.acceleration, s.yaw_rad)
}

fn log_plan_error(error: &PlanError) {
    tracing::warn!(%error, "planner step refused");
}

fn outcome_detail(report: &UpdateReport) -> String {
    match &report.outcome {
        crate::interface::UpdateOutcome::Rejected(reason) => reason.to_string(),
        other => other.kind().to_owned(),
    }
}

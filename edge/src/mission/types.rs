//! Configuration, inputs, outputs, reasons and errors of the mission state
//! machine.

use nalgebra::Vector3;

use fly0_proto::config_error::{above_field, non_negative_finite, positive_finite};
use fly0_proto::ConfigError;

use crate::clause::ClauseTrackerConfig;
use crate::time::Nanos;

/// What the UAV does when the semantic service has been unavailable for
/// `fail_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeAction {
    /// Fly back to the take-off point (default).
    ReturnHome,
    /// Assisted landing where the UAV is.
    Land,
}

/// Mission constants; the defaults are the paper's (appendix *Fixed
/// constants*, *Communication Fallback and Safety Policy*) or, where the
/// paper is silent, documented choices.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// `T_hold`: the oldest anchor the UAV may keep tracking (s). Older →
    /// hover. Paper: 4 s.
    pub hold_s: f64,
    /// `T_fail`: semantic-service silence that triggers the failsafe (s).
    /// Paper: 10 s.
    pub fail_s: f64,
    /// Failsafe routine after `fail_s`: return-to-home or assisted landing.
    pub failsafe: FailsafeAction,
    /// Resume the clause when the service returns with a fresh anchor while
    /// the failsafe is still airborne (true), or finish the failsafe (false).
    pub recover_from_failsafe: bool,
    /// Take-off altitude above ground (m). Not in the paper: 2.5 m sits in
    /// the accepted altitude band [0.8, 8.0] m with room for "above"/"below"
    /// offsets (+1.5 m / −1.0 m).
    pub takeoff_altitude_m: f64,
    /// Take-off is complete within this distance below the altitude (m).
    pub takeoff_tolerance_m: f64,
    /// A waiting hover (`Hovering`: no fresh anchor, or a clause not yet
    /// grounded) is held at least this high above the take-off point (m);
    /// 0 hovers where the wait began. Not in the paper: below about 2 m the
    /// UAV waits in the layer where people, bicycles and cars move, and a
    /// hover does not dodge what moves — the three collisions of the
    /// lock-step network runs were people and a bicycle running into a UAV
    /// waiting at 1.2–1.9 m (bench/RESULTS.md). The default is the altitude
    /// a completed take-off reaches (2.5 − 0.2 m), so the first hover is
    /// unchanged.
    pub wait_min_altitude_m: f64,
    /// How long an object-less "hover" clause lasts when the operator gave no
    /// duration (s). Not in the paper.
    pub hover_clause_s: f64,
    /// Clause-advance constants (completion radius, not-visible count).
    pub clause: ClauseTrackerConfig,
}

impl Default for MissionConfig {
    fn default() -> Self {
        MissionConfig {
            hold_s: 4.0,
            fail_s: 10.0,
            failsafe: FailsafeAction::ReturnHome,
            recover_from_failsafe: true,
            takeoff_altitude_m: 2.5,
            takeoff_tolerance_m: 0.2,
            wait_min_altitude_m: 2.3,
            hover_clause_s: 3.0,
            clause: ClauseTrackerConfig::default(),
        }
    }
}

impl MissionConfig {
    /// Checks the values (named within the `[mission]` section). The
    /// failsafe must not trigger before the hold horizon ends.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("hold_s", self.hold_s),
            ("fail_s", self.fail_s),
            ("takeoff_altitude_m", self.takeoff_altitude_m),
            ("takeoff_tolerance_m", self.takeoff_tolerance_m),
            ("hover_clause_s", self.hover_clause_s),
        ] {
            positive_finite(field, value)?;
        }
        non_negative_finite("wait_min_altitude_m", self.wait_min_altitude_m)?;
        above_field("fail_s", self.fail_s, "hold_s", self.hold_s)?;
        self.clause.validate().map_err(|e| e.within("clause"))
    }
}

/// Mission mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    /// Pre-flight: on the ground, waiting for the vehicle to be ready.
    Idle,
    /// Climbing to the take-off altitude.
    TakingOff,
    /// Following a fresh anchor of the active clause.
    Tracking,
    /// Following a cached anchor no older than `hold_s` after the last
    /// semantic update failed (missed deadline, rejection, tentative);
    /// refresh requested.
    Holding,
    /// Holding position: the anchor is older than `hold_s`, or the clause has
    /// none yet; refresh requested.
    Hovering,
    /// Executing an object-less "hover" clause for its duration.
    Loitering,
    /// Returning to the take-off point: a "return home" clause, or the
    /// failsafe after `fail_s` of service silence.
    ReturningHome,
    /// Landing: a "land" clause, or the assisted-landing failsafe.
    Landing,
    /// On the ground after a failsafe (terminal).
    Landed,
    /// Every clause done (terminal); the UAV holds its final position, or
    /// stays on the ground if the last clause landed.
    MissionComplete,
    /// The vehicle link was lost (terminal): no setpoints are sent, the
    /// autopilot's own failsafe takes over.
    Aborted,
}

impl Mode {
    /// Terminal modes never change again.
    pub fn is_terminal(self) -> bool {
        matches!(self, Mode::Landed | Mode::MissionComplete | Mode::Aborted)
    }
}

/// What the planner should execute.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum TrajectoryRequest {
    /// No setpoints (on the ground, or link lost).
    Idle,
    /// Climb vertically to this altitude above the take-off point.
    TakeOff {
        /// Target altitude (m, world z).
        altitude_m: f64,
    },
    /// Track this world-frame goal (ENU, m). Only ever emitted with an
    /// anchor no older than `hold_s`.
    Track {
        /// The anchor.
        goal: Vector3<f64>,
    },
    /// Hold this world-frame position (ENU, m).
    Hover {
        /// Position latched when the hover began.
        at: Vector3<f64>,
    },
    /// Fly back to the take-off point.
    ReturnHome {
        /// The take-off point (world ENU, m).
        home: Vector3<f64>,
    },
    /// Land where the UAV is.
    Land,
}

/// The anchor the anchor memory currently holds for the active clause.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AnchorInput {
    /// The navigable goal, world ENU (m).
    pub goal: Vector3<f64>,
    /// Capture stamp `t_s` of the semantic update that last refreshed the
    /// anchor (edge clock). Age is `now - stamp`: measured from what the
    /// world looked like, so reply latency counts against the hold horizon.
    pub stamp: Nanos,
}

/// How a semantic reply ended, as far as the mission cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum ReplyOutcome {
    /// Accepted, fused or confirmed: the anchor was refreshed.
    Accepted,
    /// Seen but held for confirmation: anchor not replaced, refresh wanted.
    Tentative,
    /// Rejected for a typed reason; `target_visible` is false when the
    /// outcome says the target was not found (no detection), which counts
    /// towards the clause's not-visible rule.
    Rejected {
        /// False for a "target not found" outcome.
        target_visible: bool,
    },
}

/// A semantic-service event since the previous step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum SemanticEvent {
    /// A reply arrived within its deadline carrying a grounding decision.
    /// Proves the service is up, whatever the outcome.
    Reply(ReplyOutcome),
    /// The outstanding query passed its deadline with no reply.
    DeadlineMissed,
    /// The cloud answered but could not ground (upstream MLLM failure,
    /// overload shedding): does not prove the semantic service is up.
    ServiceError,
}

/// One step's inputs: plain values and `now`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepInput {
    /// Edge monotonic time (ns).
    pub now: Nanos,
    /// UAV position, world ENU (m).
    pub position: Vector3<f64>,
    /// The current anchor, `None` when the anchor memory holds none.
    pub anchor: Option<AnchorInput>,
    /// The semantic event since the previous step, if any.
    pub event: Option<SemanticEvent>,
    /// The vehicle is armed and accepts offboard setpoints (leaves `Idle`).
    pub vehicle_ready: bool,
    /// The MAVLink link to the vehicle is alive.
    pub vehicle_link_ok: bool,
    /// The vehicle reports it is on the ground.
    pub landed: bool,
}

impl StepInput {
    /// A step with a healthy, ready vehicle, no anchor and no event.
    pub fn new(now: Nanos, position: Vector3<f64>) -> Self {
        StepInput {
            now,
            position,
            anchor: None,
            event: None,
            vehicle_ready: true,
            vehicle_link_ok: true,
            landed: false,
        }
    }

    /// With this anchor.
    pub fn with_anchor(mut self, goal: Vector3<f64>, stamp: Nanos) -> Self {
        self.anchor = Some(AnchorInput { goal, stamp });
        self
    }

    /// With this semantic event.
    pub fn with_event(mut self, event: SemanticEvent) -> Self {
        self.event = Some(event);
        self
    }
}

/// Why the last semantic attempt did not refresh the anchor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum UpdateMiss {
    /// The query passed its deadline.
    DeadlineMissed,
    /// The cloud could not ground.
    ServiceError,
    /// The reply was rejected.
    Rejected,
    /// The reply was tentative.
    Tentative,
}

/// Why a transition happened. Every transition carries one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum TransitionReason {
    /// The vehicle became ready: take off.
    VehicleReady,
    /// The take-off altitude was reached.
    TookOff {
        /// Altitude when it was reached (m).
        altitude_m: f64,
    },
    /// A fresh anchor for the active clause is available.
    AnchorAccepted {
        /// Its age (s).
        age_s: f64,
    },
    /// The last semantic attempt failed; keep the cached anchor, refresh.
    UpdateMissed {
        /// How it failed.
        miss: UpdateMiss,
    },
    /// The anchor is older than `hold_s` (or missing): hover.
    AnchorStale {
        /// Its age (s); `None` without an anchor.
        age_s: Option<f64>,
    },
    /// The semantic service was unavailable for longer than `fail_s`.
    ServiceLost {
        /// Silence so far (s).
        for_s: f64,
    },
    /// The service replied again and a fresh anchor is available.
    ServiceRecovered {
        /// Age of that anchor (s).
        age_s: f64,
    },
    /// The UAV entered the completion radius of the clause anchor.
    ClauseCompleted {
        /// Completed clause.
        index: usize,
        /// Distance to the anchor (m).
        distance_m: f64,
    },
    /// The clause target was not visible for consecutive semantic updates.
    TargetNotVisible {
        /// Abandoned clause.
        index: usize,
        /// Consecutive not-visible updates.
        updates: u32,
    },
    /// A hover clause's duration elapsed.
    HoverElapsed {
        /// Completed clause.
        index: usize,
    },
    /// A return-home clause reached the take-off point.
    HomeReached {
        /// Completed clause.
        index: usize,
    },
    /// A land clause touched down.
    ClauseLanded {
        /// Completed clause.
        index: usize,
    },
    /// A clause with nothing to ground ([`crate::clause::ClauseKind::Maneuver`])
    /// was skipped.
    ClauseSkipped {
        /// Skipped clause.
        index: usize,
    },
    /// The failsafe landing or return-to-home touched down.
    TouchedDown,
    /// The vehicle link was lost.
    VehicleLinkLost,
}

/// A mode change (or a clause change within a mode).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Transition {
    /// When (ns).
    pub at: Nanos,
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// Active clause index after the transition.
    pub clause_index: usize,
    /// Why.
    pub reason: TransitionReason,
}

/// One step's outputs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepOutput {
    /// Mode after the step.
    pub mode: Mode,
    /// What the planner should execute.
    pub request: TrajectoryRequest,
    /// Ask the scheduler for immediate re-grounding.
    pub refresh_requested: bool,
    /// The active clause needs grounding queries at all (a `Goto` clause is
    /// active and the UAV is airborne).
    pub grounding_wanted: bool,
    /// Active clause index (`clauses().len()` once finished).
    pub clause_index: usize,
    /// The transition taken in this step, if any.
    pub transition: Option<Transition>,
    /// Age of the active clause's anchor (s).
    pub anchor_age_s: Option<f64>,
    /// Semantic-service silence while a `Goto` clause is active (s).
    pub service_silent_s: Option<f64>,
}

/// A step refused as bad input. The mission state is unchanged and the
/// refusal is counted ([`super::Mission::rejected_steps`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StepError {
    /// `now` is earlier than the previous step's.
    #[error("time went backwards: now {now} ns < last {last} ns")]
    TimeWentBackwards {
        /// The time given.
        now: Nanos,
        /// The previous step's time.
        last: Nanos,
    },
    /// The anchor stamp is later than `now`.
    #[error("anchor stamp {stamp} ns is in the future (now {now} ns)")]
    AnchorFromFuture {
        /// The stamp.
        stamp: Nanos,
        /// Now.
        now: Nanos,
    },
    /// The anchor stamp is older than one already seen.
    #[error("anchor stamp went backwards: {stamp} ns < {last} ns")]
    AnchorWentBackwards {
        /// The stamp.
        stamp: Nanos,
        /// The newest stamp seen before.
        last: Nanos,
    },
    /// The UAV position has a NaN or infinite component.
    #[error("UAV position is not finite")]
    NonFinitePosition,
    /// The anchor goal has a NaN or infinite component.
    #[error("anchor goal is not finite")]
    NonFiniteAnchor,
}

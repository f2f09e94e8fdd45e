//! B-spline local planner (paper, *LiDAR-based Safe Trajectory
//! Optimization*): a 50 Hz receding-horizon optimiser in the manner of
//! Ego-Planner, on the same ring-buffer [`OccupancyMap`] as goal projection.
//!
//! # Method
//!
//! Each replan, from the reference state of the active trajectory at `now`:
//!
//! 1. **Goal check.** The goal is never trusted: a goal in an obstacle or its
//!    inflation moves to the nearest navigable voxel within
//!    `goal_search_radius_m` (approach side first), or the plan stops short
//!    on the way; a goal in unknown space (or outside the window) is flown
//!    towards, but the plan comes to rest at the last known-free point before
//!    it once it is within the horizon. Each case has a typed
//!    [`GoalAdjustment`].
//! 2. **Guide path** ([`guide`]): the cached one while it stays free, else the
//!    straight line if free, else a bounded A* over the map's voxels,
//!    shortened by line of sight. It is cut at `horizon_m` (7.5 m); the cut
//!    point is the *local target* where the trajectory ends at rest (so every
//!    accepted trajectory is itself a safe stop; braking from 4 m/s at
//!    3 m/s² needs 2.7 m, well inside the horizon).
//! 3. **Initial guess** ([`solve`]): the previous spline shifted by whole
//!    knots when the local target is unchanged (exact warm start), else a
//!    trapezoidal velocity profile along the previous trajectory's path
//!    extended along the guide (warm), else along the guide (cold).
//! 4. **Optimisation**: L-BFGS ([`lbfgs`]) on `J = λ_s J_s + λ_c J_c +
//!    λ_d J_d` ([`cost`]) over the free control points; the first three fix
//!    the start state, the last three the rest at the local target.
//! 5. **Feasibility / time re-allocation**: if a velocity or acceleration
//!    control point exceeds v_max or a_max by more than `limit_tolerance`,
//!    the knot span is stretched by the ratio (velocity scales 1/r,
//!    acceleration 1/r²), the start refitted and the solve repeated.
//! 6. **Acceptance**: the spline is sampled at ≤ half a voxel of travel and
//!    must not enter inflated space (escape rule, [`guide`]); otherwise the
//!    collision weight is raised ×10 (up to twice), then the next initial
//!    guess is tried.
//!
//! # Distance term
//!
//! `d(p)` is the exact Euclidean distance to the nearest occupied voxel
//! centre minus the inflation radius ([`field`]), gathered lazily from the
//! map in 0.8 m bins. The comparison with Ego-Planner's ESDF-free
//! `{p, v}` pairs and the measurements that chose it are in the crate README
//! (`edge/README.md`, *Planner*).
//!
//! # Triggers and failures
//!
//! [`Planner::step`] is called every cycle (50 Hz). It replans on: a new or
//! changed request / goal, a map update reported by the caller, a predicted
//! clearance violation of the active trajectory from `now` on (checked every
//! step, so a forgotten map-update flag is still caught), a tracking error
//! above `max_tracking_error_m` (replan from the measured state), a horizon
//! refresh every `horizon_refresh_s` while the local target is not the goal,
//! and retries every `retry_period_s` after a failure. A failed replan keeps
//! the active trajectory while it stays collision-free (it ends at rest);
//! otherwise, and whenever the request or goal just changed, the planner
//! brakes to hover at a_max ([`TrajectoryKind::SafeStop`]). A stale map
//! (older than `max_map_age_s`, or never updated) brakes too. Bad input
//! (NaN state or goal, time going backwards) is refused with a
//! [`PlanError`] and changes nothing.
//!
//! # Requests
//!
//! The mission's [`TrajectoryRequest`] is executed as is: `Track`/`Hover` plan
//! to the point; `ReturnHome` plans to the home's horizontal position at
//! `max(z, home.z + return_home_min_height_m)` latched when it begins (the
//! mission completes it on horizontal distance); `TakeOff` climbs vertically
//! at `vertical_speed_m_s` above the point where it began (collision-checked
//! with the escape rule, the vehicle starts in the ground's inflation);
//! `Land` descends vertically at `vertical_speed_m_s` to `land_height_m`
//! (not collision-checked: the ground is the target; the vehicle's land
//! detector ends it); `Idle` drops the trajectory.
//!
//! Sans-I/O: no clock, `now` is an argument; deterministic for equal inputs.

pub mod bspline;
pub mod config;
pub mod cost;
pub mod field;
pub mod guide;
pub mod lbfgs;
pub mod scenes;
pub mod solve;
pub mod trajectory;

#[cfg(test)]
mod tests;

pub use bspline::{Kinematics, UniformBspline};
pub use config::{PlannerConfig, YawMode};
pub use cost::CostTerms;
pub use guide::GuideFailure;
pub use solve::{InitialGuess, SolveFailure, SolveReport};
pub use trajectory::{Setpoint, Trajectory, TrajectoryKind};

use crate::geometry::FloatComponentwise;
use nalgebra::Vector3;
use thiserror::Error;

use crate::mission::TrajectoryRequest;
use crate::occupancy::{OccupancyMap, VoxelState};
use crate::time::{secs, to_secs, Nanos};
use guide::{polyline_free, AStar, Polyline};
use solve::{profile_control_points, Solver, MIN_OPTIMISABLE};
use trajectory::YawSettings;

/// The vehicle state the planner is given each step (world ENU, SI).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VehicleState {
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
    /// Heading, rad (ENU, counter-clockwise from east).
    pub yaw_rad: f64,
}

/// A step refused as bad input; the planner is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlanError {
    /// `now` is earlier than the previous step's.
    #[error("time went backwards: now {now} ns < last {last} ns")]
    TimeWentBackwards {
        /// The time given.
        now: Nanos,
        /// The previous step's time.
        last: Nanos,
    },
    /// Position, velocity or yaw has a NaN or infinite component.
    #[error("vehicle state is not finite")]
    NonFiniteState,
    /// The request's goal (or altitude) is not finite.
    #[error("request goal is not finite")]
    NonFiniteGoal,
    /// The request's goal (or take-off altitude) is farther from the vehicle
    /// than [`MAX_GOAL_DISTANCE_M`].
    #[error("request goal is {distance_m:.0} m away, more than {MAX_GOAL_DISTANCE_M} m")]
    GoalTooFar {
        /// Distance from the vehicle, m.
        distance_m: f64,
    },
}

/// The farthest goal a request may name, metres from the vehicle. Fly0's
/// goals come from a camera with a 35 m depth range or from a home point of
/// a local flight; the bound keeps the guide path's line-of-sight sampling
/// (one sample per 0.1 m, also beyond the map window) bounded.
pub const MAX_GOAL_DISTANCE_M: f64 = 2_000.0;

/// Why a replan produced no new trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum PlanFailure {
    /// The map has no scan, or its last scan is older than `max_map_age_s`.
    MapStale {
        /// Age of the last scan, s (`None`: never updated).
        age_s: Option<f64>,
    },
    /// The UAV is outside the map window.
    StartOutsideMap,
    /// The goal is in an obstacle with no navigable point near it and none on
    /// the way to it.
    GoalUnreachable,
    /// No guide path (A* failed).
    NoGuidePath(GuideFailure),
    /// Every initial guess failed; the last one for this reason.
    Solve(SolveFailure),
}

/// Where the requested goal lies in the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum GoalStatus {
    /// Known free and not inflated.
    Free,
    /// Occupied or within the inflation of an obstacle.
    InObstacle,
    /// Unknown voxel.
    Unknown,
    /// Outside the map window.
    OutsideWindow,
}

/// What the planner did with the goal.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum GoalAdjustment {
    /// Planned to the goal as given (or towards it, beyond the horizon).
    None,
    /// The goal was in an obstacle; planned to the nearest navigable point.
    MovedOutOfObstacle {
        /// How far it moved, m.
        moved_m: f64,
    },
    /// The plan comes to rest before the goal: at the last navigable point
    /// on the way (goal in an obstacle with no navigable point near it, or
    /// goal in unknown space within the horizon).
    StoppedShort {
        /// Distance from the rest point to the goal, m.
        short_by_m: f64,
    },
}

/// The goal as planned.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GoalResolution {
    /// The goal of the request.
    pub requested: Vector3<f64>,
    /// The point planned to.
    pub planned: Vector3<f64>,
    /// Where the requested goal lies.
    pub status: GoalStatus,
    /// What was done about it.
    pub adjustment: GoalAdjustment,
}

/// Why a replan was started.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum ReplanTrigger {
    /// A new request (kind changed, or first request).
    NewRequest,
    /// Same kind, goal moved by more than `goal_tolerance_m` (new anchor).
    GoalChanged {
        /// How far, m.
        moved_m: f64,
    },
    /// The caller reported a map update.
    MapUpdated,
    /// The active trajectory enters inflated space `in_s` from now.
    ClearanceViolation {
        /// Seconds ahead.
        in_s: f64,
    },
    /// The vehicle is farther than `max_tracking_error_m` from the reference.
    TrackingError {
        /// Distance, m.
        error_m: f64,
    },
    /// The horizon moves on (local target is not the goal).
    HorizonRefresh,
    /// Retry after a failure.
    Retry,
    /// The map's last scan became older than `max_map_age_s`.
    MapStale,
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum PlanAction {
    /// No trajectory (idle request).
    Idle,
    /// No replan needed; the active trajectory continues.
    Kept,
    /// A new trajectory replaced the active one.
    Replanned,
    /// The replan failed; the active trajectory is still collision-free and
    /// continues (it ends at rest).
    KeptAfterFailure(PlanFailure),
    /// The replan failed and the active trajectory could not be kept: a
    /// braking trajectory (to rest at a_max) replaced it.
    SafeStop(PlanFailure),
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlanOutcome {
    /// What happened.
    pub action: PlanAction,
    /// Why a replan ran, if one did.
    pub trigger: Option<ReplanTrigger>,
    /// The goal as planned, when a goal replan ran.
    pub goal: Option<GoalResolution>,
    /// The accepted solve, on `Replanned`.
    pub solve: Option<SolveReport>,
}

impl PlanOutcome {
    fn new(action: PlanAction) -> Self {
        PlanOutcome {
            action,
            trigger: None,
            goal: None,
            solve: None,
        }
    }
}

/// Counters since construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct PlannerCounters {
    /// Steps.
    pub steps: u64,
    /// Replans attempted.
    pub replans: u64,
    /// Replans that failed.
    pub failures: u64,
    /// Safe stops started.
    pub safe_stops: u64,
    /// Steps refused as bad input.
    pub rejected_inputs: u64,
}

/// The request as the planner executes it (latched values included).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Idle,
    Goal {
        goal: Vector3<f64>,
        kind: TrajectoryKind,
    },
    Land {
        from: Vector3<f64>,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct CachedGuide {
    goal: Vector3<f64>,
    line: Polyline,
    complete: bool,
}

/// The receding-horizon planner. Sans-I/O: feed it [`Planner::step`] every
/// cycle and sample [`Planner::setpoint`] for the controller.
#[derive(Debug, Clone)]
pub struct Planner {
    config: PlannerConfig,
    request: Option<TrajectoryRequest>,
    target: Target,
    active: Option<Trajectory>,
    last_now: Option<Nanos>,
    last_plan_at: Option<Nanos>,
    last_failure_at: Option<Nanos>,
    guide: Option<CachedGuide>,
    solver: Solver,
    astar: AStar,
    counters: PlannerCounters,
}

/// Corner cut of the initial-guess path, m (see [`guide::cut_corners`]).
const CORNER_CUT_M: f64 = 0.6;

/// Fraction of the horizon below which a rest point is "the goal".
const SAME_POINT_M: f64 = 0.05;

/// One initial guess of the solver: how it was made, the state and time the
/// spline starts from, its control points (m, world) and knot span (s).
type Guess = (InitialGuess, Kinematics, Nanos, Vec<Vector3<f64>>, f64);

impl Planner {
    /// A planner with no trajectory.
    pub fn new(config: PlannerConfig) -> Result<Self, fly0_proto::ConfigError> {
        config.validate()?;
        Ok(Planner {
            config,
            request: None,
            target: Target::Idle,
            active: None,
            last_now: None,
            last_plan_at: None,
            last_failure_at: None,
            guide: None,
            solver: Solver::default(),
            astar: AStar::default(),
            counters: PlannerCounters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The trajectory being executed.
    pub fn active(&self) -> Option<&Trajectory> {
        self.active.as_ref()
    }

    /// The setpoint of the active trajectory at `t` (`None` when idle).
    pub fn setpoint(&self, t: Nanos) -> Option<Setpoint> {
        self.active.as_ref().map(|a| a.sample(t))
    }

    /// Counters.
    pub fn counters(&self) -> PlannerCounters {
        self.counters
    }

    /// The current guide path (for drawing and logging).
    pub fn guide_path(&self) -> Option<&[Vector3<f64>]> {
        self.guide.as_ref().map(|g| g.line.points())
    }

    /// One planning cycle. `map_updated` reports that a scan was inserted
    /// since the previous step.
    pub fn step(
        &mut self,
        now: Nanos,
        state: &VehicleState,
        request: &TrajectoryRequest,
        map: &OccupancyMap,
        map_updated: bool,
    ) -> Result<PlanOutcome, PlanError> {
        if let Err(e) = self.validate(now, state, request) {
            self.counters.rejected_inputs += 1;
            return Err(e);
        }
        self.last_now = Some(now);
        self.counters.steps += 1;
        let (target, new_request) = self.resolve_request(state, request);
        let previous_target = self.target;
        self.target = target;
        self.request = Some(*request);
        match target {
            Target::Idle => {
                self.active = None;
                self.guide = None;
                Ok(PlanOutcome::new(PlanAction::Idle))
            }
            Target::Land { from } => {
                let needs_plan = new_request
                    || !matches!(
                        self.active.as_ref().map(Trajectory::kind),
                        Some(TrajectoryKind::Land)
                    );
                if !needs_plan {
                    return Ok(PlanOutcome::new(PlanAction::Kept));
                }
                let (start, yaw, _) = self.start_state(now, state);
                let goal = Vector3::new(from.x, from.y, self.config.land_height_m);
                let traj = self.vertical(now, &start, yaw, goal, TrajectoryKind::Land);
                self.active = Some(traj);
                self.last_plan_at = Some(now);
                self.counters.replans += 1;
                let mut out = PlanOutcome::new(PlanAction::Replanned);
                out.trigger = Some(ReplanTrigger::NewRequest);
                Ok(out)
            }
            Target::Goal { goal, kind } => {
                let trigger = self.trigger(
                    now,
                    state,
                    goal,
                    kind,
                    previous_target,
                    new_request,
                    map,
                    map_updated,
                );
                let Some(trigger) = trigger else {
                    return Ok(PlanOutcome::new(PlanAction::Kept));
                };
                Ok(self.replan_goal(now, state, goal, kind, trigger, map))
            }
        }
    }

    fn validate(
        &self,
        now: Nanos,
        state: &VehicleState,
        request: &TrajectoryRequest,
    ) -> Result<(), PlanError> {
        if let Some(last) = self.last_now {
            if now < last {
                return Err(PlanError::TimeWentBackwards { now, last });
            }
        }
        if !(state.position.is_finite() && state.velocity.is_finite() && state.yaw_rad.is_finite())
        {
            return Err(PlanError::NonFiniteState);
        }
        let finite = match *request {
            TrajectoryRequest::Idle | TrajectoryRequest::Land => true,
            TrajectoryRequest::TakeOff { altitude_m } => altitude_m.is_finite(),
            TrajectoryRequest::Track { goal } => goal.is_finite(),
            TrajectoryRequest::Hover { at } => at.is_finite(),
            TrajectoryRequest::ReturnHome { home } => home.is_finite(),
        };
        if !finite {
            return Err(PlanError::NonFiniteGoal);
        }
        let p = state.position;
        let goal = match *request {
            TrajectoryRequest::Idle | TrajectoryRequest::Land => p,
            TrajectoryRequest::TakeOff { altitude_m } => Vector3::new(p.x, p.y, altitude_m),
            TrajectoryRequest::Track { goal } => goal,
            TrajectoryRequest::Hover { at } => at,
            TrajectoryRequest::ReturnHome { home } => home,
        };
        let distance_m = goal.metric_distance(&p);
        if distance_m > MAX_GOAL_DISTANCE_M {
            return Err(PlanError::GoalTooFar { distance_m });
        }
        Ok(())
    }

    /// The target for `request`, latching take-off, landing and
    /// return-to-home values while the same request continues; and whether
    /// the request kind is new.
    fn resolve_request(&self, state: &VehicleState, request: &TrajectoryRequest) -> (Target, bool) {
        let same_kind = self
            .request
            .is_some_and(|r| std::mem::discriminant(&r) == std::mem::discriminant(request));
        let reference = self
            .active
            .as_ref()
            .zip(self.last_now)
            .map_or(state.position, |(a, t)| a.sample(t).position);
        let target = match *request {
            TrajectoryRequest::Idle => Target::Idle,
            TrajectoryRequest::Track { goal } => Target::Goal {
                goal,
                kind: TrajectoryKind::Track,
            },
            TrajectoryRequest::Hover { at } => Target::Goal {
                goal: at,
                kind: TrajectoryKind::Hover,
            },
            TrajectoryRequest::ReturnHome { home } => {
                let latched = match self.target {
                    Target::Goal {
                        goal,
                        kind: TrajectoryKind::ReturnHome,
                    } if same_kind && (goal.xy() - home.xy()).norm() < 1e-9 => goal,
                    _ => Vector3::new(
                        home.x,
                        home.y,
                        reference
                            .z
                            .max(home.z + self.config.return_home_min_height_m),
                    ),
                };
                Target::Goal {
                    goal: latched,
                    kind: TrajectoryKind::ReturnHome,
                }
            }
            TrajectoryRequest::TakeOff { altitude_m } => {
                let latched = match self.target {
                    Target::Goal {
                        goal,
                        kind: TrajectoryKind::TakeOff,
                    } if same_kind && (goal.z - altitude_m).abs() < 1e-9 => goal,
                    _ => Vector3::new(reference.x, reference.y, altitude_m),
                };
                Target::Goal {
                    goal: latched,
                    kind: TrajectoryKind::TakeOff,
                }
            }
            TrajectoryRequest::Land => match self.target {
                Target::Land { from } if same_kind => Target::Land { from },
                _ => Target::Land { from: reference },
            },
        };
        (target, !same_kind)
    }

    /// Start state: the reference of the active trajectory at `now`, or the
    /// measured state (at zero acceleration) when there is none or the
    /// vehicle is too far from it. Returns whether it is the reference.
    fn start_state(&self, now: Nanos, state: &VehicleState) -> (Kinematics, f64, bool) {
        if let Some(a) = &self.active {
            let k = a.kinematics(now);
            if (k.position - state.position).norm() <= self.config.max_tracking_error_m {
                return (k, a.sample(now).yaw_rad, true);
            }
        }
        (
            Kinematics {
                position: state.position,
                velocity: state.velocity,
                acceleration: Vector3::zeros(),
            },
            state.yaw_rad,
            false,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn trigger(
        &self,
        now: Nanos,
        state: &VehicleState,
        goal: Vector3<f64>,
        kind: TrajectoryKind,
        previous: Target,
        new_request: bool,
        map: &OccupancyMap,
        map_updated: bool,
    ) -> Option<ReplanTrigger> {
        let Some(active) = &self.active else {
            return Some(ReplanTrigger::NewRequest);
        };
        if new_request {
            return Some(ReplanTrigger::NewRequest);
        }
        if let Target::Goal {
            goal: old,
            kind: old_kind,
        } = previous
        {
            let moved_m = (old - goal).norm();
            if old_kind != kind || moved_m > self.config.goal_tolerance_m {
                return Some(ReplanTrigger::GoalChanged { moved_m });
            }
        } else {
            return Some(ReplanTrigger::NewRequest);
        }
        let error_m = (active.kinematics(now).position - state.position).norm();
        if error_m > self.config.max_tracking_error_m {
            return Some(ReplanTrigger::TrackingError { error_m });
        }
        if map_updated {
            return Some(ReplanTrigger::MapUpdated);
        }
        if active.kind() != TrajectoryKind::SafeStop && self.map_age_failure(now, map).is_some() {
            return Some(ReplanTrigger::MapStale);
        }
        if let Some(in_s) = self.violation_ahead(now, active, map) {
            return Some(ReplanTrigger::ClearanceViolation { in_s });
        }
        if let Some(failed) = self.last_failure_at {
            if now.saturating_sub(failed) >= secs(self.config.retry_period_s) {
                return Some(ReplanTrigger::Retry);
            }
            return None;
        }
        let since = now.saturating_sub(self.last_plan_at.unwrap_or(now));
        if !active.reaches_goal() && since >= secs(self.config.horizon_refresh_s) {
            return Some(ReplanTrigger::HorizonRefresh);
        }
        None
    }

    /// Seconds from `now` to the first blocked sample of `traj` (escape rule
    /// from the current reference point).
    fn violation_ahead(&self, now: Nanos, traj: &Trajectory, map: &OccupancyMap) -> Option<f64> {
        if traj.kind() == TrajectoryKind::Land {
            return None;
        }
        let from_s = to_secs(now.saturating_sub(traj.start())).max(0.0);
        solve::first_collision(map, traj.spline(), from_s).map(|t| t - from_s)
    }

    fn map_age_failure(&self, now: Nanos, map: &OccupancyMap) -> Option<PlanFailure> {
        match map.last_stamp() {
            None => Some(PlanFailure::MapStale { age_s: None }),
            Some(stamp) => {
                let age = now.saturating_sub(stamp);
                (age > secs(self.config.max_map_age_s)).then_some(PlanFailure::MapStale {
                    age_s: Some(to_secs(age)),
                })
            }
        }
    }

    fn replan_goal(
        &mut self,
        now: Nanos,
        state: &VehicleState,
        goal: Vector3<f64>,
        kind: TrajectoryKind,
        trigger: ReplanTrigger,
        map: &OccupancyMap,
    ) -> PlanOutcome {
        self.counters.replans += 1;
        let (start, yaw, from_reference) = self.start_state(now, state);
        let mut outcome = PlanOutcome::new(PlanAction::Kept);
        outcome.trigger = Some(trigger);
        let result = match self.map_age_failure(now, map) {
            Some(f) => Err(f),
            None => self.plan(
                now,
                &start,
                yaw,
                from_reference,
                goal,
                kind,
                map,
                &mut outcome,
            ),
        };
        match result {
            Ok((traj, report)) => {
                self.active = Some(traj);
                self.last_plan_at = Some(now);
                self.last_failure_at = None;
                outcome.action = PlanAction::Replanned;
                outcome.solve = Some(report);
            }
            Err(failure) => {
                self.counters.failures += 1;
                self.last_failure_at = Some(now);
                let keep = !matches!(
                    trigger,
                    ReplanTrigger::NewRequest | ReplanTrigger::GoalChanged { .. }
                ) && !matches!(failure, PlanFailure::MapStale { .. })
                    && self
                        .active
                        .as_ref()
                        .is_some_and(|a| self.violation_ahead(now, a, map).is_none());
                let already_stopping = self
                    .active
                    .as_ref()
                    .is_some_and(|a| a.kind() == TrajectoryKind::SafeStop);
                if keep || already_stopping {
                    outcome.action = if already_stopping {
                        PlanAction::SafeStop(failure)
                    } else {
                        PlanAction::KeptAfterFailure(failure)
                    };
                } else {
                    self.counters.safe_stops += 1;
                    self.active = Some(self.brake(now, &start, yaw, goal));
                    self.last_plan_at = Some(now);
                    outcome.action = PlanAction::SafeStop(failure);
                }
            }
        }
        outcome
    }

    fn yaw_settings(&self) -> YawSettings {
        YawSettings {
            mode: self.config.yaw_mode,
            max_rate_rad_s: self.config.max_yaw_rate_rad_s,
            min_speed_m_s: self.config.yaw_min_speed_m_s,
        }
    }

    /// Braking to rest along the current velocity at a_max.
    fn brake(&self, now: Nanos, start: &Kinematics, yaw: f64, goal: Vector3<f64>) -> Trajectory {
        let speed = start.velocity.norm();
        let a = self.config.max_acceleration_m_s2;
        let dir = start.velocity.try_normalize(0.0).unwrap_or_default();
        // One knot of coasting (see `profile_control_points`), then a_max.
        let dt = self.config.knot_span_s;
        let stop = start.position + dir * (speed * dt + speed * speed / (2.0 * a));
        let path = Polyline::new([start.position, stop]);
        let q = profile_control_points(&path, start, dt, speed.max(0.1), a);
        self.finish(now, q, dt, yaw, TrajectoryKind::SafeStop, goal, false)
    }

    /// A vertical climb or descent to `goal` at the vertical speed.
    fn vertical(
        &self,
        now: Nanos,
        start: &Kinematics,
        yaw: f64,
        goal: Vector3<f64>,
        kind: TrajectoryKind,
    ) -> Trajectory {
        let path = Polyline::new([start.position, goal]);
        let dt = self.config.knot_span_s;
        let a = self.config.max_acceleration_m_s2 * self.config.nominal_acceleration_fraction;
        let q = profile_control_points(&path, start, dt, self.config.vertical_speed_m_s, a);
        self.finish(now, q, dt, yaw, kind, goal, true)
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        &self,
        start_time: Nanos,
        q: Vec<Vector3<f64>>,
        dt: f64,
        yaw: f64,
        kind: TrajectoryKind,
        goal: Vector3<f64>,
        reaches_goal: bool,
    ) -> Trajectory {
        // `None` only for non-finite input, which `step` refuses.
        let spline = UniformBspline::new(q, dt).unwrap_or_else(|| UniformBspline::constant(goal));
        Trajectory::new(
            spline,
            start_time,
            yaw,
            trajectory::Meta {
                kind,
                goal,
                reaches_goal,
                planned_at: self.last_now.unwrap_or(start_time),
            },
            &self.yaw_settings(),
        )
    }

    /// A straight climb at the vertical speed (not optimised: take-off is
    /// vertical by definition), accepted only if collision-free under the
    /// escape rule (the vehicle starts in the ground's inflation).
    fn take_off(
        &self,
        now: Nanos,
        start: &Kinematics,
        yaw: f64,
        goal: Vector3<f64>,
        map: &OccupancyMap,
    ) -> Result<(Trajectory, SolveReport), PlanFailure> {
        let traj = self.vertical(now, start, yaw, goal, TrajectoryKind::TakeOff);
        if let Some(at_s) = solve::first_collision(map, traj.spline(), 0.0) {
            return Err(PlanFailure::Solve(SolveFailure::Collision { at_s }));
        }
        let (_, v, a) = solve::limit_ratio(traj.spline(), &self.config);
        let report = SolveReport {
            initial_guess: InitialGuess::Cold,
            initial_cost: 0.0,
            iterations: 0,
            evaluations: 0,
            reallocations: 0,
            rebounds: 0,
            cost: CostTerms::default(),
            knot_span_s: traj.spline().knot_span_s(),
            control_points: traj.spline().control_points().len(),
            max_velocity_m_s: v,
            max_acceleration_m_s2: a,
            last_status: lbfgs::LbfgsStatus::Converged,
        };
        Ok((traj, report))
    }

    /// Classifies the goal and moves it out of obstacles.
    fn resolve_goal(
        &self,
        map: &OccupancyMap,
        goal: Vector3<f64>,
        from: Vector3<f64>,
    ) -> Result<GoalResolution, PlanFailure> {
        let status = if !map.contains(goal) {
            GoalStatus::OutsideWindow
        } else if map.is_inflated_occupied(goal) || map.state(goal) == VoxelState::Occupied {
            GoalStatus::InObstacle
        } else if map.state(goal) == VoxelState::Unknown {
            GoalStatus::Unknown
        } else {
            GoalStatus::Free
        };
        let mut res = GoalResolution {
            requested: goal,
            planned: goal,
            status,
            adjustment: GoalAdjustment::None,
        };
        if status == GoalStatus::InObstacle {
            if let Some(q) =
                guide::nearest_navigable(map, goal, from, self.config.goal_search_radius_m)
            {
                res.planned = q;
                res.adjustment = GoalAdjustment::MovedOutOfObstacle {
                    moved_m: (q - goal).norm(),
                };
            } else {
                let line = Polyline::new([from, goal]);
                let q = guide::last_navigable_before_blocked(map, &line)
                    .ok_or(PlanFailure::GoalUnreachable)?;
                res.planned = q;
                res.adjustment = GoalAdjustment::StoppedShort {
                    short_by_m: (goal - q).norm(),
                };
            }
        }
        Ok(res)
    }

    /// The guide path from `from` to `goal`: cached while free, else the
    /// straight line if free, else A* (to the window edge when the goal is
    /// outside the window, then straight on); and whether it reaches the
    /// goal (else it stops short at the navigable point nearest to it).
    fn find_guide(
        &mut self,
        map: &OccupancyMap,
        from: Vector3<f64>,
        velocity: Vector3<f64>,
        goal: Vector3<f64>,
    ) -> Result<(Polyline, bool), PlanFailure> {
        self.solver.field.sync(map);
        let margin = self.config.guide_clearance_m;
        if let Some(cached) = &self.guide {
            if cached.complete && (cached.goal - goal).norm() <= self.config.goal_tolerance_m {
                // Re-anchor the path as first found (never an earlier
                // re-anchoring, so nothing accumulates) at the vehicle, and
                // pull it straight where the line of sight allows.
                let (s, d) = cached.line.project(from);
                if d < 1.0 {
                    let rest = cached.line.sub(s, cached.line.length());
                    let pts: Vec<Vector3<f64>> = std::iter::once(from)
                        .chain(rest.points().iter().copied())
                        .collect();
                    let mut ck = guide::Checker::widened(map, &mut self.solver.field, margin);
                    let line = Polyline::new(pts.iter().copied());
                    if polyline_free(&mut ck, &line) {
                        return Ok((guide::shorten(&mut ck, &pts), true));
                    }
                }
            }
        }
        let straight = Polyline::new([from, goal]);
        let free = {
            let mut ck = guide::Checker::widened(map, &mut self.solver.field, margin);
            polyline_free(&mut ck, &straight)
        };
        let (line, complete) = if free {
            (straight, true)
        } else {
            let inside = clip_into_window(map, from, goal);
            // Search from where the vehicle would come to rest along its
            // velocity when that is free: the guide then starts the way the
            // vehicle is going, which stops it dithering between two sides
            // of an obstacle as the map fills in.
            let lead = velocity * (velocity.norm() / (2.0 * self.config.max_acceleration_m_s2));
            let lead_point = from + lead;
            let use_lead = lead.norm() > map.voxel_size_m() && {
                let mut ck = guide::Checker::widened(map, &mut self.solver.field, margin);
                polyline_free(&mut ck, &Polyline::new([from, lead_point]))
            };
            let search_from = if use_lead { lead_point } else { from };
            // With the clearance margin first; without it if that fails.
            let mut found = Err(GuideFailure::NoPath);
            for m in [margin, 0.0] {
                let mut ck = guide::Checker::widened(map, &mut self.solver.field, m);
                found = self.astar.search(
                    &mut ck,
                    search_from,
                    inside,
                    self.config.astar_margin_m,
                    self.config.max_astar_expansions,
                );
                if matches!(found, Ok((_, true))) || m == 0.0 {
                    break;
                }
            }
            let (mut path, mut complete) = found.map_err(PlanFailure::NoGuidePath)?;
            // The lead must not make the guide turn back on itself.
            let turns_back = path
                .points()
                .get(1)
                .is_some_and(|&next| (next - lead_point).dot(&lead) < 0.0);
            if use_lead && turns_back {
                let mut ck = guide::Checker::widened(map, &mut self.solver.field, margin);
                let retry = self.astar.search(
                    &mut ck,
                    from,
                    inside,
                    self.config.astar_margin_m,
                    self.config.max_astar_expansions,
                );
                (path, complete) = retry.map_err(PlanFailure::NoGuidePath)?;
            } else if use_lead {
                path = Polyline::new(std::iter::once(from).chain(path.points().iter().copied()));
            }
            if complete && (inside - goal).norm() > 1e-6 {
                (
                    Polyline::new(path.points().iter().copied().chain([goal])),
                    true,
                )
            } else {
                (path, complete)
            }
        };
        self.guide = Some(CachedGuide {
            goal,
            line: line.clone(),
            complete,
        });
        Ok((line, complete))
    }

    #[allow(clippy::too_many_arguments)]
    fn plan(
        &mut self,
        now: Nanos,
        start: &Kinematics,
        yaw: f64,
        from_reference: bool,
        goal: Vector3<f64>,
        kind: TrajectoryKind,
        map: &OccupancyMap,
        outcome: &mut PlanOutcome,
    ) -> Result<(Trajectory, SolveReport), PlanFailure> {
        if !map.contains(start.position) {
            return Err(PlanFailure::StartOutsideMap);
        }
        let mut resolution = self.resolve_goal(map, goal, start.position)?;
        outcome.goal = Some(resolution);
        if kind == TrajectoryKind::TakeOff {
            return self.take_off(now, start, yaw, resolution.planned, map);
        }
        let (guide, complete) =
            self.find_guide(map, start.position, start.velocity, resolution.planned)?;
        if !complete {
            let end = guide.last().unwrap_or(start.position);
            resolution.planned = end;
            resolution.adjustment = GoalAdjustment::StoppedShort {
                short_by_m: (resolution.requested - end).norm(),
            };
            outcome.goal = Some(resolution);
        }
        let horizon = self.config.horizon_m;
        let mut local = guide.sub(0.0, horizon);
        let mut reaches_goal = guide.length() <= horizon + 1e-9;
        if reaches_goal
            && matches!(
                resolution.status,
                GoalStatus::Unknown | GoalStatus::OutsideWindow
            )
        {
            // Never come to rest in space nobody has seen.
            let stop = guide::last_navigable_before_blocked(map, &local).unwrap_or(start.position);
            resolution.adjustment = GoalAdjustment::StoppedShort {
                short_by_m: (resolution.planned - stop).norm(),
            };
            let (s, _) = local.project(stop);
            local = local.sub(0.0, s);
            reaches_goal = false;
            outcome.goal = Some(resolution);
        }
        let target = local.last().unwrap_or(start.position);
        let local = {
            let smooth = guide::cut_corners(&local, CORNER_CUT_M);
            let mut ck = guide::Checker::widened(map, &mut self.solver.field, 0.0);
            if polyline_free(&mut ck, &smooth) {
                smooth
            } else {
                local
            }
        };
        let c = &self.config;
        let accel = c.max_acceleration_m_s2 * c.nominal_acceleration_fraction;
        let nominal = c.max_velocity_m_s * c.nominal_speed_fraction;
        let cruise = nominal;
        // Initial guesses, best first.
        let mut guesses: Vec<Guess> = Vec::new();
        if let (true, Some(active)) = (from_reference, &self.active) {
            let same_goal = (active.goal() - resolution.planned).norm() <= c.goal_tolerance_m
                && active.kind() == kind;
            if same_goal && (active.end_position() - target).norm() <= SAME_POINT_M {
                let dt = active.spline().knot_span_s();
                let elapsed = to_secs(now.saturating_sub(active.start())).max(0.0);
                let j = ((elapsed / dt).floor() as usize)
                    .min(active.spline().segments().saturating_sub(1));
                let q = active.spline().control_points()[j..].to_vec();
                if q.len() >= MIN_OPTIMISABLE {
                    let t0 = active.start().saturating_add(secs(j as f64 * dt));
                    let k0 = active.kinematics(t0);
                    guesses.push((InitialGuess::WarmShift, k0, t0, q, dt));
                }
            } else if same_goal && active.kind() != TrajectoryKind::SafeStop {
                // Previous path from now on, then the guide beyond its end.
                let dt = active.spline().knot_span_s();
                let remaining = to_secs(active.end().saturating_sub(now)).max(0.0);
                let n = (remaining / dt).ceil() as usize;
                let mut pts: Vec<Vector3<f64>> = (0..=n)
                    .map(|k| {
                        active
                            .kinematics(now.saturating_add(secs((k as f64 * dt).min(remaining))))
                            .position
                    })
                    .collect();
                let old = Polyline::new(pts.iter().copied());
                let (s_end, d_end) = guide.project(active.end_position());
                if d_end < 0.2 && old.length() < horizon {
                    let ext = guide.sub(s_end, s_end + (horizon - old.length()));
                    pts.extend(ext.points().iter().skip(1).copied());
                    let path = guide::cut_corners(&Polyline::new(pts), CORNER_CUT_M);
                    let free = {
                        let mut ck = guide::Checker::widened(map, &mut self.solver.field, 0.0);
                        polyline_free(&mut ck, &path)
                    };
                    if free && path.last().is_some_and(|e| (e - target).norm() < 0.5) {
                        let q = profile_control_points(&path, start, c.knot_span_s, cruise, accel);
                        let mut q = q;
                        let nq = q.len();
                        for p in &mut q[nq - 3..] {
                            *p = target;
                        }
                        guesses.push((InitialGuess::WarmExtended, *start, now, q, c.knot_span_s));
                    }
                }
            }
        }
        let q = profile_control_points(&local, start, c.knot_span_s, cruise, accel);
        guesses.push((InitialGuess::Cold, *start, now, q, c.knot_span_s));
        // Last resort: half the cruise speed, more time to swerve or brake.
        let q = profile_control_points(&local, start, c.knot_span_s, 0.5 * cruise, accel);
        guesses.push((InitialGuess::ColdSlow, *start, now, q, c.knot_span_s));

        let yaw_settings = self.yaw_settings();
        let mut last_failure = SolveFailure::NonFinite;
        let mut carried: Option<SolveReport> = None;
        for (how, k0, t0, q, dt) in guesses {
            match self.solver.solve(map, c, &k0, q, dt, how, carried) {
                Ok((spline, report)) => {
                    let traj = Trajectory::new(
                        spline,
                        t0,
                        yaw_at(&self.active, t0, yaw),
                        trajectory::Meta {
                            kind,
                            goal: resolution.planned,
                            reaches_goal,
                            planned_at: now,
                        },
                        &yaw_settings,
                    );
                    return Ok((traj, report));
                }
                Err((failure, report)) => {
                    last_failure = failure;
                    carried = Some(report);
                }
            }
        }
        Err(PlanFailure::Solve(last_failure))
    }
}

/// The yaw of the active trajectory at `t`, else `fallback`.
fn yaw_at(active: &Option<Trajectory>, t: Nanos, fallback: f64) -> f64 {
    active.as_ref().map_or(fallback, |a| a.sample(t).yaw_rad)
}

/// `goal` when inside the window, else the point where the segment from
/// `from` leaves the window (one voxel inside).
fn clip_into_window(map: &OccupancyMap, from: Vector3<f64>, goal: Vector3<f64>) -> Vector3<f64> {
    if map.contains(goal) {
        return goal;
    }
    let (lo, hi) = map.window_bounds_m();
    let inset = Vector3::repeat(map.voxel_size_m());
    let (lo, hi) = (lo + inset, hi - inset);
    let d = goal - from;
    let mut t_max: f64 = 1.0;
    for i in 0..3 {
        if d[i].abs() > 1e-12 {
            let bound = if d[i] > 0.0 { hi[i] } else { lo[i] };
            let t = (bound - from[i]) / d[i];
            if t >= 0.0 {
                t_max = t_max.min(t);
            }
        }
    }
    from + d * t_max.max(0.0)
}

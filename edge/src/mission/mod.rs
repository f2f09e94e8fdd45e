//! Mission state machine: take-off, clause sequencing, and the communication
//! fallback (paper, *Persistent Goal Memory and Low-Frequency Re-grounding*
//! and appendix *Communication Fallback and Safety Policy*).
//!
//! ```text
//!  Idle ─VehicleReady─▶ TakingOff ─TookOff─▶ (mode of the first clause)
//!
//!  Goto clause:   Hovering ◀─AnchorStale── Tracking ◀─AnchorAccepted─┐
//!                    │  ▲                    │  ▲                      │
//!                    │  └─────AnchorStale─── Holding ◀─UpdateMissed────┘
//!                    └ServiceLost─▶ ReturningHome | Landing (failsafe)
//!                                        └─ServiceRecovered─▶ Tracking
//!                                        └─TouchedDown─▶ Landed
//!  any clause ─ClauseCompleted / TargetNotVisible / HoverElapsed /
//!              HomeReached / ClauseLanded / ClauseSkipped─▶ next clause
//!              (or MissionComplete after the last one)
//!  any airborne mode ─VehicleLinkLost─▶ Aborted
//! ```
//!
//! # Rules
//!
//! * An anchor is usable only for the clause it was grounded for: after a
//!   clause change, anchors stamped at or before the change are ignored, so
//!   one persistent anchor never conflates sequential targets.
//! * Anchor age is `now - stamp` with the capture stamp. Age ≤ `hold_s` (4 s)
//!   → `Track`; the mode is `Holding` (refresh requested) when the last
//!   semantic attempt since the anchor was refreshed failed, `Tracking`
//!   otherwise. Age > `hold_s`, or no anchor → `Hovering` at the position
//!   latched on entry, raised to `wait_min_altitude_m` (2.3 m) above the
//!   take-off point when it is lower: a hover does not dodge what moves, so
//!   the UAV waits above the people and bicycles. **`Track` is never
//!   emitted with an anchor older than `hold_s`.**
//! * **Semantic service unavailable** means: no [`SemanticEvent::Reply`] for
//!   longer than `fail_s` (10 s) while a `Goto` clause is active. A reply
//!   that arrives within its deadline proves the service is up whatever its
//!   outcome, including rejections: the cloud and the MLLM answered.
//!   Deadline misses and [`SemanticEvent::ServiceError`] (cloud up, MLLM
//!   not) prove nothing. The silence is counted from the last reply, or from
//!   the moment the UAV started needing the service (the first `Goto` clause
//!   after take-off or after an object-less clause) if that is later. A
//!   service that keeps answering with rejections therefore never triggers
//!   the failsafe: the UAV hovers (safe) and the clause's not-visible rule or
//!   a fresh anchor resolves it.
//! * After `fail_s` of silence the configured failsafe runs
//!   (return-to-home by default, or assisted landing). While it runs the
//!   clause does not advance (flying away makes the target invisible; that
//!   is not evidence against it). If the service replies again after the
//!   failsafe began and a fresh anchor is available, the clause resumes
//!   (`ServiceRecovered`, configurable). Touch-down ends in `Landed`.
//! * A clause ends when the UAV is inside the completion radius of its
//!   anchor, or after three consecutive "target not visible" replies (paper);
//!   object-less clauses end on their own condition (hover duration,
//!   touch-down, home reached) and manoeuvres are skipped.
//! * Bad input (time or anchor stamp going backwards, an anchor from the
//!   future, non-finite positions) is refused with a [`StepError`]; the state
//!   is unchanged and the refusal is counted. Nothing panics.

mod fsm;
mod types;

#[cfg(test)]
mod tests;

pub use types::{
    AnchorInput, FailsafeAction, MissionConfig, Mode, ReplyOutcome, SemanticEvent, StepError,
    StepInput, StepOutput, TrajectoryRequest, Transition, TransitionReason, UpdateMiss,
};

use crate::geometry::FloatComponentwise;
use nalgebra::Vector3;

use crate::clause::{ClauseTracker, Instruction};
use crate::time::{secs, to_secs, Nanos};

/// The mutable part of the mission, kept apart so that a refused step can be
/// shown to change nothing.
#[derive(Debug, Clone, PartialEq)]
struct State {
    mode: Mode,
    last_now: Option<Nanos>,
    home: Vector3<f64>,
    hover_at: Vector3<f64>,
    /// Anchors stamped at or before this belong to an earlier clause.
    clause_started_at: Option<Nanos>,
    newest_anchor_stamp: Option<Nanos>,
    last_reply_at: Option<Nanos>,
    /// Since when a `Goto` clause has needed the service.
    watch_from: Option<Nanos>,
    refresh_pending: Option<UpdateMiss>,
    failsafe_since: Option<Nanos>,
    loiter_until: Nanos,
    completed_on_ground: bool,
}

/// The mission state machine. Sans-I/O: feed it [`StepInput`]s.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    config: MissionConfig,
    hold_nanos: Nanos,
    fail_nanos: Nanos,
    tracker: ClauseTracker,
    state: State,
    rejected_steps: u64,
    last_rejection: Option<StepError>,
}

impl Mission {
    /// A mission in `Idle` for this instruction.
    pub fn new(
        instruction: Instruction,
        config: MissionConfig,
    ) -> Result<Mission, fly0_proto::ConfigError> {
        config.validate()?;
        let tracker = ClauseTracker::new(instruction, config.clause.clone())
            .map_err(|e| e.within("clause"))?;
        Ok(Mission {
            hold_nanos: secs(config.hold_s),
            fail_nanos: secs(config.fail_s),
            config,
            tracker,
            state: State {
                mode: Mode::Idle,
                last_now: None,
                home: Vector3::zeros(),
                hover_at: Vector3::zeros(),
                clause_started_at: None,
                newest_anchor_stamp: None,
                last_reply_at: None,
                watch_from: None,
                refresh_pending: None,
                failsafe_since: None,
                loiter_until: 0,
                completed_on_ground: false,
            },
            rejected_steps: 0,
            last_rejection: None,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &MissionConfig {
        &self.config
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.state.mode
    }

    /// The clause tracker (clauses and active index).
    pub fn clauses(&self) -> &ClauseTracker {
        &self.tracker
    }

    /// Steps refused as bad input so far.
    pub fn rejected_steps(&self) -> u64 {
        self.rejected_steps
    }

    /// The most recent refusal.
    pub fn last_rejection(&self) -> Option<StepError> {
        self.last_rejection
    }

    /// True while a failsafe (return-to-home or landing) is running.
    pub fn failsafe_active(&self) -> bool {
        self.state.failsafe_since.is_some()
    }

    /// The take-off point (world ENU), latched when the vehicle became ready.
    pub fn home(&self) -> Vector3<f64> {
        self.state.home
    }

    /// Advances the state machine by one step.
    pub fn step(&mut self, input: &StepInput) -> Result<StepOutput, StepError> {
        if let Err(error) = self.validate(input) {
            self.rejected_steps = self.rejected_steps.saturating_add(1);
            self.last_rejection = Some(error);
            return Err(error);
        }
        let from = self.state.mode;
        let reason = self.advance(input);
        self.state.last_now = Some(input.now);
        if let Some(anchor) = input.anchor {
            self.state.newest_anchor_stamp = Some(anchor.stamp);
        }
        let transition = reason.map(|reason| Transition {
            at: input.now,
            from,
            to: self.state.mode,
            clause_index: self.tracker.index(),
            reason,
        });
        Ok(self.output(input, transition))
    }

    fn validate(&self, input: &StepInput) -> Result<(), StepError> {
        if let Some(last) = self.state.last_now {
            if input.now < last {
                return Err(StepError::TimeWentBackwards {
                    now: input.now,
                    last,
                });
            }
        }
        if !input.position.is_finite() {
            return Err(StepError::NonFinitePosition);
        }
        if let Some(anchor) = input.anchor {
            if !anchor.goal.is_finite() {
                return Err(StepError::NonFiniteAnchor);
            }
            if anchor.stamp > input.now {
                return Err(StepError::AnchorFromFuture {
                    stamp: anchor.stamp,
                    now: input.now,
                });
            }
            if let Some(last) = self.state.newest_anchor_stamp {
                if anchor.stamp < last {
                    return Err(StepError::AnchorWentBackwards {
                        stamp: anchor.stamp,
                        last,
                    });
                }
            }
        }
        Ok(())
    }

    /// The input anchor if it belongs to the active clause.
    fn clause_anchor(&self, input: &StepInput) -> Option<AnchorInput> {
        input.anchor.filter(|a| {
            self.state
                .clause_started_at
                .is_none_or(|started| a.stamp > started)
        })
    }

    fn fresh(&self, anchor: Option<AnchorInput>, now: Nanos) -> Option<AnchorInput> {
        anchor.filter(|a| now.saturating_sub(a.stamp) <= self.hold_nanos)
    }

    /// Where a waiting hover is held: where the wait began, but no lower
    /// than `wait_min_altitude_m` above the take-off point.
    fn waiting_point(&self) -> Vector3<f64> {
        let at = self.state.hover_at;
        let floor = self.state.home.z + self.config.wait_min_altitude_m;
        Vector3::new(at.x, at.y, at.z.max(floor))
    }

    fn output(&self, input: &StepInput, transition: Option<Transition>) -> StepOutput {
        let now = input.now;
        let mode = self.state.mode;
        let anchor = self.clause_anchor(input);
        let goto_active = self.tracker.active().is_some_and(|c| c.needs_grounding());
        let airborne_goto = goto_active
            && matches!(
                mode,
                Mode::Tracking
                    | Mode::Holding
                    | Mode::Hovering
                    | Mode::ReturningHome
                    | Mode::Landing
            );
        let request = match mode {
            Mode::Idle | Mode::Aborted | Mode::Landed => TrajectoryRequest::Idle,
            Mode::TakingOff => TrajectoryRequest::TakeOff {
                altitude_m: self.state.home.z + self.config.takeoff_altitude_m,
            },
            Mode::Tracking | Mode::Holding => match self.fresh(anchor, now) {
                Some(a) => TrajectoryRequest::Track { goal: a.goal },
                // Unreachable by construction; hovering is the safe answer.
                None => TrajectoryRequest::Hover {
                    at: self.waiting_point(),
                },
            },
            Mode::Hovering => TrajectoryRequest::Hover {
                at: self.waiting_point(),
            },
            // A hover clause is the instruction itself: where it began.
            Mode::Loitering => TrajectoryRequest::Hover {
                at: self.state.hover_at,
            },
            Mode::ReturningHome => TrajectoryRequest::ReturnHome {
                home: self.state.home,
            },
            Mode::Landing => TrajectoryRequest::Land,
            Mode::MissionComplete => {
                if self.state.completed_on_ground {
                    TrajectoryRequest::Idle
                } else {
                    TrajectoryRequest::Hover {
                        at: self.state.hover_at,
                    }
                }
            }
        };
        StepOutput {
            mode,
            request,
            refresh_requested: airborne_goto && mode != Mode::Tracking,
            grounding_wanted: airborne_goto,
            clause_index: self.tracker.index(),
            transition,
            anchor_age_s: anchor.map(|a| to_secs(now.saturating_sub(a.stamp))),
            service_silent_s: if goto_active && !mode.is_terminal() {
                self.service_silence(now).map(to_secs)
            } else {
                None
            },
        }
    }
}

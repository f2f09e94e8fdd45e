//! The transition rules of [`Mission`]; see the module documentation of
//! [`super`] for what they implement.

use nalgebra::Vector3;

use super::{
    AnchorInput, FailsafeAction, Mission, Mode, ReplyOutcome, SemanticEvent, StepInput,
    TransitionReason, UpdateMiss,
};
use crate::clause::{ClauseAdvance, ClauseKind};
use crate::time::{secs, to_secs, Nanos};

impl Mission {
    fn go(&mut self, to: Mode, reason: TransitionReason) -> Option<TransitionReason> {
        self.state.mode = to;
        Some(reason)
    }

    /// The state change of one step; returns the reason of the transition
    /// taken, if any.
    pub(super) fn advance(&mut self, input: &StepInput) -> Option<TransitionReason> {
        let now = input.now;
        let mode = self.state.mode;
        if mode.is_terminal() {
            return None;
        }
        if !input.vehicle_link_ok && mode != Mode::Idle {
            return self.go(Mode::Aborted, TransitionReason::VehicleLinkLost);
        }

        // Semantic bookkeeping, whatever the mode.
        let anchor = self.clause_anchor(input);
        let new_anchor = anchor.is_some_and(|a| Some(a.stamp) != self.state.newest_anchor_stamp);
        let mut visible_update = None;
        match input.event {
            Some(SemanticEvent::Reply(outcome)) => {
                self.state.last_reply_at = Some(now);
                match outcome {
                    ReplyOutcome::Accepted => {
                        self.state.refresh_pending = None;
                        visible_update = Some(true);
                    }
                    ReplyOutcome::Tentative => {
                        self.state.refresh_pending = Some(UpdateMiss::Tentative);
                        visible_update = Some(true);
                    }
                    ReplyOutcome::Rejected { target_visible } => {
                        self.state.refresh_pending = Some(UpdateMiss::Rejected);
                        visible_update = Some(target_visible);
                    }
                }
            }
            Some(SemanticEvent::DeadlineMissed) => {
                self.state.refresh_pending = Some(UpdateMiss::DeadlineMissed);
            }
            Some(SemanticEvent::ServiceError) => {
                self.state.refresh_pending = Some(UpdateMiss::ServiceError);
            }
            None => {}
        }
        if new_anchor {
            self.state.refresh_pending = None;
        }

        match mode {
            Mode::Idle => {
                if input.vehicle_ready && input.vehicle_link_ok {
                    self.state.home = input.position;
                    return self.go(Mode::TakingOff, TransitionReason::VehicleReady);
                }
                None
            }
            Mode::TakingOff => {
                let climbed_m = input.position.z - self.state.home.z;
                if climbed_m >= self.config.takeoff_altitude_m - self.config.takeoff_tolerance_m {
                    self.enter_clause(now, input.position);
                    return Some(TransitionReason::TookOff {
                        altitude_m: climbed_m,
                    });
                }
                None
            }
            _ => self.run_clause(input, anchor, visible_update),
        }
    }

    /// Sets the mode for the (new) active clause.
    fn enter_clause(&mut self, now: Nanos, position: Vector3<f64>) {
        self.state.hover_at = position;
        self.state.failsafe_since = None;
        self.state.refresh_pending = None;
        let Some(clause) = self.tracker.active() else {
            self.state.mode = Mode::MissionComplete;
            self.state.watch_from = None;
            return;
        };
        let (mode, grounded) = match &clause.kind {
            ClauseKind::Goto(_) => (Mode::Hovering, true),
            ClauseKind::Hover { duration_s } => {
                let d = duration_s.unwrap_or(self.config.hover_clause_s);
                self.state.loiter_until = now.saturating_add(secs(d.max(0.0)));
                (Mode::Loitering, false)
            }
            ClauseKind::Land => (Mode::Landing, false),
            ClauseKind::ReturnHome => (Mode::ReturningHome, false),
            ClauseKind::Maneuver => (Mode::Hovering, false),
        };
        self.state.mode = mode;
        if grounded {
            self.state.watch_from.get_or_insert(now);
        } else {
            self.state.watch_from = None;
        }
    }

    /// Ends the active clause and enters the next one.
    fn complete_clause(
        &mut self,
        now: Nanos,
        position: Vector3<f64>,
        reason: TransitionReason,
    ) -> Option<TransitionReason> {
        self.state.clause_started_at = Some(now);
        self.enter_clause(now, position);
        Some(reason)
    }

    fn run_clause(
        &mut self,
        input: &StepInput,
        anchor: Option<AnchorInput>,
        visible_update: Option<bool>,
    ) -> Option<TransitionReason> {
        let now = input.now;
        let index = self.tracker.index();
        let Some(kind) = self.tracker.active().map(|c| c.kind.clone()) else {
            return self.go(
                Mode::MissionComplete,
                TransitionReason::ClauseSkipped { index },
            );
        };
        match kind {
            ClauseKind::Maneuver => {
                self.tracker.advance();
                self.complete_clause(
                    now,
                    input.position,
                    TransitionReason::ClauseSkipped { index },
                )
            }
            ClauseKind::Hover { .. } => {
                if now >= self.state.loiter_until {
                    self.tracker.advance();
                    return self.complete_clause(
                        now,
                        input.position,
                        TransitionReason::HoverElapsed { index },
                    );
                }
                None
            }
            ClauseKind::ReturnHome => {
                let offset = input.position - self.state.home;
                if offset.xy().norm() <= self.config.clause.completion_radius_m {
                    self.tracker.advance();
                    return self.complete_clause(
                        now,
                        input.position,
                        TransitionReason::HomeReached { index },
                    );
                }
                None
            }
            ClauseKind::Land => {
                if input.landed {
                    self.tracker.advance();
                    self.state.clause_started_at = Some(now);
                    self.state.watch_from = None;
                    if self.tracker.is_finished() {
                        self.state.completed_on_ground = true;
                        return self.go(
                            Mode::MissionComplete,
                            TransitionReason::ClauseLanded { index },
                        );
                    }
                    return self.go(Mode::TakingOff, TransitionReason::ClauseLanded { index });
                }
                None
            }
            ClauseKind::Goto(_) => self.run_goto(input, anchor, visible_update),
        }
    }

    fn run_goto(
        &mut self,
        input: &StepInput,
        anchor: Option<AnchorInput>,
        visible_update: Option<bool>,
    ) -> Option<TransitionReason> {
        let now = input.now;
        let fresh = self.fresh(anchor, now);

        if let Some(since) = self.state.failsafe_since {
            if input.landed {
                return self.go(Mode::Landed, TransitionReason::TouchedDown);
            }
            let replied_since = self.state.last_reply_at.is_some_and(|t| t > since);
            let recovered = fresh.filter(|_| self.config.recover_from_failsafe && replied_since);
            if let Some(a) = recovered {
                self.state.failsafe_since = None;
                let age_s = to_secs(now.saturating_sub(a.stamp));
                let to = if self.state.refresh_pending.is_some() {
                    Mode::Holding
                } else {
                    Mode::Tracking
                };
                return self.go(to, TransitionReason::ServiceRecovered { age_s });
            }
            return None;
        }

        if let Some(visible) = visible_update {
            if let Some(ClauseAdvance::NotVisible { index, updates }) =
                self.tracker.on_semantic_update(visible)
            {
                return self.complete_clause(
                    now,
                    input.position,
                    TransitionReason::TargetNotVisible { index, updates },
                );
            }
        }
        if let Some(a) = anchor {
            let distance_m = input.position.metric_distance(&a.goal);
            if let Some(ClauseAdvance::Reached { index, distance_m }) =
                self.tracker.on_distance(distance_m)
            {
                return self.complete_clause(
                    now,
                    input.position,
                    TransitionReason::ClauseCompleted { index, distance_m },
                );
            }
        }

        if let Some(silent) = self.service_silence(now) {
            if silent > self.fail_nanos {
                self.state.failsafe_since = Some(now);
                let to = match self.config.failsafe {
                    FailsafeAction::ReturnHome => Mode::ReturningHome,
                    FailsafeAction::Land => Mode::Landing,
                };
                return self.go(
                    to,
                    TransitionReason::ServiceLost {
                        for_s: to_secs(silent),
                    },
                );
            }
        }

        let mode = self.state.mode;
        match (fresh, self.state.refresh_pending) {
            (Some(a), pending) => {
                let age_s = to_secs(now.saturating_sub(a.stamp));
                match (mode, pending) {
                    (Mode::Tracking, None) | (Mode::Holding, Some(_)) => None,
                    (_, None) => {
                        self.go(Mode::Tracking, TransitionReason::AnchorAccepted { age_s })
                    }
                    (_, Some(miss)) => {
                        self.go(Mode::Holding, TransitionReason::UpdateMissed { miss })
                    }
                }
            }
            (None, _) => {
                if mode == Mode::Hovering {
                    return None;
                }
                self.state.hover_at = input.position;
                let age_s = anchor.map(|a| to_secs(now.saturating_sub(a.stamp)));
                self.go(Mode::Hovering, TransitionReason::AnchorStale { age_s })
            }
        }
    }

    /// Service silence while a `Goto` clause needs the service.
    pub(super) fn service_silence(&self, now: Nanos) -> Option<Nanos> {
        let watch_from = self.state.watch_from?;
        let since = self
            .state
            .last_reply_at
            .map_or(watch_from, |t| t.max(watch_from));
        Some(now.saturating_sub(since))
    }
}

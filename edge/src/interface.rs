//! The semantic-to-geometric interface: one semantic update in, exactly one
//! outcome out. A grounding reply is lifted with its capture, turned into a
//! relation target, projected into free space and offered to the anchor
//! memory; every path ends as accepted, fused, tentative, confirmed, or
//! rejected with a typed reason that the recorder and metrics count.

use fly0_proto::cloud_to_edge::{Outcome, RejectionReason};
use fly0_proto::{ConfigError, Grounding, Relation};
use nalgebra::Vector3;
use thiserror::Error;

use crate::anchor::{Anchor, AnchorDecision, AnchorMemory, Candidate};
use crate::config::CoreConfig;
use crate::goal::{
    raw_target, relation_origin, GoalConfig, GoalRejection, RawTarget, RelationFrame,
};
use crate::lift::{lift, Capture, LiftConfig, LiftRejection, Lifted, RoiScratch};
use crate::mission::{ReplyOutcome, SemanticEvent};
use crate::projection::{FreeSpace, Projected, Projector};
use crate::time::Nanos;

/// Why a semantic update did not touch the anchor.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RejectReason {
    /// The cloud gave no grounding (invalid model output after repair, model
    /// error, deadline, overload, …).
    #[error("cloud rejected the query: {reason:?}: {detail}")]
    Cloud {
        /// The cloud's typed reason.
        reason: RejectionReason,
        /// Its detail.
        detail: String,
    },
    /// The reply's groundings refer to an image of another size than the one
    /// this capture was framed into.
    #[error("reply is for a {got_width}x{got_height} image, the capture was framed at {want_width}x{want_height}")]
    ImageMismatch {
        /// Reply width.
        got_width: u32,
        /// Reply height.
        got_height: u32,
        /// Capture's grounding width.
        want_width: u32,
        /// Capture's grounding height.
        want_height: u32,
    },
    /// A `between` grounding without its second referent.
    #[error("between relation without a second grounded referent")]
    MissingSecondGrounding,
    /// The capture is older than one already applied (timestamps went backwards).
    #[error("capture stamp {stamp} is older than the last applied {last}")]
    OutOfOrder {
        /// This capture.
        stamp: Nanos,
        /// The last applied one.
        last: Nanos,
    },
    /// Lifting refused it.
    #[error(transparent)]
    Lift(#[from] LiftRejection),
    /// No navigable goal for the relation.
    #[error(transparent)]
    Goal(#[from] GoalRejection),
}

impl RejectReason {
    /// A short stable label for counters and the recorder.
    pub fn kind(&self) -> &'static str {
        match self {
            RejectReason::Cloud { reason, .. } => reason.as_str(),
            RejectReason::ImageMismatch { .. } => "image_mismatch",
            RejectReason::MissingSecondGrounding => "missing_second_grounding",
            RejectReason::OutOfOrder { .. } => "out_of_order",
            RejectReason::Lift(l) => match l {
                LiftRejection::LowConfidence { .. } => "low_confidence",
                LiftRejection::CaptureMismatch(_) => "capture_mismatch",
                LiftRejection::EmptySupport => "empty_support",
                LiftRejection::OutsideCamera => "outside_camera",
                LiftRejection::InvalidDepthRatio { .. } => "invalid_depth_ratio",
                LiftRejection::DepthVariance { .. } => "depth_variance",
                LiftRejection::LowWeight { .. } => "low_weight",
            },
            RejectReason::Goal(g) => match g {
                GoalRejection::BelowMinimumAltitude { .. } => "below_minimum_altitude",
                GoalRejection::MissingSecondReferent => "missing_second_referent",
                GoalRejection::NoFreeGoal { .. } => "no_free_goal",
            },
        }
    }
}

/// The one outcome of a semantic update.
#[derive(Debug, Clone, PartialEq)]
pub enum UpdateOutcome {
    /// What the anchor memory did with a valid candidate.
    Anchor(AnchorDecision),
    /// Nothing changed, and why.
    Rejected(RejectReason),
}

impl UpdateOutcome {
    /// A short stable label: `accepted`, `fused`, `tentative`, `confirmed`,
    /// or the rejection's kind.
    pub fn kind(&self) -> &'static str {
        match self {
            UpdateOutcome::Anchor(AnchorDecision::Accepted) => "accepted",
            UpdateOutcome::Anchor(AnchorDecision::Fused { .. }) => "fused",
            UpdateOutcome::Anchor(AnchorDecision::Tentative { .. }) => "tentative",
            UpdateOutcome::Anchor(AnchorDecision::Confirmed { .. }) => "confirmed",
            UpdateOutcome::Rejected(reason) => reason.kind(),
        }
    }

    /// Whether this update is evidence about the clause target's visibility,
    /// for the clause tracker: `Some(false)` when the model could not find it
    /// with enough confidence, `Some(true)` when it was grounded (even if its
    /// depth was unusable), `None` when the update says nothing (cloud or
    /// capture errors).
    pub fn target_visible(&self) -> Option<bool> {
        match self {
            UpdateOutcome::Anchor(_) => Some(true),
            UpdateOutcome::Rejected(reason) => match reason {
                RejectReason::Lift(LiftRejection::LowConfidence { .. })
                | RejectReason::Lift(LiftRejection::OutsideCamera)
                | RejectReason::Lift(LiftRejection::EmptySupport) => Some(false),
                RejectReason::Lift(LiftRejection::CaptureMismatch(_))
                | RejectReason::Cloud { .. }
                | RejectReason::ImageMismatch { .. }
                | RejectReason::OutOfOrder { .. } => None,
                RejectReason::Lift(_)
                | RejectReason::Goal(_)
                | RejectReason::MissingSecondGrounding => Some(true),
            },
        }
    }
}

impl UpdateOutcome {
    /// What this update tells the mission state machine. A reply in which the
    /// model answered proves the semantic service is up, whatever happened to
    /// the answer on the edge; a cloud that could not reach or could not use
    /// its model (model error, deadline, overload, a query it refused) does
    /// not.
    pub fn semantic_event(&self) -> SemanticEvent {
        match self {
            UpdateOutcome::Anchor(AnchorDecision::Tentative { .. }) => {
                SemanticEvent::Reply(ReplyOutcome::Tentative)
            }
            UpdateOutcome::Anchor(_) => SemanticEvent::Reply(ReplyOutcome::Accepted),
            UpdateOutcome::Rejected(RejectReason::Cloud { reason, .. })
                if *reason != RejectionReason::InvalidOutput =>
            {
                SemanticEvent::ServiceError
            }
            UpdateOutcome::Rejected(_) => SemanticEvent::Reply(ReplyOutcome::Rejected {
                target_visible: self.target_visible().unwrap_or(true),
            }),
        }
    }
}

/// Everything one update produced, for the mission, recorder and metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateReport {
    /// The outcome.
    pub outcome: UpdateOutcome,
    /// Whether a new grounding should be requested now (unreliable depth or
    /// a tentative update).
    pub regrounding_requested: bool,
    /// The lifted referent(s), when lifting succeeded.
    pub lifted: Vec<Lifted>,
    /// The raw relation target's first point, when one was produced.
    pub raw_target: Option<Vector3<f64>>,
    /// g_nav, when free-space projection succeeded, or the unobserved raw
    /// target flown towards instead.
    pub goal: Option<Projected>,
    /// The anchor after the update.
    pub anchor: Option<Anchor>,
}

/// The interface core of one mission: configuration, the projector's
/// lattice, the anchor memory of the active clause and reusable buffers.
#[derive(Debug, Clone)]
pub struct InterfaceCore {
    lift: LiftConfig,
    goal: GoalConfig,
    projector: Projector,
    memory: AnchorMemory,
    scratch: RoiScratch,
    last_stamp: Option<Nanos>,
}

impl InterfaceCore {
    /// A core with no anchor, using the lifting, goal and anchor sections.
    /// The whole configuration is validated first: a value that cannot work
    /// (an inverted patch range, a zero lattice step) is refused here rather
    /// than failing later inside an update.
    pub fn new(config: &CoreConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(InterfaceCore {
            lift: config.lift.clone(),
            goal: config.goal.clone(),
            projector: Projector::new(&config.goal),
            memory: AnchorMemory::new(config.anchor.clone()),
            scratch: RoiScratch::new(),
            last_stamp: None,
        })
    }

    /// The current anchor.
    pub fn anchor(&self) -> Option<Anchor> {
        self.memory.anchor()
    }

    /// Whether the active phrase is flagged as a repeated object.
    pub fn repeated_object(&self) -> bool {
        self.memory.repeated()
    }

    /// Whether a tentative candidate awaits confirmation.
    pub fn has_tentative(&self) -> bool {
        self.memory.has_tentative()
    }

    /// The active clause completed: forget its anchor, tentative and
    /// repeated-object flag.
    pub fn reset_clause(&mut self) {
        self.memory.reset();
    }

    /// Applies one grounding reply to the anchor, with the capture the query
    /// was made from and the current map.
    pub fn process(
        &mut self,
        outcome: &Outcome,
        capture: &Capture<'_>,
        map: &impl FreeSpace,
    ) -> UpdateReport {
        let mut trace = Trace::default();
        let (outcome, regrounding_requested) =
            match self.try_process(outcome, capture, map, &mut trace) {
                Ok(decision) => {
                    let tentative = matches!(decision, AnchorDecision::Tentative { .. });
                    (UpdateOutcome::Anchor(decision), tentative)
                }
                Err(reason) => {
                    let unreliable =
                        matches!(&reason, RejectReason::Lift(l) if l.requests_regrounding());
                    if !matches!(reason, RejectReason::OutOfOrder { .. }) {
                        self.memory.note_rejected_update();
                    }
                    (UpdateOutcome::Rejected(reason), unreliable)
                }
            };
        UpdateReport {
            outcome,
            regrounding_requested,
            lifted: trace.lifted,
            raw_target: trace.raw_target,
            goal: trace.goal,
            anchor: self.memory.anchor(),
        }
    }

    fn try_process(
        &mut self,
        outcome: &Outcome,
        capture: &Capture<'_>,
        map: &impl FreeSpace,
        trace: &mut Trace,
    ) -> Result<AnchorDecision, RejectReason> {
        if let Some(last) = self.last_stamp {
            if capture.stamp < last {
                return Err(RejectReason::OutOfOrder {
                    stamp: capture.stamp,
                    last,
                });
            }
        }
        self.last_stamp = Some(capture.stamp);
        let (grounding, second) = groundings(outcome, capture)?;
        let first = lift(grounding, capture, &self.lift, &mut self.scratch)?;
        trace.lifted.push(first);
        let second_lifted = match (grounding.relation(), second) {
            (Relation::Between, None) => return Err(RejectReason::MissingSecondGrounding),
            (Relation::Between, Some(other)) => {
                let lifted = lift(other, capture, &self.lift, &mut self.scratch)?;
                trace.lifted.push(lifted);
                Some(lifted)
            }
            _ => None,
        };
        let body = capture.world_from_body;
        let frame = RelationFrame::freeze(body.translation(), body.yaw_rad(), first.object_world);
        let origin = relation_origin(
            grounding.relation(),
            first.object_world,
            first.half_width_m,
            &frame,
        );
        let raw = raw_target(
            grounding.relation(),
            origin,
            second_lifted.map(|l| l.object_world),
            &frame,
            &self.goal,
        )?;
        trace.raw_target = Some(match &raw {
            RawTarget::Point(p) => *p,
            RawTarget::Ring(ring) => ring.first().copied().unwrap_or(first.object_world),
        });
        let anchor = self.memory.anchor().map(|a| a.position);
        let goal = self.projector.resolve(&raw, anchor, map)?;
        trace.goal = Some(goal);
        // A two-referent candidate is only as trustworthy as its weaker half.
        let (weight, confidence) = match second_lifted {
            Some(other) => (
                first.weight.min(other.weight),
                first.confidence.min(other.confidence),
            ),
            None => (first.weight, first.confidence),
        };
        Ok(self.memory.update(Candidate {
            position: goal.position(),
            object: first.object_world,
            weight,
            confidence,
            bbox: grounding.bbox(),
            viewpoint: first.camera_world,
            stamp: capture.stamp,
        }))
    }
}

/// What the pipeline produced before it stopped, kept for the report.
#[derive(Debug, Default)]
struct Trace {
    lifted: Vec<Lifted>,
    raw_target: Option<Vector3<f64>>,
    goal: Option<Projected>,
}

fn groundings<'o>(
    outcome: &'o Outcome,
    capture: &Capture<'_>,
) -> Result<(&'o Grounding, Option<&'o Grounding>), RejectReason> {
    match outcome {
        Outcome::Rejected { reason, detail } => Err(RejectReason::Cloud {
            reason: *reason,
            detail: detail.clone(),
        }),
        Outcome::Grounded {
            image,
            grounding,
            second,
        } => {
            let want = capture.framing.grounding_size();
            if *image != want {
                return Err(RejectReason::ImageMismatch {
                    got_width: image.width,
                    got_height: image.height,
                    want_width: want.width,
                    want_height: want.height,
                });
            }
            Ok((grounding, second.as_ref()))
        }
    }
}

#[cfg(test)]
mod tests;

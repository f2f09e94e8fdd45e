//! What a grounding ends in: the [`GroundingReply`] built from a result
//! (a grounding, two for "between", or a typed rejection) and the cost of
//! the model calls, for jobs and for the queries rejected before one.

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason, Timings};
use fly0_proto::{Grounding, ImageSize};

use crate::deadline::nanos_to_us;

/// A reply and what a caller may want to know beyond it.
#[derive(Debug, Clone, PartialEq)]
pub struct Grounded {
    /// The reply to send.
    pub reply: GroundingReply,
    /// No connection to the model server could be made at all (the one-shot
    /// CLI exits 2 for it rather than 3).
    pub connection_failed: bool,
}

/// A typed rejection on its way into a reply.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Rejection {
    pub(crate) reason: RejectionReason,
    pub(crate) detail: String,
}

impl Rejection {
    pub(crate) fn new(reason: RejectionReason, detail: impl Into<String>) -> Self {
        Rejection {
            reason,
            detail: detail.into(),
        }
    }
}

/// What the model calls of one query cost.
#[derive(Debug, Default, Clone, PartialEq)]
pub(crate) struct CallStats {
    pub(crate) attempts: u32,
    pub(crate) model_nanos: i64,
    pub(crate) first_call_nanos: Option<i64>,
    pub(crate) connect_failures: u32,
    pub(crate) answers: u32,
}

/// Builds a reply from a result (shared with the rejections of queries
/// that never became a job).
pub(crate) fn build_reply(
    model: &str,
    request_id: u64,
    receipt_nanos: i64,
    end_nanos: i64,
    stats: &CallStats,
    result: Result<(Grounding, Option<Grounding>), Rejection>,
    image: ImageSize,
) -> GroundingReply {
    let total_us = nanos_to_us(end_nanos - receipt_nanos);
    let timings = Timings {
        queue_us: stats
            .first_call_nanos
            .map_or(total_us, |t| nanos_to_us(t - receipt_nanos)),
        model_us: nanos_to_us(stats.model_nanos),
        total_us,
    };
    let outcome = match result {
        Ok((grounding, second)) => Outcome::Grounded {
            image,
            grounding,
            second,
        },
        Err(Rejection { reason, detail }) => Outcome::Rejected { reason, detail },
    };
    GroundingReply {
        request_id,
        model: model.to_owned(),
        attempts: stats.attempts,
        timings,
        outcome,
    }
}

//! Cloud → edge: the grounding reply.
//!
//! The reply to a query is one zenoh reply whose payload is a UTF-8 JSON
//! object (no attachment):
//!
//! ```text
//! {"v":1,
//!  "request_id":42,                        echoed from the query
//!  "model":"Qwen/Qwen2.5-VL-32B-Instruct", the model that answered
//!  "attempts":1,                           model calls made (2 after a schema repair)
//!  "timings":{"queue_us":120,"model_us":612000,"total_us":612300},
//!  "outcome":{"status":"grounded",
//!             "image":{"width":896,"height":896},
//!             "grounding":{"point":[448,512],"box":[400,470,500,560],
//!                          "relation":"front","confidence":0.82},
//!             "second":null}}              the second referent of a `between` clause
//!
//!  "outcome":{"status":"rejected","reason":"invalid_output",
//!             "detail":"missing required field \"box\""}
//! ```
//!
//! Groundings are re-validated on decode against the image size they claim,
//! so a reply holding a [`Grounding`] obeys the contract whoever sent it.

use crate::grounding::{Grounding, ImageSize};
use crate::relation::Relation;
use crate::wire::{decode_json, WireError, PROTOCOL_VERSION};

/// Largest reply accepted.
pub const MAX_REPLY_BYTES: usize = 16 * 1024;
/// Longest model name or rejection detail kept, in bytes.
pub const MAX_TEXT_BYTES: usize = 1024;

/// Where the cloud's time went, in microseconds of the cloud's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timings {
    /// From receipt to the start of the first model call.
    pub queue_us: u64,
    /// Time inside model calls, all attempts together.
    pub model_us: u64,
    /// From receipt to the reply.
    pub total_us: u64,
}

/// Why the cloud gave no grounding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectionReason {
    /// The model's answer broke the contract, also after the repair retry.
    InvalidOutput,
    /// The budget ran out before an answer.
    DeadlineExceeded,
    /// The model server failed (HTTP error, connection refused, bad body).
    ModelError,
    /// The query itself was invalid (corrupt image, empty clause, …).
    BadQuery,
    /// The service is at capacity and shed the query.
    Overloaded,
    /// The query spoke another protocol version.
    UnsupportedVersion,
}

impl RejectionReason {
    /// The wire token, also a stable metrics label.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectionReason::InvalidOutput => "invalid_output",
            RejectionReason::DeadlineExceeded => "deadline_exceeded",
            RejectionReason::ModelError => "model_error",
            RejectionReason::BadQuery => "bad_query",
            RejectionReason::Overloaded => "overloaded",
            RejectionReason::UnsupportedVersion => "unsupported_version",
        }
    }
}

/// What the query produced.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A valid grounding (two for a `between` clause).
    Grounded {
        /// The image the pixel coordinates refer to.
        image: ImageSize,
        /// The grounding (the first referent of a `between` clause).
        grounding: Grounding,
        /// The second referent of a `between` clause.
        second: Option<Grounding>,
    },
    /// No grounding, and why.
    Rejected {
        /// The typed reason.
        reason: RejectionReason,
        /// Human-readable detail (the parser error, the HTTP status, …).
        detail: String,
    },
}

/// A grounding reply.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundingReply {
    /// The query's request id.
    pub request_id: u64,
    /// The model that answered (or would have).
    pub model: String,
    /// Model calls made.
    pub attempts: u32,
    /// Where the time went.
    pub timings: Timings,
    /// The result.
    pub outcome: Outcome,
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplyWire {
    v: u32,
    request_id: u64,
    model: String,
    attempts: u32,
    timings: Timings,
    outcome: OutcomeWire,
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(tag = "status", rename_all = "snake_case", deny_unknown_fields)]
enum OutcomeWire {
    Grounded {
        image: ImageSize,
        grounding: GroundingWire,
        second: Option<GroundingWire>,
    },
    Rejected {
        reason: RejectionReason,
        detail: String,
    },
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct GroundingWire {
    point: [f64; 2],
    #[serde(rename = "box")]
    bbox: [f64; 4],
    relation: Relation,
    confidence: f64,
}

impl From<&Grounding> for GroundingWire {
    fn from(g: &Grounding) -> Self {
        let (p, b) = (g.point(), g.bbox());
        GroundingWire {
            point: [p.x, p.y],
            bbox: [b.x1, b.y1, b.x2, b.y2],
            relation: g.relation(),
            confidence: g.confidence(),
        }
    }
}

impl GroundingWire {
    fn validate(self, field: &'static str, image: ImageSize) -> Result<Grounding, WireError> {
        Grounding::new(self.point, self.bbox, self.relation, self.confidence, image).map_err(
            |error| WireError::InvalidField {
                field,
                detail: error.to_string(),
            },
        )
    }
}

impl GroundingReply {
    /// Encodes the reply payload.
    pub fn encode(&self) -> Vec<u8> {
        let outcome = match &self.outcome {
            Outcome::Grounded {
                image,
                grounding,
                second,
            } => OutcomeWire::Grounded {
                image: *image,
                grounding: grounding.into(),
                second: second.as_ref().map(GroundingWire::from),
            },
            Outcome::Rejected { reason, detail } => OutcomeWire::Rejected {
                reason: *reason,
                detail: truncate(detail),
            },
        };
        let wire = ReplyWire {
            v: PROTOCOL_VERSION,
            request_id: self.request_id,
            model: truncate(&self.model),
            attempts: self.attempts,
            timings: self.timings,
            outcome,
        };
        serde_json::to_vec(&wire)
            .expect("invariant: plain structs with string keys always serialise")
    }

    /// Decodes and validates a reply payload.
    pub fn decode(payload: &[u8]) -> Result<Self, WireError> {
        let wire: ReplyWire = decode_json(payload, "reply", MAX_REPLY_BYTES)?;
        let outcome = match wire.outcome {
            OutcomeWire::Grounded {
                image,
                grounding,
                second,
            } => Outcome::Grounded {
                image,
                grounding: grounding.validate("outcome.grounding", image)?,
                second: second
                    .map(|g| g.validate("outcome.second", image))
                    .transpose()?,
            },
            OutcomeWire::Rejected { reason, detail } => Outcome::Rejected { reason, detail },
        };
        Ok(GroundingReply {
            request_id: wire.request_id,
            model: wire.model,
            attempts: wire.attempts,
            timings: wire.timings,
            outcome,
        })
    }
}

/// Cuts free text to [`MAX_TEXT_BYTES`] on a character boundary so that a
/// runaway error body cannot push a reply past [`MAX_REPLY_BYTES`].
fn truncate(text: &str) -> String {
    let mut end = text.len().min(MAX_TEXT_BYTES);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grounding() -> Grounding {
        Grounding::new(
            [448.0, 512.0],
            [400.0, 470.0, 500.0, 560.0],
            Relation::Front,
            0.82,
            ImageSize::GROUNDING,
        )
        .unwrap()
    }

    fn grounded() -> GroundingReply {
        GroundingReply {
            request_id: 42,
            model: "Qwen/Qwen2.5-VL-32B-Instruct".into(),
            attempts: 1,
            timings: Timings {
                queue_us: 120,
                model_us: 612_000,
                total_us: 612_300,
            },
            outcome: Outcome::Grounded {
                image: ImageSize::GROUNDING,
                grounding: grounding(),
                second: None,
            },
        }
    }

    fn rejected() -> GroundingReply {
        GroundingReply {
            outcome: Outcome::Rejected {
                reason: RejectionReason::InvalidOutput,
                detail: "missing required field \"box\"".into(),
            },
            attempts: 2,
            ..grounded()
        }
    }

    fn edited(edit: impl FnOnce(&mut serde_json::Value)) -> Result<GroundingReply, WireError> {
        let mut json: serde_json::Value = serde_json::from_slice(&grounded().encode()).unwrap();
        edit(&mut json);
        GroundingReply::decode(&serde_json::to_vec(&json).unwrap())
    }

    #[test]
    fn round_trips() {
        for reply in [grounded(), rejected()] {
            assert_eq!(GroundingReply::decode(&reply.encode()).unwrap(), reply);
        }
        let mut between = grounded();
        if let Outcome::Grounded { second, .. } = &mut between.outcome {
            *second = Some(grounding());
        }
        assert_eq!(GroundingReply::decode(&between.encode()).unwrap(), between);
    }

    #[test]
    fn wire_shape_is_the_documented_one() {
        let json: serde_json::Value = serde_json::from_slice(&grounded().encode()).unwrap();
        assert_eq!(json["v"], 1);
        assert_eq!(json["outcome"]["status"], "grounded");
        assert_eq!(json["outcome"]["grounding"]["box"][2], 500.0);
        assert_eq!(json["outcome"]["grounding"]["relation"], "front");
        let json: serde_json::Value = serde_json::from_slice(&rejected().encode()).unwrap();
        assert_eq!(json["outcome"]["status"], "rejected");
        assert_eq!(json["outcome"]["reason"], "invalid_output");
    }

    #[test]
    fn invalid_groundings_in_a_reply_are_refused() {
        let err =
            edited(|j| j["outcome"]["grounding"]["box"] = serde_json::json!([500, 0, 400, 50]))
                .unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField {
                field: "outcome.grounding",
                ..
            }
        ));
        let err = edited(|j| j["outcome"]["grounding"]["confidence"] = 3.into()).unwrap_err();
        assert!(matches!(err, WireError::InvalidField { .. }));
        let err = edited(|j| j["outcome"]["grounding"]["relation"] = "atop".into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
    }

    #[test]
    fn malformed_replies_are_refused() {
        let err = edited(|j| j["v"] = 0.into()).unwrap_err();
        assert_eq!(err, WireError::UnsupportedVersion { got: 0 });
        let err = edited(|j| j["outcome"]["status"] = "maybe".into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let err = edited(|j| j["outcome"]["extra"] = 1.into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let err = edited(|j| {
            j.as_object_mut()
                .unwrap()
                .remove("timings")
                .map(|_| ())
                .unwrap_or(())
        })
        .unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let full = grounded().encode();
        for cut in [0, 1, full.len() / 2, full.len() - 1] {
            assert!(GroundingReply::decode(&full[..cut]).is_err(), "cut {cut}");
        }
        let mut trailing = full.clone();
        trailing.extend_from_slice(b"{}");
        assert!(matches!(
            GroundingReply::decode(&trailing),
            Err(WireError::Malformed { .. })
        ));
        assert!(matches!(
            GroundingReply::decode(&vec![b' '; MAX_REPLY_BYTES + 1]),
            Err(WireError::TooLarge { .. })
        ));
    }

    #[test]
    fn runaway_text_is_cut_to_fit() {
        let mut reply = rejected();
        reply.outcome = Outcome::Rejected {
            reason: RejectionReason::ModelError,
            detail: "é".repeat(100_000),
        };
        let bytes = reply.encode();
        assert!(bytes.len() < MAX_REPLY_BYTES);
        assert!(GroundingReply::decode(&bytes).is_ok());
    }
}

//! Mission input on `fly0/uav/{uav}/mission`: a zenoh `get` whose payload
//! is the instruction as UTF-8 text. The answer is one reply:
//!
//! ```text
//! ok:    {"mission_id": 3, "clauses": ["fly to the front of the red car", "hover above the bushes"]}
//! error: {"error": "busy", "detail": "mission 2 is flying (mode Tracking)"}      (reply_err)
//! ```
//!
//! `error` is one of `empty`, `not_utf8`, `too_long`, `instruction` (the
//! clause parser refused it), `busy` (a mission is flying: a new one is
//! accepted while the current one is `Idle` or has ended), `shutting_down`.

use serde::Serialize;
use thiserror::Error;

/// Longest instruction accepted (bytes). An operator's sentence is far
/// shorter; the clause parser and the prompt should never see megabytes.
pub const MAX_INSTRUCTION_BYTES: usize = 2048;

/// Why a mission request was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MissionRefusal {
    /// No payload, or only white space.
    #[error("the instruction is empty")]
    Empty,
    /// The payload is not UTF-8 text.
    #[error("the instruction is not UTF-8 text: {0}")]
    NotUtf8(String),
    /// Longer than [`MAX_INSTRUCTION_BYTES`].
    #[error("the instruction is {0} bytes, more than {MAX_INSTRUCTION_BYTES}")]
    TooLong(usize),
    /// The clause parser (or the pilot's configuration) refused it.
    #[error("{0}")]
    Instruction(String),
    /// A mission is in flight.
    #[error("mission {mission_id} is flying (mode {mode}); send a new one once it ends")]
    Busy {
        /// The flying mission.
        mission_id: u64,
        /// Its mode.
        mode: String,
    },
    /// The edge is shutting down (its exit action is under way).
    #[error("the edge is shutting down")]
    ShuttingDown,
}

impl MissionRefusal {
    /// The stable token in the error reply.
    pub fn kind(&self) -> &'static str {
        match self {
            MissionRefusal::Empty => "empty",
            MissionRefusal::NotUtf8(_) => "not_utf8",
            MissionRefusal::TooLong(_) => "too_long",
            MissionRefusal::Instruction(_) => "instruction",
            MissionRefusal::Busy { .. } => "busy",
            MissionRefusal::ShuttingDown => "shutting_down",
        }
    }

    /// The error reply's payload.
    pub fn to_json(&self) -> Vec<u8> {
        let wire = RefusalWire {
            error: self.kind(),
            detail: self.to_string(),
        };
        serde_json::to_vec(&wire).unwrap_or_default()
    }
}

#[derive(Serialize)]
struct RefusalWire {
    error: &'static str,
    detail: String,
}

/// The instruction text of a request payload, trimmed.
pub fn parse_request(payload: &[u8]) -> Result<String, MissionRefusal> {
    if payload.len() > MAX_INSTRUCTION_BYTES {
        return Err(MissionRefusal::TooLong(payload.len()));
    }
    let text = std::str::from_utf8(payload).map_err(|e| MissionRefusal::NotUtf8(e.to_string()))?;
    let text = text.trim();
    if text.is_empty() {
        return Err(MissionRefusal::Empty);
    }
    Ok(text.to_owned())
}

/// The success reply.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MissionAccepted {
    /// Unique within this service's run, from 1.
    pub mission_id: u64,
    /// The clauses the instruction was split into, in order.
    pub clauses: Vec<String>,
}

impl MissionAccepted {
    /// The reply payload.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    #[test]
    fn a_request_is_trimmed_utf8_text() {
        assert_eq!(
            parse_request(b"  fly to the red car\n").unwrap(),
            "fly to the red car"
        );
        assert_eq!(
            parse_request("vole vers l'arbre élevé".as_bytes()).unwrap(),
            "vole vers l'arbre élevé"
        );
    }

    #[test]
    fn empty_binary_and_huge_requests_are_refused_with_their_kind() {
        assert_eq!(parse_request(b"").unwrap_err(), MissionRefusal::Empty);
        assert_eq!(parse_request(b" \t\n").unwrap_err(), MissionRefusal::Empty);
        let err = parse_request(&[0xff, 0xfe, 0x00]).unwrap_err();
        assert_eq!(err.kind(), "not_utf8");
        let long = vec![b'a'; MAX_INSTRUCTION_BYTES + 1];
        assert_eq!(
            parse_request(&long).unwrap_err(),
            MissionRefusal::TooLong(MAX_INSTRUCTION_BYTES + 1)
        );
        assert!(parse_request(&vec![b'a'; MAX_INSTRUCTION_BYTES]).is_ok());
    }

    #[test]
    fn replies_are_the_documented_json() {
        let ok = MissionAccepted {
            mission_id: 3,
            clauses: vec!["fly to the car".into(), "land".into()],
        };
        let v: Value = serde_json::from_slice(&ok.to_json()).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"mission_id": 3, "clauses": ["fly to the car", "land"]})
        );
        let busy = MissionRefusal::Busy {
            mission_id: 2,
            mode: "Tracking".into(),
        };
        let v: Value = serde_json::from_slice(&busy.to_json()).unwrap();
        assert_eq!(v["error"], "busy");
        assert!(v["detail"].as_str().unwrap().contains("mission 2"));
    }
}

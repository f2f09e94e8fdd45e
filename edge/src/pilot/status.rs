//! What the pilot reports: counters and the status snapshot published at
//! ≥ 5 Hz by the service (mode, active clause, anchor and its age, last
//! outcome and its reason).

use crate::mission::Mode;
use crate::time::Nanos;

/// Counters since the pilot was built. Every refused input and discarded
/// reply is counted here as well as logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct PilotCounters {
    /// LiDAR scans inserted.
    pub scans: u64,
    /// LiDAR scans refused (stamp going backwards, non-finite pose).
    pub scans_refused: u64,
    /// Camera frames accepted as the latest capture.
    pub frames: u64,
    /// Camera frames refused (size mismatch, out of order).
    pub frames_refused: u64,
    /// Grounding queries sent.
    pub queries: u64,
    /// Queries that could not be built (JPEG encoding, wire checks).
    pub queries_failed: u64,
    /// Replies applied to the anchor memory (any outcome).
    pub replies: u64,
    /// Applied replies whose target lay where the map had no evidence yet
    /// (beyond the window or unseen), so the goal is flown towards
    /// unverified.
    #[serde(default)]
    pub goals_unobserved: u64,
    /// Replies discarded: late, unknown or for an ended clause.
    pub replies_discarded: u64,
    /// Queries given up at the edge's deadline, or earlier when they ended
    /// with no reply.
    pub deadline_misses: u64,
    /// Of those, the queries that ended with no reply before the deadline.
    pub queries_unanswered: u64,
    /// Start sequences PX4 refused (each is asked again later).
    pub start_refusals: u64,
    /// Mission steps refused as bad input.
    pub steps_refused: u64,
    /// Planner steps refused as bad input.
    pub plans_refused: u64,
}

/// A status snapshot.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PilotStatus {
    /// When it was taken (edge clock, ns).
    pub stamp_nanos: Nanos,
    /// The instruction being flown.
    pub instruction: String,
    /// Mission mode.
    pub mode: Mode,
    /// Active clause index (`clause_count` once finished).
    pub clause_index: usize,
    /// Number of clauses.
    pub clause_count: usize,
    /// The active clause's text.
    pub clause: Option<String>,
    /// The active clause's anchor (world ENU, m).
    pub anchor_m: Option<[f64; 3]>,
    /// Its age from the capture it was refreshed with (s).
    pub anchor_age_s: Option<f64>,
    /// Kind of the last semantic outcome (`accepted`, `fused`, `rejected`, …).
    pub last_outcome: Option<String>,
    /// Its detail: the rejection reason, or the kind again.
    pub last_detail: Option<String>,
    /// The outstanding query.
    pub pending_request: Option<u64>,
    /// Counters.
    pub counters: PilotCounters,
}

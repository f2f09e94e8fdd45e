//! Per-episode metrics: one [`FlightRecord`] scored against its
//! [`Episode`]'s ground truth. The definitions (also in `sim/README.md`):
//!
//! * **navigation error** NE: 3D distance from the last sample to the final
//!   clause's endpoint (the paper's x_goal; for multi-step, only the last
//!   clause decides success, as in the paper's formula);
//! * **collision**: the record's flag, or any sample with clearance ≤ 0;
//! * **safety abort**: the record's flag, or a clearance violation (any
//!   sample below [`SAFETY_CLEARANCE_M`], where the paper's pilot
//!   intervenes);
//! * **timed out**: the record's flag, or a flight longer than the budget;
//! * **success**: NE < the episode's success radius and none of the three;
//!   **SR@2m** the same with 2 m;
//! * **SPL** (Anderson et al.): `S · ℓ / max(p, ℓ)` with `ℓ` the episode's
//!   reference path and `p` the flown path (sum of sample-to-sample
//!   distances); **path ratio** `p / ℓ`;
//! * **minimum clearance** over the samples; **near miss** below
//!   [`NEAR_MISS_CLEARANCE_M`];
//! * **jerk**: RMS over the flight of `6 · p[t_i, …, t_i+3]`, the third
//!   divided difference of the sampled true positions (exact for cubic
//!   motion at any sample spacing; for uniform samples it is `Δ³p / Δt³`).
//!   It depends on the sample rate: record at the planner's 50 Hz;
//! * **replanning rate**: replans per minute of flight (`end − first
//!   sample`);
//! * **false lock**: the anchor samples are a step function (each holds
//!   until the next sample, the last until the end). An anchor is wrong when
//!   it is more than [`FALSE_LOCK_DISTANCE_M`] (3D) from the true endpoint of
//!   the clause it is active for. A wrong *run* is a maximal stretch of
//!   consecutive wrong samples of the same clause (the anchor may move
//!   inside it); a correct anchor, no anchor or a clause change ends it. A
//!   run lasting strictly more than [`FALSE_LOCK_MIN_S`] is a false-lock
//!   event; the episode has a false lock if it has one;
//! * **P95 goal age**: nearest-rank 95th percentile of the per-tick ages;
//! * **clauses reached**: clause endpoints passed within the success radius,
//!   in order (diagnostic; not part of success).

use fly0_edge::geometry::FloatComponentwise;
use fly0_proto::Relation;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{
    FlightRecord, MetricsError, Result, FALSE_LOCK_DISTANCE_M, FALSE_LOCK_MIN_S,
    NEAR_MISS_CLEARANCE_M, SAFETY_CLEARANCE_M,
};
use crate::episode::{Episode, InstructionType, STRICT_RADIUS_M};

/// The metrics of one flight of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeMetrics {
    /// The episode.
    pub episode_id: String,
    /// The run's seed.
    pub seed: u64,
    /// The episode's type.
    pub instruction_type: InstructionType,
    /// The episode's clause relations.
    pub relations: Vec<Relation>,
    /// Nested / compositional (the paper's per-relation row): two or more
    /// relation-bearing clauses, or a relation about a landmark-disambiguated
    /// referent.
    pub compositional: bool,
    /// Success (5 m, safe, in time).
    pub success: bool,
    /// Success with the 2 m tolerance.
    pub success_2m: bool,
    /// Navigation error (m).
    pub navigation_error_m: f64,
    /// Collision.
    pub collision: bool,
    /// Safety abort (flag or clearance violation).
    pub safety_abort: bool,
    /// Timed out.
    pub timed_out: bool,
    /// Success weighted by path length.
    pub spl: f64,
    /// Flown path length (m).
    pub path_length_m: f64,
    /// The episode's reference path length (m).
    pub reference_path_m: f64,
    /// Flown / reference path length; `None` when the reference is 0.
    pub path_ratio: Option<f64>,
    /// Minimum clearance (m); `None` when no sample had an obstacle near.
    pub min_clearance_m: Option<f64>,
    /// Near miss.
    pub near_miss: bool,
    /// RMS jerk (m/s³); `None` with fewer than four samples.
    pub jerk_rms_m_s3: Option<f64>,
    /// Flight duration (s).
    pub duration_s: f64,
    /// Replans per minute; `None` for a zero-length flight.
    pub replans_per_min: Option<f64>,
    /// At least one false-lock event.
    pub false_lock: bool,
    /// Number of false-lock events.
    pub false_lock_events: u32,
    /// Longest wrong-anchor run (s).
    pub longest_wrong_anchor_s: f64,
    /// P95 goal age (s); `None` without samples.
    pub goal_age_p95_s: Option<f64>,
    /// Fallback events.
    pub fallback_events: u32,
    /// Semantic queries.
    pub semantic_queries: u32,
    /// Queries the edge gave up on (no reply by its deadline).
    #[serde(default)]
    pub queries_given_up: u32,
    /// Replies the edge discarded (late, unknown, ended clause).
    #[serde(default)]
    pub replies_discarded: u32,
    /// Queries the network path lost (lock-step with a network scenario).
    #[serde(default)]
    pub queries_lost: Option<u32>,
    /// Replies the network path lost (lock-step with a network scenario).
    #[serde(default)]
    pub replies_lost: Option<u32>,
    /// Time hovering (s), the first hover after take-off included.
    #[serde(default)]
    pub hover_s: Option<f64>,
    /// Returns home begun.
    #[serde(default)]
    pub return_home_count: Option<u32>,
    /// Clause endpoints reached in order.
    pub clauses_reached: usize,
}

/// Clearances at or above this are "nothing near" (m).
const FAR_CLEARANCE_M: f64 = 1e5;

fn seconds(nanos: i64) -> f64 {
    // Division, not multiplication by 1e-9 (inexact in binary): 3 s of
    // nanoseconds must be exactly 3.0 for the strict false-lock threshold.
    nanos as f64 / 1e9
}

fn finite3(p: [f64; 3], field: impl FnOnce() -> String) -> Result<Vector3<f64>> {
    let v = Vector3::from(p);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(MetricsError::NonFinite(field()))
    }
}

/// Nearest-rank percentile `q` (0–100) of `values` (finite).
pub fn percentile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((q / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted.get(rank.clamp(1, sorted.len()) - 1).copied()
}

/// RMS of `6 · p[t_i..t_i+3]` over the samples (see the module doc).
pub fn jerk_rms(times_s: &[f64], positions: &[Vector3<f64>]) -> Option<f64> {
    let n = times_s.len().min(positions.len());
    if n < 4 {
        return None;
    }
    let first: Vec<Vector3<f64>> = (0..n - 1)
        .map(|i| (positions[i + 1] - positions[i]) / (times_s[i + 1] - times_s[i]))
        .collect();
    let second: Vec<Vector3<f64>> = (0..n - 2)
        .map(|i| (first[i + 1] - first[i]) / (times_s[i + 2] - times_s[i]))
        .collect();
    let sum: f64 = (0..n - 3)
        .map(|i| {
            let third = (second[i + 1] - second[i]) / (times_s[i + 3] - times_s[i]);
            (6.0 * third).norm_squared()
        })
        .sum();
    Some((sum / (n - 3) as f64).sqrt())
}

/// The false-lock analysis of an anchor timeline: (events, longest run s).
fn false_locks(episode: &Episode, record: &FlightRecord) -> Result<(u32, f64)> {
    let clauses = episode.clauses.len();
    let mut events = 0;
    let mut longest: f64 = 0.0;
    // (clause, start time) of the current wrong run.
    let mut run: Option<(usize, i64)> = None;
    let close = |run: &mut Option<(usize, i64)>, at: i64, events: &mut u32, longest: &mut f64| {
        if let Some((_, start)) = run.take() {
            let length = seconds(at.saturating_sub(start));
            *longest = longest.max(length);
            if length > FALSE_LOCK_MIN_S {
                *events += 1;
            }
        }
    };
    for (i, a) in record.anchors.iter().enumerate() {
        if i > 0 && a.t_nanos < record.anchors[i - 1].t_nanos {
            return Err(MetricsError::AnchorTimeDecreasing(i));
        }
        let truth = episode
            .clauses
            .get(a.clause)
            .ok_or(MetricsError::NoSuchClause {
                index: i,
                clause: a.clause,
                clauses,
            })?;
        let wrong = match a.anchor_m {
            Some(p) => {
                let p = finite3(p, || format!("anchors[{i}].anchor_m"))?;
                (p - Vector3::from(truth.endpoint_m)).norm() > FALSE_LOCK_DISTANCE_M
            }
            None => false,
        };
        match (run, wrong) {
            (Some((clause, _)), true) if clause == a.clause => {}
            (_, true) => {
                close(&mut run, a.t_nanos, &mut events, &mut longest);
                run = Some((a.clause, a.t_nanos));
            }
            (_, false) => close(&mut run, a.t_nanos, &mut events, &mut longest),
        }
    }
    let end = record
        .end_t_nanos
        .max(record.anchors.last().map_or(i64::MIN, |a| a.t_nanos));
    close(&mut run, end, &mut events, &mut longest);
    Ok((events, longest))
}

/// Scores one flight against its episode's ground truth.
pub fn evaluate(episode: &Episode, record: &FlightRecord) -> Result<EpisodeMetrics> {
    if record.episode_id != episode.id {
        return Err(MetricsError::WrongEpisode {
            episode: episode.id.clone(),
            record: record.episode_id.clone(),
        });
    }
    let goal = episode.goal_m().ok_or(MetricsError::NoClause)?;
    let goal = finite3(goal, || "episode goal".into())?;
    let first = record.samples.first().ok_or(MetricsError::NoSamples)?;
    let mut positions = Vec::with_capacity(record.samples.len());
    let mut times = Vec::with_capacity(record.samples.len());
    let mut min_clearance = f64::INFINITY;
    for (i, s) in record.samples.iter().enumerate() {
        if i > 0 && s.t_nanos <= record.samples[i - 1].t_nanos {
            return Err(MetricsError::TimeNotIncreasing(i));
        }
        positions.push(finite3(s.position_m, || {
            format!("samples[{i}].position_m")
        })?);
        if s.clearance_m.is_nan() {
            return Err(MetricsError::NonFinite(format!("samples[{i}].clearance_m")));
        }
        min_clearance = min_clearance.min(s.clearance_m);
        times.push(seconds(s.t_nanos.saturating_sub(first.t_nanos)));
    }
    for (i, age) in record.goal_age_s.iter().enumerate() {
        if !age.is_finite() {
            return Err(MetricsError::NonFinite(format!("goal_age_s[{i}]")));
        }
    }
    let last_t = record.samples.last().map_or(first.t_nanos, |s| s.t_nanos);
    if record.end_t_nanos < last_t {
        return Err(MetricsError::EndBeforeLastSample);
    }
    let duration_s = seconds(record.end_t_nanos.saturating_sub(first.t_nanos));
    let final_position = positions.last().copied().unwrap_or(goal);
    let navigation_error_m = (final_position - goal).norm();
    let collision = record.collided || min_clearance <= 0.0;
    let safety_abort = record.safety_abort || min_clearance < SAFETY_CLEARANCE_M;
    let timed_out = record.timed_out || duration_s > episode.time_budget_s;
    let safe = !collision && !safety_abort && !timed_out;
    let success = safe && navigation_error_m < episode.success_radius_m;
    let success_2m = safe && navigation_error_m < STRICT_RADIUS_M;
    let path_length_m: f64 = positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let reference = episode.reference_path_m;
    let spl = if !success {
        0.0
    } else if path_length_m.max(reference) > 0.0 {
        reference / path_length_m.max(reference)
    } else {
        1.0
    };
    let path_ratio = (reference > 0.0).then(|| path_length_m / reference);
    let min_clearance_m = (min_clearance < FAR_CLEARANCE_M).then_some(min_clearance);
    let near_miss = min_clearance < NEAR_MISS_CLEARANCE_M;
    let replans_per_min =
        (duration_s > 0.0).then(|| f64::from(record.replans) / (duration_s / 60.0));
    let (false_lock_events, longest_wrong_anchor_s) = false_locks(episode, record)?;
    let mut clauses_reached = 0;
    for p in &positions {
        let Some(c) = episode.clauses.get(clauses_reached) else {
            break;
        };
        if (*p - Vector3::from(c.endpoint_m)).norm() < episode.success_radius_m {
            clauses_reached += 1;
        }
    }
    let relation_bearing = episode
        .relations
        .iter()
        .filter(|r| **r != Relation::None)
        .count();
    let landmark_relation = episode
        .clauses
        .iter()
        .any(|c| c.landmark.is_some() && c.relation != Relation::None);
    Ok(EpisodeMetrics {
        episode_id: episode.id.clone(),
        seed: record.seed,
        instruction_type: episode.instruction_type,
        relations: episode.relations.clone(),
        compositional: relation_bearing >= 2 || landmark_relation,
        success,
        success_2m,
        navigation_error_m,
        collision,
        safety_abort,
        timed_out,
        spl,
        path_length_m,
        reference_path_m: reference,
        path_ratio,
        min_clearance_m,
        near_miss,
        jerk_rms_m_s3: jerk_rms(&times, &positions),
        duration_s,
        replans_per_min,
        false_lock: false_lock_events > 0,
        false_lock_events,
        longest_wrong_anchor_s,
        goal_age_p95_s: percentile(&record.goal_age_s, 95.0),
        fallback_events: record.fallback_events,
        semantic_queries: record.semantic_queries,
        queries_given_up: record.queries_given_up,
        replies_discarded: record.replies_discarded,
        queries_lost: record.queries_lost,
        replies_lost: record.replies_lost,
        hover_s: record.hover_s,
        return_home_count: record.return_home_count,
        clauses_reached,
    })
}

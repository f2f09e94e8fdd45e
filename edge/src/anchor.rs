//! Persistent goal memory (paper, *Persistent Goal Memory and Low-Frequency
//! Re-grounding*): confidence-weighted fusion, the anchor-jump consistency
//! check with tentative updates and their confirmation, and repeated-object
//! detection.

use fly0_proto::PixelBox;
use nalgebra::Vector3;

use crate::time::{secs, Nanos};

/// Bound on the repeated-object cache, whatever the update rate: at the
/// nominal 0.5–1 Hz the 10 s window holds about ten candidates.
const MAX_CACHE_ENTRIES: usize = 64;

/// Anchor-memory constants (paper appendix *Fixed constants*).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AnchorConfig {
    /// α_min: the least a valid update moves the anchor.
    pub alpha_min: f64,
    /// α_max: the most a single update moves the anchor.
    pub alpha_max: f64,
    /// τ_jump: residual above which an ambiguous update is only tentative, m.
    pub jump_m: f64,
    /// τ_agree: agreement radius for confirming a tentative update, m.
    pub agree_m: f64,
    /// Centre of the "close to the decision boundary" confidence interval.
    pub boundary_confidence: f64,
    /// Half-width of that interval.
    pub boundary_margin: f64,
    /// Rolling window of the repeated-object cache, s.
    pub repeated_window_s: f64,
    /// Two candidates farther apart than this mark a phrase repeated, m.
    pub repeated_separation_m: f64,
    /// … or whose boxes overlap less than this.
    pub repeated_iou: f64,
    /// … provided both have a model confidence above this.
    pub repeated_min_confidence: f64,
    /// Camera displacement that makes a later observation a *second
    /// viewpoint* for confirming a tentative update, m. One metre of baseline
    /// changes the bearing to a target 10 m away by about 6°, enough for a
    /// wrong-instance depth error to disagree.
    pub viewpoint_baseline_m: f64,
    /// A tentative candidate older than this is dropped unconfirmed, s.
    pub tentative_ttl_s: f64,
}

impl Default for AnchorConfig {
    fn default() -> Self {
        AnchorConfig {
            alpha_min: 0.20,
            alpha_max: 0.80,
            jump_m: 3.0,
            agree_m: 1.0,
            boundary_confidence: 0.55,
            boundary_margin: 0.10,
            repeated_window_s: 10.0,
            repeated_separation_m: 1.5,
            repeated_iou: 0.3,
            repeated_min_confidence: 0.45,
            viewpoint_baseline_m: 1.0,
            tentative_ttl_s: 10.0,
        }
    }
}

/// The persistent metric anchor ḡ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// ḡ in the world frame.
    pub position: Vector3<f64>,
    /// Capture stamp of the last update that refreshed it.
    pub refreshed_at: Nanos,
}

impl Anchor {
    /// Age at `now` (never negative).
    pub fn age(&self, now: Nanos) -> Nanos {
        (now - self.refreshed_at).max(0)
    }
}

/// One navigable candidate g_nav for the anchor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// g_nav.
    pub position: Vector3<f64>,
    /// The lifted object g_obj (the first referent's) that g_nav was derived
    /// from: the repeated-object test compares objects, not goals, because a
    /// relation goal such as `front` moves with the viewpoint while its
    /// object stays put.
    pub object: Vector3<f64>,
    /// Semantic-geometric confidence w.
    pub weight: f64,
    /// Model-reported confidence c.
    pub confidence: f64,
    /// The grounded box, for the repeated-object IoU test.
    pub bbox: PixelBox,
    /// Camera centre at capture, for the second-viewpoint test.
    pub viewpoint: Vector3<f64>,
    /// Capture stamp.
    pub stamp: Nanos,
}

/// How a tentative update got confirmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Confirmation {
    /// The very next update agreed within τ_agree.
    Consecutive,
    /// A later update from a viewpoint at least the baseline away agreed.
    SecondViewpoint,
}

/// What one candidate did to the memory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnchorDecision {
    /// First anchor of the clause.
    Accepted,
    /// Fused with weight α; ρ was the residual.
    Fused {
        /// α = clip(w, α_min, α_max).
        alpha: f64,
        /// ρ = |g_nav − ḡ|.
        residual_m: f64,
    },
    /// Held back: a jump while ambiguous. The anchor is kept and a new
    /// grounding is requested.
    Tentative {
        /// ρ.
        residual_m: f64,
        /// Why it counts as ambiguous: the phrase is repeated.
        repeated: bool,
        /// … or the confidence is close to the decision boundary.
        near_boundary: bool,
    },
    /// A tentative candidate confirmed: the anchor replaced.
    Confirmed {
        /// How.
        by: Confirmation,
    },
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    candidate: Candidate,
    /// Whether the update right after it is still to come.
    awaiting_next: bool,
}

#[derive(Debug, Clone, Copy)]
struct CacheEntry {
    object: Vector3<f64>,
    bbox: PixelBox,
    confidence: f64,
    stamp: Nanos,
}

/// The memory of one clause: anchor, pending tentative candidate, and the
/// repeated-object cache of its head phrase.
#[derive(Debug, Clone)]
pub struct AnchorMemory {
    config: AnchorConfig,
    anchor: Option<Anchor>,
    pending: Option<Pending>,
    cache: Vec<CacheEntry>,
    repeated: bool,
}

impl AnchorMemory {
    /// An empty memory.
    pub fn new(config: AnchorConfig) -> Self {
        AnchorMemory {
            config,
            anchor: None,
            pending: None,
            cache: Vec::new(),
            repeated: false,
        }
    }

    /// The current anchor.
    pub fn anchor(&self) -> Option<Anchor> {
        self.anchor
    }

    /// Whether the active phrase is flagged as a repeated object.
    pub fn repeated(&self) -> bool {
        self.repeated
    }

    /// Whether a tentative candidate awaits confirmation.
    pub fn has_tentative(&self) -> bool {
        self.pending.is_some()
    }

    /// Forgets everything: the clause changed (the repeated flag lasts
    /// "until the active clause is completed").
    pub fn reset(&mut self) {
        self.anchor = None;
        self.pending = None;
        self.cache.clear();
        self.repeated = false;
    }

    /// Records that an update produced no candidate (rejected): the next
    /// candidate is no longer *consecutive* to a pending tentative one.
    pub fn note_rejected_update(&mut self) {
        if let Some(pending) = &mut self.pending {
            pending.awaiting_next = false;
        }
    }

    /// Applies one validated candidate. The caller has checked that stamps
    /// do not go backwards.
    pub fn update(&mut self, candidate: Candidate) -> AnchorDecision {
        self.observe_for_repeats(&candidate);
        self.expire_pending(candidate.stamp);
        let Some(anchor) = self.anchor else {
            self.set_anchor(candidate.position, candidate.stamp);
            return AnchorDecision::Accepted;
        };
        let residual_m = (candidate.position - anchor.position).norm();
        if let Some(decision) = self.try_confirm(&candidate) {
            return decision;
        }
        let near_boundary = (candidate.confidence - self.config.boundary_confidence).abs()
            <= self.config.boundary_margin + 1e-12;
        if residual_m > self.config.jump_m && (self.repeated || near_boundary) {
            self.pending = Some(Pending {
                candidate,
                awaiting_next: true,
            });
            return AnchorDecision::Tentative {
                residual_m,
                repeated: self.repeated,
                near_boundary,
            };
        }
        self.note_rejected_update();
        let alpha = candidate
            .weight
            .clamp(self.config.alpha_min, self.config.alpha_max);
        let fused = alpha * candidate.position + (1.0 - alpha) * anchor.position;
        self.set_anchor(fused, candidate.stamp);
        AnchorDecision::Fused { alpha, residual_m }
    }

    fn set_anchor(&mut self, position: Vector3<f64>, stamp: Nanos) {
        self.anchor = Some(Anchor {
            position,
            refreshed_at: stamp,
        });
    }

    /// A candidate that agrees with the pending tentative one confirms it,
    /// either as the next update or from a second viewpoint. The new anchor
    /// is the mean of the two agreeing observations.
    fn try_confirm(&mut self, candidate: &Candidate) -> Option<AnchorDecision> {
        let pending = self.pending?;
        let tentative = pending.candidate;
        if (candidate.position - tentative.position).norm() > self.config.agree_m {
            return None;
        }
        let by = if pending.awaiting_next {
            Confirmation::Consecutive
        } else if (candidate.viewpoint - tentative.viewpoint).norm()
            >= self.config.viewpoint_baseline_m
        {
            Confirmation::SecondViewpoint
        } else {
            return None;
        };
        self.pending = None;
        self.set_anchor(
            0.5 * (candidate.position + tentative.position),
            candidate.stamp,
        );
        Some(AnchorDecision::Confirmed { by })
    }

    fn expire_pending(&mut self, now: Nanos) {
        let ttl = secs(self.config.tentative_ttl_s);
        if self.pending.is_some_and(|p| now - p.candidate.stamp > ttl) {
            self.pending = None;
        }
    }

    /// Adds the candidate to the 10 s cache and flags the phrase repeated when
    /// it competes with a cached one: more than 1.5 m apart or box IoU below
    /// 0.3, both with c above 0.45.
    fn observe_for_repeats(&mut self, candidate: &Candidate) {
        let window = secs(self.config.repeated_window_s);
        self.cache
            .retain(|entry| candidate.stamp - entry.stamp <= window);
        let confident = |c: f64| c > self.config.repeated_min_confidence;
        if confident(candidate.confidence) {
            let competing = self.cache.iter().any(|entry| {
                confident(entry.confidence)
                    && ((entry.object - candidate.object).norm()
                        > self.config.repeated_separation_m
                        || entry.bbox.iou(&candidate.bbox) < self.config.repeated_iou)
            });
            self.repeated |= competing;
        }
        if self.cache.len() == MAX_CACHE_ENTRIES {
            self.cache.remove(0);
        }
        self.cache.push(CacheEntry {
            object: candidate.object,
            bbox: candidate.bbox,
            confidence: candidate.confidence,
            stamp: candidate.stamp,
        });
    }
}

#[cfg(test)]
mod tests;

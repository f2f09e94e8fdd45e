//! Which clause is active, and when to move on.

use fly0_proto::config_error::{at_least, positive_finite};
use fly0_proto::ConfigError;

use super::{Clause, Instruction};

/// Clause-advance constants.
///
/// `completion_radius_m` = 1.5 m. The paper names a completion radius but not
/// its value. Success is "within 5 m" and the stricter relation metric is
/// SR@2m, so the radius must sit below 2 m with room for the anchor's own
/// error: 1.5 m leaves 0.5 m of margin to SR@2m (and 3.5 m to the 5 m
/// criterion). It is also larger than the obstacle inflation (0.45 m) plus
/// the projection lattice step (0.25 m), so an anchor projected next to an
/// obstacle can still be entered, and it is well above VIO and tracking
/// noise (decimetres), so the next clause starts without the vehicle having
/// to settle exactly on the point.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClauseTrackerConfig {
    /// Distance from the clause anchor at which the clause is complete (m).
    pub completion_radius_m: f64,
    /// Consecutive "target not visible" semantic updates that end a clause
    /// (paper: three).
    pub not_visible_updates: u32,
}

impl Default for ClauseTrackerConfig {
    fn default() -> Self {
        ClauseTrackerConfig {
            completion_radius_m: 1.5,
            not_visible_updates: 3,
        }
    }
}

impl ClauseTrackerConfig {
    /// Checks the values. Zero not-visible updates would end every clause at
    /// once.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive_finite("completion_radius_m", self.completion_radius_m)?;
        at_least("not_visible_updates", self.not_visible_updates, 1)
    }
}

/// Why the tracker moved past a clause.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum ClauseAdvance {
    /// The UAV came within the completion radius of the clause anchor.
    Reached {
        /// Index of the completed clause.
        index: usize,
        /// Distance to the anchor when it was reached (m).
        distance_m: f64,
    },
    /// The target was not visible for this many consecutive updates.
    NotVisible {
        /// Index of the abandoned clause.
        index: usize,
        /// Consecutive not-visible updates counted.
        updates: u32,
    },
    /// The caller ended the clause ([`ClauseTracker::advance`]).
    Forced {
        /// Index of the ended clause.
        index: usize,
    },
}

/// Holds the clause list and the active index.
#[derive(Debug, Clone, PartialEq)]
pub struct ClauseTracker {
    config: ClauseTrackerConfig,
    clauses: Vec<Clause>,
    index: usize,
    not_visible: u32,
}

impl ClauseTracker {
    /// A tracker at the first clause.
    pub fn new(instruction: Instruction, config: ClauseTrackerConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(ClauseTracker {
            config,
            clauses: instruction.into_clauses(),
            index: 0,
            not_visible: 0,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ClauseTrackerConfig {
        &self.config
    }

    /// All clauses.
    pub fn clauses(&self) -> &[Clause] {
        &self.clauses
    }

    /// Index of the active clause; equals `clauses().len()` once finished.
    pub fn index(&self) -> usize {
        self.index
    }

    /// The active clause, `None` once every clause is done.
    pub fn active(&self) -> Option<&Clause> {
        self.clauses.get(self.index)
    }

    /// True when every clause is done.
    pub fn is_finished(&self) -> bool {
        self.index >= self.clauses.len()
    }

    /// Consecutive not-visible updates of the active clause so far.
    pub fn not_visible_count(&self) -> u32 {
        self.not_visible
    }

    /// Feeds one semantic update of the active clause: `visible` is false when
    /// the outcome says the target was not found (a rejection for no
    /// detection). Three in a row (config) end the clause; a visible update
    /// resets the count.
    pub fn on_semantic_update(&mut self, visible: bool) -> Option<ClauseAdvance> {
        if self.is_finished() {
            return None;
        }
        if visible {
            self.not_visible = 0;
            return None;
        }
        self.not_visible = self.not_visible.saturating_add(1);
        if self.not_visible >= self.config.not_visible_updates {
            let advance = ClauseAdvance::NotVisible {
                index: self.index,
                updates: self.not_visible,
            };
            self.next();
            return Some(advance);
        }
        None
    }

    /// Feeds the distance from the UAV to the active clause's anchor; ends the
    /// clause inside the completion radius. Non-finite distances are ignored.
    pub fn on_distance(&mut self, distance_to_anchor_m: f64) -> Option<ClauseAdvance> {
        if self.is_finished() || !distance_to_anchor_m.is_finite() {
            return None;
        }
        if distance_to_anchor_m <= self.config.completion_radius_m {
            let advance = ClauseAdvance::Reached {
                index: self.index,
                distance_m: distance_to_anchor_m,
            };
            self.next();
            return Some(advance);
        }
        None
    }

    /// Ends the active clause for a reason the caller owns (a hover that
    /// elapsed, a landing that touched down, a manoeuvre that is skipped).
    pub fn advance(&mut self) -> Option<ClauseAdvance> {
        if self.is_finished() {
            return None;
        }
        let advance = ClauseAdvance::Forced { index: self.index };
        self.next();
        Some(advance)
    }

    fn next(&mut self) {
        self.index += 1;
        self.not_visible = 0;
    }
}

//! Semantic scheduler: when the next grounding query is due (paper,
//! *Persistent Goal Memory and Low-Frequency Re-grounding*).
//!
//! * Nominal cadence 0.5 Hz (one query every 2 s).
//! * Elevated cadence 1.0 Hz (every 1 s) while the UAV is closer than 12 m
//!   to the anchor, while depth uncertainty is high, or while the active
//!   clause's head noun is flagged as a repeated object.
//! * An immediate re-grounding request (after an unreliable or tentative
//!   update, a missed deadline, or a new clause) makes a query due as soon as
//!   none is in flight and at least the elevated period (1 s) has passed
//!   since the previous query was sent: "right away, but never faster than
//!   1 Hz". In effect it selects the elevated cadence for the next query.
//! * Periods run from send to send. At most one query is outstanding: one is
//!   in flight from [`SemanticScheduler::on_sent`] until
//!   [`SemanticScheduler::on_reply_or_deadline`]; the caller owns the
//!   deadline (the query's budget) and reports whichever comes first. A reply
//!   slower than the period therefore delays the next query rather than
//!   stacking queries up.
//!
//! Sans-I/O: `now` is always an argument; nothing here reads a clock.

use fly0_proto::config_error::{at_most_field, non_negative_finite, positive_finite};
use fly0_proto::ConfigError;

use crate::time::{secs, to_secs, Nanos};

/// Scheduler constants; the defaults are the paper's.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleConfig {
    /// Period of the nominal cadence, seconds (0.5 Hz → 2 s).
    pub nominal_period_s: f64,
    /// Period of the elevated cadence and floor of immediate re-grounding,
    /// seconds (1.0 Hz → 1 s).
    pub elevated_period_s: f64,
    /// Distance to the anchor below which the elevated cadence applies (m).
    pub near_target_m: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig {
            nominal_period_s: 2.0,
            elevated_period_s: 1.0,
            near_target_m: 12.0,
        }
    }
}

impl ScheduleConfig {
    /// Checks the values (named within the `[schedule]` section).
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive_finite("nominal_period_s", self.nominal_period_s)?;
        positive_finite("elevated_period_s", self.elevated_period_s)?;
        // The elevated cadence is the faster one: a longer period would
        // slow queries down exactly when they matter most.
        at_most_field(
            "elevated_period_s",
            self.elevated_period_s,
            "nominal_period_s",
            self.nominal_period_s,
        )?;
        non_negative_finite("near_target_m", self.near_target_m)
    }
}

/// What the scheduler is told at each decision; plain values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ScheduleInputs {
    /// Distance from the UAV to the current anchor (m); `None` without an
    /// anchor. A non-finite value counts as unknown (not near).
    pub distance_to_anchor_m: Option<f64>,
    /// The last lift had high depth uncertainty (variance above threshold).
    pub high_depth_uncertainty: bool,
    /// The active clause's head noun is flagged as a repeated object.
    pub repeated_object: bool,
    /// Immediate re-grounding requested (unreliable or tentative update,
    /// missed deadline, new clause, mission refresh request).
    pub regrounding_requested: bool,
}

/// Which rule sets the cadence; the first that applies in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Cadence {
    /// Immediate re-grounding, floored at the elevated period.
    Regrounding,
    /// Repeated-object ambiguity: elevated.
    RepeatedObject,
    /// High depth uncertainty: elevated.
    DepthUncertainty,
    /// Within `near_target_m` of the anchor: elevated.
    NearTarget,
    /// None of the above: nominal.
    Nominal,
}

impl Cadence {
    /// True for every cadence but [`Cadence::Nominal`].
    pub fn is_elevated(self) -> bool {
        self != Cadence::Nominal
    }
}

/// Misuse of the scheduler; the state is unchanged when one is returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// `now` is earlier than a time already seen.
    #[error("time went backwards: now {now} ns < last {last} ns")]
    TimeWentBackwards {
        /// The time given.
        now: Nanos,
        /// The latest time seen before.
        last: Nanos,
    },
    /// A query is already in flight; at most one is allowed.
    #[error("a query is already in flight since {since} ns")]
    QueryInFlight {
        /// When the outstanding query was sent.
        since: Nanos,
    },
    /// A query was sent sooner than the elevated period after the previous.
    #[error("query sent {since_last_nanos} ns after the previous one, minimum is {min_nanos} ns")]
    TooSoon {
        /// Time since the previous send.
        since_last_nanos: Nanos,
        /// The elevated period.
        min_nanos: Nanos,
    },
    /// A reply or deadline was reported with no query in flight.
    #[error("no query is in flight")]
    NoQueryInFlight,
}

/// Decides when the next grounding query is due.
#[derive(Debug, Clone, PartialEq)]
pub struct SemanticScheduler {
    config: ScheduleConfig,
    nominal_nanos: Nanos,
    elevated_nanos: Nanos,
    last_sent: Option<Nanos>,
    in_flight_since: Option<Nanos>,
    last_event: Option<Nanos>,
}

impl SemanticScheduler {
    /// A scheduler with nothing sent yet: the first query is due at once.
    pub fn new(config: ScheduleConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(SemanticScheduler {
            nominal_nanos: secs(config.nominal_period_s),
            elevated_nanos: secs(config.elevated_period_s),
            config,
            last_sent: None,
            in_flight_since: None,
            last_event: None,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ScheduleConfig {
        &self.config
    }

    /// The rule that sets the cadence for these inputs.
    pub fn cadence(&self, inputs: &ScheduleInputs) -> Cadence {
        let near = inputs
            .distance_to_anchor_m
            .is_some_and(|d| d.is_finite() && d < self.config.near_target_m);
        if inputs.regrounding_requested {
            Cadence::Regrounding
        } else if inputs.repeated_object {
            Cadence::RepeatedObject
        } else if inputs.high_depth_uncertainty {
            Cadence::DepthUncertainty
        } else if near {
            Cadence::NearTarget
        } else {
            Cadence::Nominal
        }
    }

    /// Send-to-send period for these inputs, nanoseconds.
    pub fn period(&self, inputs: &ScheduleInputs) -> Nanos {
        if self.cadence(inputs).is_elevated() {
            self.elevated_nanos
        } else {
            self.nominal_nanos
        }
    }

    /// Send-to-send period for these inputs, seconds.
    pub fn period_s(&self, inputs: &ScheduleInputs) -> f64 {
        to_secs(self.period(inputs))
    }

    /// True while a query is outstanding.
    pub fn in_flight(&self) -> bool {
        self.in_flight_since.is_some()
    }

    /// When the outstanding query was sent.
    pub fn in_flight_since(&self) -> Option<Nanos> {
        self.in_flight_since
    }

    /// When the last query was sent.
    pub fn last_sent(&self) -> Option<Nanos> {
        self.last_sent
    }

    /// Earliest time the next query may be sent for these inputs: `None`
    /// while one is in flight, `Nanos::MIN` when nothing was ever sent.
    pub fn next_due_at(&self, inputs: &ScheduleInputs) -> Option<Nanos> {
        if self.in_flight() {
            return None;
        }
        Some(match self.last_sent {
            None => Nanos::MIN,
            Some(sent) => sent.saturating_add(self.period(inputs)),
        })
    }

    /// True when a query should be sent now. False while one is in flight,
    /// and false (never a panic) when `now` is earlier than a time already
    /// seen.
    pub fn due(&self, now: Nanos, inputs: &ScheduleInputs) -> bool {
        if self.last_event.is_some_and(|last| now < last) {
            return false;
        }
        self.next_due_at(inputs).is_some_and(|at| now >= at)
    }

    fn check_time(&self, now: Nanos) -> Result<(), ScheduleError> {
        match self.last_event {
            Some(last) if now < last => Err(ScheduleError::TimeWentBackwards { now, last }),
            _ => Ok(()),
        }
    }

    /// Records that a query was sent at `now`. Refused while another is in
    /// flight or sooner than the elevated period after the previous send.
    pub fn on_sent(&mut self, now: Nanos) -> Result<(), ScheduleError> {
        self.check_time(now)?;
        if let Some(since) = self.in_flight_since {
            return Err(ScheduleError::QueryInFlight { since });
        }
        if let Some(sent) = self.last_sent {
            let since_last_nanos = now.saturating_sub(sent);
            if since_last_nanos < self.elevated_nanos {
                return Err(ScheduleError::TooSoon {
                    since_last_nanos,
                    min_nanos: self.elevated_nanos,
                });
            }
        }
        self.last_sent = Some(now);
        self.in_flight_since = Some(now);
        self.last_event = Some(now);
        Ok(())
    }

    /// Records that the outstanding query got its reply (any outcome) or
    /// passed its deadline at `now`.
    pub fn on_reply_or_deadline(&mut self, now: Nanos) -> Result<(), ScheduleError> {
        self.check_time(now)?;
        if self.in_flight_since.is_none() {
            return Err(ScheduleError::NoQueryInFlight);
        }
        self.in_flight_since = None;
        self.last_event = Some(now);
        Ok(())
    }
}

#[cfg(test)]
mod tests;

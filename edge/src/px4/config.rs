//! Configuration of the PX4 link: connection, ids and protocol timings.
//! Defaults follow PX4 and MAVLink conventions; the TOML section overrides
//! any subset and unknown keys are an error.
//!
//! ```toml
//! # [px4]
//! connection = "udpin:0.0.0.0:14540"  # udpin:HOST:PORT | udpout:HOST:PORT | serial:DEV:BAUD
//! system_id = 1                       # ours: same system as the autopilot (MAVLink convention)
//! component_id = 191                  # MAV_COMP_ID_ONBOARD_COMPUTER
//! target_system_id = 1                # the PX4
//! target_component_id = 1             # MAV_COMP_ID_AUTOPILOT1
//! heartbeat_period_s = 1.0
//! setpoint_rate_hz = 50.0
//! offboard_warmup_s = 1.1
//! setpoint_stale_s = 0.5
//! ack_timeout_s = 1.0
//! command_retries = 3
//! in_progress_timeout_s = 10.0
//! link_timeout_s = 3.0
//! ```

use thiserror::Error;

use crate::time::{secs, Nanos};

/// Connection, ids and timings of the offboard link.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Px4Config {
    /// Where the autopilot is: `udpin:HOST:PORT`, `udpout:HOST:PORT` or
    /// `serial:DEVICE:BAUD` (see [`super::ConnectionAddress`]). Default
    /// `udpin:0.0.0.0:14540`, where PX4 SITL and PX4's onboard UDP link
    /// send to.
    pub connection: String,
    /// Our MAVLink system id. Default 1: a companion computer shares the
    /// system id of the autopilot it sits on.
    pub system_id: u8,
    /// Our component id. Default 191, `MAV_COMP_ID_ONBOARD_COMPUTER`.
    pub component_id: u8,
    /// The autopilot's system id. Default 1 (PX4 `MAV_SYS_ID`).
    pub target_system_id: u8,
    /// The autopilot's component id. Default 1, `MAV_COMP_ID_AUTOPILOT1`.
    /// 0 accepts any component of the target system.
    pub target_component_id: u8,
    /// Our heartbeat period (s). MAVLink asks for ≥ 1 Hz. Default 1 s.
    pub heartbeat_period_s: f64,
    /// Setpoint stream rate (Hz). Default 50 Hz, the planner's rate; PX4
    /// needs > 2 Hz to stay in OFFBOARD.
    pub setpoint_rate_hz: f64,
    /// How long the stream runs before OFFBOARD may be requested (s). PX4
    /// refuses OFFBOARD without a live stream; Fly0's rule is ≥ 1 s. Default
    /// 1.1 s: 0.1 s of margin so the autopilot, whose receive times jitter,
    /// has seen ≥ 1 s of stream too.
    pub offboard_warmup_s: f64,
    /// A setpoint older than this (s) is streamed with its velocity and
    /// acceleration feed-forward zeroed (position hold at the last target).
    /// Default 0.5 s (25 missed planner cycles).
    pub setpoint_stale_s: f64,
    /// Wait for `COMMAND_ACK` before a retransmission (s). Default 1 s.
    pub ack_timeout_s: f64,
    /// Retransmissions after the first send (each with `confirmation` + 1).
    /// Default 3, so at most 4 sends.
    pub command_retries: u8,
    /// After `MAV_RESULT_IN_PROGRESS`, the longest wait for the final ack
    /// (s). Default 10 s.
    pub in_progress_timeout_s: f64,
    /// No vehicle heartbeat for longer than this (s) is a lost link.
    /// Default 3 s.
    pub link_timeout_s: f64,
}

impl Default for Px4Config {
    fn default() -> Self {
        Px4Config {
            connection: "udpin:0.0.0.0:14540".to_owned(),
            system_id: 1,
            component_id: 191,
            target_system_id: 1,
            target_component_id: 1,
            heartbeat_period_s: 1.0,
            setpoint_rate_hz: 50.0,
            offboard_warmup_s: 1.1,
            setpoint_stale_s: 0.5,
            ack_timeout_s: 1.0,
            command_retries: 3,
            in_progress_timeout_s: 10.0,
            link_timeout_s: 3.0,
        }
    }
}

/// A PX4 link configuration that cannot work.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Px4ConfigError {
    /// The TOML does not parse or names an unknown key.
    #[error("px4 config: {0}")]
    Toml(String),
    /// A duration or rate is not finite and > 0.
    #[error("px4 config: {field} must be finite and > 0, got {value}")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A rule between two values is broken.
    #[error("px4 config: {0}")]
    Inconsistent(&'static str),
}

/// The timings in nanoseconds, checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Timing {
    pub heartbeat_period: Nanos,
    pub setpoint_period: Nanos,
    pub offboard_warmup: Nanos,
    pub setpoint_stale: Nanos,
    pub ack_timeout: Nanos,
    pub in_progress_timeout: Nanos,
    pub link_timeout: Nanos,
}

impl Px4Config {
    /// Parses a `[px4]` table's contents and validates it.
    pub fn from_toml(text: &str) -> Result<Self, Px4ConfigError> {
        let config: Px4Config =
            toml::from_str(text).map_err(|e| Px4ConfigError::Toml(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value (the connection string is checked when the link
    /// opens).
    pub fn validate(&self) -> Result<(), Px4ConfigError> {
        self.timing().map(|_| ())
    }

    pub(crate) fn timing(&self) -> Result<Timing, Px4ConfigError> {
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(value)
            } else {
                Err(Px4ConfigError::NotPositive { field, value })
            }
        };
        let heartbeat = positive("heartbeat_period_s", self.heartbeat_period_s)?;
        let rate = positive("setpoint_rate_hz", self.setpoint_rate_hz)?;
        let timing = Timing {
            heartbeat_period: secs(heartbeat),
            setpoint_period: secs(1.0 / rate),
            offboard_warmup: secs(positive("offboard_warmup_s", self.offboard_warmup_s)?),
            setpoint_stale: secs(positive("setpoint_stale_s", self.setpoint_stale_s)?),
            ack_timeout: secs(positive("ack_timeout_s", self.ack_timeout_s)?),
            in_progress_timeout: secs(positive(
                "in_progress_timeout_s",
                self.in_progress_timeout_s,
            )?),
            link_timeout: secs(positive("link_timeout_s", self.link_timeout_s)?),
        };
        if heartbeat > 1.0 {
            return Err(Px4ConfigError::Inconsistent(
                "heartbeat_period_s must be <= 1 s (MAVLink: at least 1 Hz)",
            ));
        }
        if rate <= 2.0 {
            return Err(Px4ConfigError::Inconsistent(
                "setpoint_rate_hz must be > 2 Hz or PX4 leaves OFFBOARD",
            ));
        }
        if self.offboard_warmup_s < 1.0 {
            return Err(Px4ConfigError::Inconsistent(
                "offboard_warmup_s must be >= 1 s (setpoints before OFFBOARD)",
            ));
        }
        if timing.setpoint_period == 0 {
            return Err(Px4ConfigError::Inconsistent("setpoint_rate_hz is too high"));
        }
        Ok(timing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_conventional() {
        let config = Px4Config::default();
        config.validate().unwrap();
        assert_eq!((config.system_id, config.component_id), (1, 191));
        assert_eq!(
            (config.target_system_id, config.target_component_id),
            (1, 1)
        );
        let timing = config.timing().unwrap();
        assert_eq!(timing.setpoint_period, 20_000_000);
        assert_eq!(timing.link_timeout, 3_000_000_000);
    }

    #[test]
    fn toml_overrides_and_rejects_typos() {
        let config = Px4Config::from_toml("connection = \"udpout:10.0.0.2:14580\"\n").unwrap();
        assert_eq!(config.connection, "udpout:10.0.0.2:14580");
        assert_eq!(config.setpoint_rate_hz, 50.0);
        assert!(matches!(
            Px4Config::from_toml("setpoint_rate = 50.0"),
            Err(Px4ConfigError::Toml(_))
        ));
    }

    #[test]
    fn rejects_unsafe_values() {
        let bad = |config: Px4Config| config.validate().is_err();
        assert!(bad(Px4Config {
            offboard_warmup_s: 0.5,
            ..Default::default()
        }));
        assert!(bad(Px4Config {
            setpoint_rate_hz: 1.0,
            ..Default::default()
        }));
        assert!(bad(Px4Config {
            heartbeat_period_s: 2.0,
            ..Default::default()
        }));
        assert!(bad(Px4Config {
            ack_timeout_s: f64::NAN,
            ..Default::default()
        }));
        assert!(bad(Px4Config {
            link_timeout_s: 0.0,
            ..Default::default()
        }));
    }
}

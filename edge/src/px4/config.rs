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

use fly0_proto::config_error::{check, positive_finite, Rule};
use fly0_proto::ConfigError;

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
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Px4Config =
            toml::from_str(text).map_err(|e| ConfigError::parse("px4 config", e))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value (the connection string is checked when the link
    /// opens). Fields are named within the `[px4]` section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.timing().map(|_| ())
    }

    pub(crate) fn timing(&self) -> Result<Timing, ConfigError> {
        for (field, value) in [
            ("heartbeat_period_s", self.heartbeat_period_s),
            ("setpoint_rate_hz", self.setpoint_rate_hz),
            ("offboard_warmup_s", self.offboard_warmup_s),
            ("setpoint_stale_s", self.setpoint_stale_s),
            ("ack_timeout_s", self.ack_timeout_s),
            ("in_progress_timeout_s", self.in_progress_timeout_s),
            ("link_timeout_s", self.link_timeout_s),
        ] {
            positive_finite(field, value)?;
        }
        let rate = self.setpoint_rate_hz;
        check(
            self.heartbeat_period_s <= 1.0,
            "heartbeat_period_s",
            self.heartbeat_period_s,
            || Rule::Other("must be at most 1 s (MAVLink: at least 1 Hz)".into()),
        )?;
        check(rate > 2.0, "setpoint_rate_hz", rate, || {
            Rule::Other("must be above 2 Hz or PX4 leaves OFFBOARD".into())
        })?;
        check(
            self.offboard_warmup_s >= 1.0,
            "offboard_warmup_s",
            self.offboard_warmup_s,
            || Rule::Other("must be at least 1 s (setpoints before OFFBOARD)".into()),
        )?;
        let timing = Timing {
            heartbeat_period: secs(self.heartbeat_period_s),
            setpoint_period: secs(1.0 / rate),
            offboard_warmup: secs(self.offboard_warmup_s),
            setpoint_stale: secs(self.setpoint_stale_s),
            ack_timeout: secs(self.ack_timeout_s),
            in_progress_timeout: secs(self.in_progress_timeout_s),
            link_timeout: secs(self.link_timeout_s),
        };
        // A rate so high that its period rounds to 0 ns would stream
        // setpoints without pause.
        check(timing.setpoint_period > 0, "setpoint_rate_hz", rate, || {
            Rule::Other("is too high (its period rounds to 0 ns)".into())
        })?;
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
            Err(ConfigError::Parse { ref message, .. }) if message.contains("setpoint_rate")
        ));
    }

    #[test]
    fn rejects_unsafe_values() {
        let field = |config: Px4Config| config.validate().unwrap_err().field().map(str::to_owned);
        let named = |name: &str| Some(name.to_owned());
        assert_eq!(
            field(Px4Config {
                offboard_warmup_s: 0.5,
                ..Default::default()
            }),
            named("offboard_warmup_s")
        );
        assert_eq!(
            field(Px4Config {
                setpoint_rate_hz: 1.0,
                ..Default::default()
            }),
            named("setpoint_rate_hz")
        );
        assert_eq!(
            field(Px4Config {
                heartbeat_period_s: 2.0,
                ..Default::default()
            }),
            named("heartbeat_period_s")
        );
        let err = Px4Config {
            ack_timeout_s: f64::NAN,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(err.field(), Some("ack_timeout_s"));
        assert_eq!(err.rule(), Some(&Rule::PositiveFinite));
        assert_eq!(
            field(Px4Config {
                link_timeout_s: 0.0,
                ..Default::default()
            }),
            named("link_timeout_s")
        );
    }
}

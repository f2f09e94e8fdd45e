//! Vehicle commands (`COMMAND_LONG`) and their typed outcomes.
//!
//! | command | MAV_CMD | params |
//! |---|---|---|
//! | [`Command::Arm`] | `COMPONENT_ARM_DISARM` (400) | p1 = 1 |
//! | [`Command::Disarm`] | `COMPONENT_ARM_DISARM` (400) | p1 = 0 (no force: PX4 refuses in flight) |
//! | [`Command::SetMode`] | `DO_SET_MODE` (176) | p1 = `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED` (1), p2 = PX4 main mode, p3 = sub mode |
//! | [`Command::Takeoff`] | `NAV_TAKEOFF` (22) | p7 = altitude AMSL or NaN (PX4 then uses `MIS_TAKEOFF_ALT`); p1, p4–p6 NaN (current yaw and position) |
//! | [`Command::Land`] | `NAV_LAND` (21) | p4–p7 NaN: land here, current yaw |
//! | [`Command::ReturnToLaunch`] | `NAV_RETURN_TO_LAUNCH` (20) | none |
//!
//! NaN in a command parameter is MAVLink's "use the current value", so NaN is
//! legitimate here, unlike in setpoints.
//!
//! Each transmission carries `confirmation` = 0 for the first send and 1, 2,
//! ... for retransmissions of the same command (MAVLink command protocol).

use mavlink::dialects::common::{MavCmd, MavMessage, MavModeFlag, MavResult, COMMAND_LONG_DATA};

use super::mode::FlightMode;

/// A command to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Arm the motors.
    Arm,
    /// Disarm the motors (PX4 refuses while flying; there is no force flag:
    /// killing motors in flight is the safety pilot's decision).
    Disarm,
    /// Switch flight mode (`SetMode(FlightMode::Offboard)` is gated on the
    /// setpoint stream, see the session).
    SetMode(FlightMode),
    /// PX4 auto take-off.
    Takeoff {
        /// Target altitude above mean sea level (m); `None` lets PX4 use
        /// `MIS_TAKEOFF_ALT` above home.
        altitude_amsl_m: Option<f32>,
    },
    /// Land at the current position.
    Land,
    /// Return to launch (PX4 RTL).
    ReturnToLaunch,
}

impl Command {
    /// The MAVLink command id.
    pub fn mav_cmd(&self) -> MavCmd {
        match self {
            Command::Arm | Command::Disarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Command::SetMode(_) => MavCmd::MAV_CMD_DO_SET_MODE,
            Command::Takeoff { .. } => MavCmd::MAV_CMD_NAV_TAKEOFF,
            Command::Land => MavCmd::MAV_CMD_NAV_LAND,
            Command::ReturnToLaunch => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        }
    }

    /// `param1..param7`.
    pub fn params(&self) -> [f32; 7] {
        let nan = f32::NAN;
        match *self {
            Command::Arm => [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Command::Disarm => [0.0; 7],
            Command::SetMode(mode) => {
                let (main, sub) = mode.main_sub();
                let base = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
                [base, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0]
            }
            Command::Takeoff { altitude_amsl_m } => {
                [nan, 0.0, 0.0, nan, nan, nan, altitude_amsl_m.unwrap_or(nan)]
            }
            Command::Land => [0.0, 0.0, 0.0, nan, nan, nan, nan],
            Command::ReturnToLaunch => [0.0; 7],
        }
    }

    /// Whether this command asks for OFFBOARD (and so needs a warm stream).
    pub fn requests_offboard(&self) -> bool {
        matches!(self, Command::SetMode(FlightMode::Offboard))
    }

    /// The `COMMAND_LONG` for one transmission.
    pub fn to_message(
        &self,
        target_system: u8,
        target_component: u8,
        confirmation: u8,
    ) -> MavMessage {
        let [param1, param2, param3, param4, param5, param6, param7] = self.params();
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
            command: self.mav_cmd(),
            target_system,
            target_component,
            confirmation,
        })
    }
}

/// Why the autopilot refused a command (`COMMAND_ACK.result`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Denial {
    /// `TEMPORARILY_REJECTED`: valid, but not now (e.g. arming checks).
    TemporarilyRejected,
    /// `DENIED`: not allowed in this state.
    Denied,
    /// `UNSUPPORTED`: unknown command.
    Unsupported,
    /// `FAILED`: accepted but failed while executing.
    Failed,
    /// `CANCELLED`.
    Cancelled,
    /// `COMMAND_LONG_ONLY`.
    CommandLongOnly,
    /// `COMMAND_INT_ONLY`: resend as `COMMAND_INT`.
    CommandIntOnly,
    /// `COMMAND_UNSUPPORTED_MAV_FRAME`.
    UnsupportedFrame,
    /// `NOT_IN_CONTROL`: another component has control.
    NotInControl,
}

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    /// `MAV_RESULT_ACCEPTED`.
    Accepted,
    /// The autopilot answered with a refusal.
    Denied(Denial),
    /// No final `COMMAND_ACK` after every attempt.
    Timeout {
        /// Transmissions made (1 + retries).
        attempts: u8,
    },
    /// Never sent, or abandoned before an answer.
    Aborted(AbortReason),
}

/// Why a command was not (fully) sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortReason {
    /// OFFBOARD requested while no setpoint stream runs: PX4 would refuse,
    /// or fall out of OFFBOARD at once.
    NoSetpointStream,
    /// The session was asked to cancel it.
    Cancelled,
}

/// What one `COMMAND_ACK.result` means for the command in flight.
pub(crate) enum AckMeaning {
    /// The command ended with this outcome.
    Final(CommandOutcome),
    /// `IN_PROGRESS`: stop retransmitting, wait for the final ack.
    InProgress,
}

pub(crate) fn ack_meaning(result: MavResult) -> AckMeaning {
    use MavResult::*;
    let denial = match result {
        MAV_RESULT_ACCEPTED => return AckMeaning::Final(CommandOutcome::Accepted),
        MAV_RESULT_IN_PROGRESS => return AckMeaning::InProgress,
        MAV_RESULT_TEMPORARILY_REJECTED => Denial::TemporarilyRejected,
        MAV_RESULT_DENIED => Denial::Denied,
        MAV_RESULT_UNSUPPORTED => Denial::Unsupported,
        MAV_RESULT_FAILED => Denial::Failed,
        MAV_RESULT_CANCELLED => Denial::Cancelled,
        MAV_RESULT_COMMAND_LONG_ONLY => Denial::CommandLongOnly,
        MAV_RESULT_COMMAND_INT_ONLY => Denial::CommandIntOnly,
        MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME => Denial::UnsupportedFrame,
        MAV_RESULT_NOT_IN_CONTROL => Denial::NotInControl,
    };
    AckMeaning::Final(CommandOutcome::Denied(denial))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::px4::mode::AutoSubMode;

    fn long(command: Command, confirmation: u8) -> COMMAND_LONG_DATA {
        match command.to_message(1, 1, confirmation) {
            MavMessage::COMMAND_LONG(data) => data,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn arm_and_disarm() {
        let arm = long(Command::Arm, 0);
        assert_eq!(arm.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
        assert_eq!((arm.param1, arm.param2), (1.0, 0.0));
        assert_eq!((arm.target_system, arm.target_component), (1, 1));
        let disarm = long(Command::Disarm, 3);
        assert_eq!(disarm.param1, 0.0);
        assert_eq!(disarm.param2, 0.0, "never the 21196 force-disarm magic");
        assert_eq!(disarm.confirmation, 3);
    }

    #[test]
    fn offboard_is_px4_custom_main_mode_6() {
        let m = long(Command::SetMode(FlightMode::Offboard), 0);
        assert_eq!(m.command, MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((m.param1, m.param2, m.param3), (1.0, 6.0, 0.0));
        assert!(Command::SetMode(FlightMode::Offboard).requests_offboard());
        let hold = long(Command::SetMode(FlightMode::Auto(AutoSubMode::Loiter)), 0);
        assert_eq!((hold.param2, hold.param3), (4.0, 3.0));
        assert!(!Command::SetMode(FlightMode::Auto(AutoSubMode::Loiter)).requests_offboard());
    }

    #[test]
    fn takeoff_land_rtl() {
        let t = long(
            Command::Takeoff {
                altitude_amsl_m: Some(510.0),
            },
            0,
        );
        assert_eq!(t.command, MavCmd::MAV_CMD_NAV_TAKEOFF);
        assert_eq!(t.param7, 510.0);
        assert!(t.param4.is_nan() && t.param5.is_nan() && t.param6.is_nan());
        let t = long(
            Command::Takeoff {
                altitude_amsl_m: None,
            },
            0,
        );
        assert!(t.param7.is_nan());
        let land = long(Command::Land, 0);
        assert_eq!(land.command, MavCmd::MAV_CMD_NAV_LAND);
        assert!(land.param5.is_nan() && land.param7.is_nan());
        let rtl = long(Command::ReturnToLaunch, 0);
        assert_eq!(rtl.command, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH);
    }

    #[test]
    fn results_map_to_typed_outcomes() {
        assert!(matches!(
            ack_meaning(MavResult::MAV_RESULT_ACCEPTED),
            AckMeaning::Final(CommandOutcome::Accepted)
        ));
        assert!(matches!(
            ack_meaning(MavResult::MAV_RESULT_IN_PROGRESS),
            AckMeaning::InProgress
        ));
        assert!(matches!(
            ack_meaning(MavResult::MAV_RESULT_DENIED),
            AckMeaning::Final(CommandOutcome::Denied(Denial::Denied))
        ));
        assert!(matches!(
            ack_meaning(MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
            AckMeaning::Final(CommandOutcome::Denied(Denial::TemporarilyRejected))
        ));
    }
}

//! PX4 flight modes as carried in `HEARTBEAT.custom_mode`.
//!
//! PX4 packs its mode into the 32-bit custom mode as a little-endian union
//! (`px4_custom_mode.h`):
//!
//! ```text
//!  bits 31..24   23..16      15..0
//!      sub_mode  main_mode   reserved (0)
//! ```
//!
//! `custom_mode` is meaningful only when `base_mode` has
//! `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`; PX4 always sets it. Main modes:
//! 1 MANUAL, 2 ALTCTL, 3 POSCTL, 4 AUTO, 5 ACRO, 6 OFFBOARD, 7 STABILIZED,
//! 8 RATTITUDE (legacy), 9 SIMPLE (reserved), 10 TERMINATION. AUTO sub
//! modes: 1 READY, 2 TAKEOFF, 3 LOITER, 4 MISSION, 5 RTL, 6 LAND, 7 (was
//! RTGS), 8 FOLLOW_TARGET, 9 PRECLAND, 10 VTOL_TAKEOFF, 11..18 EXTERNAL1..8.
//! POSCTL sub modes: 0 POSCTL, 1 ORBIT, 2 SLOW. Values PX4 may add later
//! decode as `Unknown`, never as an error.

/// PX4 main mode number of OFFBOARD.
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;

/// A PX4 flight mode (main mode with its sub mode where PX4 has one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// MANUAL (main 1).
    Manual,
    /// ALTCTL, altitude hold (main 2).
    Altitude,
    /// POSCTL, position hold (main 3) with its sub mode.
    Position(PositionSubMode),
    /// AUTO (main 4) with its sub mode.
    Auto(AutoSubMode),
    /// ACRO (main 5).
    Acro,
    /// OFFBOARD (main 6): PX4 follows our setpoint stream.
    Offboard,
    /// STABILIZED (main 7).
    Stabilized,
    /// RATTITUDE, removed from current PX4 (main 8).
    Rattitude,
    /// Flight termination (main 10).
    Termination,
    /// A main mode this build does not know, or no custom mode at all.
    Unknown {
        /// Raw main mode.
        main_mode: u8,
        /// Raw sub mode.
        sub_mode: u8,
    },
}

/// Sub modes of AUTO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AutoSubMode {
    /// READY (1).
    Ready,
    /// TAKEOFF (2).
    Takeoff,
    /// LOITER, PX4's "Hold" (3).
    Loiter,
    /// MISSION (4).
    Mission,
    /// RTL, return to launch (5).
    Rtl,
    /// LAND (6).
    Land,
    /// FOLLOW_TARGET (8).
    FollowTarget,
    /// PRECLAND, precision landing (9).
    Precland,
    /// VTOL_TAKEOFF (10).
    VtolTakeoff,
    /// EXTERNAL1..8 (11..18): modes registered by external components; the
    /// number is 1..=8.
    External(u8),
    /// A sub mode this build does not know (raw value).
    Unknown(u8),
}

/// Sub modes of POSCTL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PositionSubMode {
    /// Plain position control (0).
    Position,
    /// ORBIT (1).
    Orbit,
    /// SLOW (2).
    Slow,
    /// A sub mode this build does not know (raw value).
    Unknown(u8),
}

impl AutoSubMode {
    fn from_raw(sub: u8) -> Self {
        match sub {
            1 => Self::Ready,
            2 => Self::Takeoff,
            3 => Self::Loiter,
            4 => Self::Mission,
            5 => Self::Rtl,
            6 => Self::Land,
            8 => Self::FollowTarget,
            9 => Self::Precland,
            10 => Self::VtolTakeoff,
            11..=18 => Self::External(sub - 10),
            other => Self::Unknown(other),
        }
    }

    fn raw(self) -> u8 {
        match self {
            Self::Ready => 1,
            Self::Takeoff => 2,
            Self::Loiter => 3,
            Self::Mission => 4,
            Self::Rtl => 5,
            Self::Land => 6,
            Self::FollowTarget => 8,
            Self::Precland => 9,
            Self::VtolTakeoff => 10,
            Self::External(n) => n.saturating_add(10),
            Self::Unknown(raw) => raw,
        }
    }
}

impl PositionSubMode {
    fn from_raw(sub: u8) -> Self {
        match sub {
            0 => Self::Position,
            1 => Self::Orbit,
            2 => Self::Slow,
            other => Self::Unknown(other),
        }
    }

    fn raw(self) -> u8 {
        match self {
            Self::Position => 0,
            Self::Orbit => 1,
            Self::Slow => 2,
            Self::Unknown(raw) => raw,
        }
    }
}

impl FlightMode {
    /// Decodes PX4's main and sub mode numbers.
    pub fn from_main_sub(main_mode: u8, sub_mode: u8) -> Self {
        match main_mode {
            1 => Self::Manual,
            2 => Self::Altitude,
            3 => Self::Position(PositionSubMode::from_raw(sub_mode)),
            4 => Self::Auto(AutoSubMode::from_raw(sub_mode)),
            5 => Self::Acro,
            PX4_MAIN_MODE_OFFBOARD => Self::Offboard,
            7 => Self::Stabilized,
            8 => Self::Rattitude,
            10 => Self::Termination,
            _ => Self::Unknown {
                main_mode,
                sub_mode,
            },
        }
    }

    /// Decodes `HEARTBEAT.custom_mode` (see the module doc for the layout).
    pub fn from_custom_mode(custom_mode: u32) -> Self {
        let [_, _, main_mode, sub_mode] = custom_mode.to_le_bytes();
        Self::from_main_sub(main_mode, sub_mode)
    }

    /// PX4's `(main_mode, sub_mode)` numbers, as `MAV_CMD_DO_SET_MODE`
    /// takes them in `param2` and `param3`. Modes without sub modes use 0.
    pub fn main_sub(self) -> (u8, u8) {
        match self {
            Self::Manual => (1, 0),
            Self::Altitude => (2, 0),
            Self::Position(sub) => (3, sub.raw()),
            Self::Auto(sub) => (4, sub.raw()),
            Self::Acro => (5, 0),
            Self::Offboard => (PX4_MAIN_MODE_OFFBOARD, 0),
            Self::Stabilized => (7, 0),
            Self::Rattitude => (8, 0),
            Self::Termination => (10, 0),
            Self::Unknown {
                main_mode,
                sub_mode,
            } => (main_mode, sub_mode),
        }
    }

    /// Encodes the mode as `HEARTBEAT.custom_mode` (what a PX4 sends).
    pub fn to_custom_mode(self) -> u32 {
        let (main_mode, sub_mode) = self.main_sub();
        u32::from_le_bytes([0, 0, main_mode, sub_mode])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_px4_custom_modes() {
        // Values as seen from PX4 SITL heartbeats.
        assert_eq!(
            FlightMode::from_custom_mode(0x0006_0000),
            FlightMode::Offboard
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0003_0000),
            FlightMode::Position(PositionSubMode::Position)
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0204_0000),
            FlightMode::Auto(AutoSubMode::Takeoff)
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0304_0000),
            FlightMode::Auto(AutoSubMode::Loiter)
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0504_0000),
            FlightMode::Auto(AutoSubMode::Rtl)
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0604_0000),
            FlightMode::Auto(AutoSubMode::Land)
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0001_0000),
            FlightMode::Manual
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0007_0000),
            FlightMode::Stabilized
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x0C04_0000),
            FlightMode::Auto(AutoSubMode::External(2))
        );
    }

    #[test]
    fn unknown_values_are_kept_not_rejected() {
        assert_eq!(
            FlightMode::from_custom_mode(0x0563_0000),
            FlightMode::Unknown {
                main_mode: 0x63,
                sub_mode: 5
            }
        );
        assert_eq!(
            FlightMode::from_custom_mode(0x6304_0000),
            FlightMode::Auto(AutoSubMode::Unknown(0x63))
        );
        assert_eq!(
            FlightMode::from_custom_mode(0),
            FlightMode::Unknown {
                main_mode: 0,
                sub_mode: 0
            }
        );
    }

    #[test]
    fn every_main_and_sub_mode_round_trips() {
        for main in 0..=u8::MAX {
            for sub in 0..=u8::MAX {
                let mode = FlightMode::from_main_sub(main, sub);
                let (m, s) = mode.main_sub();
                assert_eq!(m, main);
                // Modes without sub modes normalise the sub mode to 0; POSCTL,
                // AUTO and unknown main modes keep it.
                let keeps_sub = matches!(
                    mode,
                    FlightMode::Position(_) | FlightMode::Auto(_) | FlightMode::Unknown { .. }
                );
                assert_eq!(s, if keeps_sub { sub } else { 0 }, "main {main} sub {sub}");
                assert_eq!(FlightMode::from_custom_mode(mode.to_custom_mode()), mode);
            }
        }
    }
}

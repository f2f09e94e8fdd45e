//! The offboard setpoint: what the planner asks PX4 to track, in world ENU,
//! and its `SET_POSITION_TARGET_LOCAL_NED` encoding.
//!
//! # Type mask
//!
//! `type_mask` bits are *ignore* flags (1 = PX4 ignores the field). We send
//! position, velocity and acceleration feed-forward and yaw; yaw rate is
//! ignored, so the mask is `0x0800` (2048):
//!
//! ```text
//!  bit  value  name                 ours
//!   0       1  X_IGNORE             0  position x (north) used
//!   1       2  Y_IGNORE             0  position y (east) used
//!   2       4  Z_IGNORE             0  position z (down) used
//!   3       8  VX_IGNORE            0  velocity feed-forward used
//!   4      16  VY_IGNORE            0
//!   5      32  VZ_IGNORE            0
//!   6      64  AX_IGNORE            0  acceleration feed-forward used
//!   7     128  AY_IGNORE            0
//!   8     256  AZ_IGNORE            0
//!   9     512  FORCE_SET            0  afx..afz are accelerations, not forces
//!  10    1024  YAW_IGNORE           0  yaw used
//!  11    2048  YAW_RATE_IGNORE      1  yaw rate ignored
//!  12-15       (reserved)           0
//! ```
//!
//! Frame `MAV_FRAME_LOCAL_NED` (1): PX4's local origin, x north, y east,
//! z down. Conversion from ENU happens here and nowhere else.

use mavlink::dialects::common::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;
use thiserror::Error;

use super::frames::{ned_from_enu, ned_yaw_from_enu};

/// The `type_mask` of every setpoint we send (see the module doc).
pub const SETPOINT_TYPE_MASK: u16 =
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE.bits();

/// Which part of a setpoint was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointField {
    /// `position_enu`.
    Position,
    /// `velocity_enu`.
    Velocity,
    /// `acceleration_enu`.
    Acceleration,
    /// `yaw_rad`.
    Yaw,
}

/// Why a setpoint was refused (it is never sent; the last valid one stays).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SetpointError {
    /// NaN or infinite, or too large for MAVLink's `f32`.
    #[error("setpoint {0:?} is not finite (as f32)")]
    NonFinite(SetpointField),
}

/// A validated setpoint in the world frame (ENU, metres, m/s, m/s², yaw
/// counter-clockwise from east). Every component is finite as an `f32`, so
/// a `Setpoint` can always be put on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    position_enu: Vector3<f64>,
    velocity_enu: Vector3<f64>,
    acceleration_enu: Vector3<f64>,
    yaw_rad: f64,
}

fn finite_as_f32(v: f64) -> bool {
    (v as f32).is_finite()
}

fn check(v: Vector3<f64>, field: SetpointField) -> Result<Vector3<f64>, SetpointError> {
    if finite_as_f32(v.x) && finite_as_f32(v.y) && finite_as_f32(v.z) {
        Ok(v)
    } else {
        Err(SetpointError::NonFinite(field))
    }
}

impl Setpoint {
    /// A full position/velocity/acceleration/yaw setpoint. Refuses anything
    /// that is not finite once narrowed to `f32`.
    pub fn new(
        position_enu: Vector3<f64>,
        velocity_enu: Vector3<f64>,
        acceleration_enu: Vector3<f64>,
        yaw_rad: f64,
    ) -> Result<Self, SetpointError> {
        if !finite_as_f32(yaw_rad) {
            return Err(SetpointError::NonFinite(SetpointField::Yaw));
        }
        Ok(Setpoint {
            position_enu: check(position_enu, SetpointField::Position)?,
            velocity_enu: check(velocity_enu, SetpointField::Velocity)?,
            acceleration_enu: check(acceleration_enu, SetpointField::Acceleration)?,
            yaw_rad,
        })
    }

    /// Hold still at `position_enu` facing `yaw_rad` (zero feed-forward).
    pub fn hold(position_enu: Vector3<f64>, yaw_rad: f64) -> Result<Self, SetpointError> {
        Setpoint::new(position_enu, Vector3::zeros(), Vector3::zeros(), yaw_rad)
    }

    /// The same position and yaw with the feed-forward terms zeroed: what
    /// the session streams once the planner's setpoint has gone stale.
    pub fn held(&self) -> Setpoint {
        Setpoint {
            velocity_enu: Vector3::zeros(),
            acceleration_enu: Vector3::zeros(),
            ..*self
        }
    }

    /// Target position, world ENU (m).
    pub fn position_enu(&self) -> Vector3<f64> {
        self.position_enu
    }

    /// Velocity feed-forward, world ENU (m/s).
    pub fn velocity_enu(&self) -> Vector3<f64> {
        self.velocity_enu
    }

    /// Acceleration feed-forward, world ENU (m/s²).
    pub fn acceleration_enu(&self) -> Vector3<f64> {
        self.acceleration_enu
    }

    /// Target heading, ENU (rad, counter-clockwise from east).
    pub fn yaw_rad(&self) -> f64 {
        self.yaw_rad
    }

    /// The `SET_POSITION_TARGET_LOCAL_NED` message for this setpoint.
    pub fn to_message(
        &self,
        time_boot_ms: u32,
        target_system: u8,
        target_component: u8,
    ) -> MavMessage {
        let p = ned_from_enu(self.position_enu);
        let v = ned_from_enu(self.velocity_enu);
        let a = ned_from_enu(self.acceleration_enu);
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            afx: a.x as f32,
            afy: a.y as f32,
            afz: a.z as f32,
            yaw: ned_yaw_from_enu(self.yaw_rad) as f32,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_retain(SETPOINT_TYPE_MASK),
            target_system,
            target_component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn type_mask_ignores_only_yaw_rate() {
        assert_eq!(SETPOINT_TYPE_MASK, 0x0800);
        assert_eq!(SETPOINT_TYPE_MASK, 1 << 11);
    }

    #[test]
    fn refuses_non_finite_components() {
        let ok = Vector3::new(1.0, 2.0, 3.0);
        let nan = Vector3::new(0.0, f64::NAN, 0.0);
        assert_eq!(
            Setpoint::new(nan, ok, ok, 0.0),
            Err(SetpointError::NonFinite(SetpointField::Position))
        );
        assert_eq!(
            Setpoint::new(ok, nan, ok, 0.0),
            Err(SetpointError::NonFinite(SetpointField::Velocity))
        );
        assert_eq!(
            Setpoint::new(ok, ok, Vector3::repeat(f64::INFINITY), 0.0),
            Err(SetpointError::NonFinite(SetpointField::Acceleration))
        );
        assert_eq!(
            Setpoint::new(ok, ok, ok, f64::NAN),
            Err(SetpointError::NonFinite(SetpointField::Yaw))
        );
        // Finite as f64 but infinite as f32.
        assert_eq!(
            Setpoint::new(Vector3::new(1e300, 0.0, 0.0), ok, ok, 0.0),
            Err(SetpointError::NonFinite(SetpointField::Position))
        );
    }

    #[test]
    fn encodes_in_local_ned() {
        // 5 m east, 10 m north, 3 m up, flying north at 2 m/s, facing north.
        let sp = Setpoint::new(
            Vector3::new(5.0, 10.0, 3.0),
            Vector3::new(0.0, 2.0, 0.5),
            Vector3::new(0.1, 0.0, -0.2),
            FRAC_PI_2,
        )
        .unwrap();
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = sp.to_message(42, 1, 1) else {
            panic!("wrong message");
        };
        assert_eq!((m.x, m.y, m.z), (10.0, 5.0, -3.0));
        assert_eq!((m.vx, m.vy, m.vz), (2.0, 0.0, -0.5));
        assert_eq!((m.afx, m.afy, m.afz), (0.0, 0.1, 0.2));
        assert!(m.yaw.abs() < 1e-7);
        assert_eq!(m.type_mask.bits(), 0x0800);
        assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(
            (m.target_system, m.target_component, m.time_boot_ms),
            (1, 1, 42)
        );
    }

    #[test]
    fn held_zeroes_feed_forward_only() {
        let sp = Setpoint::new(Vector3::repeat(1.0), Vector3::x(), Vector3::y(), 0.5).unwrap();
        let held = sp.held();
        assert_eq!(held.position_enu(), Vector3::repeat(1.0));
        assert_eq!(held.yaw_rad(), 0.5);
        assert_eq!(held.velocity_enu(), Vector3::zeros());
        assert_eq!(held.acceleration_enu(), Vector3::zeros());
    }
}

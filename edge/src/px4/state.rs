//! Vehicle state in: PX4's NED/FRD telemetry converted to world ENU and body
//! FLU at the boundary.
//!
//! | message | gives | rule |
//! |---|---|---|
//! | `HEARTBEAT` | armed, mode | armed = `base_mode & MAV_MODE_FLAG_SAFETY_ARMED`; mode from `custom_mode` when `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED` is set |
//! | `LOCAL_POSITION_NED` | position, velocity | local NED → ENU |
//! | `ATTITUDE_QUATERNION` | attitude | `ned_from_frd` → `enu_from_flu`; `repr_offset_q` is display-only and ignored |
//! | `ODOMETRY` | position, attitude, velocity | pose frame must be `MAV_FRAME_LOCAL_NED`; velocity frame (`child_frame_id`) `MAV_FRAME_BODY_FRD` (PX4's choice, rotated by the attitude) or `MAV_FRAME_LOCAL_NED`; NaN velocity = unknown, the rest is still used |
//!
//! A message with non-finite position or attitude, a non-unit quaternion
//! or a frame other than those above is refused whole and counted; the
//! previous state stays. The world frame is PX4's local frame turned to ENU:
//! no origin offset is applied here (PX4's local origin is where its
//! estimator started, normally the take-off point).
//!
//! `stamp` is the companion's receive time (`now`) of the newest kinematic
//! message, never the autopilot's `time_boot_ms`: clocks of different
//! machines are not compared.

use crate::geometry::FloatComponentwise;
use mavlink::dialects::common::{
    MavFrame, MavModeFlag, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
    ODOMETRY_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};

use super::frames::{enu_flu_from_ned_frd, enu_from_ned, quat_from_wxyz};
use super::mode::FlightMode;
use crate::geometry::{Pose, UNIT_QUATERNION_TOLERANCE};
use crate::time::Nanos;

/// What the vehicle reports, in Fly0's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Position in the world frame (ENU, m).
    pub position_enu: Vector3<f64>,
    /// Velocity in the world frame (ENU, m/s).
    pub velocity_enu: Vector3<f64>,
    /// Body FLU pose in the world frame (translation = `position_enu`).
    pub world_from_body: Pose,
    /// Motors armed.
    pub armed: bool,
    /// PX4 flight mode.
    pub mode: FlightMode,
    /// Receive time of the newest position/attitude message (ns, caller's
    /// clock).
    pub stamp: Nanos,
}

/// Why a telemetry message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TelemetryRejection {
    /// NaN or infinite position or attitude.
    NonFinite,
    /// Quaternion norm outside [`UNIT_QUATERNION_TOLERANCE`].
    NonUnitQuaternion,
    /// A frame this adapter does not convert.
    UnsupportedFrame,
}

/// Armed flag and mode from a vehicle heartbeat.
pub fn decode_heartbeat(heartbeat: &HEARTBEAT_DATA) -> (bool, FlightMode) {
    let armed = heartbeat
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
    let mode = if heartbeat
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    {
        FlightMode::from_custom_mode(heartbeat.custom_mode)
    } else {
        FlightMode::Unknown {
            main_mode: 0,
            sub_mode: 0,
        }
    };
    (armed, mode)
}

fn finite_vec(x: f32, y: f32, z: f32) -> Option<Vector3<f64>> {
    let v = Vector3::new(f64::from(x), f64::from(y), f64::from(z));
    v.is_finite().then_some(v)
}

/// `enu_from_flu` from a MAVLink `[w, x, y, z]` `ned_from_frd` quaternion.
fn attitude_enu(q_wxyz: [f32; 4]) -> Result<UnitQuaternion<f64>, TelemetryRejection> {
    let q = quat_from_wxyz(q_wxyz);
    if !q.coords.is_finite() {
        return Err(TelemetryRejection::NonFinite);
    }
    if (q.norm() - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
        return Err(TelemetryRejection::NonUnitQuaternion);
    }
    Ok(enu_flu_from_ned_frd(UnitQuaternion::from_quaternion(q)))
}

/// Position and velocity (ENU) from `LOCAL_POSITION_NED`.
pub fn decode_local_position(
    m: &LOCAL_POSITION_NED_DATA,
) -> Result<(Vector3<f64>, Vector3<f64>), TelemetryRejection> {
    let p = finite_vec(m.x, m.y, m.z).ok_or(TelemetryRejection::NonFinite)?;
    let v = finite_vec(m.vx, m.vy, m.vz).ok_or(TelemetryRejection::NonFinite)?;
    Ok((enu_from_ned(p), enu_from_ned(v)))
}

/// `enu_from_flu` attitude from `ATTITUDE_QUATERNION`.
pub fn decode_attitude(
    m: &ATTITUDE_QUATERNION_DATA,
) -> Result<UnitQuaternion<f64>, TelemetryRejection> {
    attitude_enu([m.q1, m.q2, m.q3, m.q4])
}

/// What one `ODOMETRY` message gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryEnu {
    /// Position, world ENU.
    pub position_enu: Vector3<f64>,
    /// `enu_from_flu`.
    pub attitude: UnitQuaternion<f64>,
    /// Velocity, world ENU, when the message has one.
    pub velocity_enu: Option<Vector3<f64>>,
}

/// Pose and velocity from `ODOMETRY` (see the module table for frames).
pub fn decode_odometry(m: &ODOMETRY_DATA) -> Result<OdometryEnu, TelemetryRejection> {
    if m.frame_id != MavFrame::MAV_FRAME_LOCAL_NED {
        return Err(TelemetryRejection::UnsupportedFrame);
    }
    let p = finite_vec(m.x, m.y, m.z).ok_or(TelemetryRejection::NonFinite)?;
    let attitude = attitude_enu(m.q)?;
    let velocity_ned = match m.child_frame_id {
        MavFrame::MAV_FRAME_LOCAL_NED => finite_vec(m.vx, m.vy, m.vz),
        MavFrame::MAV_FRAME_BODY_FRD => {
            finite_vec(m.vx, m.vy, m.vz).map(|v_frd| {
                // attitude_enu checked the quaternion: finite, unit within tolerance.
                UnitQuaternion::from_quaternion(quat_from_wxyz(m.q)) * v_frd
            })
        }
        _ => return Err(TelemetryRejection::UnsupportedFrame),
    };
    Ok(OdometryEnu {
        position_enu: enu_from_ned(p),
        attitude,
        velocity_enu: velocity_ned.map(enu_from_ned),
    })
}

/// Assembles [`VehicleState`] from the latest of each message.
#[derive(Debug, Clone, Default)]
pub(crate) struct StateTracker {
    armed: Option<bool>,
    mode: Option<FlightMode>,
    position_enu: Option<Vector3<f64>>,
    velocity_enu: Option<Vector3<f64>>,
    attitude: Option<UnitQuaternion<f64>>,
    stamp: Option<Nanos>,
}

/// Discrete changes a heartbeat revealed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct HeartbeatChanges {
    pub armed: Option<bool>,
    pub mode: Option<(Option<FlightMode>, FlightMode)>,
}

impl StateTracker {
    pub(crate) fn on_heartbeat(&mut self, heartbeat: &HEARTBEAT_DATA) -> HeartbeatChanges {
        let (armed, mode) = decode_heartbeat(heartbeat);
        let mut changes = HeartbeatChanges::default();
        if self.armed != Some(armed) {
            changes.armed = Some(armed);
            self.armed = Some(armed);
        }
        if self.mode != Some(mode) {
            changes.mode = Some((self.mode, mode));
            self.mode = Some(mode);
        }
        changes
    }

    pub(crate) fn on_local_position(
        &mut self,
        m: &LOCAL_POSITION_NED_DATA,
        now: Nanos,
    ) -> Result<(), TelemetryRejection> {
        let (p, v) = decode_local_position(m)?;
        self.position_enu = Some(p);
        self.velocity_enu = Some(v);
        self.stamp = Some(now);
        Ok(())
    }

    pub(crate) fn on_attitude(
        &mut self,
        m: &ATTITUDE_QUATERNION_DATA,
        now: Nanos,
    ) -> Result<(), TelemetryRejection> {
        self.attitude = Some(decode_attitude(m)?);
        self.stamp = Some(now);
        Ok(())
    }

    pub(crate) fn on_odometry(
        &mut self,
        m: &ODOMETRY_DATA,
        now: Nanos,
    ) -> Result<(), TelemetryRejection> {
        let odometry = decode_odometry(m)?;
        self.position_enu = Some(odometry.position_enu);
        self.attitude = Some(odometry.attitude);
        if let Some(v) = odometry.velocity_enu {
            self.velocity_enu = Some(v);
        }
        self.stamp = Some(now);
        Ok(())
    }

    pub(crate) fn armed(&self) -> Option<bool> {
        self.armed
    }

    pub(crate) fn mode(&self) -> Option<FlightMode> {
        self.mode
    }

    /// The full state once every part has been seen at least once.
    pub(crate) fn state(&self) -> Option<VehicleState> {
        let position_enu = self.position_enu?;
        let world_from_body = Pose::new(position_enu, self.attitude?).ok()?;
        Some(VehicleState {
            position_enu,
            velocity_enu: self.velocity_enu?,
            world_from_body,
            armed: self.armed?,
            mode: self.mode?,
            stamp: self.stamp?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::px4::frames::quat_to_wxyz;
    use crate::px4::mode::AutoSubMode;
    use mavlink::dialects::common::{MavAutopilot, MavState, MavType};
    use std::f64::consts::FRAC_PI_2;

    fn heartbeat(base_mode: MavModeFlag, custom_mode: u32) -> HEARTBEAT_DATA {
        HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }
    }

    #[test]
    fn heartbeat_gives_armed_and_mode() {
        let flags = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        assert_eq!(
            decode_heartbeat(&heartbeat(flags, 0x0504_0000)),
            (true, FlightMode::Auto(AutoSubMode::Rtl))
        );
        let (armed, mode) = decode_heartbeat(&heartbeat(MavModeFlag::empty(), 0x0006_0000));
        assert!(!armed);
        assert!(
            matches!(mode, FlightMode::Unknown { .. }),
            "no custom-mode flag"
        );
    }

    #[test]
    fn local_position_is_converted_to_enu() {
        let m = LOCAL_POSITION_NED_DATA {
            time_boot_ms: 0,
            x: 10.0,
            y: 5.0,
            z: -3.0,
            vx: 1.0,
            vy: 2.0,
            vz: -0.5,
        };
        let (p, v) = decode_local_position(&m).unwrap();
        assert_eq!(p, Vector3::new(5.0, 10.0, 3.0));
        assert_eq!(v, Vector3::new(2.0, 1.0, 0.5));
        let bad = LOCAL_POSITION_NED_DATA { x: f32::NAN, ..m };
        assert_eq!(
            decode_local_position(&bad),
            Err(TelemetryRejection::NonFinite)
        );
    }

    #[test]
    fn attitude_facing_north_is_enu_yaw_half_pi() {
        let m = ATTITUDE_QUATERNION_DATA {
            q1: 1.0,
            ..Default::default()
        };
        let q = decode_attitude(&m).unwrap();
        let pose = Pose::new(Vector3::zeros(), q).unwrap();
        assert!((pose.yaw_rad() - FRAC_PI_2).abs() < 1e-9);
        let zero = ATTITUDE_QUATERNION_DATA::default();
        assert_eq!(
            decode_attitude(&zero),
            Err(TelemetryRejection::NonUnitQuaternion)
        );
    }

    #[test]
    fn odometry_rotates_body_velocity() {
        // Facing east (NED yaw +π/2), flying forward at 3 m/s in body FRD.
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let m = ODOMETRY_DATA {
            x: 1.0,
            y: 2.0,
            z: -4.0,
            q: quat_to_wxyz(q),
            vx: 3.0,
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..Default::default()
        };
        let odo = decode_odometry(&m).unwrap();
        assert_eq!(odo.position_enu, Vector3::new(2.0, 1.0, 4.0));
        let v = odo.velocity_enu.unwrap();
        assert!((v - Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-6, "{v}");
        let nan_velocity = ODOMETRY_DATA {
            vx: f32::NAN,
            ..m.clone()
        };
        assert_eq!(decode_odometry(&nan_velocity).unwrap().velocity_enu, None);
        let frd = ODOMETRY_DATA {
            frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
            ..m
        };
        assert_eq!(
            decode_odometry(&frd),
            Err(TelemetryRejection::UnsupportedFrame)
        );
    }

    #[test]
    fn state_needs_every_part() {
        let mut tracker = StateTracker::default();
        assert!(tracker.state().is_none());
        tracker.on_heartbeat(&heartbeat(
            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            0x0003_0000,
        ));
        let lp = LOCAL_POSITION_NED_DATA {
            x: 1.0,
            ..Default::default()
        };
        tracker.on_local_position(&lp, 5).unwrap();
        assert!(tracker.state().is_none());
        let att = ATTITUDE_QUATERNION_DATA {
            q1: 1.0,
            ..Default::default()
        };
        tracker.on_attitude(&att, 7).unwrap();
        let state = tracker.state().unwrap();
        assert_eq!(state.position_enu, Vector3::new(0.0, 1.0, 0.0));
        assert_eq!(state.world_from_body.translation(), state.position_enu);
        assert_eq!(state.stamp, 7);
        assert!(!state.armed);
    }
}

//! ENU/FLU ↔ NED/FRD conversions. The only place in Fly0 where PX4's frames
//! appear: everything outside [`crate::px4`] is ENU (world) and FLU (body).
//!
//! ```text
//!  world ENU: x east,  y north, z up        body FLU: x forward, y left,  z up
//!  PX4   NED: x north, y east,  z down      body FRD: x forward, y right, z down
//!
//!  vector:      v_ned = (v_enu.y, v_enu.x, -v_enu.z)      (its own inverse)
//!  body vector: v_frd = (v_flu.x, -v_flu.y, -v_flu.z)     (its own inverse)
//!  yaw:         yaw_ned = wrap(π/2 − yaw_enu)             (its own inverse)
//!               ENU yaw is counter-clockwise from east, NED yaw clockwise from north
//!  attitude:    ned_from_frd = NED_FROM_ENU · enu_from_flu · FLU_FROM_FRD
//! ```
//!
//! MAVLink carries quaternions as `[w, x, y, z]` (`q1..q4`), rotating body FRD
//! into local NED; [`quat_from_wxyz`] and [`quat_to_wxyz`] do the reordering.

use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI, TAU};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Rotation taking ENU coordinates to NED coordinates: 180° about the
/// horizontal axis halfway between east and north. Self-inverse.
const NED_FROM_ENU: UnitQuaternion<f64> =
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0));

/// Rotation taking FRD body coordinates to FLU body coordinates: 180° about
/// the forward axis. Self-inverse.
const FLU_FROM_FRD: UnitQuaternion<f64> =
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0));

/// A world vector (position, velocity, acceleration) from ENU to NED.
pub fn ned_from_enu(v_enu: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// A world vector (position, velocity, acceleration) from NED to ENU.
pub fn enu_from_ned(v_ned: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// A body vector from FLU to FRD.
pub fn frd_from_flu(v_flu: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_flu.x, -v_flu.y, -v_flu.z)
}

/// A body vector from FRD to FLU.
pub fn flu_from_frd(v_frd: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_frd.x, -v_frd.y, -v_frd.z)
}

/// Wraps an angle to `(-π, π]`. Non-finite input stays non-finite.
pub fn wrap_pi(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    // rem_euclid maps +π to -π; keep the conventional half-open (-π, π].
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// Heading from ENU (counter-clockwise from east) to NED (clockwise from
/// north), wrapped to `(-π, π]`.
pub fn ned_yaw_from_enu(yaw_enu_rad: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_enu_rad)
}

/// Heading from NED (clockwise from north) to ENU (counter-clockwise from
/// east), wrapped to `(-π, π]`.
pub fn enu_yaw_from_ned(yaw_ned_rad: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_ned_rad)
}

/// Attitude from `enu_from_flu` (Fly0's `world_from_body` rotation) to
/// `ned_from_frd` (PX4's attitude quaternion).
pub fn ned_frd_from_enu_flu(enu_from_flu: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let mut q = NED_FROM_ENU * enu_from_flu * FLU_FROM_FRD;
    q.renormalize();
    q
}

/// Attitude from `ned_from_frd` (PX4's attitude quaternion) to `enu_from_flu`
/// (Fly0's `world_from_body` rotation).
pub fn enu_flu_from_ned_frd(ned_from_frd: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let mut q = NED_FROM_ENU.conjugate() * ned_from_frd * FLU_FROM_FRD.conjugate();
    q.renormalize();
    q
}

/// A quaternion from MAVLink's `[w, x, y, z]` order, as received: not yet
/// known to be finite or of unit norm.
pub fn quat_from_wxyz(q: [f32; 4]) -> Quaternion<f64> {
    Quaternion::new(
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    )
}

/// A quaternion to MAVLink's `[w, x, y, z]` order.
pub fn quat_to_wxyz(q: UnitQuaternion<f64>) -> [f32; 4] {
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same_rotation(a: UnitQuaternion<f64>, b: UnitQuaternion<f64>) -> bool {
        a.dot(&b).abs() > 1.0 - 1e-9
    }

    #[test]
    fn world_vectors_swap_axes_and_flip_up() {
        let east = Vector3::x();
        let north = Vector3::y();
        let up = Vector3::z();
        assert_eq!(ned_from_enu(east), Vector3::new(0.0, 1.0, 0.0));
        assert_eq!(ned_from_enu(north), Vector3::new(1.0, 0.0, 0.0));
        assert_eq!(ned_from_enu(up), Vector3::new(0.0, 0.0, -1.0));
        // 3 m above the origin, 10 m north, 5 m east.
        let p_ned = Vector3::new(10.0, 5.0, -3.0);
        assert_eq!(enu_from_ned(p_ned), Vector3::new(5.0, 10.0, 3.0));
    }

    #[test]
    fn body_vectors_flip_left_and_up() {
        assert_eq!(
            frd_from_flu(Vector3::new(1.0, 2.0, 3.0)),
            Vector3::new(1.0, -2.0, -3.0)
        );
        assert_eq!(
            flu_from_frd(Vector3::new(1.0, -2.0, -3.0)),
            Vector3::new(1.0, 2.0, 3.0)
        );
    }

    #[test]
    fn yaw_conversion_matches_headings() {
        // Facing north: ENU π/2, NED 0.
        assert!((ned_yaw_from_enu(FRAC_PI_2)).abs() < 1e-12);
        // Facing east: ENU 0, NED π/2.
        assert!((ned_yaw_from_enu(0.0) - FRAC_PI_2).abs() < 1e-12);
        // Facing west: ENU π, NED -π/2.
        assert!((ned_yaw_from_enu(PI) + FRAC_PI_2).abs() < 1e-12);
        // Facing south: ENU -π/2, NED π (the wrap is (-π, π]).
        assert!((ned_yaw_from_enu(-FRAC_PI_2) - PI).abs() < 1e-12);
        assert!((enu_yaw_from_ned(PI) + FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn wrap_is_half_open() {
        assert!((wrap_pi(PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(TAU + 0.25) - 0.25).abs() < 1e-12);
        assert!((wrap_pi(-TAU - 0.25) + 0.25).abs() < 1e-12);
        assert!(wrap_pi(f64::NAN).is_nan());
    }

    #[test]
    fn body_facing_north_is_yaw_zero_in_ned() {
        let enu_from_flu = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let ned_from_frd = ned_frd_from_enu_flu(enu_from_flu);
        assert!(same_rotation(ned_from_frd, UnitQuaternion::identity()));
        // And the level body facing east is NED yaw +π/2 (clockwise from north).
        let east = ned_frd_from_enu_flu(UnitQuaternion::identity());
        assert!(same_rotation(
            east,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2)
        ));
    }

    #[test]
    fn roll_and_pitch_keep_aerospace_signs() {
        // Nose up by 0.2 rad while facing north: in FLU that is a rotation of
        // -0.2 about body y (left); in FRD it is pitch +0.2.
        let enu_from_flu = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.2);
        let (roll, pitch, yaw) = ned_frd_from_enu_flu(enu_from_flu).euler_angles();
        assert!(yaw.abs() < 1e-9 && (pitch - 0.2).abs() < 1e-9 && roll.abs() < 1e-9);
        // Right wing down by 0.1 rad: +0.1 about FLU x, roll +0.1 in FRD.
        let enu_from_flu = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1);
        let (roll, pitch, yaw) = ned_frd_from_enu_flu(enu_from_flu).euler_angles();
        assert!(yaw.abs() < 1e-9 && pitch.abs() < 1e-9 && (roll - 0.1).abs() < 1e-9);
    }

    #[test]
    fn wxyz_order_round_trips() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let wxyz = quat_to_wxyz(q);
        assert!((f64::from(wxyz[0]) - q.w).abs() < 1e-7);
        assert!((f64::from(wxyz[3]) - q.k).abs() < 1e-7);
        // f32 storage: equal to about 1e-7.
        assert!(q.dot(&quat_from_wxyz(wxyz)) > 1.0 - 1e-6);
    }

    fn any_rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
        (-PI..PI, -1.5f64..1.5, -PI..PI)
            .prop_map(|(yaw, pitch, roll)| UnitQuaternion::from_euler_angles(roll, pitch, yaw))
    }

    proptest! {
        #[test]
        fn vectors_round_trip(x in -1e4f64..1e4, y in -1e4f64..1e4, z in -1e4f64..1e4) {
            let v = Vector3::new(x, y, z);
            prop_assert_eq!(enu_from_ned(ned_from_enu(v)), v);
            prop_assert_eq!(flu_from_frd(frd_from_flu(v)), v);
        }

        #[test]
        fn yaw_round_trips(yaw in -10.0f64..10.0) {
            let back = enu_yaw_from_ned(ned_yaw_from_enu(yaw));
            prop_assert!(wrap_pi(back - yaw).abs() < 1e-9);
        }

        #[test]
        fn attitude_round_trips(q in any_rotation()) {
            let back = enu_flu_from_ned_frd(ned_frd_from_enu_flu(q));
            prop_assert!(same_rotation(back, q));
        }

        /// The defining property: rotating a body vector in ENU/FLU and then
        /// converting equals converting first and rotating in NED/FRD.
        #[test]
        fn attitude_agrees_with_vector_conversions(
            q in any_rotation(), x in -5.0f64..5.0, y in -5.0f64..5.0, z in -5.0f64..5.0,
        ) {
            let v_flu = Vector3::new(x, y, z);
            let via_enu = ned_from_enu(q * v_flu);
            let via_ned = ned_frd_from_enu_flu(q) * frd_from_flu(v_flu);
            prop_assert!((via_enu - via_ned).norm() < 1e-9);
        }

        /// Body heading survives the attitude conversion as the yaw rule says.
        #[test]
        fn attitude_yaw_matches_yaw_rule(yaw in -PI..PI) {
            let (_, _, yaw_ned) = ned_frd_from_enu_flu(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
                .euler_angles();
            prop_assert!(wrap_pi(yaw_ned - ned_yaw_from_enu(yaw)).abs() < 1e-9);
        }
    }
}

//! Rigid transforms and the small vocabulary of frames shared by the core.

use glam::{DQuat, DVec3};
use thiserror::Error;

/// How far a quaternion's norm may stray from 1 before it is refused rather
/// than silently renormalised: a larger error means the producer is broken.
pub const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// Why a pose could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PoseError {
    /// The translation has a NaN or infinite component.
    #[error("pose translation is not finite")]
    NonFiniteTranslation,
    /// The rotation has a NaN or infinite component.
    #[error("pose rotation is not finite")]
    NonFiniteRotation,
    /// The rotation quaternion is not of unit length.
    #[error(
        "pose rotation quaternion has norm {norm}, expected 1 +/- {UNIT_QUATERNION_TOLERANCE}"
    )]
    NonUnitRotation {
        /// The norm that was received.
        norm: f64,
    },
}

/// A rigid transform `parent_from_child`: maps points expressed in the child
/// frame into the parent frame (`p_parent = R * p_child + t`).
///
/// The rotation is always a unit quaternion: construction through
/// [`Pose::new`] refuses anything else, so code holding a `Pose` never has to
/// re-check it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pose {
    translation: DVec3,
    rotation: DQuat,
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        translation: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// Builds a pose, rejecting non-finite values and non-unit quaternions.
    /// A quaternion within [`UNIT_QUATERNION_TOLERANCE`] of unit norm is
    /// renormalised so that drift from float round-off does not accumulate.
    pub fn new(translation: DVec3, rotation: DQuat) -> Result<Self, PoseError> {
        if !translation.is_finite() {
            return Err(PoseError::NonFiniteTranslation);
        }
        if !rotation.is_finite() {
            return Err(PoseError::NonFiniteRotation);
        }
        let norm = rotation.length();
        if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(PoseError::NonUnitRotation { norm });
        }
        Ok(Pose {
            translation,
            rotation: rotation / norm,
        })
    }

    /// Rebuilds a recorded pose bit for bit: the same checks as [`Pose::new`]
    /// but no renormalisation (a recorded rotation is unit already, and
    /// dividing by a norm of 1 − ε would change its last bits).
    pub fn from_recorded(translation: DVec3, rotation: DQuat) -> Result<Self, PoseError> {
        Pose::new(translation, rotation)?;
        Ok(Pose {
            translation,
            rotation,
        })
    }

    /// A pose from a position and a yaw about world-up (ENU heading, radians,
    /// counter-clockwise from east).
    pub fn from_position_yaw(translation: DVec3, yaw_rad: f64) -> Result<Self, PoseError> {
        Pose::new(translation, DQuat::from_rotation_z(yaw_rad))
    }

    /// The translation part (the child origin in the parent frame).
    pub fn translation(&self) -> DVec3 {
        self.translation
    }

    /// The rotation part.
    pub fn rotation(&self) -> DQuat {
        self.rotation
    }

    /// Maps a point from the child frame to the parent frame.
    pub fn transform_point(&self, point_in_child: DVec3) -> DVec3 {
        self.rotation * point_in_child + self.translation
    }

    /// Rotates a direction from the child frame to the parent frame.
    pub fn transform_vector(&self, vector_in_child: DVec3) -> DVec3 {
        self.rotation * vector_in_child
    }

    /// Composition: `self` is `a_from_b`, `other` is `b_from_c`; the result is `a_from_c`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            translation: self.transform_point(other.translation),
            rotation: (self.rotation * other.rotation).normalize(),
        }
    }

    /// The inverse transform (`child_from_parent`).
    pub fn inverse(&self) -> Pose {
        let rotation = self.rotation.conjugate();
        Pose {
            translation: -(rotation * self.translation),
            rotation,
        }
    }

    /// Heading of the child's x axis projected on the parent's horizontal plane
    /// (radians, counter-clockwise from parent +x). For a body pose in ENU this
    /// is the UAV yaw.
    pub fn yaw_rad(&self) -> f64 {
        let forward = self.rotation * DVec3::X;
        forward.y.atan2(forward.x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn rejects_non_unit_and_non_finite_rotations() {
        let q = DQuat::from_xyzw(0.0, 0.0, 0.0, 2.0);
        assert!(matches!(
            Pose::new(DVec3::ZERO, q),
            Err(PoseError::NonUnitRotation { .. })
        ));
        let nan = DQuat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0);
        assert_eq!(
            Pose::new(DVec3::ZERO, nan),
            Err(PoseError::NonFiniteRotation)
        );
        assert_eq!(
            Pose::new(DVec3::new(f64::INFINITY, 0.0, 0.0), DQuat::IDENTITY),
            Err(PoseError::NonFiniteTranslation)
        );
    }

    #[test]
    fn compose_and_inverse_round_trip() {
        let a = Pose::from_position_yaw(DVec3::new(1.0, 2.0, 3.0), FRAC_PI_2).unwrap();
        let b = Pose::from_position_yaw(DVec3::new(-1.0, 0.5, 0.0), 0.3).unwrap();
        let p = DVec3::new(0.7, -0.2, 1.1);
        let via_compose = a.compose(&b).transform_point(p);
        let step_by_step = a.transform_point(b.transform_point(p));
        assert!((via_compose - step_by_step).length() < 1e-12);
        let back = a.inverse().transform_point(a.transform_point(p));
        assert!((back - p).length() < 1e-12);
    }

    #[test]
    fn yaw_of_a_rotated_body() {
        let pose = Pose::from_position_yaw(DVec3::ZERO, FRAC_PI_2).unwrap();
        assert!((pose.yaw_rad() - FRAC_PI_2).abs() < 1e-12);
        // Body x (forward) now points north in ENU.
        assert!((pose.transform_vector(DVec3::X) - DVec3::Y).length() < 1e-12);
    }
}

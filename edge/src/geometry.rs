//! Rigid transforms and the small vocabulary of frames shared by the core.

use nalgebra::{Isometry3, Quaternion, SVector, Scalar, Translation3, UnitQuaternion, Vector3};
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
/// [`Pose::new`] or [`Pose::from_xyzw`] refuses anything else, so code
/// holding a `Pose` never has to re-check it. It serialises as
/// `{"translation": [x, y, z], "rotation": [x, y, z, w]}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    parent_from_child: Isometry3<f64>,
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        parent_from_child: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.0),
            UnitQuaternion::new_unchecked(Quaternion::new(1.0, 0.0, 0.0, 0.0)),
        ),
    };

    /// Builds a pose, rejecting non-finite values and rotations that are not
    /// unit (a `UnitQuaternion` built unchecked from a producer's numbers may
    /// be neither). A quaternion within [`UNIT_QUATERNION_TOLERANCE`] of unit
    /// norm is renormalised so that drift from float round-off does not
    /// accumulate.
    pub fn new(
        translation: Vector3<f64>,
        rotation: UnitQuaternion<f64>,
    ) -> Result<Self, PoseError> {
        Pose::checked(translation, rotation.into_inner(), true)
    }

    /// Builds a pose from a quaternion as the wire carries it, `[x, y, z, w]`,
    /// with the checks of [`Pose::new`].
    pub fn from_xyzw(translation: Vector3<f64>, xyzw: [f64; 4]) -> Result<Self, PoseError> {
        let [x, y, z, w] = xyzw;
        Pose::checked(translation, Quaternion::new(w, x, y, z), true)
    }

    /// Rebuilds a recorded pose bit for bit: the same checks as [`Pose::new`]
    /// but no renormalisation (a recorded rotation is unit already, and
    /// dividing by a norm of 1 − ε would change its last bits).
    pub fn from_recorded(translation: Vector3<f64>, xyzw: [f64; 4]) -> Result<Self, PoseError> {
        let [x, y, z, w] = xyzw;
        Pose::checked(translation, Quaternion::new(w, x, y, z), false)
    }

    fn checked(
        translation: Vector3<f64>,
        rotation: Quaternion<f64>,
        renormalise: bool,
    ) -> Result<Self, PoseError> {
        if !translation.iter().all(|c| c.is_finite()) {
            return Err(PoseError::NonFiniteTranslation);
        }
        if !rotation.coords.iter().all(|c| c.is_finite()) {
            return Err(PoseError::NonFiniteRotation);
        }
        let norm = rotation.norm();
        if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(PoseError::NonUnitRotation { norm });
        }
        let rotation = if renormalise {
            rotation / norm
        } else {
            rotation
        };
        Ok(Pose {
            parent_from_child: Isometry3::from_parts(
                Translation3::from(translation),
                // Checked just above: finite and of unit norm.
                UnitQuaternion::new_unchecked(rotation),
            ),
        })
    }

    /// A pose from a position and a yaw about world-up (ENU heading, radians,
    /// counter-clockwise from east).
    pub fn from_position_yaw(translation: Vector3<f64>, yaw_rad: f64) -> Result<Self, PoseError> {
        Pose::new(
            translation,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
        )
    }

    /// The transform as an nalgebra isometry.
    pub fn isometry(&self) -> &Isometry3<f64> {
        &self.parent_from_child
    }

    /// The translation part (the child origin in the parent frame).
    pub fn translation(&self) -> Vector3<f64> {
        self.parent_from_child.translation.vector
    }

    /// The rotation part.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.parent_from_child.rotation
    }

    /// The rotation as the wire carries it, `[x, y, z, w]`.
    pub fn rotation_xyzw(&self) -> [f64; 4] {
        let q = self.parent_from_child.rotation.into_inner();
        [q.i, q.j, q.k, q.w]
    }

    /// Maps a point from the child frame to the parent frame.
    pub fn transform_point(&self, point_in_child: Vector3<f64>) -> Vector3<f64> {
        self.parent_from_child.rotation * point_in_child + self.parent_from_child.translation.vector
    }

    /// Rotates a direction from the child frame to the parent frame.
    pub fn transform_vector(&self, vector_in_child: Vector3<f64>) -> Vector3<f64> {
        self.parent_from_child.rotation * vector_in_child
    }

    /// Composition: `self` is `a_from_b`, `other` is `b_from_c`; the result is `a_from_c`.
    pub fn compose(&self, other: &Pose) -> Pose {
        let mut a_from_c = self.parent_from_child * other.parent_from_child;
        // Products of unit quaternions drift from unit norm by round-off.
        a_from_c.rotation.renormalize();
        Pose {
            parent_from_child: a_from_c,
        }
    }

    /// The inverse transform (`child_from_parent`).
    pub fn inverse(&self) -> Pose {
        Pose {
            parent_from_child: self.parent_from_child.inverse(),
        }
    }

    /// Heading of the child's x axis projected on the parent's horizontal plane
    /// (radians, counter-clockwise from parent +x). For a body pose in ENU this
    /// is the UAV yaw.
    pub fn yaw_rad(&self) -> f64 {
        let forward = self.parent_from_child.rotation * Vector3::x();
        forward.y.atan2(forward.x)
    }
}

impl serde::Serialize for Pose {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut s = serializer.serialize_struct("Pose", 2)?;
        s.serialize_field("translation", &<[f64; 3]>::from(self.translation()))?;
        s.serialize_field("rotation", &self.rotation_xyzw())?;
        s.end()
    }
}

/// Whole-vector questions and conversions nalgebra does not name for its
/// small fixed vectors: is every component below another's, the components
/// as an array (a slice borrow would do for reading, but arrays are `Copy`
/// keys and wire fields).
pub trait Componentwise<T, const D: usize> {
    /// The components as an array.
    fn to_array(&self) -> [T; D];
    /// Every component is below the other's.
    fn all_lt(&self, other: &Self) -> bool;
    /// Every component is at most the other's.
    fn all_le(&self, other: &Self) -> bool;
    /// Every component is above the other's.
    fn all_gt(&self, other: &Self) -> bool;
    /// Every component is at least the other's.
    fn all_ge(&self, other: &Self) -> bool;
    /// Some component is below the other's.
    fn any_lt(&self, other: &Self) -> bool {
        !self.all_ge(other)
    }
    /// Some component is above the other's.
    fn any_gt(&self, other: &Self) -> bool {
        !self.all_le(other)
    }
    /// Some component is at most the other's.
    fn any_le(&self, other: &Self) -> bool {
        !self.all_gt(other)
    }
    /// Some component is at least the other's.
    fn any_ge(&self, other: &Self) -> bool {
        !self.all_lt(other)
    }
}

impl<T: Scalar + Copy + PartialOrd, const D: usize> Componentwise<T, D> for SVector<T, D> {
    fn to_array(&self) -> [T; D] {
        self.data.0[0]
    }
    fn all_lt(&self, other: &Self) -> bool {
        self.iter().zip(other.iter()).all(|(a, b)| a < b)
    }
    fn all_le(&self, other: &Self) -> bool {
        self.iter().zip(other.iter()).all(|(a, b)| a <= b)
    }
    fn all_gt(&self, other: &Self) -> bool {
        self.iter().zip(other.iter()).all(|(a, b)| a > b)
    }
    fn all_ge(&self, other: &Self) -> bool {
        self.iter().zip(other.iter()).all(|(a, b)| a >= b)
    }
}

/// Finiteness and rounding of every component of a float vector (voxel
/// indices and input checks need them; nalgebra has no componentwise floor).
pub trait FloatComponentwise {
    /// Every component is finite (neither NaN nor infinite).
    fn is_finite(&self) -> bool;
    /// Each component rounded down.
    fn floor(&self) -> Self;
    /// Each component rounded up.
    fn ceil(&self) -> Self;
    /// Each component rounded to the nearest integer, half away from zero.
    fn round(&self) -> Self;
}

macro_rules! float_componentwise {
    ($($t:ty),*) => {$(
        impl<const D: usize> FloatComponentwise for SVector<$t, D> {
            fn is_finite(&self) -> bool {
                self.iter().all(|c| c.is_finite())
            }
            fn floor(&self) -> Self {
                self.map(<$t>::floor)
            }
            fn ceil(&self) -> Self {
                self.map(<$t>::ceil)
            }
            fn round(&self) -> Self {
                self.map(<$t>::round)
            }
        }
    )*};
}
float_componentwise!(f32, f64);

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn rejects_non_unit_and_non_finite_rotations() {
        assert!(matches!(
            Pose::from_xyzw(Vector3::zeros(), [0.0, 0.0, 0.0, 2.0]),
            Err(PoseError::NonUnitRotation { .. })
        ));
        assert_eq!(
            Pose::from_xyzw(Vector3::zeros(), [f64::NAN, 0.0, 0.0, 1.0]),
            Err(PoseError::NonFiniteRotation)
        );
        assert_eq!(
            Pose::new(
                Vector3::new(f64::INFINITY, 0.0, 0.0),
                UnitQuaternion::identity()
            ),
            Err(PoseError::NonFiniteTranslation)
        );
    }

    #[test]
    fn compose_and_inverse_round_trip() {
        let a = Pose::from_position_yaw(Vector3::new(1.0, 2.0, 3.0), FRAC_PI_2).unwrap();
        let b = Pose::from_position_yaw(Vector3::new(-1.0, 0.5, 0.0), 0.3).unwrap();
        let p = Vector3::new(0.7, -0.2, 1.1);
        let via_compose = a.compose(&b).transform_point(p);
        let step_by_step = a.transform_point(b.transform_point(p));
        assert!((via_compose - step_by_step).norm() < 1e-12);
        let back = a.inverse().transform_point(a.transform_point(p));
        assert!((back - p).norm() < 1e-12);
    }

    #[test]
    fn yaw_of_a_rotated_body() {
        let pose = Pose::from_position_yaw(Vector3::zeros(), FRAC_PI_2).unwrap();
        assert!((pose.yaw_rad() - FRAC_PI_2).abs() < 1e-12);
        // Body x (forward) now points north in ENU.
        assert!((pose.transform_vector(Vector3::x()) - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn serialises_translation_and_xyzw_rotation() {
        let pose = Pose::from_xyzw(Vector3::new(1.0, 2.0, 3.0), [0.0, 0.0, 0.6, 0.8]).unwrap();
        let json = serde_json::to_value(pose).unwrap();
        assert_eq!(
            json,
            serde_json::json!({"translation": [1.0, 2.0, 3.0], "rotation": [0.0, 0.0, 0.6, 0.8]})
        );
        assert_eq!(
            Pose::from_recorded(pose.translation(), pose.rotation_xyzw()),
            Ok(pose)
        );
    }
}

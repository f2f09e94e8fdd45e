//! What the vehicle can see: line of sight to an object (ray casts to a few
//! points of it, through the sensors' tracer) and whether it lies in the
//! camera's field of view.

use nalgebra::Vector3;

use crate::scene::{object_id, SceneObject};
use crate::trace::Snapshot;

/// Half the camera's horizontal field of view (deg): the default camera
/// (`CameraConfig::default`) is 72° wide.
pub const HALF_FOV_DEG: f64 = 36.0;

/// Margin inside the field of view for "in view" (deg), so a target is not
/// cut by the image border.
pub const FOV_MARGIN_DEG: f64 = 8.0;

/// Farthest a target may be for grounding (m): the depth camera's range.
pub const MAX_RANGE_M: f64 = 35.0;

/// Points of an object that rays aim at: its centre at a quarter, half and
/// three quarters of its height, and the sides of its footprint at half
/// height, as seen from `from`.
fn aim_points(o: &SceneObject, from: Vector3<f64>) -> Vec<Vector3<f64>> {
    let base = Vector3::from(o.position_m);
    let h = o.size_m[2];
    let to = base - from;
    let side = Vector3::new(-to.y, to.x, 0.0)
        .try_normalize(0.0)
        .unwrap_or(Vector3::x());
    let half_width = 0.3 * o.size_m[0].min(o.size_m[1]);
    vec![
        base + Vector3::z() * (0.5 * h),
        base + Vector3::z() * (0.25 * h),
        base + Vector3::z() * (0.75 * h),
        base + Vector3::z() * (0.5 * h) + side * half_width,
        base + Vector3::z() * (0.5 * h) - side * half_width,
    ]
}

/// How many of the aim points of object `index` the first surface hit from
/// `from` belongs to (0 = hidden), within [`MAX_RANGE_M`].
pub fn visible_rays(
    snapshot: &Snapshot<'_>,
    from: Vector3<f64>,
    index: usize,
    o: &SceneObject,
) -> usize {
    let id = object_id(index);
    aim_points(o, from)
        .into_iter()
        .filter(|p| {
            let d = *p - from;
            let len = d.norm();
            len > 1e-6
                && len <= MAX_RANGE_M
                && snapshot
                    .cast(from, d / len, MAX_RANGE_M)
                    .is_some_and(|hit| hit.instance == id)
        })
        .count()
}

/// Bearing of `to` seen from `from` (rad, CCW from east).
pub fn bearing(from: Vector3<f64>, to: Vector3<f64>) -> f64 {
    (to.y - from.y).atan2(to.x - from.x)
}

/// `angle` wrapped to (−π, π].
pub fn wrap(angle: f64) -> f64 {
    let a = angle.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}

/// Whether `to` is inside the field of view (less the margin) of a level
/// camera at `from` facing `yaw_rad`, horizontally and vertically.
pub fn in_view(from: Vector3<f64>, yaw_rad: f64, to: Vector3<f64>) -> bool {
    let limit = (HALF_FOV_DEG - FOV_MARGIN_DEG).to_radians();
    let d = to - from;
    let horizontal = d.x.hypot(d.y);
    let off_axis = wrap(bearing(from, to) - yaw_rad).abs();
    let forward = horizontal * off_axis.cos();
    forward > 0.0 && off_axis <= limit && d.z.atan2(forward).abs() <= limit
}

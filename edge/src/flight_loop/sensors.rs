//! Sensor messages (`fly0_proto::sensors`) into the pilot's inputs.
//!
//! * Every input is stamped with the edge's own monotonic receive time: the
//!   sender's stamp is another machine's clock (DESIGN, *Clocks differ
//!   across machines*), and the pilot compares capture stamps with its own
//!   `now`.
//! * The body pose is the one in the message header (the sender's estimate
//!   at the capture instant); without one, the newest VIO/PX4 estimate the
//!   edge holds, if it is recent enough; otherwise the input is refused.
//! * Depth arrives in millimetres with 0 as invalid and leaves as metres
//!   with NaN as invalid.

use crate::geometry::Componentwise;
use fly0_proto::sensors::{BodyPose, CameraMessage, LidarMessage};
use nalgebra::Vector3;
use thiserror::Error;

use crate::camera::Intrinsics;
use crate::geometry::Pose;
use crate::lift::DepthFrame;
use crate::pilot::CameraFrame;
use crate::time::Nanos;

/// Why a sensor message could not become a pilot input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SensorInputError {
    /// No pose in the header and no recent estimate to fall back on.
    #[error("no pose in the message and no estimate newer than {max_age_s} s")]
    NoPose {
        /// The age limit of the fallback.
        max_age_s: f64,
    },
    /// The header pose is not a valid rigid transform.
    #[error("header pose: {0}")]
    Pose(String),
    /// The image does not fit its declared size.
    #[error("camera frame: {0}")]
    Camera(String),
}

/// Header pose → [`Pose`] (the proto checks finiteness and unit norm; the
/// geometry type checks again with its own tolerance).
pub fn pose_of(body: &BodyPose) -> Result<Pose, SensorInputError> {
    let [w, x, y, z] = body.rotation_wxyz;
    Pose::from_xyzw(Vector3::from(body.translation_m), [x, y, z, w])
        .map_err(|e| SensorInputError::Pose(e.to_string()))
}

/// [`Pose`] → header pose.
pub fn body_pose(pose: &Pose) -> BodyPose {
    let [x, y, z, w] = pose.rotation_xyzw();
    BodyPose {
        translation_m: pose.translation().to_array(),
        rotation_wxyz: [w, x, y, z],
    }
}

/// The newest pose estimate the edge holds (VIO messages and PX4
/// telemetry), by receive time.
#[derive(Debug, Clone, Default)]
pub struct LatestEstimate {
    latest: Option<(Nanos, Pose)>,
}

impl LatestEstimate {
    /// Offers an estimate received at `stamp`; an older one than held is
    /// ignored.
    pub fn offer(&mut self, stamp: Nanos, pose: Pose) {
        if self.latest.is_none_or(|(held, _)| stamp >= held) {
            self.latest = Some((stamp, pose));
        }
    }

    /// The estimate, if it is at most `max_age` old at `now`.
    pub fn at(&self, now: Nanos, max_age: Nanos) -> Option<Pose> {
        self.latest
            .filter(|(stamp, _)| now.saturating_sub(*stamp) <= max_age)
            .map(|(_, pose)| pose)
    }
}

fn resolve_pose(
    header: Option<&BodyPose>,
    fallback: Option<Pose>,
    max_age_s: f64,
) -> Result<Pose, SensorInputError> {
    match header {
        Some(body) => pose_of(body),
        None => fallback.ok_or(SensorInputError::NoPose { max_age_s }),
    }
}

/// Depth in millimetres (0 = invalid) → metres (NaN = invalid).
pub fn depth_m(depth_mm: &[u16]) -> Vec<f32> {
    depth_mm
        .iter()
        .map(|&mm| {
            if mm == 0 {
                f32::NAN
            } else {
                f32::from(mm) / 1000.0
            }
        })
        .collect()
}

/// A camera message received at `received` → the pilot's frame.
/// `fallback` is the estimate to use when the header has no pose (see
/// [`LatestEstimate::at`]); `max_age_s` only words the error.
pub fn camera_frame(
    message: CameraMessage,
    received: Nanos,
    fallback: Option<Pose>,
    max_age_s: f64,
) -> Result<CameraFrame, SensorInputError> {
    let world_from_body = resolve_pose(message.world_from_body.as_ref(), fallback, max_age_s)?;
    let depth = DepthFrame::new(message.width, message.height, depth_m(&message.depth_mm))
        .map_err(|e| SensorInputError::Camera(e.to_string()))?;
    let intrinsics = Intrinsics {
        fx: message.k.fx,
        fy: message.k.fy,
        cx: message.k.cx,
        cy: message.k.cy,
        width: message.width,
        height: message.height,
    };
    Ok(CameraFrame {
        stamp: received,
        rgb: message.rgb,
        depth,
        intrinsics,
        world_from_body,
    })
}

/// A LiDAR scan ready for `Pilot::on_lidar`.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarInput {
    /// Returns in the LiDAR frame (m).
    pub points_in_lidar: Vec<Vector3<f32>>,
    /// The body pose at the scan.
    pub world_from_body: Pose,
    /// Receive time (edge clock).
    pub stamp: Nanos,
}

/// A LiDAR message received at `received` → the pilot's scan input.
pub fn lidar_input(
    message: LidarMessage,
    received: Nanos,
    fallback: Option<Pose>,
    max_age_s: f64,
) -> Result<LidarInput, SensorInputError> {
    let world_from_body = resolve_pose(message.world_from_body.as_ref(), fallback, max_age_s)?;
    Ok(LidarInput {
        points_in_lidar: message
            .points
            .iter()
            .map(|p| Vector3::<f32>::from(*p))
            .collect(),
        world_from_body,
        stamp: received,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_proto::sensors::PinholeK;

    fn message(pose: Option<BodyPose>) -> CameraMessage {
        CameraMessage {
            stamp_nanos: 123_456_789_000, // another machine's clock
            world_from_body: pose,
            width: 3,
            height: 2,
            k: PinholeK {
                fx: 2.0,
                fy: 2.5,
                cx: 1.5,
                cy: 1.0,
            },
            rgb: (0..18).collect(),
            depth_mm: vec![0, 1, 1500, 65535, 0, 2000],
        }
    }

    fn yawed(x: f64, yaw: f64) -> Pose {
        Pose::from_position_yaw(Vector3::new(x, 2.0, 3.0), yaw).unwrap()
    }

    #[test]
    fn millimetres_become_metres_and_zero_becomes_nan() {
        let d = depth_m(&[0, 1, 1500, 65535]);
        assert!(d[0].is_nan());
        assert_eq!(d[1], 0.001);
        assert_eq!(d[2], 1.5);
        assert_eq!(d[3], 65.535);
    }

    #[test]
    fn a_camera_message_keeps_its_pixels_k_and_header_pose_with_the_receive_stamp() {
        let header = yawed(1.0, 0.7);
        let other = yawed(9.0, -1.0);
        let frame = camera_frame(message(Some(body_pose(&header))), 42, Some(other), 0.2).unwrap();
        assert_eq!(frame.stamp, 42, "edge receive time, not the sender's stamp");
        assert_eq!(frame.rgb, (0..18).collect::<Vec<u8>>());
        assert_eq!((frame.depth.width(), frame.depth.height()), (3, 2));
        let d = frame.depth.samples();
        assert!(d[0].is_nan() && d[4].is_nan());
        assert_eq!(d[2], 1.5);
        assert_eq!(d[5], 2.0);
        let k = frame.intrinsics;
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (2.0, 2.5, 1.5, 1.0));
        assert_eq!((k.width, k.height), (3, 2));
        // The header's pose wins over the fallback estimate.
        let p = frame.world_from_body;
        assert!((p.translation() - header.translation()).norm() < 1e-12);
        assert!((p.yaw_rad() - 0.7).abs() < 1e-12);
    }

    #[test]
    fn without_a_header_pose_the_estimate_is_used_or_the_frame_refused() {
        let estimate = yawed(5.0, 0.1);
        let frame = camera_frame(message(None), 7, Some(estimate), 0.2).unwrap();
        assert_eq!(frame.world_from_body, estimate);
        let err = camera_frame(message(None), 7, None, 0.2).unwrap_err();
        assert_eq!(err, SensorInputError::NoPose { max_age_s: 0.2 });
    }

    #[test]
    fn a_bad_header_pose_or_size_is_refused() {
        let bad = BodyPose {
            translation_m: [0.0; 3],
            rotation_wxyz: [2.0, 0.0, 0.0, 0.0],
        };
        assert!(matches!(
            camera_frame(message(Some(bad)), 0, None, 0.2),
            Err(SensorInputError::Pose(_))
        ));
        let mut short = message(None);
        short.depth_mm.pop();
        assert!(matches!(
            camera_frame(short, 0, Some(Pose::IDENTITY), 0.2),
            Err(SensorInputError::Camera(_))
        ));
    }

    #[test]
    fn pose_round_trips_through_the_header() {
        let p = yawed(-3.0, 2.5);
        let back = pose_of(&body_pose(&p)).unwrap();
        assert!((back.translation() - p.translation()).norm() < 1e-12);
        assert!(back.rotation().angle_to(&p.rotation()) < 1e-9);
    }

    #[test]
    fn the_latest_estimate_ages_out_and_never_goes_back() {
        let mut e = LatestEstimate::default();
        assert!(e.at(0, 10).is_none());
        e.offer(100, yawed(1.0, 0.0));
        e.offer(50, yawed(2.0, 0.0)); // older: ignored
        assert_eq!(e.at(110, 10).unwrap().translation().x, 1.0);
        assert!(e.at(111, 10).is_none());
        e.offer(200, yawed(3.0, 0.0));
        assert_eq!(e.at(200, 10).unwrap().translation().x, 3.0);
    }

    #[test]
    fn lidar_points_keep_their_values_and_take_the_header_pose() {
        let header = yawed(1.0, 0.3);
        let scan = LidarMessage {
            stamp_nanos: -5,
            world_from_body: Some(body_pose(&header)),
            points: vec![[1.0, 2.0, 3.0], [-0.5, 0.0, 10.0]],
        };
        let input = lidar_input(scan.clone(), 9, None, 0.2).unwrap();
        assert_eq!(input.stamp, 9);
        assert_eq!(
            input.points_in_lidar,
            vec![
                Vector3::<f32>::new(1.0, 2.0, 3.0),
                Vector3::<f32>::new(-0.5, 0.0, 10.0)
            ]
        );
        assert!((input.world_from_body.translation() - header.translation()).norm() < 1e-12);
        let no_pose = LidarMessage {
            world_from_body: None,
            ..scan
        };
        assert!(lidar_input(no_pose, 9, None, 0.2).is_err());
    }
}

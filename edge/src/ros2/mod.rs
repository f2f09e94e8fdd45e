//! A ROS 2 sensor stack in, the drone's intent out (sans-I/O).
//!
//! On a real drone the camera, depth, LiDAR and odometry drivers publish ROS 2
//! messages; through `zenoh-bridge-ros2dds` or `rmw_zenoh` they reach zenoh as
//! CDR bytes (`fly0_proto::ros2`). This module turns them into the flight
//! loop's own sensor inputs and turns the loop's records back into ROS 2
//! messages for RViz or Foxglove:
//!
//! * [`input`] — colour + depth + `CameraInfo` paired into one RGB-D frame,
//!   `PointCloud2` into a scan, `Odometry` into pose estimates, each with the
//!   body pose interpolated at its header stamp;
//! * [`mounts`] — the camera and LiDAR mounts from `/tf_static`;
//! * [`outputs`] — vehicle pose, anchor, goal, planned path and markers.
//!
//! Frames: the odometry's frame is Fly0's world (ENU, REP 103), its child
//! frame is the body (FLU, `base_link`), the camera frame is optical (x right,
//! y down, z forward: a ROS `*_optical_frame`). Every frame id that arrives is
//! checked against the configured one; a message in another frame is refused,
//! never re-interpreted.

pub mod input;
pub mod mounts;
pub mod outputs;

/// The frame ids the edge expects on its ROS 2 inputs.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Frames {
    /// The odometry's frame: the edge's world (ENU).
    pub world: String,
    /// The body frame (FLU): the odometry's child frame and the root of the
    /// sensor mounts in `/tf_static`.
    pub body: String,
    /// The camera's optical frame (colour and aligned depth).
    pub camera: String,
    /// The LiDAR's frame.
    pub lidar: String,
}

impl Default for Ros2Frames {
    fn default() -> Self {
        Ros2Frames {
            world: "odom".into(),
            body: "base_link".into(),
            camera: "camera_color_optical_frame".into(),
            lidar: "lidar_link".into(),
        }
    }
}

#[cfg(test)]
mod tests;

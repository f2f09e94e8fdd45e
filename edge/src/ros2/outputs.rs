//! What the drone intends, as ROS 2 messages for RViz or Foxglove: the
//! vehicle pose, the active anchor, the goal and the planned path, and one
//! `MarkerArray` that draws them with the mission mode as text.
//!
//! Built from the flight loop's records and status (the same ones the
//! flight recorder writes), in the odometry's world frame; stamps are the
//! edge's clock.

use fly0_proto::ros2::msgs::{
    marker_action, marker_type, ColorRgba, Header, Marker, MarkerArray, Path, Pose, PoseStamped,
    Quaternion, Ros2Message, Time, Vector3,
};
use nalgebra::Vector3 as V3;

use crate::flight_loop::{Record, ServiceStatus};
use crate::geometry::Pose as BodyPose;

/// One of the edge's ROS 2 output topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputTopic {
    /// `geometry_msgs/PoseStamped`: the vehicle.
    Pose,
    /// `geometry_msgs/PoseStamped`: the active clause's anchor.
    Anchor,
    /// `geometry_msgs/PoseStamped`: the goal the planner flies to.
    Goal,
    /// `nav_msgs/Path`: the planned trajectory.
    Path,
    /// `visualization_msgs/MarkerArray`: anchor, goal and mode.
    Markers,
}

impl OutputTopic {
    /// Every output.
    pub const ALL: [OutputTopic; 5] = [
        OutputTopic::Pose,
        OutputTopic::Anchor,
        OutputTopic::Goal,
        OutputTopic::Path,
        OutputTopic::Markers,
    ];

    /// The ROS 2 type it carries.
    pub fn type_name(self) -> &'static str {
        match self {
            OutputTopic::Pose | OutputTopic::Anchor | OutputTopic::Goal => PoseStamped::TYPE_NAME,
            OutputTopic::Path => Path::TYPE_NAME,
            OutputTopic::Markers => MarkerArray::TYPE_NAME,
        }
    }

    /// rmw_zenoh's type hash (`RIHS01_…`, ROS 2 Iron and later) of that type.
    pub fn type_hash(self) -> &'static str {
        match self {
            OutputTopic::Pose | OutputTopic::Anchor | OutputTopic::Goal => {
                "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
            }
            OutputTopic::Path => {
                "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b"
            }
            OutputTopic::Markers => {
                "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf"
            }
        }
    }
}

/// Marker ids within the `fly0` namespace.
const ANCHOR_ID: i32 = 0;
const GOAL_ID: i32 = 1;
const MODE_ID: i32 = 2;

const ANCHOR_COLOUR: ColorRgba = ColorRgba {
    r: 1.0,
    g: 0.55,
    b: 0.0,
    a: 0.8,
};
const GOAL_COLOUR: ColorRgba = ColorRgba {
    r: 0.1,
    g: 0.8,
    b: 0.2,
    a: 0.9,
};
const TEXT_COLOUR: ColorRgba = ColorRgba {
    r: 1.0,
    g: 1.0,
    b: 1.0,
    a: 1.0,
};

fn point(p: V3<f64>) -> Vector3 {
    Vector3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn at(p: V3<f64>) -> Pose {
    Pose {
        position: point(p),
        orientation: Quaternion::default(),
    }
}

fn pose_of(p: &BodyPose) -> Pose {
    let [x, y, z, w] = p.rotation_xyzw();
    Pose {
        position: point(p.translation()),
        orientation: Quaternion { x, y, z, w },
    }
}

/// Encodes the loop's records and status as ROS 2 messages.
#[derive(Debug, Clone)]
pub struct Ros2Outputs {
    world_frame: String,
}

impl Ros2Outputs {
    /// Messages in `world_frame` (the odometry's frame).
    pub fn new(world_frame: impl Into<String>) -> Self {
        Ros2Outputs {
            world_frame: world_frame.into(),
        }
    }

    fn header(&self, stamp: i64) -> Header<'_> {
        Header {
            stamp: Time::from_nanos(stamp),
            frame_id: &self.world_frame,
        }
    }

    fn sphere(
        &self,
        stamp: i64,
        id: i32,
        p: V3<f64>,
        diameter_m: f64,
        color: ColorRgba,
    ) -> Marker<'_> {
        Marker {
            header: self.header(stamp),
            ns: "fly0",
            id,
            kind: marker_type::SPHERE,
            action: marker_action::ADD,
            pose: at(p),
            scale: Vector3 {
                x: diameter_m,
                y: diameter_m,
                z: diameter_m,
            },
            color,
            ..Marker::default()
        }
    }

    /// The messages one record gives (none for most records).
    pub fn from_record(&self, record: &Record) -> Vec<(OutputTopic, Vec<u8>)> {
        match record {
            Record::Pose {
                stamp,
                world_from_body,
            } => {
                let message = PoseStamped {
                    header: self.header(*stamp),
                    pose: pose_of(world_from_body),
                };
                vec![(OutputTopic::Pose, message.encode())]
            }
            Record::Trajectory { stamp, points } => {
                let header = self.header(*stamp);
                let poses = points
                    .iter()
                    .map(|p| PoseStamped {
                        header,
                        pose: at(*p),
                    })
                    .collect();
                vec![(OutputTopic::Path, Path { header, poses }.encode())]
            }
            Record::Outcome { stamp, report } => {
                let mut out = Vec::new();
                let mut markers = Vec::new();
                if let Some(anchor) = &report.anchor {
                    let message = PoseStamped {
                        header: self.header(*stamp),
                        pose: at(anchor.position),
                    };
                    out.push((OutputTopic::Anchor, message.encode()));
                    markers.push(self.sphere(
                        *stamp,
                        ANCHOR_ID,
                        anchor.position,
                        1.2,
                        ANCHOR_COLOUR,
                    ));
                }
                if let Some(goal) = report.goal {
                    let message = PoseStamped {
                        header: self.header(*stamp),
                        pose: at(goal.position()),
                    };
                    out.push((OutputTopic::Goal, message.encode()));
                    markers.push(self.sphere(*stamp, GOAL_ID, goal.position(), 0.7, GOAL_COLOUR));
                }
                if !markers.is_empty() {
                    out.push((OutputTopic::Markers, MarkerArray { markers }.encode()));
                }
                out
            }
            _ => Vec::new(),
        }
    }

    /// The mode and clause as a text marker above the vehicle.
    pub fn from_status(&self, status: &ServiceStatus) -> Option<(OutputTopic, Vec<u8>)> {
        let (pilot, vehicle) = (status.pilot.as_ref()?, status.vehicle.as_ref()?);
        let text = match &pilot.clause {
            Some(clause) => format!("{:?}: {clause}", pilot.mode),
            None => format!("{:?}", pilot.mode),
        };
        let [x, y, z] = vehicle.position_m;
        let marker = Marker {
            header: self.header(status.stamp_nanos),
            ns: "fly0",
            id: MODE_ID,
            kind: marker_type::TEXT_VIEW_FACING,
            action: marker_action::ADD,
            pose: at(V3::new(x, y, z + 1.0)),
            scale: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.4,
            },
            color: TEXT_COLOUR,
            text: &text,
            ..Marker::default()
        };
        Some((
            OutputTopic::Markers,
            MarkerArray {
                markers: vec![marker],
            }
            .encode(),
        ))
    }
}

//! The simulator's sensors as a ROS 2 drone publishes them, under the
//! `zenoh-bridge-ros2dds` convention (key = topic name, payload = CDR):
//! `fly0-sim world --ros2`, so that the edge is flown through its ROS 2
//! input exactly as on a drone with a ROS 2 sensor stack.
//!
//! Topics and frames are the edge's `[ros2]` defaults
//! (`fly0_edge::service::config::Ros2Section`), which follow the common
//! drivers: an RGB-D camera (`rgb8` colour, `16UC1` aligned depth in mm,
//! `CameraInfo`), a LiDAR `PointCloud2` (x y z intensity as float32),
//! `nav_msgs/Odometry` from the VIO, and the two mounts on `/tf_static`
//! (re-sent every second, so a late subscriber gets them). Unlike Fly0's own
//! camera and scan messages, nothing carries a header pose: the edge finds
//! each frame's pose from the odometry stream, as it must on a real drone.
//!
//! Stamps are the world's virtual clock (ns from the start).

use fly0_edge::geometry::Pose;
use fly0_edge::service::config::Ros2Section;
use fly0_edge::time::Nanos;
use fly0_proto::ros2::keys::Convention;
use fly0_proto::ros2::msgs::{
    CameraInfo, Header, Image, Odometry, PointCloud2, PointField, Pose as RosPose, Quaternion,
    Ros2Message, TfMessage, Time, TransformStamped, Vector3,
};
use fly0_proto::ZenohSettings;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use crate::publish::{depth_mm, put_counted, zenoh_error, PublishCounters, PublishError};
use crate::realtime::SensorSink;
use crate::world::{StepOutput, World};

/// How often `/tf_static` is re-sent (virtual time).
const TF_PERIOD: Nanos = 1_000_000_000;
/// The intensity every simulated return reports.
const INTENSITY: f32 = 100.0;

fn ros_pose(pose: &Pose) -> RosPose {
    let t = pose.translation();
    let [x, y, z, w] = pose.rotation_xyzw();
    RosPose {
        position: Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: Quaternion { x, y, z, w },
    }
}

/// The sensor messages of one world, as CDR payloads.
#[derive(Debug, Clone, Default)]
pub struct Ros2Encoder {
    section: Ros2Section,
}

impl Ros2Encoder {
    /// The topics and frames.
    pub fn section(&self) -> &Ros2Section {
        &self.section
    }

    fn header<'a>(&'a self, frame_id: &'a str, stamp: Nanos) -> Header<'a> {
        Header {
            stamp: Time::from_nanos(stamp),
            frame_id,
        }
    }

    /// Colour (`rgb8`), aligned depth (`16UC1` mm) and `CameraInfo` of one
    /// frame.
    pub fn camera(&self, world: &World, frame: &crate::camera::RgbdFrame) -> [Vec<u8>; 3] {
        let k = &world.config().camera.intrinsics;
        let header = self.header(&self.section.frames.camera, frame.stamp);
        let colour = Image {
            header,
            height: frame.height,
            width: frame.width,
            encoding: "rgb8",
            is_bigendian: 0,
            step: 3 * frame.width,
            data: &frame.rgb,
        };
        let depth_bytes: Vec<u8> = depth_mm(&frame.depth_m)
            .iter()
            .flat_map(|mm| mm.to_le_bytes())
            .collect();
        let depth = Image {
            encoding: "16UC1",
            step: 2 * frame.width,
            data: &depth_bytes,
            ..colour
        };
        let info = CameraInfo {
            header,
            height: frame.height,
            width: frame.width,
            distortion_model: "plumb_bob",
            d: vec![0.0; 5],
            k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
        };
        [colour.encode(), depth.encode(), info.encode()]
    }

    /// One scan as a `PointCloud2` (x y z intensity, float32, unordered).
    pub fn lidar(&self, scan: &crate::lidar::LidarScan) -> Vec<u8> {
        let fields = PointField::xyzi_float32();
        let mut data = Vec::with_capacity(scan.points_in_lidar.len() * 16);
        for p in &scan.points_in_lidar {
            for v in [p.x, p.y, p.z, INTENSITY] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let width = scan.points_in_lidar.len() as u32;
        PointCloud2 {
            header: self.header(&self.section.frames.lidar, scan.stamp),
            height: 1,
            width,
            fields,
            is_bigendian: false,
            point_step: 16,
            row_step: 16 * width,
            data: &data,
            is_dense: true,
        }
        .encode()
    }

    /// One VIO estimate as `Odometry` of the body in the world frame.
    pub fn odometry(&self, stamp: Nanos, world_from_body: &Pose) -> Vec<u8> {
        Odometry {
            header: self.header(&self.section.frames.world, stamp),
            child_frame_id: &self.section.frames.body,
            pose: ros_pose(world_from_body),
            pose_covariance: [0.0; 36],
        }
        .encode()
    }

    /// The camera and LiDAR mounts as a `/tf_static` message.
    pub fn mounts(&self, world: &World, stamp: Nanos) -> Vec<u8> {
        let f = &self.section.frames;
        let config = world.config();
        let transforms = [
            (&f.camera, &config.camera.body_from_camera),
            (&f.lidar, &config.lidar.body_from_lidar),
        ]
        .into_iter()
        .map(|(child, pose)| TransformStamped {
            header: self.header(&f.body, stamp),
            child_frame_id: child,
            transform: ros_pose(pose),
        })
        .collect();
        TfMessage { transforms }.encode()
    }
}

#[derive(Clone, Copy)]
enum Topic {
    Colour,
    Depth,
    CameraInfo,
    Lidar,
    Odometry,
    TfStatic,
}

/// Publishes a world's sensor output as ROS 2 messages on zenoh.
pub struct Ros2SensorPublisher {
    session: zenoh::Session,
    encoder: Ros2Encoder,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    next_tf: Nanos,
    counters: PublishCounters,
}

impl std::fmt::Debug for Ros2SensorPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2SensorPublisher")
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Ros2SensorPublisher {
    /// Opens a session from `config` and declares the six publishers.
    pub fn open(config: &ZenohSettings) -> Result<Self, PublishError> {
        let session = zenoh::open(config.to_zenoh()?)
            .wait()
            .map_err(zenoh_error("opening the session"))?;
        let encoder = Ros2Encoder::default();
        let s = encoder.section();
        let key =
            |topic: &str, type_name: &str| Convention::Ros2Bridge.publish_key(topic, type_name, "");
        let topics = [
            (
                key(&s.colour_topic, Image::TYPE_NAME),
                CongestionControl::Block,
            ),
            (
                key(&s.depth_topic, Image::TYPE_NAME),
                CongestionControl::Block,
            ),
            (
                key(&s.camera_info_topic, CameraInfo::TYPE_NAME),
                CongestionControl::Block,
            ),
            (
                key(&s.lidar_topic, PointCloud2::TYPE_NAME),
                CongestionControl::Block,
            ),
            (
                key(&s.odometry_topic, Odometry::TYPE_NAME),
                CongestionControl::Drop,
            ),
            (
                key(&s.tf_static_topic, TfMessage::TYPE_NAME),
                CongestionControl::Block,
            ),
        ];
        let mut publishers = Vec::new();
        for (key, congestion) in topics {
            let publisher = session
                .declare_publisher(key)
                .congestion_control(congestion)
                .wait()
                .map_err(zenoh_error("declaring a ROS 2 publisher"))?;
            publishers.push(publisher);
        }
        tracing::info!(colour = %s.colour_topic, zid = %session.zid(), "publishing sensors on zenoh as ROS 2 messages");
        Ok(Ros2SensorPublisher {
            session,
            encoder,
            publishers,
            next_tf: 0,
            counters: PublishCounters::default(),
        })
    }

    /// What was published so far.
    pub fn counters(&self) -> PublishCounters {
        self.counters
    }

    fn put(&mut self, topic: Topic, bytes: Vec<u8>) -> bool {
        put_counted(&self.publishers[topic as usize], bytes, &mut self.counters)
    }

    /// Undeclares the publishers and closes the session.
    pub fn close(self) {
        drop(self.publishers);
        if let Err(error) = self.session.close().wait() {
            tracing::warn!(%error, "closing the zenoh session");
        }
    }
}

impl SensorSink for Ros2SensorPublisher {
    fn on_step(&mut self, world: &World, out: &StepOutput) {
        let now = world.now();
        if now >= self.next_tf {
            let mounts = self.encoder.mounts(world, now);
            self.put(Topic::TfStatic, mounts);
            self.next_tf = now + TF_PERIOD;
        }
        // Odometry first: a frame of this step then finds its pose.
        if let Some((stamp, pose)) = &out.vio {
            if self.put(Topic::Odometry, self.encoder.odometry(*stamp, pose)) {
                self.counters.vio += 1;
            }
        }
        if let Some(scan) = &out.lidar {
            if self.put(Topic::Lidar, self.encoder.lidar(scan)) {
                self.counters.lidar += 1;
            }
        }
        if let Some(frame) = &out.camera {
            let [colour, depth, info] = self.encoder.camera(world, frame);
            // The intrinsics before the images they describe.
            let sent = self.put(Topic::CameraInfo, info)
                & self.put(Topic::Depth, depth)
                & self.put(Topic::Colour, colour);
            if sent {
                self.counters.camera += 1;
            }
        }
    }
}

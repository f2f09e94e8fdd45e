//! The simulator's sensors on zenoh, as a drone's drivers would publish
//! them (`fly0_proto::sensors` on `fly0/uav/{uav}/sensor/{camera,lidar,vio}`),
//! so that the `fly0-edge` service flies the simulated world through the
//! same code path as a real one.
//!
//! * **camera**: each [`RgbdFrame`] with the camera's intrinsics, depth in
//!   millimetres (NaN, non-positive or beyond 65.535 m → 0 = invalid);
//! * **LiDAR**: each scan's points in the LiDAR frame;
//! * **VIO**: each pose the estimator publishes (`StepOutput::vio`).
//!
//! The header pose of a frame or scan is the **VIO estimate** of the body
//! pose at the capture instant (`Vio::estimate` of the true pose, drift
//! without the white noise), never the ground truth: that is what a camera
//! with on-board tracking would stamp, and what the edge must live with.
//!
//! Camera and LiDAR messages are sent with zenoh's blocking congestion
//! control: they are large and fragmented, and dropping a fragment drops
//! the frame; the rare frames are worth a short wait of the real-time loop.
//! VIO poses are small and frequent: a dropped one is replaced 33 ms later.

use fly0_edge::camera::Intrinsics;
use fly0_edge::geometry::Componentwise;
use fly0_edge::geometry::Pose;
use fly0_edge::time::Nanos;
use fly0_proto::keys::{self, KeyId, Sensor};
use fly0_proto::sensors::{BodyPose, CameraMessage, LidarMessage, PinholeK, PoseMessage};
use fly0_proto::ZenohSettings;
use thiserror::Error;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use crate::camera::RgbdFrame;
use crate::lidar::LidarScan;
use crate::realtime::SensorSink;
use crate::world::{StepOutput, World};

/// Why the publisher could not start.
#[derive(Debug, Error)]
pub enum PublishError {
    /// The zenoh settings.
    #[error("zenoh config: {0}")]
    Config(#[from] fly0_proto::ConfigError),
    /// A zenoh call failed.
    #[error("zenoh: {what}: {detail}")]
    Zenoh {
        /// What was attempted.
        what: &'static str,
        /// zenoh's message.
        detail: String,
    },
}

pub(crate) fn zenoh_error(what: &'static str) -> impl FnOnce(zenoh::Error) -> PublishError {
    move |e| PublishError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// What was published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PublishCounters {
    /// Camera frames sent.
    pub camera: u64,
    /// LiDAR scans sent.
    pub lidar: u64,
    /// VIO poses sent.
    pub vio: u64,
    /// Puts zenoh refused (logged once, then counted).
    pub failed: u64,
}

/// Puts one message; a refusal is counted in `counters.failed` (the first
/// one logged). Returns whether it was sent.
pub(crate) fn put_counted(
    publisher: &zenoh::pubsub::Publisher<'static>,
    bytes: Vec<u8>,
    counters: &mut PublishCounters,
) -> bool {
    match publisher.put(bytes).wait() {
        Ok(()) => true,
        Err(error) => {
            if counters.failed == 0 {
                tracing::warn!(%error, "sensor message not published (later ones counted)");
            }
            counters.failed += 1;
            false
        }
    }
}

/// A pose as the sensor header carries it.
pub fn body_pose(pose: &Pose) -> BodyPose {
    let q = pose.rotation();
    BodyPose {
        translation_m: pose.translation().to_array(),
        rotation_wxyz: [q.w, q.i, q.j, q.k],
    }
}

/// Depth (m, NaN invalid) → the wire's millimetres (0 invalid).
pub fn depth_mm(depth_m: &[f32]) -> Vec<u16> {
    depth_m
        .iter()
        .map(|&d| {
            let mm = (f64::from(d) * 1000.0).round();
            // NaN fails both comparisons; 0 is reserved for "invalid".
            if mm >= 1.0 && mm <= f64::from(u16::MAX) {
                mm as u16
            } else {
                0
            }
        })
        .collect()
}

/// A rendered frame as a camera message with the given header pose.
pub fn camera_message(frame: &RgbdFrame, k: &Intrinsics, world_from_body: &Pose) -> CameraMessage {
    CameraMessage {
        stamp_nanos: frame.stamp,
        world_from_body: Some(body_pose(world_from_body)),
        width: frame.width,
        height: frame.height,
        k: PinholeK {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        },
        rgb: frame.rgb.clone(),
        depth_mm: depth_mm(&frame.depth_m),
    }
}

/// A scan as a LiDAR message with the given header pose.
pub fn lidar_message(scan: &LidarScan, world_from_body: &Pose) -> LidarMessage {
    LidarMessage {
        stamp_nanos: scan.stamp,
        world_from_body: Some(body_pose(world_from_body)),
        points: scan.points_in_lidar.iter().map(|p| p.to_array()).collect(),
    }
}

/// A VIO pose as a pose message.
pub fn pose_message(stamp: Nanos, pose: &Pose) -> PoseMessage {
    PoseMessage {
        stamp_nanos: stamp,
        world_from_body: body_pose(pose),
    }
}

/// Publishes a world's sensor output on zenoh for one UAV.
pub struct SensorPublisher {
    session: zenoh::Session,
    camera: zenoh::pubsub::Publisher<'static>,
    lidar: zenoh::pubsub::Publisher<'static>,
    vio: zenoh::pubsub::Publisher<'static>,
    counters: PublishCounters,
}

impl std::fmt::Debug for SensorPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SensorPublisher")
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl SensorPublisher {
    /// Opens a session from `config` and declares the three publishers.
    pub fn open(config: &ZenohSettings, uav: &KeyId) -> Result<Self, PublishError> {
        let config = config.to_zenoh()?;
        let session = zenoh::open(config)
            .wait()
            .map_err(zenoh_error("opening the session"))?;
        SensorPublisher::on(session, uav)
    }

    /// Declares the publishers on an open session.
    pub fn on(session: zenoh::Session, uav: &KeyId) -> Result<Self, PublishError> {
        let declare = |sensor, congestion| {
            session
                .declare_publisher(keys::sensor(uav, sensor))
                .congestion_control(congestion)
                .wait()
                .map_err(zenoh_error("declaring a sensor publisher"))
        };
        let camera = declare(Sensor::Camera, CongestionControl::Block)?;
        let lidar = declare(Sensor::Lidar, CongestionControl::Block)?;
        let vio = declare(Sensor::Vio, CongestionControl::Drop)?;
        tracing::info!(
            camera = %keys::sensor(uav, Sensor::Camera),
            zid = %session.zid(),
            "publishing sensors on zenoh"
        );
        Ok(SensorPublisher {
            session,
            camera,
            lidar,
            vio,
            counters: PublishCounters::default(),
        })
    }

    /// What was published so far.
    pub fn counters(&self) -> PublishCounters {
        self.counters
    }

    /// Publishes what one step produced. `world` is the world right after
    /// that step: its vehicle state is the one the sensors captured.
    pub fn publish(&mut self, world: &World, out: &StepOutput) {
        if out.camera.is_none() && out.lidar.is_none() && out.vio.is_none() {
            return;
        }
        let believed = world.vio().estimate(&world.vehicle().pose());
        if let Some(frame) = &out.camera {
            let message = camera_message(frame, &world.config().camera.intrinsics, &believed);
            if self.put(Kind::Camera, message.encode()) {
                self.counters.camera += 1;
            }
        }
        if let Some(scan) = &out.lidar {
            if self.put(Kind::Lidar, lidar_message(scan, &believed).encode()) {
                self.counters.lidar += 1;
            }
        }
        if let Some((stamp, pose)) = &out.vio {
            if self.put(Kind::Vio, pose_message(*stamp, pose).encode()) {
                self.counters.vio += 1;
            }
        }
    }

    fn put(&mut self, kind: Kind, bytes: Vec<u8>) -> bool {
        let publisher = match kind {
            Kind::Camera => &self.camera,
            Kind::Lidar => &self.lidar,
            Kind::Vio => &self.vio,
        };
        put_counted(publisher, bytes, &mut self.counters)
    }

    /// Undeclares the publishers and closes the session.
    pub fn close(self) {
        let SensorPublisher {
            session,
            camera,
            lidar,
            vio,
            ..
        } = self;
        drop((camera, lidar, vio));
        if let Err(error) = session.close().wait() {
            tracing::warn!(%error, "closing the zenoh session");
        }
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Camera,
    Lidar,
    Vio,
}

impl SensorSink for SensorPublisher {
    fn on_step(&mut self, world: &World, out: &StepOutput) {
        self.publish(world, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn metres_become_millimetres_and_invalid_becomes_zero() {
        let mm = depth_mm(&[
            1.5,
            f32::NAN,
            0.0,
            -2.0,
            0.0004,
            0.0006,
            65.535,
            70.0,
            f32::INFINITY,
        ]);
        assert_eq!(mm, vec![1500, 0, 0, 0, 0, 1, 65535, 0, 0]);
    }

    #[test]
    fn messages_carry_the_given_pose_and_the_data() {
        let pose = Pose::from_position_yaw(Vector3::new(1.0, 2.0, 3.0), 0.5).unwrap();
        let frame = RgbdFrame {
            width: 2,
            height: 1,
            rgb: vec![1, 2, 3, 4, 5, 6],
            depth_m: vec![2.0, f32::NAN],
            instance: vec![7, 8],
            stamp: 99,
            world_from_camera: Pose::IDENTITY,
        };
        let k = Intrinsics {
            fx: 10.0,
            fy: 11.0,
            cx: 1.0,
            cy: 0.5,
            width: 2,
            height: 1,
        };
        let m = CameraMessage::decode(&camera_message(&frame, &k, &pose).encode()).unwrap();
        assert_eq!(m.depth_mm, vec![2000, 0]);
        assert_eq!(m.rgb, frame.rgb);
        assert_eq!((m.k.fx, m.k.fy, m.k.cx, m.k.cy), (10.0, 11.0, 1.0, 0.5));
        assert_eq!(m.stamp_nanos, 99);
        let header = m.world_from_body.unwrap();
        assert_eq!(header.translation_m, [1.0, 2.0, 3.0]);
        let q = pose.rotation();
        assert_eq!(header.rotation_wxyz, [q.w, q.i, q.j, q.k]);

        let scan = LidarScan {
            stamp: 5,
            points_in_lidar: vec![Vector3::<f32>::new(1.0, -2.0, 0.5)],
            instance: vec![3],
            world_from_lidar: Pose::IDENTITY,
        };
        let l = LidarMessage::decode(&lidar_message(&scan, &pose).encode()).unwrap();
        assert_eq!(l.points, vec![[1.0, -2.0, 0.5]]);
        assert_eq!(l.world_from_body.unwrap().translation_m, [1.0, 2.0, 3.0]);
    }
}

//! The zenoh side of a ROS 2 drone (`sensors.source = "ros2-bridge" |
//! "rmw-zenoh"`): subscribers on the ROS 2 sensor topics, the wait for the
//! mounts on `/tf_static`, and the publishers of the drone's intent.
//!
//! The decoding and pairing are `crate::ros2` (sans-I/O); this file routes
//! bytes. Every refused message is counted with the counter of its sensor
//! and logged (the first one at warn, the rest at debug), and the loop's
//! previous state stands.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fly0_proto::ros2::keys::Convention;
use fly0_proto::ros2::msgs::{
    CameraInfo, CompressedImage, Image, Odometry, PointCloud2, TfMessage,
};
use fly0_proto::ros2::Ros2Message;
use zenoh::Wait;

use super::config::Ros2Section;
use super::zenoh_error::{io_error, IoError};
use super::zenoh_io::{log_malformed, Inbox, Input};
use crate::clock::monotonic_now;
use crate::flight_loop::{bump, LoopCounters, LoopInput};
use crate::geometry::Pose;
use crate::ros2::input::{Ros2Input, Ros2InputError};
use crate::ros2::mounts::StaticTransforms;
use crate::ros2::outputs::OutputTopic;

/// The camera and LiDAR mounts read from `/tf_static`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounts {
    /// `body_from_camera` (optical frame).
    pub body_from_camera: Pose,
    /// `body_from_lidar`.
    pub body_from_lidar: Pose,
}

/// Why the mounts could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MountError {
    /// zenoh refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] IoError),
    /// Nothing linked the body to a sensor frame in time.
    #[error("no /tf_static transform {body} → {missing} within {wait_s} s on {key} (is the driver's static transform published?)")]
    NotFound {
        /// The body frame.
        body: String,
        /// The sensor frame(s) not linked.
        missing: String,
        /// The wait.
        wait_s: f64,
        /// The key listened on.
        key: String,
    },
}

/// Waits up to `ros2.tf_wait_s` for `/tf_static` to link the body frame to
/// the camera and LiDAR frames. Listens to live samples and asks the
/// caches that serve a transient-local topic (zenoh-bridge-ros2dds ≥ 1.5
/// and rmw_zenoh: an advanced publisher's cache under `@adv`; older
/// bridges: `@ros2_pub_cache`).
pub fn wait_for_mounts(
    session: &zenoh::Session,
    ros2: &Ros2Section,
    convention: Convention,
) -> Result<Mounts, MountError> {
    let key = convention.subscribe_key(&ros2.tf_static_topic, TfMessage::TYPE_NAME);
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    let live = tx.clone();
    let _subscriber = session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let _ = live.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(io_error("declaring the /tf_static subscriber"))?;
    let wait = Duration::from_secs_f64(ros2.tf_wait_s);
    for cache in ["@adv/**", "@ros2_pub_cache/**"] {
        let cached = tx.clone();
        session
            .get(format!("{key}/{cache}"))
            .timeout(wait)
            .callback(move |reply| {
                if let Ok(sample) = reply.result() {
                    let _ = cached.send(sample.payload().to_bytes().into_owned());
                }
            })
            .wait()
            .map_err(io_error("asking for cached /tf_static"))?;
    }
    drop(tx);
    let frames = &ros2.frames;
    let mut tree = StaticTransforms::default();
    let deadline = Instant::now() + wait;
    loop {
        let camera = tree.resolve(&frames.body, &frames.camera);
        let lidar = tree.resolve(&frames.body, &frames.lidar);
        if let (Some(body_from_camera), Some(body_from_lidar)) = (camera, lidar) {
            tracing::info!(
                camera = ?body_from_camera.translation(),
                lidar = ?body_from_lidar.translation(),
                "sensor mounts from /tf_static"
            );
            return Ok(Mounts {
                body_from_camera,
                body_from_lidar,
            });
        }
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(payload) => {
                if let Err(error) = tree.offer(&payload) {
                    tracing::warn!(%key, %error, "/tf_static message refused");
                }
            }
            Err(_) => {
                let missing: Vec<&str> = [(camera, &frames.camera), (lidar, &frames.lidar)]
                    .into_iter()
                    .filter(|(found, _)| found.is_none())
                    .map(|(_, frame)| frame.as_str())
                    .collect();
                return Err(MountError::NotFound {
                    body: frames.body.clone(),
                    missing: missing.join(", "),
                    wait_s: ros2.tf_wait_s,
                    key,
                });
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Stream {
    Colour,
    CompressedColour,
    Depth,
    CameraInfo,
    Lidar,
    Odometry,
}

/// Declares the ROS 2 sensor subscribers; they feed `inbox`.
pub fn declare_inputs(
    session: &zenoh::Session,
    ros2: &Ros2Section,
    convention: Convention,
    inbox: &Inbox,
    counters: &Arc<LoopCounters>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, IoError> {
    let assembler = Arc::new(Mutex::new(Ros2Input::new(
        ros2.frames.clone(),
        ros2.timing(),
    )));
    let colour = if ros2.colour_compressed {
        (Stream::CompressedColour, CompressedImage::TYPE_NAME)
    } else {
        (Stream::Colour, Image::TYPE_NAME)
    };
    let streams = [
        (&ros2.colour_topic, colour),
        (&ros2.depth_topic, (Stream::Depth, Image::TYPE_NAME)),
        (
            &ros2.camera_info_topic,
            (Stream::CameraInfo, CameraInfo::TYPE_NAME),
        ),
        (&ros2.lidar_topic, (Stream::Lidar, PointCloud2::TYPE_NAME)),
        (
            &ros2.odometry_topic,
            (Stream::Odometry, Odometry::TYPE_NAME),
        ),
    ];
    let mut subscribers = Vec::new();
    for (topic, (stream, type_name)) in streams {
        let key = convention.subscribe_key(topic, type_name);
        let (inbox, counters, assembler) = (inbox.clone(), counters.clone(), assembler.clone());
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let received = monotonic_now();
                let key = sample.key_expr().as_str();
                // A poisoned lock means a panic elsewhere; the pairing state
                // is plain data and stays usable.
                let mut ros = assembler.lock().unwrap_or_else(|p| p.into_inner());
                let unpaired = ros.unpaired();
                let result = route(&mut ros, stream, &bytes);
                let overtaken = ros.unpaired() - unpaired;
                drop(ros);
                if overtaken > 0 {
                    counters
                        .ros2_images_unpaired
                        .fetch_add(overtaken, std::sync::atomic::Ordering::Relaxed);
                }
                match result {
                    Ok(Some(input)) => {
                        bump(match &input {
                            LoopInput::Lidar(_) => &counters.lidar_received,
                            LoopInput::Vio(_) => &counters.vio_received,
                            _ => &counters.camera_received,
                        });
                        inbox.send(Input::Loop(input, received));
                    }
                    Ok(None) => {}
                    Err(error) => {
                        let (counter, sensor) = match stream {
                            Stream::Lidar => (&counters.lidar_malformed, "ROS 2 LiDAR"),
                            Stream::Odometry => (&counters.vio_malformed, "ROS 2 odometry"),
                            _ => (&counters.camera_malformed, "ROS 2 camera"),
                        };
                        log_malformed(counter, sensor, key, &error);
                    }
                }
            })
            .wait()
            .map_err(io_error("declaring a ROS 2 sensor subscriber"))?;
        tracing::info!(%key, ?stream, "ROS 2 input");
        subscribers.push(subscriber);
    }
    Ok(subscribers)
}

/// One message of `stream` through the assembler: the loop input it
/// completes, if any.
fn route(
    ros: &mut Ros2Input,
    stream: Stream,
    bytes: &[u8],
) -> Result<Option<LoopInput>, Ros2InputError> {
    let frame =
        |m: Option<fly0_proto::sensors::CameraMessage>| m.map(|m| LoopInput::Camera(Box::new(m)));
    Ok(match stream {
        Stream::Colour => frame(ros.colour(bytes)?),
        Stream::CompressedColour => frame(ros.compressed_colour(bytes)?),
        Stream::Depth => frame(ros.depth(bytes)?),
        Stream::CameraInfo => {
            ros.camera_info(bytes)?;
            None
        }
        Stream::Lidar => Some(LoopInput::Lidar(ros.lidar(bytes)?)),
        Stream::Odometry => Some(LoopInput::Vio(ros.odometry(bytes)?)),
    })
}

/// The publishers of the drone's intent.
pub struct Ros2Publishers {
    publishers: Vec<(OutputTopic, zenoh::pubsub::Publisher<'static>)>,
}

impl std::fmt::Debug for Ros2Publishers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let keys: Vec<&str> = self
            .publishers
            .iter()
            .map(|(_, p)| p.key_expr().as_str())
            .collect();
        f.debug_struct("Ros2Publishers")
            .field("keys", &keys)
            .finish()
    }
}

impl Ros2Publishers {
    /// Declares one publisher per output topic.
    pub fn declare(
        session: &zenoh::Session,
        ros2: &Ros2Section,
        convention: Convention,
    ) -> Result<Self, IoError> {
        let mut publishers = Vec::new();
        for topic in OutputTopic::ALL {
            let key = ros2.output_key(topic, convention);
            let publisher = session
                .declare_publisher(key)
                .wait()
                .map_err(io_error("declaring a ROS 2 output publisher"))?;
            publishers.push((topic, publisher));
        }
        Ok(Ros2Publishers { publishers })
    }

    /// Publishes one message on its topic.
    pub fn publish(&self, topic: OutputTopic, bytes: Vec<u8>) -> Result<(), IoError> {
        let Some((_, publisher)) = self.publishers.iter().find(|(t, _)| *t == topic) else {
            return Ok(());
        };
        publisher
            .put(bytes)
            .wait()
            .map_err(io_error("publishing a ROS 2 output"))
    }
}

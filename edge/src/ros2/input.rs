//! ROS 2 sensor messages into the flight loop's inputs.
//!
//! * **RGB-D.** A colour image (`Image` rgb8/bgr8/mono8, or a JPEG
//!   `CompressedImage`) and an aligned depth image (`16UC1` mm or `32FC1` m)
//!   with stamps within `max_pair_gap_s` become one Fly0 camera frame, with
//!   the intrinsics of the latest `CameraInfo` of the same size. Fly0
//!   projects with a pinhole: a `CameraInfo` with distortion is refused
//!   (the rectified topics have none). Drivers
//!   publish the two streams separately and either may arrive first; the
//!   newest few of each wait for their partner, and one that is overtaken
//!   is counted as unpaired.
//! * **Poses.** Every `Odometry` is a pose estimate for the loop, and is
//!   kept for a short window: a frame or scan gets the body pose
//!   interpolated at its own header stamp (linear position, spherical
//!   orientation), so a frame taken while flying at 5 m/s is placed where
//!   it was taken, not where the drone was when the message arrived; a
//!   frame newer than the newest odometry is placed at constant velocity
//!   from the two newest samples. No odometry near the stamp: no header
//!   pose, and the loop falls back to its newest estimate.
//! * **Stamps.** Header stamps become the capture stamps
//!   (`stamp_nanos`). The loop still stamps each input with its own
//!   receive time (the sender's clock is another machine's).

use std::collections::VecDeque;

use fly0_proto::ros2::msgs::{CameraInfo, CompressedImage, Image, Odometry, PointCloud2};
use fly0_proto::ros2::{Ros2Error, Ros2Message};
use fly0_proto::sensors::{BodyPose, CameraMessage, LidarMessage, PinholeK, PoseMessage};
use nalgebra::Vector3;
use thiserror::Error;

use super::Ros2Frames;
use crate::geometry::Pose;

/// Why a ROS 2 message did not become an input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Ros2InputError {
    /// The bytes are not the message (truncated, bad layout, …).
    #[error(transparent)]
    Decode(#[from] Ros2Error),
    /// The message is in another frame than configured.
    #[error("{topic}: frame {got:?}, expected {expected:?}")]
    Frame {
        /// Which input.
        topic: &'static str,
        /// The configured frame.
        expected: String,
        /// The message's frame.
        got: String,
    },
    /// A JPEG that does not decode.
    #[error("compressed colour image: {0}")]
    Jpeg(String),
    /// A compressed format other than JPEG.
    #[error("compressed colour image format {0:?} (only jpeg is read)")]
    CompressedFormat(String),
    /// An odometry pose that is not a rigid transform.
    #[error("odometry pose: {0}")]
    Pose(String),
    /// Colour and depth (or `CameraInfo`) disagree on the image size.
    #[error("{what}: {got_w}×{got_h}, the colour image is {w}×{h}")]
    Size {
        /// Which input disagrees.
        what: &'static str,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The colour image's width.
        w: u32,
        /// The colour image's height.
        h: u32,
    },
    /// The camera info declares lens distortion: Fly0 projects with a
    /// pinhole model, so it needs the rectified image.
    #[error("camera info declares distortion {model:?} {d:?}: subscribe to the rectified image (image_rect…) and its camera info")]
    Distorted {
        /// The distortion model.
        model: String,
        /// Its coefficients.
        d: Vec<f64>,
    },
    /// The intrinsics are not a finite pinhole with positive focal lengths.
    #[error("camera info: K = {0:?} is not a pinhole matrix")]
    Intrinsics([f64; 9]),
}

/// The pairing and pose-lookup windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputTiming {
    /// Largest stamp difference between a colour and a depth image of one
    /// frame (s). Aligned-depth drivers give equal stamps.
    pub max_pair_gap_s: f64,
    /// Largest gap between the two odometry samples a pose is interpolated
    /// between, and how far outside the samples a stamp may lie (s).
    pub max_pose_gap_s: f64,
}

impl Default for InputTiming {
    fn default() -> Self {
        InputTiming {
            max_pair_gap_s: 0.005,
            max_pose_gap_s: 0.1,
        }
    }
}

/// How many unpaired images of each stream wait for their partner.
const PAIR_QUEUE: usize = 4;
/// Odometry kept for interpolation (a 200 Hz VIO fills it in 1.3 s).
const POSE_WINDOW: usize = 256;

struct Colour {
    stamp: i64,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

struct Depth {
    stamp: i64,
    width: u32,
    height: u32,
    depth_mm: Vec<u16>,
}

/// Turns ROS 2 messages into the loop's sensor messages.
pub struct Ros2Input {
    frames: Ros2Frames,
    timing: InputTiming,
    k: Option<(u32, u32, PinholeK)>,
    colours: VecDeque<Colour>,
    depths: VecDeque<Depth>,
    poses: VecDeque<(i64, Pose)>,
    unpaired: u64,
}

impl std::fmt::Debug for Ros2Input {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Input")
            .field("frames", &self.frames)
            .field("waiting_colour", &self.colours.len())
            .field("waiting_depth", &self.depths.len())
            .field("poses", &self.poses.len())
            .field("unpaired", &self.unpaired)
            .finish_non_exhaustive()
    }
}

fn check_frame(topic: &'static str, expected: &str, got: &str) -> Result<(), Ros2InputError> {
    if got == expected {
        Ok(())
    } else {
        Err(Ros2InputError::Frame {
            topic,
            expected: expected.to_owned(),
            got: got.to_owned(),
        })
    }
}

fn body_pose(pose: &Pose) -> BodyPose {
    let [x, y, z, w] = pose.rotation_xyzw();
    BodyPose {
        translation_m: pose.translation().into(),
        rotation_wxyz: [w, x, y, z],
    }
}

fn nanos_s(nanos: i64) -> f64 {
    nanos as f64 * 1e-9
}

impl Ros2Input {
    /// An assembler expecting `frames`.
    pub fn new(frames: Ros2Frames, timing: InputTiming) -> Self {
        Ros2Input {
            frames,
            timing,
            k: None,
            colours: VecDeque::new(),
            depths: VecDeque::new(),
            poses: VecDeque::new(),
            unpaired: 0,
        }
    }

    /// Images that were overtaken before their partner came.
    pub fn unpaired(&self) -> u64 {
        self.unpaired
    }

    /// An `Odometry` payload → a pose estimate (and kept for lookups).
    pub fn odometry(&mut self, payload: &[u8]) -> Result<PoseMessage, Ros2InputError> {
        let odometry = Odometry::decode(payload)?;
        check_frame("odometry", &self.frames.world, odometry.header.frame_id)?;
        check_frame("odometry child", &self.frames.body, odometry.child_frame_id)?;
        let p = odometry.pose;
        let q = p.orientation;
        let pose = Pose::from_xyzw(
            Vector3::new(p.position.x, p.position.y, p.position.z),
            [q.x, q.y, q.z, q.w],
        )
        .map_err(|e| Ros2InputError::Pose(e.to_string()))?;
        let stamp = odometry.header.stamp.nanos();
        // Out-of-order samples are kept sorted; a duplicate stamp replaces.
        let at = self.poses.partition_point(|(s, _)| *s < stamp);
        if self.poses.get(at).is_some_and(|(s, _)| *s == stamp) {
            self.poses[at].1 = pose;
        } else {
            self.poses.insert(at, (stamp, pose));
        }
        while self.poses.len() > POSE_WINDOW {
            self.poses.pop_front();
        }
        Ok(PoseMessage {
            stamp_nanos: stamp,
            world_from_body: body_pose(&pose),
        })
    }

    /// The body pose at `stamp`: interpolated between the odometry samples
    /// around it, or extrapolated at constant velocity from the two newest
    /// when the frame is newer than the odometry (a 30 Hz VIO is up to
    /// 33 ms behind a frame that has just arrived); `None` when the samples
    /// are further than `max_pose_gap_s` from the stamp or from each other.
    pub fn pose_at(&self, stamp: i64) -> Option<Pose> {
        let gap = self.timing.max_pose_gap_s;
        let after = self.poses.partition_point(|(s, _)| *s < stamp);
        let sample = |i: usize| self.poses.get(i);
        let (a, b) = match (after.checked_sub(1).and_then(sample), sample(after)) {
            (_, Some((s, pose))) if *s == stamp => return Some(*pose),
            (Some(a), Some(b)) => (a, b),
            // Newer than every sample: the two newest, if it is close.
            (Some(b), None) => match after.checked_sub(2).and_then(sample) {
                Some(a) if nanos_s(stamp - b.0) <= gap => (a, b),
                _ => return (nanos_s(stamp - b.0) <= gap).then_some(b.1),
            },
            // Older than every sample: only a stamp right before the first.
            (None, Some((s, pose))) => return (nanos_s(s - stamp) <= gap).then_some(*pose),
            (None, None) => return None,
        };
        let ((s0, p0), (s1, p1)) = (a, b);
        if nanos_s(s1 - s0) > gap || nanos_s(stamp - s1) > gap {
            return None;
        }
        let t = (stamp - s0) as f64 / (s1 - s0) as f64;
        let translation = p0.translation() + (p1.translation() - p0.translation()) * t;
        let step = p0.rotation().inverse() * p1.rotation();
        Pose::new(translation, p0.rotation() * step.powf(t)).ok()
    }

    fn header_pose(&self, stamp: i64) -> Option<BodyPose> {
        self.pose_at(stamp).map(|p| body_pose(&p))
    }

    /// A `CameraInfo` payload: the intrinsics of the frames that follow.
    pub fn camera_info(&mut self, payload: &[u8]) -> Result<(), Ros2InputError> {
        let info = CameraInfo::decode(payload)?;
        check_frame("camera info", &self.frames.camera, info.header.frame_id)?;
        let [fx, s, cx, z0, fy, cy, z1, z2, one] = info.k;
        let pinhole = [fx, fy, cx, cy].iter().all(|v| v.is_finite())
            && fx > 0.0
            && fy > 0.0
            && [s, z0, z1, z2] == [0.0; 4]
            && one == 1.0;
        if !pinhole {
            return Err(Ros2InputError::Intrinsics(info.k));
        }
        if info.d.iter().any(|&c| c != 0.0) {
            return Err(Ros2InputError::Distorted {
                model: info.distortion_model.to_owned(),
                d: info.d.clone(),
            });
        }
        self.k = Some((info.width, info.height, PinholeK { fx, fy, cx, cy }));
        Ok(())
    }

    /// A colour `Image` payload; the frame, once its depth has come.
    pub fn colour(&mut self, payload: &[u8]) -> Result<Option<CameraMessage>, Ros2InputError> {
        let image = Image::decode(payload)?;
        check_frame("colour", &self.frames.camera, image.header.frame_id)?;
        let colour = Colour {
            stamp: image.header.stamp.nanos(),
            width: image.width,
            height: image.height,
            rgb: image.rgb()?,
        };
        self.offer_colour(colour)
    }

    /// A JPEG `CompressedImage` payload; the frame, once its depth has come.
    pub fn compressed_colour(
        &mut self,
        payload: &[u8],
    ) -> Result<Option<CameraMessage>, Ros2InputError> {
        let image = CompressedImage::decode(payload)?;
        check_frame("colour", &self.frames.camera, image.header.frame_id)?;
        // `jpeg`, or image_transport's `rgb8; jpeg compressed bgr8`.
        if !image.format.contains("jpeg") {
            return Err(Ros2InputError::CompressedFormat(image.format.to_owned()));
        }
        let max_side = fly0_proto::sensors::MAX_IMAGE_SIDE as usize;
        let decoded = crate::jpeg::decode_rgb(image.data, max_side)
            .map_err(|e| Ros2InputError::Jpeg(e.to_string()))?;
        let (width, height, rgb) = (decoded.width as u32, decoded.height as u32, decoded.rgb);
        let colour = Colour {
            stamp: image.header.stamp.nanos(),
            width,
            height,
            rgb,
        };
        self.offer_colour(colour)
    }

    /// A depth `Image` payload; the frame, once its colour has come.
    pub fn depth(&mut self, payload: &[u8]) -> Result<Option<CameraMessage>, Ros2InputError> {
        let image = Image::decode(payload)?;
        check_frame("depth", &self.frames.camera, image.header.frame_id)?;
        let depth = Depth {
            stamp: image.header.stamp.nanos(),
            width: image.width,
            height: image.height,
            depth_mm: image.depth_mm()?,
        };
        let gap = self.gap_nanos();
        if let Some(colour) = take_partner(&mut self.colours, |c| c.stamp, depth.stamp, gap) {
            return self.frame(colour, depth).map(Some);
        }
        push_bounded(&mut self.depths, depth, &mut self.unpaired);
        Ok(None)
    }

    fn gap_nanos(&self) -> i64 {
        (self.timing.max_pair_gap_s * 1e9) as i64
    }

    fn offer_colour(&mut self, colour: Colour) -> Result<Option<CameraMessage>, Ros2InputError> {
        let gap = self.gap_nanos();
        if let Some(depth) = take_partner(&mut self.depths, |d| d.stamp, colour.stamp, gap) {
            return self.frame(colour, depth).map(Some);
        }
        push_bounded(&mut self.colours, colour, &mut self.unpaired);
        Ok(None)
    }

    fn frame(&self, colour: Colour, depth: Depth) -> Result<CameraMessage, Ros2InputError> {
        let size = |what, got_w, got_h| Ros2InputError::Size {
            what,
            got_w,
            got_h,
            w: colour.width,
            h: colour.height,
        };
        if (depth.width, depth.height) != (colour.width, colour.height) {
            return Err(size("aligned depth", depth.width, depth.height));
        }
        let k = match self.k {
            Some((w, h, k)) if (w, h) == (colour.width, colour.height) => k,
            Some((w, h, _)) => return Err(size("camera info", w, h)),
            None => return Err(size("camera info (none received yet)", 0, 0)),
        };
        Ok(CameraMessage {
            stamp_nanos: colour.stamp,
            world_from_body: self.header_pose(colour.stamp),
            width: colour.width,
            height: colour.height,
            k,
            rgb: colour.rgb,
            depth_mm: depth.depth_mm,
        })
    }

    /// A `PointCloud2` payload → a scan in the LiDAR frame.
    pub fn lidar(&mut self, payload: &[u8]) -> Result<LidarMessage, Ros2InputError> {
        let cloud = PointCloud2::decode(payload)?;
        check_frame("lidar", &self.frames.lidar, cloud.header.frame_id)?;
        let stamp = cloud.header.stamp.nanos();
        Ok(LidarMessage {
            stamp_nanos: stamp,
            world_from_body: self.header_pose(stamp),
            points: cloud.xyz()?.points,
        })
    }
}

/// Removes and returns the first waiting image within `gap` ns of `at`.
fn take_partner<T>(
    queue: &mut VecDeque<T>,
    stamp: impl Fn(&T) -> i64,
    at: i64,
    gap: i64,
) -> Option<T> {
    let i = queue
        .iter()
        .position(|item| (stamp(item) - at).abs() <= gap)?;
    queue.remove(i)
}

fn push_bounded<T>(queue: &mut VecDeque<T>, item: T, overtaken: &mut u64) {
    if queue.len() == PAIR_QUEUE {
        queue.pop_front();
        *overtaken += 1;
    }
    queue.push_back(item);
}

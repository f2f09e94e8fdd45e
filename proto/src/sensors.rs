//! Sensor streams to the edge (`fly0/uav/{uav}/sensor/{camera,lidar,vio}`):
//! what a camera driver, a LiDAR driver and a VIO node on the drone — or the
//! simulator in real time — publish for the edge service.
//!
//! Every message is one binary payload, little-endian, starting with a
//! common header:
//!
//! ```text
//!  offset  size  field
//!  0       4     magic  "F0SN"
//!  4       1     kind   1 = camera, 2 = lidar, 3 = pose
//!  5       1     version (this build: 1)
//!  6       2     reserved, 0
//!  8       8     stamp_nanos  i64, the sender's monotonic clock
//!  16      1     has_pose  0 | 1
//!  17      7     reserved, 0
//!  24      56    world_from_body: x y z qw qx qy qz as f64 (zeros without a pose)
//!  80      …     body of the kind
//! ```
//!
//! Camera body (RGB-D aligned, the depth in millimetres, 0 = invalid):
//!
//! ```text
//!  80   4  width u32      84  4  height u32
//!  88   32 fx fy cx cy f64
//!  120  w·h·3  sRGB u8, row-major
//!  …    w·h·2  depth u16 (mm), row-major
//! ```
//!
//! LiDAR body (points in the LiDAR frame):
//!
//! ```text
//!  80   4  count u32
//!  84   count·12  x y z f32 (m)
//! ```
//!
//! Pose body: empty (the header's pose is the message).
//!
//! Decoding refuses a wrong magic, kind or version, a truncated body,
//! trailing bytes, sizes that disagree, and non-finite numbers in the pose
//! and intrinsics. Nothing panics.

use thiserror::Error;

/// Magic bytes of every sensor message.
pub const MAGIC: [u8; 4] = *b"F0SN";
/// Sensor encoding version of this build.
pub const SENSOR_VERSION: u8 = 1;
/// Largest image side accepted (px).
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// Most LiDAR points in one scan.
pub const MAX_POINTS: u32 = 1_000_000;

const HEADER_LEN: usize = 80;

/// Why bytes are not a sensor message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SensorError {
    /// Shorter than the header or the body it declares.
    #[error("sensor message truncated: {len} bytes, need {need}")]
    Truncated {
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// Bytes after the declared body.
    #[error("sensor message has {0} trailing bytes")]
    Trailing(usize),
    /// Not a sensor message.
    #[error("not a fly0 sensor message (bad magic)")]
    Magic,
    /// Another kind than expected.
    #[error("expected a {expected} message, got kind {got}")]
    Kind {
        /// What the caller expected.
        expected: &'static str,
        /// The kind byte received.
        got: u8,
    },
    /// Another encoding version.
    #[error("unsupported sensor encoding version {0} (this build speaks {SENSOR_VERSION})")]
    Version(u8),
    /// A field out of range.
    #[error("invalid {field}: {detail}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
}

/// A body pose: translation (m) and unit quaternion `[w, x, y, z]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Position, world ENU (m).
    pub translation_m: [f64; 3],
    /// Orientation `[w, x, y, z]`, unit norm.
    pub rotation_wxyz: [f64; 4],
}

/// Pinhole intrinsics of an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeK {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

/// An aligned RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMessage {
    /// Capture time (sender's clock, ns).
    pub stamp_nanos: i64,
    /// The body pose the sender estimated at capture, if it has one.
    pub world_from_body: Option<BodyPose>,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Intrinsics.
    pub k: PinholeK,
    /// sRGB, `width × height × 3`.
    pub rgb: Vec<u8>,
    /// Depth (mm), `width × height`, 0 = invalid.
    pub depth_mm: Vec<u16>,
}

/// A LiDAR scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarMessage {
    /// Scan time (sender's clock, ns).
    pub stamp_nanos: i64,
    /// The body pose at the scan, if the sender has one.
    pub world_from_body: Option<BodyPose>,
    /// Returns in the LiDAR frame (m).
    pub points: Vec<[f32; 3]>,
}

/// A pose estimate (VIO).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMessage {
    /// Estimate time (sender's clock, ns).
    pub stamp_nanos: i64,
    /// The estimate.
    pub world_from_body: BodyPose,
}

const CAMERA: u8 = 1;
const LIDAR: u8 = 2;
const POSE: u8 = 3;

fn header(out: &mut Vec<u8>, kind: u8, stamp: i64, pose: Option<&BodyPose>) {
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&[kind, SENSOR_VERSION, 0, 0]);
    out.extend_from_slice(&stamp.to_le_bytes());
    out.push(u8::from(pose.is_some()));
    out.extend_from_slice(&[0; 7]);
    let values = pose.map_or([0.0; 7], |p| {
        let [x, y, z] = p.translation_m;
        let [w, qx, qy, qz] = p.rotation_wxyz;
        [x, y, z, w, qx, qy, qz]
    });
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads fields in order and fails on the first short read.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], SensorError> {
        let need = self.at.saturating_add(n);
        let slice = self
            .bytes
            .get(self.at..need)
            .ok_or(SensorError::Truncated {
                len: self.bytes.len(),
                need,
            })?;
        self.at = need;
        Ok(slice)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], SensorError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn u32(&mut self) -> Result<u32, SensorError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    fn f64(&mut self) -> Result<f64, SensorError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    fn finish(&self) -> Result<(), SensorError> {
        match self.bytes.len() - self.at {
            0 => Ok(()),
            n => Err(SensorError::Trailing(n)),
        }
    }
}

fn invalid(field: &'static str, detail: impl Into<String>) -> SensorError {
    SensorError::Invalid {
        field,
        detail: detail.into(),
    }
}

/// Reads the header; returns the stamp and the pose.
fn read_header(
    r: &mut Reader<'_>,
    kind: u8,
    name: &'static str,
) -> Result<(i64, Option<BodyPose>), SensorError> {
    if r.bytes.len() < HEADER_LEN {
        return Err(SensorError::Truncated {
            len: r.bytes.len(),
            need: HEADER_LEN,
        });
    }
    if r.array::<4>()? != MAGIC {
        return Err(SensorError::Magic);
    }
    let [got, version, _, _] = r.array::<4>()?;
    if got != kind {
        return Err(SensorError::Kind {
            expected: name,
            got,
        });
    }
    if version != SENSOR_VERSION {
        return Err(SensorError::Version(version));
    }
    let stamp = i64::from_le_bytes(r.array()?);
    let has_pose = r.array::<8>()?[0];
    let mut v = [0.0; 7];
    for slot in &mut v {
        *slot = r.f64()?;
    }
    let pose = match has_pose {
        0 => None,
        1 => Some(checked_pose(v)?),
        other => return Err(invalid("has_pose", format!("{other} is not 0 or 1"))),
    };
    Ok((stamp, pose))
}

fn checked_pose(v: [f64; 7]) -> Result<BodyPose, SensorError> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(invalid("world_from_body", "not finite"));
    }
    let norm = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(invalid(
            "world_from_body",
            format!("quaternion norm {norm} is not 1"),
        ));
    }
    Ok(BodyPose {
        translation_m: [v[0], v[1], v[2]],
        rotation_wxyz: [v[3], v[4], v[5], v[6]],
    })
}

impl CameraMessage {
    /// Encodes the message.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(120 + self.rgb.len() + self.depth_mm.len() * 2);
        header(
            &mut out,
            CAMERA,
            self.stamp_nanos,
            self.world_from_body.as_ref(),
        );
        out.extend_from_slice(&self.width.to_le_bytes());
        out.extend_from_slice(&self.height.to_le_bytes());
        for v in [self.k.fx, self.k.fy, self.k.cx, self.k.cy] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.rgb);
        for d in &self.depth_mm {
            out.extend_from_slice(&d.to_le_bytes());
        }
        out
    }

    /// Decodes and checks a message.
    pub fn decode(bytes: &[u8]) -> Result<Self, SensorError> {
        let mut r = Reader { bytes, at: 0 };
        let (stamp_nanos, world_from_body) = read_header(&mut r, CAMERA, "camera")?;
        let (width, height) = (r.u32()?, r.u32()?);
        for (field, side) in [("width", width), ("height", height)] {
            if side == 0 || side > MAX_IMAGE_SIDE {
                return Err(invalid(
                    field,
                    format!("{side} is not in 1..={MAX_IMAGE_SIDE}"),
                ));
            }
        }
        let k = PinholeK {
            fx: r.f64()?,
            fy: r.f64()?,
            cx: r.f64()?,
            cy: r.f64()?,
        };
        if ![k.fx, k.fy].iter().all(|f| f.is_finite() && *f > 0.0)
            || ![k.cx, k.cy].iter().all(|c| c.is_finite())
        {
            return Err(invalid("k", format!("{k:?}")));
        }
        let pixels = width as usize * height as usize;
        let rgb = r.take(pixels * 3)?.to_vec();
        let depth_mm = r
            .take(pixels * 2)?
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        r.finish()?;
        Ok(CameraMessage {
            stamp_nanos,
            world_from_body,
            width,
            height,
            k,
            rgb,
            depth_mm,
        })
    }
}

impl LidarMessage {
    /// Encodes the message.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 4 + self.points.len() * 12);
        header(
            &mut out,
            LIDAR,
            self.stamp_nanos,
            self.world_from_body.as_ref(),
        );
        let count = u32::try_from(self.points.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&count.to_le_bytes());
        for p in self.points.iter().take(count as usize) {
            for v in p {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Decodes and checks a message. Non-finite points are kept: the map
    /// skips and counts them, as it does for a driver's own.
    pub fn decode(bytes: &[u8]) -> Result<Self, SensorError> {
        let mut r = Reader { bytes, at: 0 };
        let (stamp_nanos, world_from_body) = read_header(&mut r, LIDAR, "lidar")?;
        let count = r.u32()?;
        if count > MAX_POINTS {
            return Err(invalid("count", format!("{count} > {MAX_POINTS}")));
        }
        let points = r
            .take(count as usize * 12)?
            .chunks_exact(12)
            .map(|c| {
                let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                [f(0), f(4), f(8)]
            })
            .collect();
        r.finish()?;
        Ok(LidarMessage {
            stamp_nanos,
            world_from_body,
            points,
        })
    }
}

impl PoseMessage {
    /// Encodes the message.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN);
        header(
            &mut out,
            POSE,
            self.stamp_nanos,
            Some(&self.world_from_body),
        );
        out
    }

    /// Decodes and checks a message.
    pub fn decode(bytes: &[u8]) -> Result<Self, SensorError> {
        let mut r = Reader { bytes, at: 0 };
        let (stamp_nanos, pose) = read_header(&mut r, POSE, "pose")?;
        r.finish()?;
        let world_from_body =
            pose.ok_or_else(|| invalid("has_pose", "a pose message needs one"))?;
        Ok(PoseMessage {
            stamp_nanos,
            world_from_body,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> BodyPose {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        BodyPose {
            translation_m: [1.0, -2.0, 3.5],
            rotation_wxyz: [h, 0.0, 0.0, h],
        }
    }

    fn camera() -> CameraMessage {
        CameraMessage {
            stamp_nanos: 123_456_789,
            world_from_body: Some(pose()),
            width: 3,
            height: 2,
            k: PinholeK {
                fx: 2.0,
                fy: 2.0,
                cx: 1.5,
                cy: 1.0,
            },
            rgb: (0..18).collect(),
            depth_mm: vec![0, 1000, 2500, 65535, 7, 8],
        }
    }

    #[test]
    fn every_message_round_trips() {
        let c = camera();
        let bytes = c.encode();
        assert_eq!(bytes.len(), 120 + 18 + 12);
        assert_eq!(CameraMessage::decode(&bytes).unwrap(), c);
        let l = LidarMessage {
            stamp_nanos: -5,
            world_from_body: None,
            points: vec![[1.0, 2.0, 3.0], [f32::NAN, 0.0, -1.5]],
        };
        let back = LidarMessage::decode(&l.encode()).unwrap();
        assert_eq!(back.points[0], [1.0, 2.0, 3.0]);
        assert!(back.points[1][0].is_nan());
        assert_eq!(back.world_from_body, None);
        let p = PoseMessage {
            stamp_nanos: 9,
            world_from_body: pose(),
        };
        assert_eq!(PoseMessage::decode(&p.encode()).unwrap(), p);
    }

    /// The layout drawn in the module docs, byte by byte.
    #[test]
    fn the_header_is_laid_out_as_documented() {
        let b = camera().encode();
        assert_eq!(&b[0..4], b"F0SN");
        assert_eq!((b[4], b[5]), (1, 1));
        assert_eq!(
            i64::from_le_bytes(b[8..16].try_into().unwrap()),
            123_456_789
        );
        assert_eq!(b[16], 1);
        assert_eq!(f64::from_le_bytes(b[24..32].try_into().unwrap()), 1.0);
        assert_eq!(u32::from_le_bytes(b[80..84].try_into().unwrap()), 3);
        assert_eq!(b[120], 0, "rgb starts at 120");
        assert_eq!(u16::from_le_bytes([b[140], b[141]]), 1000, "second depth");
    }

    #[test]
    fn malformed_messages_are_refused_with_a_reason() {
        let good = camera().encode();
        assert!(matches!(
            CameraMessage::decode(&good[..good.len() - 1]),
            Err(SensorError::Truncated { .. })
        ));
        let mut long = good.clone();
        long.push(0);
        assert_eq!(CameraMessage::decode(&long), Err(SensorError::Trailing(1)));
        let mut magic = good.clone();
        magic[0] = b'X';
        assert_eq!(CameraMessage::decode(&magic), Err(SensorError::Magic));
        let mut version = good.clone();
        version[5] = 9;
        assert_eq!(
            CameraMessage::decode(&version),
            Err(SensorError::Version(9))
        );
        assert!(matches!(
            LidarMessage::decode(&good),
            Err(SensorError::Kind {
                expected: "lidar",
                got: 1
            })
        ));
        let mut nan = good.clone();
        nan[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(
            CameraMessage::decode(&nan),
            Err(SensorError::Invalid {
                field: "world_from_body",
                ..
            })
        ));
        let mut quat = good.clone();
        quat[48..56].copy_from_slice(&2.0f64.to_le_bytes());
        assert!(matches!(
            CameraMessage::decode(&quat),
            Err(SensorError::Invalid {
                field: "world_from_body",
                ..
            })
        ));
        let mut zero_w = good.clone();
        zero_w[80..84].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            CameraMessage::decode(&zero_w),
            Err(SensorError::Invalid { field: "width", .. })
        ));
        let mut huge = good;
        huge[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(CameraMessage::decode(&huge).is_err());
        assert!(matches!(
            PoseMessage::decode(&[0; 10]),
            Err(SensorError::Truncated { len: 10, need: 80 })
        ));
        let mut lidar = LidarMessage {
            stamp_nanos: 0,
            world_from_body: None,
            points: vec![],
        }
        .encode();
        lidar[80..84].copy_from_slice(&(MAX_POINTS + 1).to_le_bytes());
        assert!(matches!(
            LidarMessage::decode(&lidar),
            Err(SensorError::Invalid { field: "count", .. })
        ));
    }
}

//! The ROS 2 messages Fly0 reads and writes, field for field as their
//! `.msg` definitions (Humble and later) lay them out in CDR.
//!
//! Strings and `uint8[]` borrow from the payload, so a decoded
//! `PointCloud2` or `Image` costs no copy of its data.

use super::cdr::{CdrReader, CdrWriter};
use super::Ros2Error;

/// A message type: its ROS name, its CDR reader and writer.
pub trait Ros2Message<'a>: Sized {
    /// The ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    const TYPE_NAME: &'static str;

    /// Reads the fields in order.
    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error>;

    /// Writes the fields in order.
    fn write(&self, w: &mut CdrWriter);

    /// Decodes a whole payload (encapsulation header included).
    fn decode(payload: &'a [u8]) -> Result<Self, Ros2Error> {
        let mut r = CdrReader::new(payload)?;
        let message = Self::read(&mut r)?;
        r.finish()?;
        Ok(message)
    }

    /// Encodes the message as little-endian CDR with its header.
    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::default();
        self.write(&mut w);
        w.finish()
    }
}

/// `builtin_interfaces/Time` (and `Duration`, the same layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second, below 10⁹.
    pub nanosec: u32,
}

const NANOS_PER_S: i64 = 1_000_000_000;

impl Time {
    /// The time `nanos` after the clock's epoch (saturating at the
    /// `int32` seconds range).
    pub fn from_nanos(nanos: i64) -> Time {
        let sec = nanos.div_euclid(NANOS_PER_S);
        let nanosec = nanos.rem_euclid(NANOS_PER_S) as u32;
        Time {
            sec: sec.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
            nanosec,
        }
    }

    /// Nanoseconds since the clock's epoch.
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * NANOS_PER_S + i64::from(self.nanosec)
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, Ros2Error> {
        let sec = r.i32()?;
        let nanosec = r.u32()?;
        if i64::from(nanosec) >= NANOS_PER_S {
            return Err(Ros2Error::invalid(
                "stamp.nanosec",
                format!("{nanosec} ≥ 10⁹"),
            ));
        }
        Ok(Time { sec, nanosec })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Header<'a> {
    /// Capture (or validity) time.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: &'a str,
}

impl<'a> Header<'a> {
    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(Header {
            stamp: Time::read(r)?,
            frame_id: r.string("header.frame_id")?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.stamp.write(w);
        w.string(self.frame_id);
    }
}

/// `geometry_msgs/Vector3` and `geometry_msgs/Point` (the same layout).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, Ros2Error> {
        Ok(Vector3 {
            x: r.f64()?,
            y: r.f64()?,
            z: r.f64()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.f64s(&[self.x, self.y, self.z]);
    }
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, Ros2Error> {
        Ok(Quaternion {
            x: r.f64()?,
            y: r.f64()?,
            z: r.f64()?,
            w: r.f64()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.f64s(&[self.x, self.y, self.z, self.w]);
    }
}

/// `geometry_msgs/Pose` (and `Transform`: translation and rotation, the
/// same layout).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, Ros2Error> {
        Ok(Pose {
            position: Vector3::read(r)?,
            orientation: Quaternion::read(r)?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.position.write(w);
        self.orientation.write(w);
    }
}

/// `sensor_msgs/PointField` datatypes.
pub mod point_datatype {
    /// `INT8`.
    pub const INT8: u8 = 1;
    /// `UINT8`.
    pub const UINT8: u8 = 2;
    /// `INT16`.
    pub const INT16: u8 = 3;
    /// `UINT16`.
    pub const UINT16: u8 = 4;
    /// `INT32`.
    pub const INT32: u8 = 5;
    /// `UINT32`.
    pub const UINT32: u8 = 6;
    /// `FLOAT32`.
    pub const FLOAT32: u8 = 7;
    /// `FLOAT64`.
    pub const FLOAT64: u8 = 8;
}

/// `sensor_msgs/PointField`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PointField<'a> {
    /// Field name (`x`, `y`, `z`, `intensity`, …).
    pub name: &'a str,
    /// Byte offset within a point.
    pub offset: u32,
    /// One of [`point_datatype`].
    pub datatype: u8,
    /// Elements in the field.
    pub count: u32,
}

impl PointField<'static> {
    /// `x y z intensity` as float32 at offsets 0, 4, 8, 12: the 16-byte
    /// point most LiDAR drivers publish (Livox, Velodyne, the simulator).
    pub fn xyzi_float32() -> Vec<PointField<'static>> {
        ["x", "y", "z", "intensity"]
            .iter()
            .zip(0u32..)
            .map(|(&name, i)| PointField {
                name,
                offset: 4 * i,
                datatype: point_datatype::FLOAT32,
                count: 1,
            })
            .collect()
    }
}

impl<'a> PointField<'a> {
    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(PointField {
            name: r.string("fields.name")?,
            offset: r.u32()?,
            datatype: r.u8()?,
            count: r.u32()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.string(self.name);
        w.u32(self.offset);
        w.u8(self.datatype);
        w.u32(self.count);
    }
}

/// `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointCloud2<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Rows (1 for an unordered cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The point layout.
    pub fields: Vec<PointField<'a>>,
    /// Byte order of `data`.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points.
    pub data: &'a [u8],
    /// No invalid (NaN) points.
    pub is_dense: bool,
}

impl<'a> Ros2Message<'a> for PointCloud2<'a> {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/PointCloud2";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let header = Header::read(r)?;
        let height = r.u32()?;
        let width = r.u32()?;
        // A field is at least its name's length word, offset, type and count.
        let n = r.sequence_len(4 + 4 + 1 + 4)?;
        let fields = (0..n)
            .map(|_| PointField::read(r))
            .collect::<Result<_, _>>()?;
        Ok(PointCloud2 {
            header,
            height,
            width,
            fields,
            is_bigendian: r.bool("is_bigendian")?,
            point_step: r.u32()?,
            row_step: r.u32()?,
            data: r.bytes()?,
            is_dense: r.bool("is_dense")?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.sequence_len(self.fields.len());
        for f in &self.fields {
            f.write(w);
        }
        w.bool(self.is_bigendian);
        w.u32(self.point_step);
        w.u32(self.row_step);
        w.bytes(self.data);
        w.bool(self.is_dense);
    }
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Image<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Rows (px).
    pub height: u32,
    /// Columns (px).
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, `16UC1`, `32FC1`, …).
    pub encoding: &'a str,
    /// Byte order of multi-byte pixels.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// The pixels.
    pub data: &'a [u8],
}

impl<'a> Ros2Message<'a> for Image<'a> {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(Image {
            header: Header::read(r)?,
            height: r.u32()?,
            width: r.u32()?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8()?,
            step: r.u32()?,
            data: r.bytes()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(self.data);
    }
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompressedImage<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// `jpeg`, `png`, or `rgb8; jpeg compressed bgr8` and the like.
    pub format: &'a str,
    /// The compressed bytes.
    pub data: &'a [u8],
}

impl<'a> Ros2Message<'a> for CompressedImage<'a> {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(CompressedImage {
            header: Header::read(r)?,
            format: r.string("format")?,
            data: r.bytes()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(self.format);
        w.bytes(self.data);
    }
}

/// `sensor_msgs/CameraInfo` (the region of interest is read and dropped:
/// Fly0 uses full frames).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Rows (px).
    pub height: u32,
    /// Columns (px).
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, or empty.
    pub distortion_model: &'a str,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major: fx 0 cx / 0 fy cy / 0 0 1.
    pub k: [f64; 9],
    /// Rectification rotation.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3 × 4.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
}

impl<'a> Ros2Message<'a> for CameraInfo<'a> {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let info = CameraInfo {
            header: Header::read(r)?,
            height: r.u32()?,
            width: r.u32()?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_sequence()?,
            k: r.f64_array()?,
            r: r.f64_array()?,
            p: r.f64_array()?,
            binning_x: r.u32()?,
            binning_y: r.u32()?,
        };
        // roi: x_offset, y_offset, height, width, do_rectify.
        for _ in 0..4 {
            r.u32()?;
        }
        r.bool("roi.do_rectify")?;
        Ok(info)
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(self.distortion_model);
        w.sequence_len(self.d.len());
        w.f64s(&self.d);
        w.f64s(&self.k);
        w.f64s(&self.r);
        w.f64s(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        for _ in 0..4 {
            w.u32(0);
        }
        w.bool(false);
    }
}

/// `nav_msgs/Odometry` (the twist is read and dropped).
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry<'a> {
    /// Stamp and the frame of the pose (the odometry's world).
    pub header: Header<'a>,
    /// The body frame the pose locates.
    pub child_frame_id: &'a str,
    /// The body's pose in `header.frame_id`.
    pub pose: Pose,
    /// Row-major 6 × 6 covariance of the pose.
    pub pose_covariance: [f64; 36],
}

impl<'a> Ros2Message<'a> for Odometry<'a> {
    const TYPE_NAME: &'static str = "nav_msgs/msg/Odometry";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let odometry = Odometry {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            pose: Pose::read(r)?,
            pose_covariance: r.f64_array()?,
        };
        // twist: linear, angular, covariance.
        r.f64_array::<{ 6 + 36 }>()?;
        Ok(odometry)
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(self.child_frame_id);
        self.pose.write(w);
        w.f64s(&self.pose_covariance);
        w.f64s(&[0.0; 6 + 36]);
    }
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransformStamped<'a> {
    /// Stamp and the parent frame.
    pub header: Header<'a>,
    /// The frame the transform locates.
    pub child_frame_id: &'a str,
    /// The child's pose in the parent (translation, rotation).
    pub transform: Pose,
}

impl<'a> TransformStamped<'a> {
    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(TransformStamped {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            transform: Pose::read(r)?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(self.child_frame_id);
        self.transform.write(w);
    }
}

/// `tf2_msgs/TFMessage` (`/tf` and `/tf_static`).
#[derive(Debug, Clone, PartialEq)]
pub struct TfMessage<'a> {
    /// The transforms.
    pub transforms: Vec<TransformStamped<'a>>,
}

impl<'a> Ros2Message<'a> for TfMessage<'a> {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        // A transform is at least a stamp, two string lengths and 7 f64.
        let n = r.sequence_len(8 + 4 + 4 + 7 * 8)?;
        let transforms = (0..n)
            .map(|_| TransformStamped::read(r))
            .collect::<Result<_, _>>()?;
        Ok(TfMessage { transforms })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.sequence_len(self.transforms.len());
        for t in &self.transforms {
            t.write(w);
        }
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseStamped<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// The pose.
    pub pose: Pose,
}

impl<'a> Ros2Message<'a> for PoseStamped<'a> {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/PoseStamped";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        Ok(PoseStamped {
            header: Header::read(r)?,
            pose: Pose::read(r)?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.pose.write(w);
    }
}

/// `nav_msgs/Path`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Path<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// The poses along the path.
    pub poses: Vec<PoseStamped<'a>>,
}

impl<'a> Ros2Message<'a> for Path<'a> {
    const TYPE_NAME: &'static str = "nav_msgs/msg/Path";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let header = Header::read(r)?;
        let n = r.sequence_len(8 + 4 + 7 * 8)?;
        let poses = (0..n)
            .map(|_| PoseStamped::read(r))
            .collect::<Result<_, _>>()?;
        Ok(Path { header, poses })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.sequence_len(self.poses.len());
        for p in &self.poses {
            p.write(w);
        }
    }
}

/// `std_msgs/ColorRGBA`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ColorRgba {
    /// Red, 0–1.
    pub r: f32,
    /// Green, 0–1.
    pub g: f32,
    /// Blue, 0–1.
    pub b: f32,
    /// Opacity, 0–1.
    pub a: f32,
}

impl ColorRgba {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, Ros2Error> {
        Ok(ColorRgba {
            r: r.f32()?,
            g: r.f32()?,
            b: r.f32()?,
            a: r.f32()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        for v in [self.r, self.g, self.b, self.a] {
            w.f32(v);
        }
    }
}

/// `visualization_msgs/Marker` types Fly0 draws.
pub mod marker_type {
    /// `ARROW`.
    pub const ARROW: i32 = 0;
    /// `SPHERE`.
    pub const SPHERE: i32 = 2;
    /// `LINE_STRIP`.
    pub const LINE_STRIP: i32 = 4;
    /// `TEXT_VIEW_FACING`.
    pub const TEXT_VIEW_FACING: i32 = 9;
}

/// `visualization_msgs/Marker` actions.
pub mod marker_action {
    /// `ADD` (also modifies).
    pub const ADD: i32 = 0;
    /// `DELETE`.
    pub const DELETE: i32 = 2;
}

/// `visualization_msgs/Marker` (Humble's layout; the texture and mesh
/// fields are always empty here).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Marker<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Namespace; with `id`, the marker's identity.
    pub ns: &'a str,
    /// Identity within the namespace.
    pub id: i32,
    /// One of [`marker_type`].
    pub kind: i32,
    /// One of [`marker_action`].
    pub action: i32,
    /// Pose of the marker.
    pub pose: Pose,
    /// Size (m) per axis.
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRgba,
    /// How long it stays (zero: until replaced).
    pub lifetime: Time,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Points of a line strip.
    pub points: Vec<Vector3>,
    /// Text of a text marker.
    pub text: &'a str,
}

impl<'a> Marker<'a> {
    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let header = Header::read(r)?;
        let ns = r.string("ns")?;
        let id = r.i32()?;
        let kind = r.i32()?;
        let action = r.i32()?;
        let pose = Pose::read(r)?;
        let scale = Vector3::read(r)?;
        let color = ColorRgba::read(r)?;
        let lifetime = Time::read(r)?;
        let frame_locked = r.bool("frame_locked")?;
        let n = r.sequence_len(24)?;
        let points = (0..n).map(|_| Vector3::read(r)).collect::<Result<_, _>>()?;
        let n = r.sequence_len(16)?;
        for _ in 0..n {
            ColorRgba::read(r)?;
        }
        r.string("texture_resource")?;
        CompressedImage::read(r)?;
        let n = r.sequence_len(8)?;
        for _ in 0..2 * n {
            r.f32()?;
        }
        let text = r.string("text")?;
        r.string("mesh_resource")?;
        r.string("mesh_file.filename")?;
        r.bytes()?;
        r.bool("mesh_use_embedded_materials")?;
        Ok(Marker {
            header,
            ns,
            id,
            kind,
            action,
            pose,
            scale,
            color,
            lifetime,
            frame_locked,
            points,
            text,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(self.ns);
        w.i32(self.id);
        w.i32(self.kind);
        w.i32(self.action);
        self.pose.write(w);
        self.scale.write(w);
        self.color.write(w);
        self.lifetime.write(w);
        w.bool(self.frame_locked);
        w.sequence_len(self.points.len());
        for p in &self.points {
            p.write(w);
        }
        w.sequence_len(0); // colors
        w.string(""); // texture_resource
        CompressedImage {
            header: Header::default(),
            format: "",
            data: &[],
        }
        .write(w); // texture
        w.sequence_len(0); // uv_coordinates
        w.string(self.text);
        w.string(""); // mesh_resource
        w.string(""); // mesh_file.filename
        w.bytes(&[]); // mesh_file.data
        w.bool(false); // mesh_use_embedded_materials
    }
}

/// `visualization_msgs/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerArray<'a> {
    /// The markers.
    pub markers: Vec<Marker<'a>>,
}

impl<'a> Ros2Message<'a> for MarkerArray<'a> {
    const TYPE_NAME: &'static str = "visualization_msgs/msg/MarkerArray";

    fn read(r: &mut CdrReader<'a>) -> Result<Self, Ros2Error> {
        let n = r.sequence_len(64)?;
        let markers = (0..n).map(|_| Marker::read(r)).collect::<Result<_, _>>()?;
        Ok(MarkerArray { markers })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.sequence_len(self.markers.len());
        for m in &self.markers {
            m.write(w);
        }
    }
}

//! The Foxglove message shapes the recorder writes, in Foxglove's JSON
//! message encoding, with a JSON Schema per schema name.
//!
//! Foxglove's panels recognise a channel by its schema *name*
//! (`foxglove.CompressedImage`, …) and read JSON messages field by field; the
//! schema text tells them the field types, in particular which strings are
//! base64 `bytes` (`"contentEncoding": "base64"`). The schemas below list the
//! fields we write, with Foxglove's names, units and enum values; fields we
//! never set are left out (the panels treat them as absent).

use serde::Serialize;
use serde_json::{json, Value};

use crate::time::Nanos;

/// `foxglove.Time`: seconds and nanoseconds since the recording's epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, < 1e9.
    pub nsec: u32,
}

impl Time {
    /// `stamp` (ns), or `None` before the epoch or after 2106.
    pub fn from_nanos(stamp: Nanos) -> Option<Time> {
        let sec = u32::try_from(stamp.div_euclid(1_000_000_000)).ok()?;
        let nsec = u32::try_from(stamp.rem_euclid(1_000_000_000)).ok()?;
        Some(Time { sec, nsec })
    }
}

/// `foxglove.Vector3` / `foxglove.Point3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.Color`, components in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

/// `foxglove.Point2`, image pixels from the top-left corner of the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point2 {
    /// Column.
    pub x: f64,
    /// Row.
    pub y: f64,
}

/// `foxglove.CompressedImage`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompressedImage {
    /// Capture stamp.
    pub timestamp: Time,
    /// Frame of the camera.
    pub frame_id: String,
    /// The image file, base64.
    pub data: String,
    /// `jpeg` or `png`.
    pub format: String,
}

/// `foxglove.CircleAnnotation`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CircleAnnotation {
    /// Stamp of the image it annotates.
    pub timestamp: Time,
    /// Centre, pixels.
    pub position: Point2,
    /// Diameter, pixels.
    pub diameter: f64,
    /// Outline width, pixels.
    pub thickness: f64,
    /// Fill.
    pub fill_color: Color,
    /// Outline.
    pub outline_color: Color,
}

/// `foxglove.PointsAnnotationType::LINE_LOOP`: a closed polygon.
pub const POINTS_LINE_LOOP: u8 = 2;

/// `foxglove.PointsAnnotation`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointsAnnotation {
    /// Stamp of the image it annotates.
    pub timestamp: Time,
    /// `PointsAnnotationType`.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Vertices, pixels.
    pub points: Vec<Point2>,
    /// Outline.
    pub outline_color: Color,
    /// Fill (transparent for a box).
    pub fill_color: Color,
    /// Line width, pixels.
    pub thickness: f64,
}

/// `foxglove.TextAnnotation`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TextAnnotation {
    /// Stamp of the image it annotates.
    pub timestamp: Time,
    /// Bottom-left of the text, pixels.
    pub position: Point2,
    /// The text.
    pub text: String,
    /// Font size, pixels.
    pub font_size: f64,
    /// Text colour.
    pub text_color: Color,
    /// Background colour.
    pub background_color: Color,
}

/// `foxglove.ImageAnnotations`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageAnnotations {
    /// Circles.
    pub circles: Vec<CircleAnnotation>,
    /// Polygons and lines.
    pub points: Vec<PointsAnnotation>,
    /// Labels.
    pub texts: Vec<TextAnnotation>,
}

/// `foxglove.SpherePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpherePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Diameters along each axis, metres.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// `foxglove.LinePrimitive` type `LINE_STRIP`.
pub const LINE_STRIP: u8 = 0;

/// `foxglove.LinePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinePrimitive {
    /// `LineType`.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: Pose,
    /// Width, metres.
    pub thickness: f64,
    /// Whether `thickness` is in pixels instead.
    pub scale_invariant: bool,
    /// Vertices.
    pub points: Vec<Vector3>,
    /// Colour.
    pub color: Color,
}

/// `foxglove.SceneEntity` (spheres and lines only).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneEntity {
    /// Stamp.
    pub timestamp: Time,
    /// Frame of the primitives.
    pub frame_id: String,
    /// Identifier; a later entity with the same id replaces it.
    pub id: String,
    /// Zero: shown until replaced.
    pub lifetime: Time,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Spheres.
    pub spheres: Vec<SpherePrimitive>,
    /// Lines.
    pub lines: Vec<LinePrimitive>,
}

/// `foxglove.SceneUpdate` (no deletions).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneUpdate {
    /// Deletions (always empty: entities are replaced by id).
    pub deletions: Vec<Value>,
    /// Entities to add or replace.
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseInFrame {
    /// Stamp.
    pub timestamp: Time,
    /// Frame the pose is expressed in.
    pub frame_id: String,
    /// The pose.
    pub pose: Pose,
}

/// `foxglove.NumericType::FLOAT32`.
pub const FLOAT32: u8 = 7;

/// `foxglove.PackedElementField`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PackedElementField {
    /// Field name (`x`, `y`, `z`).
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// `NumericType`.
    #[serde(rename = "type")]
    pub kind: u8,
}

/// `foxglove.PointCloud`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointCloud {
    /// Stamp.
    pub timestamp: Time,
    /// Frame of the points.
    pub frame_id: String,
    /// Origin of the points in the frame.
    pub pose: Pose,
    /// Bytes per point.
    pub point_stride: u32,
    /// Layout of a point.
    pub fields: Vec<PackedElementField>,
    /// Points, little-endian, base64.
    pub data: String,
}

/// `foxglove.Log`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Log {
    /// Stamp.
    pub timestamp: Time,
    /// `LogLevel`: 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    pub level: u8,
    /// The line.
    pub message: String,
    /// Source (a module name).
    pub name: String,
    /// Source file (empty: unknown).
    pub file: String,
    /// Source line (0: unknown).
    pub line: u32,
}

fn number() -> Value {
    json!({"type": "number"})
}

fn integer() -> Value {
    json!({"type": "integer"})
}

fn string() -> Value {
    json!({"type": "string"})
}

fn bytes() -> Value {
    json!({"type": "string", "contentEncoding": "base64"})
}

fn object(title: &str, properties: Value) -> Value {
    json!({"title": title, "type": "object", "properties": properties})
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

fn time() -> Value {
    object("time", json!({"sec": integer(), "nsec": integer()}))
}

fn vector3(title: &str) -> Value {
    object(title, json!({"x": number(), "y": number(), "z": number()}))
}

fn color() -> Value {
    object(
        "foxglove.Color",
        json!({"r": number(), "g": number(), "b": number(), "a": number()}),
    )
}

fn point2() -> Value {
    object("foxglove.Point2", json!({"x": number(), "y": number()}))
}

fn pose() -> Value {
    object(
        "foxglove.Pose",
        json!({
            "position": vector3("foxglove.Vector3"),
            "orientation": object(
                "foxglove.Quaternion",
                json!({"x": number(), "y": number(), "z": number(), "w": number()}),
            ),
        }),
    )
}

/// The JSON Schema of the Foxglove schema `name`, or `None` if the recorder
/// does not write it.
pub fn schema(name: &str) -> Option<Value> {
    let schema = match name {
        "foxglove.CompressedImage" => json!({
            "timestamp": time(), "frame_id": string(), "data": bytes(), "format": string(),
        }),
        "foxglove.ImageAnnotations" => json!({
            "circles": array(object("foxglove.CircleAnnotation", json!({
                "timestamp": time(), "position": point2(), "diameter": number(),
                "thickness": number(), "fill_color": color(), "outline_color": color(),
            }))),
            "points": array(object("foxglove.PointsAnnotation", json!({
                "timestamp": time(), "type": integer(), "points": array(point2()),
                "outline_color": color(), "fill_color": color(), "thickness": number(),
            }))),
            "texts": array(object("foxglove.TextAnnotation", json!({
                "timestamp": time(), "position": point2(), "text": string(),
                "font_size": number(), "text_color": color(), "background_color": color(),
            }))),
        }),
        "foxglove.SceneUpdate" => json!({
            "deletions": array(json!({"type": "object"})),
            "entities": array(object("foxglove.SceneEntity", json!({
                "timestamp": time(), "frame_id": string(), "id": string(),
                "lifetime": time(), "frame_locked": {"type": "boolean"},
                "spheres": array(object("foxglove.SpherePrimitive", json!({
                    "pose": pose(), "size": vector3("foxglove.Vector3"), "color": color(),
                }))),
                "lines": array(object("foxglove.LinePrimitive", json!({
                    "type": integer(), "pose": pose(), "thickness": number(),
                    "scale_invariant": {"type": "boolean"},
                    "points": array(vector3("foxglove.Point3")), "color": color(),
                }))),
            }))),
        }),
        "foxglove.PoseInFrame" => json!({
            "timestamp": time(), "frame_id": string(), "pose": pose(),
        }),
        "foxglove.PointCloud" => json!({
            "timestamp": time(), "frame_id": string(), "pose": pose(),
            "point_stride": integer(),
            "fields": array(object("foxglove.PackedElementField", json!({
                "name": string(), "offset": integer(), "type": integer(),
            }))),
            "data": bytes(),
        }),
        "foxglove.Log" => json!({
            "timestamp": time(), "level": integer(), "message": string(),
            "name": string(), "file": string(), "line": integer(),
        }),
        _ => return None,
    };
    Some(object(name, schema))
}

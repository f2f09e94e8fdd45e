//! The scene file format, TOML or JSON with the same structure (the full
//! description with an example is in `sim/README.md`):
//!
//! ```toml
//! format = "fly0-scene/1"          # required, this exact string
//! name = "my-yard"                 # required
//! kind = "custom"                  # campus | park | street | custom (default custom)
//! seed = 7                         # optional: the generator seed
//! extent_m = [60.0, 40.0]          # required: area [x, y] (m) centred on the origin
//!
//! [[objects]]
//! class = "car"                    # required: one of the 17 class names
//! position_m = [10.0, -4.0]        # required: base centre [x, y] or [x, y, z] (m, ENU)
//! yaw_deg = 90.0                   # default 0: heading of the object's x axis
//! size_m = [4.4, 1.8, 1.5]         # default: the class's typical size
//! color = [200, 30, 30]            # default: the class colour (sRGB)
//!
//! [objects.motion]                 # pedestrians and bicycles only
//! waypoints_m = [[20.0, -4.0]]     # visited after position_m, then walked back
//! speed_m_s = 1.3
//! ```
//!
//! Parsing goes through a generic value tree so that every error names the
//! field it is about (`objects[3].size_m[2]: must be finite and > 0`);
//! unknown keys are errors too.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};
use thiserror::Error;

use super::{Class, Motion, Scene, SceneKind, SceneObject};

/// The value of the `format` key this build reads and writes.
pub const FORMAT: &str = "fly0-scene/1";

/// Largest coordinate accepted (m).
const MAX_COORD_M: f64 = 100_000.0;

/// Why a scene could not be read or written.
#[derive(Debug, Error)]
pub enum SceneFileError {
    /// The file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The text is not valid TOML / JSON.
    #[error("scene file syntax: {0}")]
    Syntax(String),
    /// A field is missing, unknown, of the wrong type or out of range.
    #[error("{field}: {message}")]
    Field {
        /// Path of the field (`objects[3].size_m[2]`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The file name has no `.toml` or `.json` extension.
    #[error("{0}: scene files end in .toml or .json")]
    Extension(String),
    /// The scene cannot be serialised.
    #[error("cannot serialise the scene: {0}")]
    Serialize(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, SceneFileError>;

/// The two encodings of the format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneFormat {
    /// TOML (the authoring format).
    Toml,
    /// JSON.
    Json,
}

impl SceneFormat {
    /// The format of a file name, by extension.
    pub fn of_path(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("toml") => Ok(SceneFormat::Toml),
            Some("json") => Ok(SceneFormat::Json),
            _ => Err(SceneFileError::Extension(path.display().to_string())),
        }
    }
}

fn field_error(field: impl Into<String>, message: impl Into<String>) -> SceneFileError {
    SceneFileError::Field {
        field: field.into(),
        message: message.into(),
    }
}

/// Reads a scene file (format by extension).
pub fn load(path: &Path) -> Result<Scene> {
    let format = SceneFormat::of_path(path)?;
    let text = std::fs::read_to_string(path).map_err(|source| SceneFileError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse(&text, format)
}

/// Writes a scene file (format by extension).
pub fn save(scene: &Scene, path: &Path) -> Result<()> {
    let format = SceneFormat::of_path(path)?;
    let text = to_string(scene, format)?;
    std::fs::write(path, text).map_err(|source| SceneFileError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[derive(Serialize)]
struct FileOut<'a> {
    format: &'static str,
    #[serde(flatten)]
    scene: &'a Scene,
}

/// The scene as file text.
pub fn to_string(scene: &Scene, format: SceneFormat) -> Result<String> {
    let out = FileOut {
        format: FORMAT,
        scene,
    };
    match format {
        SceneFormat::Toml => {
            toml::to_string(&out).map_err(|e| SceneFileError::Serialize(e.to_string()))
        }
        SceneFormat::Json => {
            serde_json::to_string_pretty(&out).map_err(|e| SceneFileError::Serialize(e.to_string()))
        }
    }
}

/// Parses scene text and validates every field.
pub fn parse(text: &str, format: SceneFormat) -> Result<Scene> {
    let value: Value = match format {
        SceneFormat::Toml => {
            toml::from_str(text).map_err(|e| SceneFileError::Syntax(e.to_string()))?
        }
        SceneFormat::Json => {
            serde_json::from_str(text).map_err(|e| SceneFileError::Syntax(e.to_string()))?
        }
    };
    scene_from_value(&value)
}

/// A table of the value tree with the path it sits at.
struct Table<'a> {
    map: &'a Map<String, Value>,
    path: String,
}

impl<'a> Table<'a> {
    fn new(value: &'a Value, path: &str, allowed: &[&str]) -> Result<Self> {
        let map = value.as_object().ok_or_else(|| {
            field_error(
                if path.is_empty() { "(top level)" } else { path },
                "expected a table",
            )
        })?;
        let table = Table {
            map,
            path: path.to_owned(),
        };
        if let Some(key) = map.keys().find(|k| !allowed.contains(&k.as_str())) {
            return Err(field_error(
                table.at(key),
                format!("unknown field; expected one of {}", allowed.join(", ")),
            ));
        }
        Ok(table)
    }

    fn at(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_owned()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    fn raw(&self, key: &str) -> Option<&'a Value> {
        self.map.get(key)
    }

    fn optional<T: DeserializeOwned>(&self, key: &str, expected: &str) -> Result<Option<T>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => T::deserialize(v)
                .map(Some)
                .map_err(|_| field_error(self.at(key), format!("expected {expected}, got {v}"))),
        }
    }

    fn required<T: DeserializeOwned>(&self, key: &str, expected: &str) -> Result<T> {
        self.optional(key, expected)?
            .ok_or_else(|| field_error(self.at(key), "missing"))
    }
}

fn check_finite(field: &str, values: &[f64], positive: bool) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        let ok = v.is_finite() && v.abs() <= MAX_COORD_M && (!positive || *v > 0.0);
        if !ok {
            let what = if positive {
                "must be finite and > 0"
            } else {
                "must be finite and within ±100 km"
            };
            return Err(field_error(
                format!("{field}[{i}]"),
                format!("{what}, got {v}"),
            ));
        }
    }
    Ok(())
}

fn scene_from_value(value: &Value) -> Result<Scene> {
    let top = Table::new(
        value,
        "",
        &["format", "name", "kind", "seed", "extent_m", "objects"],
    )?;
    let format: String = top.required("format", "a string")?;
    if format != FORMAT {
        return Err(field_error(
            "format",
            format!("unsupported format {format:?}, this build reads {FORMAT:?}"),
        ));
    }
    let name: String = top.required("name", "a string")?;
    let kind: SceneKind = top
        .optional("kind", "one of campus, park, street, custom")?
        .unwrap_or(SceneKind::Custom);
    let seed: Option<u64> = top.optional("seed", "a non-negative integer")?;
    let extent_m: [f64; 2] = top.required("extent_m", "an array of 2 numbers")?;
    check_finite("extent_m", &extent_m, true)?;
    let objects = match top.raw("objects") {
        None => Vec::new(),
        Some(Value::Array(items)) => items
            .iter()
            .enumerate()
            .map(|(i, item)| object_from_value(item, &format!("objects[{i}]")))
            .collect::<Result<Vec<_>>>()?,
        Some(other) => {
            return Err(field_error(
                "objects",
                format!("expected an array of tables, got {other}"),
            ))
        }
    };
    Ok(Scene {
        name,
        kind,
        seed,
        extent_m,
        objects,
    })
}

fn object_from_value(value: &Value, path: &str) -> Result<SceneObject> {
    let t = Table::new(
        value,
        path,
        &[
            "class",
            "position_m",
            "yaw_deg",
            "size_m",
            "color",
            "motion",
        ],
    )?;
    let class_name: String = t.required("class", "a class name")?;
    let class = Class::from_name(&class_name).ok_or_else(|| {
        let names: Vec<&str> = Class::ALL.iter().map(|c| c.name()).collect();
        field_error(
            t.at("class"),
            format!(
                "unknown class {class_name:?}; expected one of {}",
                names.join(", ")
            ),
        )
    })?;
    let position: Vec<f64> = t.required("position_m", "an array of 2 or 3 numbers")?;
    let position_m = match position.as_slice() {
        [x, y] => [*x, *y, 0.0],
        [x, y, z] => [*x, *y, *z],
        _ => {
            return Err(field_error(
                t.at("position_m"),
                format!("expected 2 or 3 numbers, got {}", position.len()),
            ))
        }
    };
    check_finite(&t.at("position_m"), &position_m, false)?;
    let yaw_deg: f64 = t.optional("yaw_deg", "a number")?.unwrap_or(0.0);
    check_finite(&t.at("yaw_deg"), &[yaw_deg], false)?;
    let size_m: [f64; 3] = t
        .optional("size_m", "an array of 3 numbers")?
        .unwrap_or_else(|| class.default_size());
    check_finite(&t.at("size_m"), &size_m, true)?;
    let color: [u8; 3] = t
        .optional("color", "an array of 3 integers 0..=255")?
        .unwrap_or_else(|| class.default_color());
    let motion = match t.raw("motion") {
        None => None,
        Some(v) => {
            if !class.can_move() {
                return Err(field_error(
                    t.at("motion"),
                    format!(
                        "a {} cannot move (only pedestrian and bicycle)",
                        class.name()
                    ),
                ));
            }
            let path = t.at("motion");
            let m = Table::new(v, &path, &["waypoints_m", "speed_m_s"])?;
            let waypoints_m: Vec<[f64; 2]> =
                m.required("waypoints_m", "an array of [x, y] points")?;
            if waypoints_m.is_empty() {
                return Err(field_error(m.at("waypoints_m"), "needs at least one point"));
            }
            for (i, p) in waypoints_m.iter().enumerate() {
                check_finite(&format!("{}[{i}]", m.at("waypoints_m")), p, false)?;
            }
            let speed_m_s: f64 = m.required("speed_m_s", "a number")?;
            check_finite(&m.at("speed_m_s"), &[speed_m_s], true)?;
            Some(Motion {
                waypoints_m,
                speed_m_s,
            })
        }
    };
    Ok(SceneObject {
        class,
        position_m,
        yaw_deg,
        size_m,
        color,
        motion,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
format = "fly0-scene/1"
name = "yard"
extent_m = [60.0, 40.0]

[[objects]]
class = "car"
position_m = [10.0, -4.0]
yaw_deg = 90.0
color = [0, 0, 255]

[[objects]]
class = "pedestrian"
position_m = [0.0, 5.0, 0.0]

[objects.motion]
waypoints_m = [[10.0, 5.0], [10.0, 10.0]]
speed_m_s = 1.3
"#;

    fn field_of(text: &str) -> String {
        match parse(text, SceneFormat::Toml) {
            Err(SceneFileError::Field { field, .. }) => field,
            other => panic!("expected a field error, got {other:?}"),
        }
    }

    #[test]
    fn example_parses_with_defaults() {
        let scene = parse(EXAMPLE, SceneFormat::Toml).expect("parse");
        assert_eq!(scene.kind, SceneKind::Custom);
        assert_eq!(scene.objects.len(), 2);
        let car = &scene.objects[0];
        assert_eq!(car.size_m, Class::Car.default_size());
        assert_eq!(car.color, [0, 0, 255]);
        assert_eq!(car.position_m, [10.0, -4.0, 0.0]);
        let walker = &scene.objects[1];
        assert_eq!(walker.color, Class::Pedestrian.default_color());
        assert_eq!(walker.motion.as_ref().map(|m| m.waypoints_m.len()), Some(2));
    }

    #[test]
    fn round_trips_through_toml_and_json() {
        let scene = parse(EXAMPLE, SceneFormat::Toml).expect("parse");
        for format in [SceneFormat::Toml, SceneFormat::Json] {
            let text = to_string(&scene, format).expect("write");
            let back = parse(&text, format).expect("read back");
            assert_eq!(back, scene, "{format:?}:\n{text}");
        }
    }

    #[test]
    fn errors_name_the_field() {
        let bad_size = EXAMPLE.replace("yaw_deg = 90.0", "size_m = [1.0, -2.0, 1.0]");
        assert_eq!(field_of(&bad_size), "objects[0].size_m[1]");
        let bad_type = EXAMPLE.replace("yaw_deg = 90.0", "yaw_deg = \"north\"");
        assert_eq!(field_of(&bad_type), "objects[0].yaw_deg");
        let bad_class = EXAMPLE.replace("\"car\"", "\"tank\"");
        assert_eq!(field_of(&bad_class), "objects[0].class");
        let unknown = EXAMPLE.replace("yaw_deg = 90.0", "yaw = 90.0");
        assert_eq!(field_of(&unknown), "objects[0].yaw");
        let bad_speed = EXAMPLE.replace("speed_m_s = 1.3", "speed_m_s = 0.0");
        assert_eq!(field_of(&bad_speed), "objects[1].motion.speed_m_s[0]");
        let moving_car = EXAMPLE.replace("\"pedestrian\"", "\"car\"");
        assert_eq!(field_of(&moving_car), "objects[1].motion");
        let no_extent = EXAMPLE.replace("extent_m = [60.0, 40.0]", "");
        assert_eq!(field_of(&no_extent), "extent_m");
        let wrong_format = EXAMPLE.replace("fly0-scene/1", "fly0-scene/9");
        assert_eq!(field_of(&wrong_format), "format");
        let short = EXAMPLE.replace("[10.0, -4.0]", "[10.0]");
        assert_eq!(field_of(&short), "objects[0].position_m");
        let nan_json = r#"{"format":"fly0-scene/1","name":"x","extent_m":[1,1],
            "objects":[{"class":"bin","position_m":[1e999,0]}]}"#;
        assert!(parse(nan_json, SceneFormat::Json).is_err());
    }

    #[test]
    fn syntax_errors_are_typed() {
        assert!(matches!(
            parse("format = ", SceneFormat::Toml),
            Err(SceneFileError::Syntax(_))
        ));
        assert!(matches!(
            parse("{", SceneFormat::Json),
            Err(SceneFileError::Syntax(_))
        ));
        assert!(matches!(
            SceneFormat::of_path(Path::new("a.yaml")),
            Err(SceneFileError::Extension(_))
        ));
    }
}

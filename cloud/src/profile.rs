//! Coordinate profiles: how a model family writes coordinates, and the
//! conversion of its answer to grounding-image pixels **before** the proto
//! parser validates it. Sans-I/O.
//!
//! | profile | who | a point means |
//! |---|---|---|
//! | `pixels` | GPT-4o, LLaVA, anything that follows the prompt | pixels of the image as sent |
//! | `qwen2.5-vl` | Qwen2.5-VL | pixels of the image *after* Qwen's resize to multiples of 28 |
//! | `norm1000` | Qwen2-VL, Qwen3-VL, InternVL, MiniCPM-V | `[x, y]` in 0–1000 |
//! | `norm1000-yx` | Gemini | `[y, x]` in 0–1000; boxes `[ymin, xmin, ymax, xmax]` |
//! | `unit` | Moondream and others | `[x, y]` in 0–1 |
//!
//! The conversion rewrites only `point` and `box` of a well-formed object and
//! hands the result to [`fly0_proto::parse_grounding`], which stays the single
//! authority on every rule (clipping by 2 px, 8 px boxes, duplicates, types).
//! When the text is not a single object the rewrite does nothing and the
//! parser reports the error on the original text.
//!
//! The 896×896 grounding image is a multiple of 28 (Qwen2.5-VL), 32
//! (Qwen3-VL) and 448 (InternVL tiles), so the families with a known resize
//! rule see it unresized; for other sizes the Qwen profile converts from the
//! size Qwen's processor resizes to (the service does not re-encode JPEGs).

use std::fmt;
use std::str::FromStr;

use fly0_proto::{parse_grounding, GroundingError, ImageSize};
use serde::de::{Deserializer, MapAccess, Visitor};
use serde_json::Value;

/// Which number of a pair comes first in the model's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisOrder {
    /// `[x, y]` and `[x1, y1, x2, y2]`.
    XFirst,
    /// `[y, x]` and `[y1, x1, y2, x2]` (Gemini).
    YFirst,
}

/// Qwen2.5-VL's image processor rule (`smart_resize`): each side rounded to a
/// multiple of `factor`, the area kept within `[min_pixels, max_pixels]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QwenResize {
    /// Patch size × merge size (28 for Qwen2.5-VL).
    pub factor: u32,
    /// Smallest area after resizing (Qwen's default 56 × 56).
    pub min_pixels: u64,
    /// Largest area after resizing (Qwen's default 16384 × 28 × 28).
    pub max_pixels: u64,
}

impl QwenResize {
    /// Qwen2.5-VL's defaults (`preprocessor_config.json`).
    pub const QWEN2_5_VL: QwenResize = QwenResize {
        factor: 28,
        min_pixels: 56 * 56,
        max_pixels: 16_384 * 28 * 28,
    };

    /// The size the processor resizes an image of `image` size to.
    pub fn resized(&self, image: ImageSize) -> ImageSize {
        let factor = f64::from(self.factor.max(1));
        let (w, h) = (f64::from(image.width), f64::from(image.height));
        let mut w_bar = factor.max(round_half_even(w / factor) * factor);
        let mut h_bar = factor.max(round_half_even(h / factor) * factor);
        let area = w_bar * h_bar;
        if area > self.max_pixels as f64 {
            let beta = ((w * h) / self.max_pixels as f64).sqrt();
            w_bar = factor.max((w / beta / factor).floor() * factor);
            h_bar = factor.max((h / beta / factor).floor() * factor);
        } else if area < self.min_pixels as f64 {
            let beta = (self.min_pixels as f64 / (w * h)).sqrt();
            w_bar = (w * beta / factor).ceil() * factor;
            h_bar = (h * beta / factor).ceil() * factor;
        }
        ImageSize {
            width: w_bar as u32,
            height: h_bar as u32,
        }
    }
}

/// Python's `round`: halves go to the even neighbour (`round(2.5) == 2`),
/// which is what the reference processor uses.
fn round_half_even(v: f64) -> f64 {
    let r = v.round();
    if (v - v.trunc()).abs() == 0.5 && r % 2.0 != 0.0 {
        r - v.signum()
    } else {
        r
    }
}

/// How a model writes coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoordinateProfile {
    /// Pixels of the image as sent (the prompt's own convention).
    Pixels,
    /// Pixels of the image after Qwen's resize.
    QwenResized(QwenResize),
    /// Normalised coordinates in `[0, scale]`.
    Normalized {
        /// 1000 or 1.
        scale: f64,
        /// Which coordinate comes first.
        order: AxisOrder,
    },
}

/// A profile name that is not known.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown coordinate profile {0:?} (expected auto, pixels, qwen2.5-vl, norm1000, norm1000-yx or unit)")]
pub struct UnknownProfile(pub String);

/// The profile setting of the config file and the CLI: a fixed profile, or
/// detection from the model name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProfileSetting {
    /// Detect from the model name ([`CoordinateProfile::detect`]).
    #[default]
    Auto,
    /// [`CoordinateProfile::Pixels`].
    Pixels,
    /// [`CoordinateProfile::QwenResized`].
    Qwen25Vl,
    /// 0–1000, x first.
    Norm1000,
    /// 0–1000, y first.
    Norm1000Yx,
    /// 0–1, x first.
    Unit,
}

impl ProfileSetting {
    /// The profile for a model, with `qwen` as the Qwen resize rule.
    pub fn resolve(self, model: &str, qwen: QwenResize) -> CoordinateProfile {
        match self {
            ProfileSetting::Auto => CoordinateProfile::detect(model, qwen),
            ProfileSetting::Pixels => CoordinateProfile::Pixels,
            ProfileSetting::Qwen25Vl => CoordinateProfile::QwenResized(qwen),
            ProfileSetting::Norm1000 => CoordinateProfile::NORM1000,
            ProfileSetting::Norm1000Yx => CoordinateProfile::NORM1000_YX,
            ProfileSetting::Unit => CoordinateProfile::UNIT,
        }
    }
}

impl FromStr for ProfileSetting {
    type Err = UnknownProfile;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "auto" => ProfileSetting::Auto,
            "pixels" => ProfileSetting::Pixels,
            "qwen2.5-vl" => ProfileSetting::Qwen25Vl,
            "norm1000" => ProfileSetting::Norm1000,
            "norm1000-yx" => ProfileSetting::Norm1000Yx,
            "unit" => ProfileSetting::Unit,
            other => return Err(UnknownProfile(other.to_owned())),
        })
    }
}

impl<'de> serde::Deserialize<'de> for ProfileSetting {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = <String as serde::Deserialize>::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl CoordinateProfile {
    /// 0–1000, x first.
    pub const NORM1000: CoordinateProfile = CoordinateProfile::Normalized {
        scale: 1000.0,
        order: AxisOrder::XFirst,
    };
    /// 0–1000, y first (Gemini).
    pub const NORM1000_YX: CoordinateProfile = CoordinateProfile::Normalized {
        scale: 1000.0,
        order: AxisOrder::YFirst,
    };
    /// 0–1, x first.
    pub const UNIT: CoordinateProfile = CoordinateProfile::Normalized {
        scale: 1.0,
        order: AxisOrder::XFirst,
    };

    /// The profile of a model family, from its name (case-insensitive, with
    /// or without an organisation prefix, Hugging Face or Ollama spelling).
    /// Unknown models answer in the prompt's pixels.
    pub fn detect(model: &str, qwen: QwenResize) -> CoordinateProfile {
        let name = model.to_ascii_lowercase().replace('_', "-");
        let has = |needle: &str| name.contains(needle);
        if has("qwen2.5-vl") || has("qwen2.5vl") || has("qwen2-5-vl") {
            CoordinateProfile::QwenResized(qwen)
        } else if has("qwen2-vl")
            || has("qwen3-vl")
            || has("qwen3vl")
            || has("internvl")
            || has("minicpm-v")
            || has("minicpm-o")
        {
            CoordinateProfile::NORM1000
        } else if has("gemini") {
            CoordinateProfile::NORM1000_YX
        } else if has("moondream") {
            CoordinateProfile::UNIT
        } else {
            CoordinateProfile::Pixels
        }
    }

    /// The profile's name, as in the config file and the metrics.
    pub fn name(&self) -> &'static str {
        match self {
            CoordinateProfile::Pixels => "pixels",
            CoordinateProfile::QwenResized(_) => "qwen2.5-vl",
            CoordinateProfile::Normalized {
                order: AxisOrder::YFirst,
                ..
            } => "norm1000-yx",
            CoordinateProfile::Normalized { scale, .. } if *scale == 1.0 => "unit",
            CoordinateProfile::Normalized { .. } => "norm1000",
        }
    }

    /// The extent `(x, y)` of the model's coordinate space for an image.
    pub fn model_extent(&self, image: ImageSize) -> (f64, f64) {
        match self {
            CoordinateProfile::Pixels => (f64::from(image.width), f64::from(image.height)),
            CoordinateProfile::QwenResized(rule) => {
                let r = rule.resized(image);
                (f64::from(r.width), f64::from(r.height))
            }
            CoordinateProfile::Normalized { scale, .. } => (*scale, *scale),
        }
    }

    /// The axis order of the model's pairs.
    pub fn order(&self) -> AxisOrder {
        match self {
            CoordinateProfile::Normalized { order, .. } => *order,
            _ => AxisOrder::XFirst,
        }
    }

    /// True when the model's numbers already are grounding-image pixels.
    pub fn is_identity_for(&self, image: ImageSize) -> bool {
        self.order() == AxisOrder::XFirst
            && self.model_extent(image) == (f64::from(image.width), f64::from(image.height))
    }

    /// Converts a model point (in the model's order) to image pixels `[x, y]`.
    pub fn point_to_image(&self, point: [f64; 2], image: ImageSize) -> [f64; 2] {
        let (mx, my) = match self.order() {
            AxisOrder::XFirst => (point[0], point[1]),
            AxisOrder::YFirst => (point[1], point[0]),
        };
        let (ex, ey) = self.model_extent(image);
        [
            scale(mx, f64::from(image.width), ex),
            scale(my, f64::from(image.height), ey),
        ]
    }

    /// Converts a model box (in the model's order) to image pixels
    /// `[x1, y1, x2, y2]`.
    pub fn box_to_image(&self, bbox: [f64; 4], image: ImageSize) -> [f64; 4] {
        let (x1, y1, x2, y2) = match self.order() {
            AxisOrder::XFirst => (bbox[0], bbox[1], bbox[2], bbox[3]),
            AxisOrder::YFirst => (bbox[1], bbox[0], bbox[3], bbox[2]),
        };
        let (ex, ey) = self.model_extent(image);
        let (w, h) = (f64::from(image.width), f64::from(image.height));
        [
            scale(x1, w, ex),
            scale(y1, h, ey),
            scale(x2, w, ex),
            scale(y2, h, ey),
        ]
    }

    /// Parses a model answer: converts its coordinates to pixels of `image`,
    /// then validates with the proto parser.
    pub fn parse(
        &self,
        text: &str,
        image: ImageSize,
    ) -> Result<fly0_proto::Grounding, GroundingError> {
        if self.is_identity_for(image) {
            return parse_grounding(text, image);
        }
        match self.rewrite(text, image) {
            Some(converted) => parse_grounding(&converted, image),
            None => parse_grounding(text, image),
        }
    }

    /// The object with `point` and `box` converted, keys in their order and
    /// duplicates kept (so the parser still sees them); `None` when the text
    /// is not one object, so the parser judges the original.
    fn rewrite(&self, text: &str, image: ImageSize) -> Option<String> {
        if text.len() > fly0_proto::MAX_RESPONSE_BYTES {
            return None;
        }
        let body = unfence(text.trim());
        let mut reader = serde_json::Deserializer::from_str(body);
        let entries = (&mut reader).deserialize_map(EntriesVisitor).ok()?;
        reader.end().ok()?;
        let mut out = String::with_capacity(body.len() + 32);
        out.push('{');
        for (i, (key, value)) in entries.into_iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let value = match key.as_str() {
                "point" => match numbers::<2>(&value) {
                    Some(p) => finite_or(value, &self.point_to_image(p, image)),
                    None => value,
                },
                "box" => match numbers::<4>(&value) {
                    Some(b) => finite_or(value, &self.box_to_image(b, image)),
                    None => value,
                },
                _ => value,
            };
            out.push_str(&serde_json::to_string(&key).ok()?);
            out.push(':');
            out.push_str(&serde_json::to_string(&value).ok()?);
        }
        out.push('}');
        Some(out)
    }

    /// The parser's error restated in the model's own units and order, for
    /// the repair prompt: a model that answers in 0–1000 is told its own
    /// numbers, not pixels it never wrote.
    pub fn error_in_model_units(&self, error: &GroundingError, image: ImageSize) -> GroundingError {
        if self.is_identity_for(image) {
            return error.clone();
        }
        let (ex, ey) = self.model_extent(image);
        let (w, h) = (f64::from(image.width), f64::from(image.height));
        let back_x = |v: f64| scale(v, ex, w);
        let back_y = |v: f64| scale(v, ey, h);
        match error {
            GroundingError::OutOfImage { axis, value, .. } => {
                // Axis names are "point x", "box x1", "box y2", …
                let is_x = axis.contains(" x");
                GroundingError::OutOfImage {
                    axis,
                    value: if is_x { back_x(*value) } else { back_y(*value) },
                    limit: if is_x { ex } else { ey },
                }
            }
            GroundingError::InvertedBox { x1, y1, x2, y2 } => GroundingError::InvertedBox {
                x1: back_x(*x1),
                y1: back_y(*y1),
                x2: back_x(*x2),
                y2: back_y(*y2),
            },
            GroundingError::BoxTooSmall { width, height } => GroundingError::BoxTooSmall {
                width: back_x(*width),
                height: back_y(*height),
            },
            other => other.clone(),
        }
    }
}

impl fmt::Display for CoordinateProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// `v` from a space of extent `from` to one of extent `to`. Multiplying first
/// keeps hand-computed values exact (`100 × 896 / 1000 = 89.6`).
fn scale(v: f64, to: f64, from: f64) -> f64 {
    v * to / from
}

/// The converted numbers, or the original value when a conversion overflowed
/// (the parser then reports the original as out of the image).
fn finite_or<const N: usize>(original: Value, converted: &[f64; N]) -> Value {
    if converted.iter().all(|v| v.is_finite()) {
        Value::Array(converted.iter().map(|v| Value::from(*v)).collect())
    } else {
        original
    }
}

/// An array of exactly `N` numbers.
fn numbers<const N: usize>(value: &Value) -> Option<[f64; N]> {
    let items = value.as_array()?;
    if items.len() != N {
        return None;
    }
    let mut out = [0.0; N];
    for (slot, item) in out.iter_mut().zip(items) {
        *slot = item.as_f64()?;
    }
    Some(out)
}

/// The inside of one markdown fence spanning the text, or the text. Only a
/// hint for the rewrite: the parser checks the fence rules itself.
fn unfence(text: &str) -> &str {
    let Some(rest) = text.strip_prefix("```") else {
        return text;
    };
    let Some((_, inner)) = rest.split_once('\n') else {
        return text;
    };
    match inner.trim_end().strip_suffix("```") {
        Some(inner) => inner.trim(),
        None => text,
    }
}

/// Reads an object's entries in order, duplicates included.
struct EntriesVisitor;

impl<'de> Visitor<'de> for EntriesVisitor {
    type Value = Vec<(String, Value)>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON object")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut entries = Vec::new();
        while let Some(entry) = map.next_entry::<String, Value>()? {
            entries.push(entry);
        }
        Ok(entries)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_proto::Relation;

    const G: ImageSize = ImageSize::GROUNDING;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    fn answer(point: &str, bbox: &str) -> String {
        format!(r#"{{"point":{point},"box":{bbox},"relation":"front","confidence":0.9}}"#)
    }

    #[test]
    fn detects_families_from_model_names() {
        let q = QwenResize::QWEN2_5_VL;
        for (model, name) in [
            ("Qwen/Qwen2.5-VL-32B-Instruct", "qwen2.5-vl"),
            ("qwen2.5vl:7b", "qwen2.5-vl"),
            ("Qwen2_5_VL-3B", "qwen2.5-vl"),
            ("Qwen/Qwen3-VL-8B-Instruct", "norm1000"),
            ("qwen3-vl:30b", "norm1000"),
            ("Qwen/Qwen2-VL-7B-Instruct", "norm1000"),
            ("OpenGVLab/InternVL3-8B", "norm1000"),
            ("openbmb/MiniCPM-V-2_6", "norm1000"),
            ("minicpm-v:8b", "norm1000"),
            ("gemini-2.5-flash", "norm1000-yx"),
            ("vikhyatk/moondream2", "unit"),
            ("gpt-4o-mini", "pixels"),
            ("llava-hf/llava-1.5-7b-hf", "pixels"),
        ] {
            assert_eq!(CoordinateProfile::detect(model, q).name(), name, "{model}");
        }
    }

    #[test]
    fn qwen_resize_rule_by_hand() {
        let q = QwenResize::QWEN2_5_VL;
        let r = |w, h| {
            q.resized(ImageSize {
                width: w,
                height: h,
            })
        };
        // 896 = 32 × 28: no resize.
        assert_eq!(r(896, 896), G);
        // 640 / 28 = 22.86 → 23 × 28 = 644; 480 / 28 = 17.14 → 17 × 28 = 476.
        assert_eq!(
            r(640, 480),
            ImageSize {
                width: 644,
                height: 476
            }
        );
        // Ties go to even: 70 / 28 = 2.5 → 2 → 56; 98 / 28 = 3.5 → 4 → 112.
        assert_eq!(
            r(70, 98),
            ImageSize {
                width: 56,
                height: 112
            }
        );
        // 4000 × 3000: 142.86 → 143 → 4004, 107.14 → 107 → 2996; area 11 995 984 fits.
        assert_eq!(
            r(4000, 3000),
            ImageSize {
                width: 4004,
                height: 2996
            }
        );
        // 6000 × 4000 is too large: beta = sqrt(24e6 / 12 845 056) = 1.36690;
        // 6000 / beta / 28 = 156.77 → 4368, 4000 / beta / 28 = 104.51 → 2912.
        assert_eq!(
            r(6000, 4000),
            ImageSize {
                width: 4368,
                height: 2912
            }
        );
        // 20 × 20 is too small: beta = sqrt(3136 / 400) = 2.8 → 56 / 28 = 2 → 56.
        assert_eq!(
            r(20, 20),
            ImageSize {
                width: 56,
                height: 56
            }
        );
    }

    #[test]
    fn pixels_profile_is_the_identity() {
        let p = CoordinateProfile::Pixels;
        assert!(p.is_identity_for(G));
        let g = p
            .parse(&answer("[448,512]", "[400,470,500,560]"), G)
            .unwrap();
        assert_eq!(g.point().x, 448.0);
        assert_eq!(g.bbox().y2, 560.0);
    }

    #[test]
    fn qwen_pixels_on_the_resized_input_by_hand() {
        let p = CoordinateProfile::QwenResized(QwenResize::QWEN2_5_VL);
        // 896 × 896 is sent unresized: identity.
        assert!(p.is_identity_for(G));
        // 640 × 480 is seen as 644 × 476: x × 640 / 644, y × 480 / 476.
        let image = ImageSize {
            width: 640,
            height: 480,
        };
        assert!(!p.is_identity_for(image));
        let g = p
            .parse(&answer("[322,238]", "[0,0,644,476]"), image)
            .unwrap();
        assert!(close(g.point().x, 320.0) && close(g.point().y, 240.0));
        let b = g.bbox();
        assert!(close(b.x2, 640.0) && close(b.y2, 480.0));
        // 161 × 640 / 644 = 160, 119 × 480 / 476 = 120.
        assert_eq!(p.point_to_image([161.0, 119.0], image), [160.0, 120.0]);
    }

    #[test]
    fn norm1000_x_first_by_hand() {
        let p = CoordinateProfile::NORM1000;
        let g = p
            .parse(&answer("[500,250]", "[100,200,300,400]"), G)
            .unwrap();
        // 500 × 896 / 1000 = 448, 250 × 896 / 1000 = 224.
        assert_eq!((g.point().x, g.point().y), (448.0, 224.0));
        let b = g.bbox();
        assert_eq!((b.x1, b.y1, b.x2, b.y2), (89.6, 179.2, 268.8, 358.4));
        assert_eq!(g.relation(), Relation::Front);
    }

    #[test]
    fn norm1000_y_first_by_hand() {
        let p = CoordinateProfile::NORM1000_YX;
        // Gemini: point [y, x], box [ymin, xmin, ymax, xmax].
        let g = p
            .parse(&answer("[250,500]", "[200,100,400,300]"), G)
            .unwrap();
        assert_eq!((g.point().x, g.point().y), (448.0, 224.0));
        let b = g.bbox();
        assert_eq!((b.x1, b.y1, b.x2, b.y2), (89.6, 179.2, 268.8, 358.4));
    }

    #[test]
    fn unit_by_hand() {
        let p = CoordinateProfile::UNIT;
        let g = p
            .parse(&answer("[0.5,0.25]", "[0.25,0.5,0.75,1.0]"), G)
            .unwrap();
        assert_eq!((g.point().x, g.point().y), (448.0, 224.0));
        let b = g.bbox();
        assert_eq!((b.x1, b.y1, b.x2, b.y2), (224.0, 448.0, 672.0, 896.0));
        // A non-square image: 0.5 of 640 × 480.
        let image = ImageSize {
            width: 640,
            height: 480,
        };
        assert_eq!(p.point_to_image([0.5, 0.5], image), [320.0, 240.0]);
    }

    #[test]
    fn validation_happens_after_conversion() {
        // 1001/1000 of 896 = 896.9: within the 2 px clip tolerance, clipped.
        let p = CoordinateProfile::NORM1000;
        let g = p
            .parse(&answer("[1001,500]", "[0,0,1001,1000]"), G)
            .unwrap();
        assert_eq!(g.point().x, 896.0);
        // 1010/1000 of 896 = 904.96: outside by more than 2 px.
        let err = p
            .parse(&answer("[1010,500]", "[0,0,1000,1000]"), G)
            .unwrap_err();
        assert_eq!(err.kind(), "out_of_image");
        // A 1000-scale box 8 units wide is 7.17 px: too small in pixels.
        let err = p
            .parse(&answer("[500,500]", "[500,500,508,600]"), G)
            .unwrap_err();
        assert_eq!(err.kind(), "box_too_small");
    }

    #[test]
    fn the_parser_still_judges_structure() {
        let p = CoordinateProfile::NORM1000;
        let fenced = format!("```json\n{}\n```", answer("[500,250]", "[100,200,300,400]"));
        assert!(p.parse(&fenced, G).is_ok());
        let dup = r#"{"point":[1,2],"point":[3,4],"box":[0,0,500,500],"relation":"front","confidence":0.5}"#;
        assert_eq!(p.parse(dup, G).unwrap_err().kind(), "duplicate_field");
        let prose = format!("Here it is: {}", answer("[500,250]", "[100,200,300,400]"));
        assert_eq!(p.parse(&prose, G).unwrap_err().kind(), "json");
        let trailing = format!("{} thanks", answer("[500,250]", "[100,200,300,400]"));
        assert_eq!(
            p.parse(&trailing, G).unwrap_err().kind(),
            "trailing_content"
        );
        let stringy = r#"{"point":["500","250"],"box":[100,200,300,400],"relation":"front","confidence":0.5}"#;
        assert_eq!(p.parse(stringy, G).unwrap_err().kind(), "wrong_type");
        let short =
            r#"{"point":[500],"box":[100,200,300,400],"relation":"front","confidence":0.5}"#;
        assert_eq!(p.parse(short, G).unwrap_err().kind(), "wrong_type");
        assert_eq!(p.parse("", G).unwrap_err().kind(), "empty");
        // Extra keys survive the rewrite and are ignored by the parser.
        let extra = r#"{"label":"car","point":[500,250],"box":[100,200,300,400],"relation":"near","confidence":0.5}"#;
        assert_eq!(p.parse(extra, G).unwrap().relation(), Relation::Near);
        // A huge number that overflows on conversion stays out of the image.
        let huge = answer("[1e308,1]", "[0,0,500,500]");
        assert_eq!(
            CoordinateProfile::UNIT.parse(&huge, G).unwrap_err().kind(),
            "out_of_image"
        );
    }

    #[test]
    fn repair_errors_speak_the_models_units() {
        let p = CoordinateProfile::NORM1000;
        let err = p
            .parse(&answer("[1200,500]", "[0,0,1000,1000]"), G)
            .unwrap_err();
        let shown = p.error_in_model_units(&err, G);
        match shown {
            GroundingError::OutOfImage { axis, value, limit } => {
                assert_eq!(axis, "point x");
                assert!(close(value, 1200.0));
                assert_eq!(limit, 1000.0);
            }
            other => panic!("{other:?}"),
        }
        let err = p
            .parse(&answer("[500,500]", "[500,500,505,600]"), G)
            .unwrap_err();
        match p.error_in_model_units(&err, G) {
            GroundingError::BoxTooSmall { width, height } => {
                assert!(close(width, 5.0) && close(height, 100.0));
            }
            other => panic!("{other:?}"),
        }
        // Pixels: unchanged.
        let err = GroundingError::MissingField("box");
        assert_eq!(CoordinateProfile::Pixels.error_in_model_units(&err, G), err);
    }

    #[test]
    fn settings_parse_and_resolve() {
        let q = QwenResize::QWEN2_5_VL;
        assert_eq!("auto".parse::<ProfileSetting>(), Ok(ProfileSetting::Auto));
        assert!("pixel".parse::<ProfileSetting>().is_err());
        assert_eq!(
            ProfileSetting::Auto.resolve("gemini-2.0-flash", q),
            CoordinateProfile::NORM1000_YX
        );
        assert_eq!(
            ProfileSetting::Unit.resolve("Qwen/Qwen2.5-VL-7B", q),
            CoordinateProfile::UNIT
        );
        for name in ["pixels", "qwen2.5-vl", "norm1000", "norm1000-yx", "unit"] {
            let setting: ProfileSetting = name.parse().unwrap();
            assert_eq!(setting.resolve("x", q).name(), name);
        }
    }
}

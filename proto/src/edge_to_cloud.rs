//! Edge → cloud: the grounding query.
//!
//! A query is one zenoh `get` on [`crate::keys::grounding`] whose **payload**
//! is the JPEG image, byte for byte, and whose **attachment** is a UTF-8 JSON
//! object of metadata:
//!
//! ```text
//! payload:    FF D8 … FF D9                      the JPEG (≤ 4 MiB)
//! attachment: {"v":1,                            PROTOCOL_VERSION
//!              "uav":"uav-1",                    key id of the asking UAV
//!              "request_id":42,                  unique per UAV, echoed in the reply
//!              "clause":"fly to the front of the red car",
//!              "between":null,                   or ["the tree","the bench"]
//!              "image":{"width":896,"height":896,"encoding":"jpeg"},
//!              "capture_stamp_nanos":1234567890, edge clock, opaque to the cloud
//!              "budget_ms":1500}                 time left for the answer
//! ```
//!
//! The deadline crosses the link as a budget (DESIGN: clocks differ across
//! machines): the cloud sheds work at its receipt time plus `budget_ms`.

use crate::grounding::ImageSize;
use crate::jpeg::jpeg_dimensions;
use crate::keys::KeyId;
use crate::wire::{decode_json, WireError, PROTOCOL_VERSION};

/// Largest metadata attachment accepted.
pub const MAX_ATTACHMENT_BYTES: usize = 8 * 1024;
/// Largest JPEG payload accepted (an 896×896 frame is about 100 KB).
pub const MAX_IMAGE_BYTES: usize = 4 * 1024 * 1024;
/// Longest clause or referent phrase, in bytes.
pub const MAX_PHRASE_BYTES: usize = 512;
/// Largest image side accepted, in pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;
/// Largest deadline budget; a longer one is a bug on the edge.
pub const MAX_BUDGET_MS: u32 = 60_000;

/// The image encoding of the payload. Only JPEG today; the field exists so
/// that adding one is a version bump, not a guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageEncoding {
    /// Baseline or progressive JPEG.
    Jpeg,
}

/// The image description in the metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ImageMeta {
    width: u32,
    height: u32,
    encoding: ImageEncoding,
}

/// The attachment, as it is on the wire.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct QueryMeta {
    v: u32,
    uav: KeyId,
    request_id: u64,
    clause: String,
    between: Option<[String; 2]>,
    image: ImageMeta,
    capture_stamp_nanos: i64,
    budget_ms: u32,
}

/// What the edge fills in to ask for a grounding.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryRequest {
    /// The asking UAV.
    pub uav: KeyId,
    /// Unique per UAV; the reply echoes it.
    pub request_id: u64,
    /// The active clause.
    pub clause: String,
    /// For a `between` clause, the two referent phrases, each grounded once.
    pub between: Option<[String; 2]>,
    /// Capture time of the image on the edge's clock (opaque to the cloud).
    pub capture_stamp_nanos: i64,
    /// Time the cloud may spend, from its receipt of the query.
    pub budget_ms: u32,
}

/// A validated grounding query: the metadata checked and the payload a JPEG
/// whose frame header matches the declared size.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundingQuery {
    meta: QueryMeta,
    jpeg: Vec<u8>,
}

impl GroundingQuery {
    /// Builds a query; the image size is read from the JPEG itself.
    pub fn new(request: QueryRequest, jpeg: Vec<u8>) -> Result<Self, WireError> {
        let (width, height) = jpeg_dimensions(&jpeg)?;
        let meta = QueryMeta {
            v: PROTOCOL_VERSION,
            uav: request.uav,
            request_id: request.request_id,
            clause: request.clause,
            between: request.between,
            image: ImageMeta {
                width,
                height,
                encoding: ImageEncoding::Jpeg,
            },
            capture_stamp_nanos: request.capture_stamp_nanos,
            budget_ms: request.budget_ms,
        };
        validate(&meta, &jpeg)?;
        Ok(GroundingQuery { meta, jpeg })
    }

    /// Encodes to `(payload, attachment)`.
    pub fn encode(&self) -> (&[u8], Vec<u8>) {
        let attachment = serde_json::to_vec(&self.meta)
            .expect("invariant: plain structs with string keys always serialise");
        (&self.jpeg, attachment)
    }

    /// Decodes and validates a query from its payload and attachment.
    pub fn decode(payload: &[u8], attachment: &[u8]) -> Result<Self, WireError> {
        let meta: QueryMeta = decode_json(attachment, "query attachment", MAX_ATTACHMENT_BYTES)?;
        validate(&meta, payload)?;
        Ok(GroundingQuery {
            meta,
            jpeg: payload.to_vec(),
        })
    }

    /// The asking UAV.
    pub fn uav(&self) -> &KeyId {
        &self.meta.uav
    }

    /// The request id.
    pub fn request_id(&self) -> u64 {
        self.meta.request_id
    }

    /// The active clause.
    pub fn clause(&self) -> &str {
        &self.meta.clause
    }

    /// The two referents of a `between` clause.
    pub fn between(&self) -> Option<&[String; 2]> {
        self.meta.between.as_ref()
    }

    /// The JPEG bytes.
    pub fn jpeg(&self) -> &[u8] {
        &self.jpeg
    }

    /// The image size (declared and checked against the JPEG header).
    pub fn image_size(&self) -> ImageSize {
        ImageSize {
            width: self.meta.image.width,
            height: self.meta.image.height,
        }
    }

    /// Capture stamp on the edge's clock.
    pub fn capture_stamp_nanos(&self) -> i64 {
        self.meta.capture_stamp_nanos
    }

    /// The deadline budget in milliseconds.
    pub fn budget_ms(&self) -> u32 {
        self.meta.budget_ms
    }
}

fn validate(meta: &QueryMeta, jpeg: &[u8]) -> Result<(), WireError> {
    check_phrase("clause", &meta.clause)?;
    if let Some(referents) = &meta.between {
        for referent in referents {
            check_phrase("between", referent)?;
        }
    }
    if meta.budget_ms == 0 || meta.budget_ms > MAX_BUDGET_MS {
        return Err(WireError::InvalidField {
            field: "budget_ms",
            detail: format!("{} is outside 1..={MAX_BUDGET_MS}", meta.budget_ms),
        });
    }
    let ImageMeta { width, height, .. } = meta.image;
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE_PX || height > MAX_IMAGE_SIDE_PX {
        return Err(WireError::InvalidField {
            field: "image",
            detail: format!("{width}x{height} is outside 1..={MAX_IMAGE_SIDE_PX} pixels a side"),
        });
    }
    if jpeg.len() > MAX_IMAGE_BYTES {
        return Err(WireError::TooLarge {
            part: "query payload",
            len: jpeg.len(),
            max: MAX_IMAGE_BYTES,
        });
    }
    let actual = jpeg_dimensions(jpeg)?;
    if actual != (width, height) {
        return Err(WireError::InvalidField {
            field: "image",
            detail: format!(
                "declared {width}x{height} but the JPEG is {}x{}",
                actual.0, actual.1
            ),
        });
    }
    Ok(())
}

fn check_phrase(field: &'static str, phrase: &str) -> Result<(), WireError> {
    let detail = if phrase.trim().is_empty() {
        "is empty".to_owned()
    } else if phrase.len() > MAX_PHRASE_BYTES {
        format!(
            "is {} bytes; at most {MAX_PHRASE_BYTES} are allowed",
            phrase.len()
        )
    } else if phrase.chars().any(char::is_control) {
        "contains control characters".to_owned()
    } else {
        return Ok(());
    };
    Err(WireError::InvalidField { field, detail })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jpeg::{header_only_jpeg_for_tests, JpegError};

    fn request() -> QueryRequest {
        QueryRequest {
            uav: KeyId::new("uav-1").unwrap(),
            request_id: 42,
            clause: "fly to the front of the red car".into(),
            between: None,
            capture_stamp_nanos: 1_234_567_890,
            budget_ms: 1500,
        }
    }

    fn query() -> GroundingQuery {
        GroundingQuery::new(request(), header_only_jpeg_for_tests(896, 896)).unwrap()
    }

    fn attachment_with(edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
        let (_, attachment) = query().encode();
        let mut json: serde_json::Value = serde_json::from_slice(&attachment).unwrap();
        edit(&mut json);
        serde_json::to_vec(&json).unwrap()
    }

    fn decode_edited(
        edit: impl FnOnce(&mut serde_json::Value),
    ) -> Result<GroundingQuery, WireError> {
        GroundingQuery::decode(
            &header_only_jpeg_for_tests(896, 896),
            &attachment_with(edit),
        )
    }

    #[test]
    fn round_trip() {
        let q = query();
        let (payload, attachment) = q.encode();
        let back = GroundingQuery::decode(payload, &attachment).unwrap();
        assert_eq!(back, q);
        assert_eq!(back.image_size(), ImageSize::GROUNDING);
        assert_eq!(back.clause(), "fly to the front of the red car");
        assert_eq!(back.budget_ms(), 1500);
    }

    #[test]
    fn between_referents_travel() {
        let mut r = request();
        r.clause = "fly between the tree and the bench".into();
        r.between = Some(["the tree".into(), "the bench".into()]);
        let q = GroundingQuery::new(r, header_only_jpeg_for_tests(896, 896)).unwrap();
        let (payload, attachment) = q.encode();
        let back = GroundingQuery::decode(payload, &attachment).unwrap();
        assert_eq!(back.between().unwrap()[1], "the bench");
    }

    #[test]
    fn other_versions_are_refused_as_such() {
        let err = decode_edited(|j| j["v"] = 2.into()).unwrap_err();
        assert_eq!(err, WireError::UnsupportedVersion { got: 2 });
        // Even when the rest of the message is of another shape.
        let err = GroundingQuery::decode(&[], br#"{"v":7,"whatever":true}"#).unwrap_err();
        assert_eq!(err, WireError::UnsupportedVersion { got: 7 });
    }

    #[test]
    fn malformed_metadata_is_refused() {
        for bad in [
            &b""[..],
            b"not json",
            b"{\"v\":1}",
            b"[1]",
            b"{\"v\":\"1\"}",
        ] {
            let err =
                GroundingQuery::decode(&header_only_jpeg_for_tests(896, 896), bad).unwrap_err();
            assert!(matches!(err, WireError::Malformed { .. }), "{err:?}");
        }
        let err = decode_edited(|j| j["extra"] = true.into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let err = decode_edited(|j| j["request_id"] = "42".into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let mut trailing = query().encode().1;
        trailing.extend_from_slice(b" {}");
        let err =
            GroundingQuery::decode(&header_only_jpeg_for_tests(896, 896), &trailing).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let err = GroundingQuery::decode(&[], &vec![b' '; MAX_ATTACHMENT_BYTES + 1]).unwrap_err();
        assert!(matches!(err, WireError::TooLarge { .. }));
    }

    #[test]
    fn bad_field_values_are_refused() {
        let err = decode_edited(|j| j["clause"] = "  ".into()).unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField {
                field: "clause",
                ..
            }
        ));
        let err = decode_edited(|j| j["clause"] = "x".repeat(513).into()).unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField {
                field: "clause",
                ..
            }
        ));
        let err = decode_edited(|j| j["between"] = serde_json::json!(["tree", ""])).unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField {
                field: "between",
                ..
            }
        ));
        let err = decode_edited(|j| j["budget_ms"] = 0.into()).unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField {
                field: "budget_ms",
                ..
            }
        ));
        let err = decode_edited(|j| j["uav"] = "a/b".into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
        let err = decode_edited(|j| j["image"]["encoding"] = "png".into()).unwrap_err();
        assert!(matches!(err, WireError::Malformed { .. }));
    }

    #[test]
    fn payload_must_be_a_jpeg_of_the_declared_size() {
        let (_, attachment) = query().encode();
        let err = GroundingQuery::decode(b"\x89PNG....", &attachment).unwrap_err();
        assert_eq!(err, WireError::Image(JpegError::NotJpeg));
        let err =
            GroundingQuery::decode(&header_only_jpeg_for_tests(640, 480), &attachment).unwrap_err();
        assert!(matches!(
            err,
            WireError::InvalidField { field: "image", .. }
        ));
        let mut huge = header_only_jpeg_for_tests(896, 896);
        huge.resize(MAX_IMAGE_BYTES + 1, 0);
        let err = GroundingQuery::decode(&huge, &attachment).unwrap_err();
        assert!(matches!(err, WireError::TooLarge { .. }));
    }
}

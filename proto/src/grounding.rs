//! The validated grounding: what the MLLM says about one image, in
//! grounding-image pixels. A [`Grounding`] can only be built through
//! [`Grounding::new`] (or the parser that calls it), so holding one means every
//! rule of the contract has been checked.

use crate::relation::Relation;
use crate::GroundingError;

/// Side of the square grounding image every semantic update uses (paper,
/// appendix *Fixed constants*: 896×896).
pub const GROUNDING_IMAGE_SIDE_PX: u32 = 896;

/// Coordinates outside the image by at most this much are clipped to the
/// border; larger violations reject the update (appendix *Prompt Design*).
pub const CLIP_TOLERANCE_PX: f64 = 2.0;

/// Minimum box width and height after clipping (appendix *Prompt Design*).
pub const MIN_BOX_SIDE_PX: f64 = 8.0;

/// Size of an image in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSize {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl ImageSize {
    /// The 896×896 grounding image.
    pub const GROUNDING: ImageSize = ImageSize {
        width: GROUNDING_IMAGE_SIDE_PX,
        height: GROUNDING_IMAGE_SIDE_PX,
    };
}

/// A point in image pixels. The image spans `[0, width] × [0, height]`
/// (pixel edges, so a box may end on the last edge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelPoint {
    /// Column, growing to the right.
    pub x: f64,
    /// Row, growing downwards.
    pub y: f64,
}

/// An axis-aligned box in image pixels with `x1 < x2` and `y1 < y2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelBox {
    /// Left edge.
    pub x1: f64,
    /// Top edge.
    pub y1: f64,
    /// Right edge.
    pub x2: f64,
    /// Bottom edge.
    pub y2: f64,
}

impl PixelBox {
    /// Width in pixels.
    pub fn width(&self) -> f64 {
        self.x2 - self.x1
    }

    /// Height in pixels.
    pub fn height(&self) -> f64 {
        self.y2 - self.y1
    }

    /// The box centre (the paper's p̃, used for back-projection).
    pub fn center(&self) -> PixelPoint {
        PixelPoint {
            x: 0.5 * (self.x1 + self.x2),
            y: 0.5 * (self.y1 + self.y2),
        }
    }

    /// Intersection over union with another box (0 when disjoint).
    pub fn iou(&self, other: &PixelBox) -> f64 {
        let w = (self.x2.min(other.x2) - self.x1.max(other.x1)).max(0.0);
        let h = (self.y2.min(other.y2) - self.y1.max(other.y1)).max(0.0);
        let intersection = w * h;
        let union = self.width() * self.height() + other.width() * other.height() - intersection;
        if union > 0.0 {
            intersection / union
        } else {
            0.0
        }
    }
}

/// One validated answer of the grounding contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grounding {
    point: PixelPoint,
    bbox: PixelBox,
    relation: Relation,
    confidence: f64,
}

/// Which coordinate a bounds error is about, for messages the model can act on.
const POINT_AXES: [&str; 2] = ["point x", "point y"];
const BOX_AXES: [&str; 4] = ["box x1", "box y1", "box x2", "box y2"];

impl Grounding {
    /// Validates raw numbers against the contract for an image of `image`
    /// size: finite values, coordinates inside the image (clipping violations
    /// up to [`CLIP_TOLERANCE_PX`]), `x1 < x2`, `y1 < y2`, sides of at least
    /// [`MIN_BOX_SIDE_PX`] after clipping, and confidence in `[0, 1]`.
    pub fn new(
        point: [f64; 2],
        bbox: [f64; 4],
        relation: Relation,
        confidence: f64,
        image: ImageSize,
    ) -> Result<Self, GroundingError> {
        let limits = [f64::from(image.width), f64::from(image.height)];
        let mut clipped_point = [0.0; 2];
        for (axis, value) in point.into_iter().enumerate() {
            clipped_point[axis] = clip_coordinate(POINT_AXES[axis], value, limits[axis])?;
        }
        let mut clipped_box = [0.0; 4];
        for (axis, value) in bbox.into_iter().enumerate() {
            clipped_box[axis] = clip_coordinate(BOX_AXES[axis], value, limits[axis % 2])?;
        }
        let [x1, y1, x2, y2] = clipped_box;
        // Swapped corners get their own message; equal corners are a
        // zero-size box and fall to the size rule below.
        if x1 > x2 || y1 > y2 {
            return Err(GroundingError::InvertedBox { x1, y1, x2, y2 });
        }
        let (width, height) = (x2 - x1, y2 - y1);
        if width < MIN_BOX_SIDE_PX || height < MIN_BOX_SIDE_PX {
            return Err(GroundingError::BoxTooSmall { width, height });
        }
        if !confidence.is_finite() {
            return Err(GroundingError::NonFinite {
                field: "confidence",
            });
        }
        if !(0.0..=1.0).contains(&confidence) {
            return Err(GroundingError::ConfidenceOutOfRange { value: confidence });
        }
        Ok(Grounding {
            point: PixelPoint {
                x: clipped_point[0],
                y: clipped_point[1],
            },
            bbox: PixelBox { x1, y1, x2, y2 },
            relation,
            confidence,
        })
    }

    /// The representative pixel of the target.
    pub fn point(&self) -> PixelPoint {
        self.point
    }

    /// The box enclosing the target.
    pub fn bbox(&self) -> PixelBox {
        self.bbox
    }

    /// The dominant navigational relation.
    pub fn relation(&self) -> Relation {
        self.relation
    }

    /// The model-reported confidence, in `[0, 1]`.
    pub fn confidence(&self) -> f64 {
        self.confidence
    }

    /// The contract's JSON object for this grounding (what a model should have
    /// written; also the wire form inside a reply).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "point": [self.point.x, self.point.y],
            "box": [self.bbox.x1, self.bbox.y1, self.bbox.x2, self.bbox.y2],
            "relation": self.relation.as_str(),
            "confidence": self.confidence,
        })
    }
}

/// Clips a coordinate that is outside `[0, limit]` by at most
/// [`CLIP_TOLERANCE_PX`]; refuses non-finite values and larger violations.
fn clip_coordinate(axis: &'static str, value: f64, limit: f64) -> Result<f64, GroundingError> {
    if !value.is_finite() {
        return Err(GroundingError::NonFinite { field: axis });
    }
    if value < -CLIP_TOLERANCE_PX || value > limit + CLIP_TOLERANCE_PX {
        return Err(GroundingError::OutOfImage { axis, value, limit });
    }
    Ok(value.clamp(0.0, limit))
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMAGE: ImageSize = ImageSize::GROUNDING;

    fn build(
        point: [f64; 2],
        bbox: [f64; 4],
        confidence: f64,
    ) -> Result<Grounding, GroundingError> {
        Grounding::new(point, bbox, Relation::Front, confidence, IMAGE)
    }

    #[test]
    fn valid_grounding_keeps_its_values() {
        let g = build([450.0, 500.0], [400.0, 420.0, 520.0, 610.0], 0.82).unwrap();
        assert_eq!(g.point(), PixelPoint { x: 450.0, y: 500.0 });
        assert_eq!(g.bbox().width(), 120.0);
        assert_eq!(g.bbox().height(), 190.0);
        assert_eq!(g.bbox().center(), PixelPoint { x: 460.0, y: 515.0 });
        assert_eq!(g.relation(), Relation::Front);
        assert_eq!(g.confidence(), 0.82);
    }

    #[test]
    fn up_to_two_pixels_outside_is_clipped() {
        let g = build([-2.0, 898.0], [-2.0, -1.5, 897.0, 898.0], 0.5).unwrap();
        assert_eq!(g.point(), PixelPoint { x: 0.0, y: 896.0 });
        assert_eq!(
            g.bbox(),
            PixelBox {
                x1: 0.0,
                y1: 0.0,
                x2: 896.0,
                y2: 896.0
            }
        );
    }

    #[test]
    fn more_than_two_pixels_outside_is_rejected() {
        let err = build([-2.01, 10.0], [0.0, 0.0, 100.0, 100.0], 0.5).unwrap_err();
        assert!(matches!(
            err,
            GroundingError::OutOfImage {
                axis: "point x",
                ..
            }
        ));
        let err = build([10.0, 10.0], [0.0, 0.0, 100.0, 898.5], 0.5).unwrap_err();
        assert!(matches!(
            err,
            GroundingError::OutOfImage { axis: "box y2", .. }
        ));
    }

    #[test]
    fn box_sides_must_be_at_least_eight_pixels_after_clipping() {
        assert!(build([5.0, 5.0], [0.0, 0.0, 8.0, 8.0], 0.5).is_ok());
        let err = build([5.0, 5.0], [0.0, 0.0, 7.9, 50.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::BoxTooSmall { .. }));
        // 9 px wide before clipping, 7 px after.
        let err = build([1.0, 5.0], [-2.0, 0.0, 7.0, 50.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::BoxTooSmall { width, .. } if width == 7.0));
    }

    #[test]
    fn swapped_and_zero_size_corners_are_rejected() {
        let err = build([5.0, 5.0], [100.0, 0.0, 20.0, 50.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::InvertedBox { .. }));
        let err = build([5.0, 5.0], [0.0, 60.0, 50.0, 10.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::InvertedBox { .. }));
        let err = build([5.0, 5.0], [30.0, 30.0, 30.0, 30.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::BoxTooSmall { .. }));
    }

    #[test]
    fn confidence_must_be_finite_and_in_unit_interval() {
        assert!(build([5.0, 5.0], [0.0, 0.0, 50.0, 50.0], 0.0).is_ok());
        assert!(build([5.0, 5.0], [0.0, 0.0, 50.0, 50.0], 1.0).is_ok());
        for bad in [-0.01, 1.01, 85.0] {
            let err = build([5.0, 5.0], [0.0, 0.0, 50.0, 50.0], bad).unwrap_err();
            assert!(matches!(err, GroundingError::ConfidenceOutOfRange { .. }));
        }
        let err = build([5.0, 5.0], [0.0, 0.0, 50.0, 50.0], f64::NAN).unwrap_err();
        assert!(matches!(
            err,
            GroundingError::NonFinite {
                field: "confidence"
            }
        ));
    }

    #[test]
    fn non_finite_coordinates_are_rejected() {
        let err = build([f64::INFINITY, 5.0], [0.0, 0.0, 50.0, 50.0], 0.5).unwrap_err();
        assert!(matches!(
            err,
            GroundingError::NonFinite { field: "point x" }
        ));
        let err = build([5.0, 5.0], [0.0, f64::NAN, 50.0, 50.0], 0.5).unwrap_err();
        assert!(matches!(err, GroundingError::NonFinite { field: "box y1" }));
    }

    #[test]
    fn iou_of_boxes() {
        let a = PixelBox {
            x1: 0.0,
            y1: 0.0,
            x2: 10.0,
            y2: 10.0,
        };
        let b = PixelBox {
            x1: 5.0,
            y1: 0.0,
            x2: 15.0,
            y2: 10.0,
        };
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-12);
        assert_eq!(a.iou(&a), 1.0);
        let far = PixelBox {
            x1: 100.0,
            y1: 100.0,
            x2: 110.0,
            y2: 110.0,
        };
        assert_eq!(a.iou(&far), 0.0);
    }
}

//! Uncertainty-aware 3D goal lifting (paper, *Uncertainty-aware 3D Goal
//! Lifting*): ROI depth aggregation around the grounded point, the
//! reliability gate, back-projection with the pose **of capture time**, and
//! the semantic-geometric confidence `w = c·exp(−σ²/τσ²)`.

use fly0_proto::{Grounding, PixelBox, PixelPoint};
use nalgebra::Vector3;
use thiserror::Error;

use crate::camera::{CameraError, GroundingFraming, Intrinsics};
use crate::geometry::Pose;
use crate::time::Nanos;

/// Lifting constants (paper appendix *Fixed constants*).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiftConfig {
    /// Patch side as a fraction of the shorter box side.
    pub patch_fraction: f64,
    /// Lower clip of the patch side before rounding to odd, grounding px.
    pub patch_min_px: f64,
    /// Upper clip of the patch side before rounding to odd, grounding px.
    pub patch_max_px: f64,
    /// Valid depths are strictly above this (d_min).
    pub depth_min_m: f64,
    /// Valid depths are strictly below this (d_max).
    pub depth_max_m: f64,
    /// τ_occ: minimum valid-depth ratio η.
    pub min_valid_ratio: f64,
    /// τ_var: maximum trimmed depth variance, m².
    pub max_depth_variance_m2: f64,
    /// Fraction of valid depths trimmed at each end before the variance.
    pub trim_fraction: f64,
    /// τ_σ: converts depth variance into semantic-geometric confidence, m.
    pub tau_sigma_m: f64,
    /// Minimum model-reported confidence c.
    pub min_confidence: f64,
    /// Minimum semantic-geometric confidence w.
    pub min_weight: f64,
}

impl Default for LiftConfig {
    fn default() -> Self {
        LiftConfig {
            patch_fraction: 0.35,
            patch_min_px: 21.0,
            patch_max_px: 96.0,
            depth_min_m: 0.8,
            depth_max_m: 35.0,
            min_valid_ratio: 0.35,
            max_depth_variance_m2: 2.25,
            trim_fraction: 0.10,
            tau_sigma_m: 1.5,
            min_confidence: 0.35,
            min_weight: 0.25,
        }
    }
}

impl LiftConfig {
    /// The adaptive odd patch side `s = 2⌊clip(0.35·min(w,h), 21, 96)/2⌋ + 1`
    /// in grounding pixels, for a box of `width × height` grounding pixels.
    pub fn patch_side_px(&self, width: f64, height: f64) -> u32 {
        let clipped =
            (self.patch_fraction * width.min(height)).clamp(self.patch_min_px, self.patch_max_px);
        2 * (clipped / 2.0).floor() as u32 + 1
    }
}

/// A depth image aligned with the camera image: z-depth in metres, row-major.
/// Invalid samples (no return, sky) may be NaN, infinite, zero or negative:
/// the lifting treats anything outside `(d_min, d_max)` as missing.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    width: u32,
    height: u32,
    depth_m: Vec<f32>,
}

impl DepthFrame {
    /// Wraps a buffer, refusing one whose length does not match the size.
    pub fn new(width: u32, height: u32, depth_m: Vec<f32>) -> Result<Self, CameraError> {
        let expected = width as usize * height as usize;
        if depth_m.len() != expected || expected == 0 {
            return Err(CameraError::BufferSize {
                len: depth_m.len(),
                expected,
                width,
                height,
            });
        }
        Ok(DepthFrame {
            width,
            height,
            depth_m,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The samples, row-major.
    pub fn samples(&self) -> &[f32] {
        &self.depth_m
    }
}

/// An integer pixel rectangle `[x0, x1) × [y0, y1)` of the depth image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl PixelRect {
    /// Number of pixels.
    pub fn area(&self) -> usize {
        (self.x1.saturating_sub(self.x0) as usize) * (self.y1.saturating_sub(self.y0) as usize)
    }
}

/// Depth statistics over the support region Ω.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiStats {
    /// |Ω|: pixels in the region.
    pub total: usize,
    /// |D|: pixels with a valid depth.
    pub valid: usize,
    /// η = |D| / |Ω|.
    pub valid_ratio: f64,
    /// Median of the valid depths (element ⌊n/2⌋ of the sorted set, to the
    /// histogram's bin: 2^-13 of the depth), m.
    pub median_m: f64,
    /// Population variance after trimming ⌊0.1·n⌋ samples at each end, m².
    pub variance_m2: f64,
}

/// Depth bins are runs of `2^BIN_SHIFT` consecutive `f32` values. Positive
/// finite floats order like their bit patterns, so a bin is an integer shift
/// of the bits: no float-to-int conversion in the hot loop (it costs more
/// than the rest of the loop on x86-64). A bin spans 2^-13 of its value,
/// i.e. 0.5 mm at 5 m, 1 mm at 10 m and 4 mm at 35 m — far finer than the
/// ZED 2i's depth noise at those ranges, so it never changes a decision,
/// while one counting pass replaces three selections.
const BIN_SHIFT: u32 = 10;

/// Reusable histogram for [`roi_statistics`], so the semantic loop does not
/// allocate. Between calls every bin is zero.
#[derive(Debug, Clone, Default)]
pub struct RoiScratch {
    counts: Vec<u32>,
}

impl RoiScratch {
    /// An empty buffer; it grows to the depth range on first use.
    pub fn new() -> Self {
        RoiScratch::default()
    }
}

/// Aggregates the depths of `rect`: valid ratio, median and the variance
/// after trimming, from a histogram built in one pass. Returns `None` when
/// no depth is valid. Pixels of `rect` outside the frame count as missing
/// depth (they lower η); an empty or inverted `rect` has no valid depth.
pub fn roi_statistics(
    depth: &DepthFrame,
    rect: PixelRect,
    config: &LiftConfig,
    scratch: &mut RoiScratch,
) -> Option<RoiStats> {
    // Valid depths d satisfy lo < d < hi; as bits, lo_bits < b < hi_bits.
    // Negative values, NaN and infinities all fall outside that range.
    let lo_bits = (config.depth_min_m as f32).to_bits();
    let hi_bits = (config.depth_max_m as f32).to_bits();
    let span = hi_bits.saturating_sub(lo_bits).saturating_sub(1);
    let counts = &mut scratch.counts;
    let bins = (span >> BIN_SHIFT) as usize + 2;
    if counts.len() < bins {
        counts.resize(bins, 0);
    }
    let x1 = rect.x1.min(depth.width) as usize;
    let x0 = (rect.x0.min(depth.width) as usize).min(x1);
    let (mut scanned, mut min_bin, mut max_bin) = (0usize, u32::MAX, 0u32);
    for row in rect.y0..rect.y1.min(depth.height) {
        let start = row as usize * depth.width as usize;
        for &d in &depth.depth_m[start + x0..start + x1] {
            let bits = d.to_bits();
            let valid = bits.wrapping_sub(lo_bits + 1) < span;
            // Bin 0 collects the invalid samples; valid bins start at 1.
            let bin = if valid {
                ((bits - lo_bits - 1) >> BIN_SHIFT) + 1
            } else {
                0
            };
            counts[bin as usize] += 1;
            max_bin = max_bin.max(bin);
            min_bin = min_bin.min(if valid { bin } else { u32::MAX });
        }
        scanned += x1.saturating_sub(x0);
    }
    let invalid = std::mem::take(&mut counts[0]) as usize;
    let valid = scanned - invalid;
    if valid == 0 {
        return None;
    }
    let used = &mut counts[min_bin as usize..=max_bin as usize];
    let depth_of = |i: usize| {
        let bin = min_bin as usize + i - 1;
        let centre = lo_bits + 1 + ((bin as u32) << BIN_SHIFT) + (1 << (BIN_SHIFT - 1));
        f64::from(f32::from_bits(centre))
    };
    let (median_m, variance_m2) = histogram_stats(used, depth_of, valid, config.trim_fraction);
    used.fill(0);
    let total = rect.area();
    Some(RoiStats {
        total,
        valid,
        valid_ratio: valid as f64 / total as f64,
        median_m,
        variance_m2,
    })
}

/// Median (rank ⌊n/2⌋) and the population variance of ranks
/// `[⌊t·n⌋, n − ⌊t·n⌋)` of a histogram whose bin `i` holds depth `depth_of(i)`.
fn histogram_stats(
    counts: &[u32],
    depth_of: impl Fn(usize) -> f64,
    n: usize,
    trim_fraction: f64,
) -> (f64, f64) {
    let trim = (trim_fraction * n as f64).floor() as usize;
    let (keep_lo, keep_hi) = if 2 * trim >= n {
        (0, n)
    } else {
        (trim, n - trim)
    };
    let (mut rank, mut median, mut sum, mut kept) = (0usize, None, 0.0f64, 0usize);
    for (i, &count) in counts.iter().enumerate() {
        let count = count as usize;
        if count == 0 {
            continue;
        }
        if median.is_none() && rank + count > n / 2 {
            median = Some(depth_of(i));
        }
        let in_keep = (rank + count)
            .min(keep_hi)
            .saturating_sub(rank.max(keep_lo));
        sum += in_keep as f64 * depth_of(i);
        kept += in_keep;
        rank += count;
    }
    let mean = sum / kept as f64;
    let (mut rank, mut squares) = (0usize, 0.0f64);
    for (i, &count) in counts.iter().enumerate() {
        let count = count as usize;
        let in_keep = (rank + count)
            .min(keep_hi)
            .saturating_sub(rank.max(keep_lo));
        squares += in_keep as f64 * (depth_of(i) - mean).powi(2);
        rank += count;
    }
    (median.unwrap_or(mean), squares / kept as f64)
}

/// Everything the lifting needs from the moment the image was captured.
#[derive(Debug, Clone, Copy)]
pub struct Capture<'a> {
    /// Aligned depth at capture time.
    pub depth: &'a DepthFrame,
    /// Intrinsics of the camera (and aligned depth) image.
    pub intrinsics: Intrinsics,
    /// How the camera image was fitted into the grounding image.
    pub framing: GroundingFraming,
    /// Camera-to-body extrinsic `T_IC`.
    pub body_from_camera: Pose,
    /// Body pose in the world **at capture time** `T_t`.
    pub world_from_body: Pose,
    /// Capture time.
    pub stamp: Nanos,
}

/// Why a grounding could not be lifted. Each is counted and recorded.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LiftRejection {
    /// c below the minimum model confidence (checked before lifting).
    #[error("model confidence {confidence:.3} is below {min}")]
    LowConfidence {
        /// c.
        confidence: f64,
        /// The threshold.
        min: f64,
    },
    /// The depth frame, intrinsics or framing disagree on the image size.
    #[error("capture mismatch: {0}")]
    CaptureMismatch(String),
    /// The grounded point lies so far outside its box that the patch and
    /// the box do not intersect.
    #[error("the grounded point's patch does not intersect its box")]
    EmptySupport,
    /// The support region lies outside the camera image (letterbox padding).
    #[error("the grounded region lies outside the camera image")]
    OutsideCamera,
    /// η below τ_occ: missing depth, sky or occlusion dominates. Unreliable:
    /// re-grounding is requested.
    #[error("valid depth ratio {ratio:.3} is below {min}")]
    InvalidDepthRatio {
        /// η.
        ratio: f64,
        /// τ_occ.
        min: f64,
    },
    /// σ² above τ_var: a depth discontinuity. Unreliable: re-grounding is requested.
    #[error("depth variance {variance_m2:.3} m² is above {max} m²")]
    DepthVariance {
        /// σ², m².
        variance_m2: f64,
        /// τ_var.
        max: f64,
    },
    /// w below the minimum semantic-geometric confidence.
    #[error("semantic-geometric confidence {weight:.3} is below {min}")]
    LowWeight {
        /// w.
        weight: f64,
        /// The threshold.
        min: f64,
    },
}

impl LiftRejection {
    /// Whether the paper marks this update *unreliable* and asks for a new grounding.
    pub fn requests_regrounding(&self) -> bool {
        matches!(
            self,
            LiftRejection::InvalidDepthRatio { .. } | LiftRejection::DepthVariance { .. }
        )
    }
}

/// A lifted object-centric target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lifted {
    /// g_obj in the world frame.
    pub object_world: Vector3<f64>,
    /// The camera centre in the world at capture time.
    pub camera_world: Vector3<f64>,
    /// Depth statistics of the support region.
    pub stats: RoiStats,
    /// The patch side used, grounding px.
    pub patch_side_px: u32,
    /// Half the box's width at the median depth, m: how far the grounded
    /// region reaches to either side of g_obj (for `left` / `right`).
    pub half_width_m: f64,
    /// Model-reported confidence c.
    pub confidence: f64,
    /// Semantic-geometric confidence w.
    pub weight: f64,
}

/// Lifts a grounding with the depth and pose of its capture.
pub fn lift(
    grounding: &Grounding,
    capture: &Capture<'_>,
    config: &LiftConfig,
    scratch: &mut RoiScratch,
) -> Result<Lifted, LiftRejection> {
    let confidence = grounding.confidence();
    if confidence < config.min_confidence {
        return Err(LiftRejection::LowConfidence {
            confidence,
            min: config.min_confidence,
        });
    }
    check_capture(capture)?;
    let bbox = grounding.bbox();
    let patch_side_px = config.patch_side_px(bbox.width(), bbox.height());
    let region = support_region(grounding.point(), bbox, patch_side_px);
    if region.x1 >= region.x2 || region.y1 >= region.y2 {
        return Err(LiftRejection::EmptySupport);
    }
    let rect = depth_rect(&capture.framing, region).ok_or(LiftRejection::OutsideCamera)?;
    let stats = roi_statistics(capture.depth, rect, config, scratch).ok_or(
        LiftRejection::InvalidDepthRatio {
            ratio: 0.0,
            min: config.min_valid_ratio,
        },
    )?;
    if stats.valid_ratio < config.min_valid_ratio {
        return Err(LiftRejection::InvalidDepthRatio {
            ratio: stats.valid_ratio,
            min: config.min_valid_ratio,
        });
    }
    if stats.variance_m2 > config.max_depth_variance_m2 {
        return Err(LiftRejection::DepthVariance {
            variance_m2: stats.variance_m2,
            max: config.max_depth_variance_m2,
        });
    }
    let weight = confidence * (-stats.variance_m2 / config.tau_sigma_m.powi(2)).exp();
    if weight < config.min_weight {
        return Err(LiftRejection::LowWeight {
            weight,
            min: config.min_weight,
        });
    }
    let centre = capture.framing.to_camera(bbox.center());
    let in_camera = capture
        .intrinsics
        .back_project(centre.x, centre.y, stats.median_m);
    let world_from_camera = capture.world_from_body.compose(&capture.body_from_camera);
    let side = |x: f64| {
        let p = capture.framing.to_camera(PixelPoint {
            x,
            y: bbox.center().y,
        });
        capture.intrinsics.back_project(p.x, p.y, stats.median_m)
    };
    Ok(Lifted {
        object_world: world_from_camera.transform_point(in_camera),
        camera_world: world_from_camera.translation(),
        stats,
        patch_side_px,
        half_width_m: 0.5 * side(bbox.x1).metric_distance(&side(bbox.x2)),
        confidence,
        weight,
    })
}

fn check_capture(capture: &Capture<'_>) -> Result<(), LiftRejection> {
    let k = capture.intrinsics;
    k.validate()
        .map_err(|e| LiftRejection::CaptureMismatch(e.to_string()))?;
    let depth = (capture.depth.width, capture.depth.height);
    if depth != (k.width, k.height) {
        return Err(LiftRejection::CaptureMismatch(format!(
            "depth frame is {}x{} but the intrinsics are for {}x{}",
            depth.0, depth.1, k.width, k.height
        )));
    }
    if capture.framing.camera_size() != k.size() {
        return Err(LiftRejection::CaptureMismatch(format!(
            "framing is for a {}x{} camera but the intrinsics are for {}x{}",
            capture.framing.camera_size().width,
            capture.framing.camera_size().height,
            k.width,
            k.height
        )));
    }
    Ok(())
}

/// Ω: the square patch of side `s` centred on the point, intersected with
/// the box, in grounding pixels (continuous coordinates).
fn support_region(point: PixelPoint, bbox: PixelBox, side_px: u32) -> PixelBox {
    let half = f64::from(side_px) / 2.0;
    PixelBox {
        x1: (point.x - half).max(bbox.x1),
        y1: (point.y - half).max(bbox.y1),
        x2: (point.x + half).min(bbox.x2),
        y2: (point.y + half).min(bbox.y2),
    }
}

/// The depth pixels the lifting of a grounding with box `bbox` can read: its
/// support region lies inside the box, so no pixel outside this rectangle is
/// read. The replay records exactly these.
pub fn depth_pixels_of_box(framing: &GroundingFraming, bbox: PixelBox) -> Option<PixelRect> {
    depth_rect(framing, bbox)
}

/// The depth pixels whose centres lie in a grounding-pixel region, clipped
/// to the image; `None` when none does (the region is empty or off-image).
fn depth_rect(framing: &GroundingFraming, region: PixelBox) -> Option<PixelRect> {
    let a = framing.to_camera(PixelPoint {
        x: region.x1,
        y: region.y1,
    });
    let b = framing.to_camera(PixelPoint {
        x: region.x2,
        y: region.y2,
    });
    let size = framing.camera_size();
    // Pixel i has its centre at i + 0.5: it is inside when a ≤ i + 0.5 < b.
    let first = |lo: f64| (lo - 0.5).ceil().max(0.0);
    let end = |hi: f64, limit: u32| (hi - 0.5).ceil().clamp(0.0, f64::from(limit));
    let rect = PixelRect {
        x0: first(a.x) as u32,
        y0: first(a.y) as u32,
        x1: end(b.x, size.width) as u32,
        y1: end(b.y, size.height) as u32,
    };
    (rect.x0 < rect.x1 && rect.y0 < rect.y1).then_some(rect)
}

#[cfg(test)]
mod tests;

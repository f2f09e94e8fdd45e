//! The camera model and the grounding-image framing.
//!
//! Every semantic update is grounded on a square 896×896 image. A camera frame
//! of any size is fitted into it by **letterboxing**: scaled uniformly so that
//! its longer side spans 896 px and centred, the rest filled with mid grey.
//! Letterboxing keeps the camera's whole field of view (a centre crop would
//! hide objects at the sides of a 16:9 frame from the model) at the cost of
//! unused rows; the map is a uniform scale plus an offset, so it is exactly
//! invertible. Grounding pixels that fall in the padding map outside the
//! camera image and are rejected by the lifting step.
//!
//! Depth is aligned with the RGB image (same size, same intrinsics), as the
//! ZED 2i's aligned depth and the simulator's camera provide.

use fly0_proto::{ImageSize, PixelPoint};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::geometry::Pose;

/// Why intrinsics or a frame are unusable.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// Focal lengths must be positive and finite, the principal point finite.
    #[error("invalid intrinsics: {0}")]
    InvalidIntrinsics(&'static str),
    /// The image has a zero side.
    #[error("image size {width}x{height} has a zero side")]
    EmptyImage {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// A buffer whose length does not match its declared size.
    #[error("buffer has {len} elements, expected {expected} for {width}x{height}")]
    BufferSize {
        /// Elements received.
        len: usize,
        /// Elements expected.
        expected: usize,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
    },
}

/// Pinhole intrinsics of a camera image (pixels; pixel centres at `+0.5`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Checks the values once so the lifting code can trust them.
    pub fn validate(&self) -> Result<(), CameraError> {
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(CameraError::InvalidIntrinsics(
                "focal lengths must be positive",
            ));
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(CameraError::InvalidIntrinsics(
                "principal point must be finite",
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::EmptyImage {
                width: self.width,
                height: self.height,
            });
        }
        Ok(())
    }

    /// The image size.
    pub fn size(&self) -> ImageSize {
        ImageSize {
            width: self.width,
            height: self.height,
        }
    }

    /// The camera-frame point at z-depth `depth_m` seen at pixel `(u, v)`:
    /// `d · K⁻¹ [u, v, 1]ᵀ` (camera optical frame: x right, y down, z forward).
    pub fn back_project(&self, u: f64, v: f64, depth_m: f64) -> Vector3<f64> {
        Vector3::new(
            (u - self.cx) / self.fx * depth_m,
            (v - self.cy) / self.fy * depth_m,
            depth_m,
        )
    }

    /// The pixel where a camera-frame point projects, if it is in front of the camera.
    pub fn project(&self, point_in_camera: Vector3<f64>) -> Option<PixelPoint> {
        (point_in_camera.z > 0.0).then(|| PixelPoint {
            x: self.fx * point_in_camera.x / point_in_camera.z + self.cx,
            y: self.fy * point_in_camera.y / point_in_camera.z + self.cy,
        })
    }
}

/// The camera-to-body extrinsic `body_from_camera` of a camera looking
/// straight ahead: optical z along body x (forward), optical x along body −y
/// (right), optical y along body −z (down), its centre at `translation_in_body`.
pub fn forward_camera_mount(
    translation_in_body: Vector3<f64>,
) -> Result<Pose, crate::geometry::PoseError> {
    let body_from_optical = Matrix3::from_columns(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    let rotation =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(body_from_optical));
    Pose::new(translation_in_body, rotation)
}

/// The letterbox map between a camera image and the square grounding image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundingFraming {
    camera: ImageSize,
    grounding: ImageSize,
    /// Grounding pixels per camera pixel.
    scale: f64,
    /// Grounding-image position of the camera image's top-left corner.
    offset_x: f64,
    offset_y: f64,
}

impl GroundingFraming {
    /// The framing of a `camera`-sized frame into the 896×896 grounding image.
    pub fn new(camera: ImageSize) -> Result<Self, CameraError> {
        Self::with_grounding_size(camera, ImageSize::GROUNDING)
    }

    /// The framing into a grounding image of another size (tests, other models).
    pub fn with_grounding_size(
        camera: ImageSize,
        grounding: ImageSize,
    ) -> Result<Self, CameraError> {
        for size in [camera, grounding] {
            if size.width == 0 || size.height == 0 {
                return Err(CameraError::EmptyImage {
                    width: size.width,
                    height: size.height,
                });
            }
        }
        let scale = (f64::from(grounding.width) / f64::from(camera.width))
            .min(f64::from(grounding.height) / f64::from(camera.height));
        Ok(GroundingFraming {
            camera,
            grounding,
            scale,
            offset_x: 0.5 * (f64::from(grounding.width) - scale * f64::from(camera.width)),
            offset_y: 0.5 * (f64::from(grounding.height) - scale * f64::from(camera.height)),
        })
    }

    /// The camera image size.
    pub fn camera_size(&self) -> ImageSize {
        self.camera
    }

    /// The grounding image size.
    pub fn grounding_size(&self) -> ImageSize {
        self.grounding
    }

    /// Grounding pixels per camera pixel.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Camera pixel → grounding pixel.
    pub fn to_grounding(&self, camera: PixelPoint) -> PixelPoint {
        PixelPoint {
            x: camera.x * self.scale + self.offset_x,
            y: camera.y * self.scale + self.offset_y,
        }
    }

    /// Grounding pixel → camera (and aligned depth) pixel. May lie outside the
    /// camera image when the grounding pixel is in the letterbox padding.
    pub fn to_camera(&self, grounding: PixelPoint) -> PixelPoint {
        PixelPoint {
            x: (grounding.x - self.offset_x) / self.scale,
            y: (grounding.y - self.offset_y) / self.scale,
        }
    }

    /// Renders the grounding image from an RGB8 camera frame (row-major,
    /// 3 bytes a pixel) with bilinear sampling; padding is mid grey.
    pub fn render_rgb(&self, rgb: &[u8]) -> Result<Vec<u8>, CameraError> {
        let (cw, ch) = (self.camera.width as usize, self.camera.height as usize);
        if rgb.len() != cw * ch * 3 {
            return Err(CameraError::BufferSize {
                len: rgb.len(),
                expected: cw * ch * 3,
                width: self.camera.width,
                height: self.camera.height,
            });
        }
        let (gw, gh) = (
            self.grounding.width as usize,
            self.grounding.height as usize,
        );
        let mut out = vec![128u8; gw * gh * 3];
        for gy in 0..gh {
            for gx in 0..gw {
                // Sample at the grounding pixel's centre.
                let source = self.to_camera(PixelPoint {
                    x: gx as f64 + 0.5,
                    y: gy as f64 + 0.5,
                });
                if source.x < 0.0 || source.y < 0.0 || source.x > cw as f64 || source.y > ch as f64
                {
                    continue;
                }
                let pixel = bilinear(rgb, cw, ch, source.x - 0.5, source.y - 0.5);
                out[(gy * gw + gx) * 3..][..3].copy_from_slice(&pixel);
            }
        }
        Ok(out)
    }
}

/// Bilinear sample of an RGB8 image at continuous pixel-index coordinates,
/// clamped to the border.
fn bilinear(rgb: &[u8], width: usize, height: usize, x: f64, y: f64) -> [u8; 3] {
    let x = x.clamp(0.0, (width - 1) as f64);
    let y = y.clamp(0.0, (height - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize, c: usize| f64::from(rgb[(yy * width + xx) * 3 + c]);
    let mut out = [0u8; 3];
    for (c, value) in out.iter_mut().enumerate() {
        let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
        let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
        *value = (top * (1.0 - fy) + bottom * fy).round() as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size(width: u32, height: u32) -> ImageSize {
        ImageSize { width, height }
    }

    #[test]
    fn square_frames_of_grounding_size_map_identically() {
        let framing = GroundingFraming::new(size(896, 896)).unwrap();
        let p = PixelPoint {
            x: 123.5,
            y: 700.25,
        };
        assert_eq!(framing.to_camera(p), p);
        assert_eq!(framing.scale(), 1.0);
    }

    #[test]
    fn wide_frames_are_letterboxed_and_the_map_inverts() {
        let framing = GroundingFraming::new(size(1280, 720)).unwrap();
        assert!((framing.scale() - 0.7).abs() < 1e-12);
        // 720 rows become 504, centred: 196 px of padding above.
        let top_left = framing.to_grounding(PixelPoint { x: 0.0, y: 0.0 });
        assert!((top_left.x - 0.0).abs() < 1e-9 && (top_left.y - 196.0).abs() < 1e-9);
        let p = PixelPoint {
            x: 1000.0,
            y: 333.0,
        };
        let back = framing.to_camera(framing.to_grounding(p));
        assert!((back.x - p.x).abs() < 1e-9 && (back.y - p.y).abs() < 1e-9);
        // A pixel in the top padding maps above the camera image.
        assert!(framing.to_camera(PixelPoint { x: 448.0, y: 100.0 }).y < 0.0);
    }

    #[test]
    fn rendering_scales_content_and_pads_with_grey() {
        // A 4x2 frame: left half red, right half blue.
        let mut rgb = Vec::new();
        for _row in 0..2 {
            for col in 0..4 {
                rgb.extend_from_slice(if col < 2 { &[255, 0, 0] } else { &[0, 0, 255] });
            }
        }
        let framing = GroundingFraming::with_grounding_size(size(4, 2), size(8, 8)).unwrap();
        let out = framing.render_rgb(&rgb).unwrap();
        let px = |x: usize, y: usize| &out[(y * 8 + x) * 3..][..3];
        assert_eq!(px(0, 0), &[128, 128, 128], "padding above");
        assert_eq!(px(0, 3), &[255, 0, 0]);
        assert_eq!(px(7, 4), &[0, 0, 255]);
        assert_eq!(px(7, 7), &[128, 128, 128], "padding below");
        assert!(matches!(
            framing.render_rgb(&rgb[..5]),
            Err(CameraError::BufferSize { .. })
        ));
    }

    #[test]
    fn back_projection_inverts_projection() {
        let k = Intrinsics {
            fx: 500.0,
            fy: 510.0,
            cx: 448.0,
            cy: 440.0,
            width: 896,
            height: 896,
        };
        k.validate().unwrap();
        let p = k.back_project(600.0, 300.0, 7.5);
        assert_eq!(p.z, 7.5);
        let pixel = k.project(p).unwrap();
        assert!((pixel.x - 600.0).abs() < 1e-9 && (pixel.y - 300.0).abs() < 1e-9);
        assert!(k.project(Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn the_forward_mount_looks_along_body_x() {
        let mount = forward_camera_mount(Vector3::new(0.1, 0.0, 0.05)).unwrap();
        // A point 5 m down the optical axis is 5 m ahead of the camera.
        let ahead = mount.transform_point(Vector3::new(0.0, 0.0, 5.0));
        assert!((ahead - Vector3::new(5.1, 0.0, 0.05)).norm() < 1e-12);
        // Image right is body right (−y), image down is body down (−z).
        assert!((mount.transform_vector(Vector3::x()) + Vector3::y()).norm() < 1e-12);
        assert!((mount.transform_vector(Vector3::y()) + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn bad_intrinsics_are_refused() {
        let good = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 448.0,
            cy: 448.0,
            width: 896,
            height: 896,
        };
        assert!(Intrinsics { fx: 0.0, ..good }.validate().is_err());
        assert!(Intrinsics {
            fy: f64::NAN,
            ..good
        }
        .validate()
        .is_err());
        assert!(Intrinsics {
            cx: f64::INFINITY,
            ..good
        }
        .validate()
        .is_err());
        assert!(Intrinsics { width: 0, ..good }.validate().is_err());
        assert!(GroundingFraming::new(size(0, 10)).is_err());
    }
}

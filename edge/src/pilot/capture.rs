//! Camera captures as the pilot keeps them: the frame the grounding image
//! was made from, with the depth, intrinsics and pose of the same instant,
//! held until the reply to its query is lifted (DESIGN, *Lifting uses the
//! capture*).

use fly0_proto::ImageSize;
use thiserror::Error;

use crate::camera::{CameraError, GroundingFraming, Intrinsics};
use crate::geometry::Pose;
use crate::lift::{Capture, DepthFrame};
use crate::time::Nanos;

/// Why a camera frame was refused (the previous capture is kept).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CaptureError {
    /// The colour buffer, depth frame or intrinsics disagree on the size.
    #[error("camera frame: {0}")]
    Camera(#[from] CameraError),
    /// Colour and depth images have different sizes.
    #[error("colour image is {rgb_width}×{rgb_height} but depth is {depth_width}×{depth_height}")]
    SizeMismatch {
        /// Colour width (px).
        rgb_width: u32,
        /// Colour height (px).
        rgb_height: u32,
        /// Depth width (px).
        depth_width: u32,
        /// Depth height (px).
        depth_height: u32,
    },
    /// The frame is older than the capture already held.
    #[error("frame stamped {stamp} ns is older than the capture held ({held} ns)")]
    OutOfOrder {
        /// The frame's stamp.
        stamp: Nanos,
        /// The held capture's stamp.
        held: Nanos,
    },
    /// The JPEG encoder failed.
    #[error("JPEG encoding failed: {0}")]
    Jpeg(String),
}

/// One RGB-D frame from the camera driver (or the simulator).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Capture time on the edge clock.
    pub stamp: Nanos,
    /// sRGB, `[r, g, b]` per pixel, row-major, `intrinsics.width × height`.
    pub rgb: Vec<u8>,
    /// Depth aligned with the colour image.
    pub depth: DepthFrame,
    /// Intrinsics of the colour (and aligned depth) image.
    pub intrinsics: Intrinsics,
    /// The body pose the edge believed at `stamp` (VIO / PX4 estimate).
    pub world_from_body: Pose,
}

/// A frame accepted as the latest capture: validated, with its framing
/// into the grounding image.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCapture {
    frame: CameraFrame,
    framing: GroundingFraming,
    body_from_camera: Pose,
}

impl StoredCapture {
    /// Validates a frame against its intrinsics.
    pub fn new(frame: CameraFrame, body_from_camera: Pose) -> Result<Self, CaptureError> {
        frame.intrinsics.validate()?;
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        if frame.depth.width() != w || frame.depth.height() != h {
            return Err(CaptureError::SizeMismatch {
                rgb_width: w,
                rgb_height: h,
                depth_width: frame.depth.width(),
                depth_height: frame.depth.height(),
            });
        }
        let framing = GroundingFraming::new(ImageSize {
            width: w,
            height: h,
        })?;
        let expected = w as usize * h as usize * 3;
        if frame.rgb.len() != expected {
            return Err(CaptureError::Camera(CameraError::BufferSize {
                len: frame.rgb.len(),
                expected,
                width: w,
                height: h,
            }));
        }
        Ok(StoredCapture {
            frame,
            framing,
            body_from_camera,
        })
    }

    /// Capture time.
    pub fn stamp(&self) -> Nanos {
        self.frame.stamp
    }

    /// The frame as received.
    pub fn frame(&self) -> &CameraFrame {
        &self.frame
    }

    /// The view the interface core lifts a reply with.
    pub fn as_capture(&self) -> Capture<'_> {
        Capture {
            depth: &self.frame.depth,
            intrinsics: self.frame.intrinsics,
            framing: self.framing,
            body_from_camera: self.body_from_camera,
            world_from_body: self.frame.world_from_body,
            stamp: self.frame.stamp,
        }
    }

    /// The grounding image (letterboxed to 896×896) as a baseline JPEG.
    pub fn grounding_jpeg(&self, quality: u8) -> Result<Vec<u8>, CaptureError> {
        let rgb = self.framing.render_rgb(&self.frame.rgb)?;
        let size = self.framing.grounding_size();
        encode_jpeg(&rgb, size, quality)
    }
}

/// Encodes an sRGB buffer as a baseline JPEG.
pub fn encode_jpeg(rgb: &[u8], size: ImageSize, quality: u8) -> Result<Vec<u8>, CaptureError> {
    let (w, h) = (
        u16::try_from(size.width).map_err(|_| CaptureError::Jpeg("width over 65535".into()))?,
        u16::try_from(size.height).map_err(|_| CaptureError::Jpeg("height over 65535".into()))?,
    );
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    encoder
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| CaptureError::Jpeg(e.to_string()))?;
    Ok(out)
}

//! The image as the model receives it: a `data:` URL with a base64 JPEG,
//! decoded to 8-bit RGB. Also the JPEG encoder used by tests and the
//! calibration command to send rendered frames the way the edge does.

use base64::Engine as _;
use thiserror::Error;

/// The largest side accepted: a vLLM server would resize anything larger;
/// the bound keeps a hostile header from making the decoder allocate
/// gigabytes.
pub const MAX_SIDE_PX: usize = 4096;

/// Why an image part cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ImageError {
    /// An `http(s)` URL or anything else that is not a `data:` URL.
    #[error("only data: URLs are supported for image_url (the simulated server fetches nothing)")]
    NotDataUrl,
    /// A data URL without `;base64,`.
    #[error("the image data URL must be base64-encoded (data:image/jpeg;base64,...)")]
    NotBase64Url,
    /// The payload is not valid base64.
    #[error("invalid base64 in the image data URL: {0}")]
    Base64(String),
    /// Bytes that do not start like a JPEG.
    #[error("the image is not a JPEG (the simulated model reads JPEG images only)")]
    NotJpeg,
    /// The JPEG decoder refused the bytes.
    #[error("cannot decode the JPEG image: {0}")]
    Decode(String),
    /// Larger than [`MAX_SIDE_PX`].
    #[error("the image is {width}x{height}; at most {MAX_SIDE_PX} pixels a side are accepted")]
    TooLarge {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
    },
}

/// A decoded RGB image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// `[r, g, b]` per pixel, row-major.
    pub rgb: Vec<u8>,
}

impl RgbImage {
    /// The pixel at `(x, y)` (callers stay in range).
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        match self.rgb.get(i..i + 3) {
            Some([r, g, b]) => [*r, *g, *b],
            _ => [0; 3],
        }
    }
}

/// The JPEG bytes of a `data:image/...;base64,...` URL.
pub fn data_url_bytes(url: &str) -> Result<Vec<u8>, ImageError> {
    let rest = url
        .trim()
        .strip_prefix("data:")
        .ok_or(ImageError::NotDataUrl)?;
    let (_, payload) = rest
        .split_once(";base64,")
        .ok_or(ImageError::NotBase64Url)?;
    // Data URLs in the wild sometimes carry line breaks; base64 itself does not.
    let payload: String = payload
        .chars()
        .filter(|c| !c.is_ascii_whitespace())
        .collect();
    base64::engine::general_purpose::STANDARD
        .decode(payload.as_bytes())
        .map_err(|e| ImageError::Base64(e.to_string()))
}

/// Decodes a baseline or progressive JPEG to RGB (the edge's decoder of
/// untrusted JPEG bytes, with this server's size bound).
pub fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, ImageError> {
    use fly0_edge::jpeg::{decode_rgb, JpegDecodeError};
    let image = decode_rgb(bytes, MAX_SIDE_PX).map_err(|e| match e {
        JpegDecodeError::NotJpeg => ImageError::NotJpeg,
        JpegDecodeError::TooLarge { width, height, .. } => ImageError::TooLarge { width, height },
        JpegDecodeError::Decode(detail) => ImageError::Decode(detail),
    })?;
    Ok(RgbImage {
        width: image.width,
        height: image.height,
        rgb: image.rgb,
    })
}

/// Why a frame could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("JPEG encoding failed: {0}")]
pub struct EncodeError(pub String);

/// Encodes RGB as a baseline JPEG (4:2:0, like a camera pipeline).
pub fn encode_jpeg(
    width: u32,
    height: u32,
    rgb: &[u8],
    quality: u8,
) -> Result<Vec<u8>, EncodeError> {
    let w = u16::try_from(width).map_err(|_| EncodeError(format!("width {width}")))?;
    let h = u16::try_from(height).map_err(|_| EncodeError(format!("height {height}")))?;
    let mut out = Vec::new();
    let encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    encoder
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| EncodeError(e.to_string()))?;
    Ok(out)
}

/// A JPEG as a `data:` URL.
pub fn jpeg_data_url(jpeg: &[u8]) -> String {
    format!(
        "data:image/jpeg;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(jpeg)
    )
}

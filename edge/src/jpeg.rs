//! JPEG decoding for untrusted bytes: a ROS 2 `CompressedImage` on the edge,
//! the grounding image in the simulated model.
//!
//! The decoder is a dependency fed with bytes from the network: its output
//! size is bounded before it allocates, and a panic inside it becomes a
//! refusal, never a crashed process.

use thiserror::Error;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// A decoded 8-bit RGB image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedRgb {
    /// Columns (px).
    pub width: usize,
    /// Rows (px).
    pub height: usize,
    /// `width × height × 3` bytes, row-major.
    pub rgb: Vec<u8>,
}

/// Why bytes did not decode.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum JpegDecodeError {
    /// Bytes that do not start like a JPEG.
    #[error("not a JPEG (no start-of-image marker)")]
    NotJpeg,
    /// Larger than the caller's bound.
    #[error("JPEG of {width}×{height} px exceeds the {max_side_px} px limit")]
    TooLarge {
        /// Declared width.
        width: usize,
        /// Declared height.
        height: usize,
        /// The bound.
        max_side_px: usize,
    },
    /// The decoder refused the bytes (or failed on them).
    #[error("cannot decode the JPEG: {0}")]
    Decode(String),
}

/// Decodes a baseline or progressive JPEG to RGB, each side at most
/// `max_side_px`.
pub fn decode_rgb(bytes: &[u8], max_side_px: usize) -> Result<DecodedRgb, JpegDecodeError> {
    if !bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        return Err(JpegDecodeError::NotJpeg);
    }
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(max_side_px)
        .set_max_height(max_side_px);
    let decoded = std::panic::catch_unwind(|| {
        let mut decoder = JpegDecoder::new_with_options(std::io::Cursor::new(bytes), options);
        let pixels = decoder.decode();
        (pixels, decoder.info())
    });
    let (pixels, info) = decoded.map_err(|_| JpegDecodeError::Decode("decoder failure".into()))?;
    let pixels = pixels.map_err(|e| JpegDecodeError::Decode(format!("{e:?}")))?;
    let info = info.ok_or_else(|| JpegDecodeError::Decode("no image header".into()))?;
    let (width, height) = (usize::from(info.width), usize::from(info.height));
    if width > max_side_px || height > max_side_px {
        return Err(JpegDecodeError::TooLarge {
            width,
            height,
            max_side_px,
        });
    }
    if width == 0 || height == 0 || pixels.len() != width * height * 3 {
        return Err(JpegDecodeError::Decode(format!(
            "{} bytes of pixels for {width}x{height}",
            pixels.len()
        )));
    }
    Ok(DecodedRgb {
        width,
        height,
        rgb: pixels,
    })
}

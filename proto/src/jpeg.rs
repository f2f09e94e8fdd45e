//! Just enough JPEG to check a payload before anyone decodes it: the start
//! marker and the frame header's dimensions.

/// Why a payload is not a plausible JPEG.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JpegError {
    /// Does not start with the SOI marker `FF D8`.
    #[error("payload is not a JPEG (no start-of-image marker)")]
    NotJpeg,
    /// Ends before a frame header was found.
    #[error("JPEG is truncated before its frame header")]
    Truncated,
    /// A segment does not start with `FF`.
    #[error("JPEG segment structure is corrupt at byte {0}")]
    Corrupt(usize),
}

/// Reads `(width, height)` from the first start-of-frame segment.
pub fn jpeg_dimensions(bytes: &[u8]) -> Result<(u32, u32), JpegError> {
    if bytes.len() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return Err(JpegError::NotJpeg);
    }
    let mut at = 2;
    loop {
        // Markers may be padded with any number of 0xFF fill bytes.
        if *bytes.get(at).ok_or(JpegError::Truncated)? != 0xFF {
            return Err(JpegError::Corrupt(at));
        }
        while bytes.get(at) == Some(&0xFF) {
            at += 1;
        }
        let marker = *bytes.get(at).ok_or(JpegError::Truncated)?;
        at += 1;
        if marker == 0xD9 || marker == 0xDA {
            // End of image or start of scan before any frame header.
            return Err(JpegError::Truncated);
        }
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            continue; // stand-alone markers carry no length
        }
        let length = read_u16(bytes, at)? as usize;
        if length < 2 {
            return Err(JpegError::Corrupt(at));
        }
        let is_frame_header =
            matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_frame_header {
            // length(2) precision(1) height(2) width(2)
            let height = read_u16(bytes, at + 3)?;
            let width = read_u16(bytes, at + 5)?;
            return Ok((u32::from(width), u32::from(height)));
        }
        at += length;
    }
}

fn read_u16(bytes: &[u8], at: usize) -> Result<u16, JpegError> {
    match bytes.get(at..at + 2) {
        Some(&[hi, lo]) => Ok(u16::from_be_bytes([hi, lo])),
        _ => Err(JpegError::Truncated),
    }
}

/// A minimal structurally valid JPEG header (SOI, an APP0 segment, SOF0 with
/// the given size, EOI) for tests of code that only sniffs headers.
pub fn header_only_jpeg_for_tests(width: u16, height: u16) -> Vec<u8> {
    let mut bytes = vec![0xFF, 0xD8];
    bytes.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x10]);
    bytes.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
    bytes.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x0B, 0x08]);
    bytes.extend_from_slice(&height.to_be_bytes());
    bytes.extend_from_slice(&width.to_be_bytes());
    bytes.extend_from_slice(&[0x01, 0x01, 0x11, 0x00]);
    bytes.extend_from_slice(&[0xFF, 0xD9]);
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_frame_size() {
        assert_eq!(
            jpeg_dimensions(&header_only_jpeg_for_tests(896, 640)),
            Ok((896, 640))
        );
    }

    #[test]
    fn rejects_garbage_and_truncation_without_panicking() {
        assert_eq!(
            jpeg_dimensions(b"\x89PNG\r\n\x1a\n"),
            Err(JpegError::NotJpeg)
        );
        assert_eq!(jpeg_dimensions(&[]), Err(JpegError::NotJpeg));
        let full = header_only_jpeg_for_tests(896, 896);
        for cut in 4..full.len() - 8 {
            assert!(jpeg_dimensions(&full[..cut]).is_err(), "cut at {cut}");
        }
        let mut corrupt = full.clone();
        corrupt[2] = 0x00;
        assert_eq!(jpeg_dimensions(&corrupt), Err(JpegError::Corrupt(2)));
    }
}

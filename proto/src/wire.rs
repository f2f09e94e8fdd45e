//! What every wire message shares: the protocol version gate and the errors
//! of decoding.

use crate::jpeg::JpegError;
use crate::keys::KeyIdError;

/// The wire protocol version. Bump it whenever an encoding in
/// `edge_to_cloud` or `cloud_to_edge` changes; the fingerprint test in
/// `tests/wire_fingerprint.rs` fails until you do.
pub const PROTOCOL_VERSION: u32 = 1;

/// Why bytes from the wire are not a valid message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The message names a protocol version this build does not speak.
    #[error("unsupported protocol version {got} (this build speaks {PROTOCOL_VERSION})")]
    UnsupportedVersion {
        /// The version received.
        got: u64,
    },
    /// The JSON part is missing, malformed, has unknown or mistyped fields.
    #[error("malformed {part}: {detail}")]
    Malformed {
        /// Which part (`query attachment`, `reply`).
        part: &'static str,
        /// The reader's message.
        detail: String,
    },
    /// A part is larger than the protocol allows.
    #[error("{part} is {len} bytes; at most {max} are allowed")]
    TooLarge {
        /// Which part.
        part: &'static str,
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A field value outside what the protocol allows.
    #[error("invalid field {field}: {detail}")]
    InvalidField {
        /// The field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// The image payload is not a JPEG of the declared size.
    #[error("image payload: {0}")]
    Image(#[from] JpegError),
    /// An id is not a valid key chunk.
    #[error("invalid id: {0}")]
    Id(#[from] KeyIdError),
}

/// Reads only `"v"` so that a message of another version is refused as such,
/// before its (possibly different) fields are judged.
pub(crate) fn check_version(json: &[u8], part: &'static str) -> Result<(), WireError> {
    #[derive(serde::Deserialize)]
    struct Probe {
        v: u64,
    }
    let probe: Probe = serde_json::from_slice(json).map_err(|error| WireError::Malformed {
        part,
        detail: error.to_string(),
    })?;
    if probe.v != u64::from(PROTOCOL_VERSION) {
        return Err(WireError::UnsupportedVersion { got: probe.v });
    }
    Ok(())
}

/// Decodes a versioned JSON part strictly (unknown fields and trailing bytes
/// are errors).
pub(crate) fn decode_json<T: serde::de::DeserializeOwned>(
    json: &[u8],
    part: &'static str,
    max: usize,
) -> Result<T, WireError> {
    if json.len() > max {
        return Err(WireError::TooLarge {
            part,
            len: json.len(),
            max,
        });
    }
    check_version(json, part)?;
    serde_json::from_slice(json).map_err(|error| WireError::Malformed {
        part,
        detail: error.to_string(),
    })
}

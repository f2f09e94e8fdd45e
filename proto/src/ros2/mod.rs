//! ROS 2 messages on zenoh: what a drone's ROS 2 sensor stack publishes and
//! what RViz or Foxglove read, without a ROS installation.
//!
//! * [`cdr`] — the CDR encapsulation, reader and writer;
//! * [`msgs`] — the messages Fly0 takes in (`PointCloud2`, `Image`,
//!   `CompressedImage`, `CameraInfo`, `Odometry`, `TFMessage`) and gives out
//!   (`PoseStamped`, `Path`, `MarkerArray`);
//! * [`convert`] — their data into Fly0's arrays (XYZ points, RGB, depth mm);
//! * [`keys`] — the zenoh key of a ROS 2 topic under `zenoh-bridge-ros2dds`
//!   and under `rmw_zenoh`.
//!
//! A small decoder of our own rather than a serde CDR crate: the messages
//! are nine fixed layouts, the big arrays must stay borrowed slices of the
//! payload, and every length must be checked against the bytes left before
//! anything is allocated — which is what lets the edge take hostile bytes.

pub mod cdr;
pub mod convert;
pub mod keys;
pub mod msgs;

pub use msgs::Ros2Message;

/// Why bytes are not the ROS 2 message or data they claim to be.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Ros2Error {
    /// The payload ends before a field it must hold.
    #[error("ROS 2 message truncated: {len} bytes, need {need}")]
    Truncated {
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// The encapsulation is not plain CDR (big- or little-endian).
    #[error("unsupported CDR encapsulation 0x{0:04x} (plain CDR is 0x0000 or 0x0001)")]
    Encapsulation(u16),
    /// More bytes after the message than end padding.
    #[error("ROS 2 message has {0} bytes after its last field")]
    Trailing(usize),
    /// An image encoding this edge does not read.
    #[error("unsupported image encoding {0:?}")]
    Encoding(String),
    /// A field out of range or inconsistent with another.
    #[error("invalid {field}: {detail}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
}

impl Ros2Error {
    pub(crate) fn invalid(field: &'static str, detail: impl Into<String>) -> Self {
        Ros2Error::Invalid {
            field,
            detail: detail.into(),
        }
    }
}

#[cfg(test)]
mod tests;

//! `fly0-proto`: the contract between the Fly0 edge, the cloud and the MLLM.
//!
//! Types and codecs only, no I/O (but `ZenohSettings::to_zenoh`, feature
//! `zenoh`, reads the settings' base file):
//!
//! * [`Grounding`] and [`Relation`] — the fixed JSON grounding contract, in
//!   pixels of the 896×896 grounding image;
//! * [`parse_grounding`] — the strict parser from model text to a validated
//!   grounding, with a typed [`GroundingError`] whose text the repair prompt
//!   quotes;
//! * [`prompt`] — the grounding prompt and the single schema-repair prompt;
//! * [`schema`] — the contract as a JSON Schema value for `json_schema` mode;
//! * [`keys`] — zenoh key expressions of every channel;
//! * [`routing`] — which cloud replica answers a query;
//! * [`edge_to_cloud`] / [`cloud_to_edge`] — the grounding query and reply,
//!   their wire encodings and [`PROTOCOL_VERSION`];
//! * [`sensors`] — the camera, LiDAR and pose streams to the edge;
//! * [`ros2`] — the ROS 2 messages (CDR) a drone's sensor stack publishes
//!   and ROS tools read, and their zenoh keys;
//! * [`config_error`] — the one error type of every Fly0 config (field,
//!   value, rule) and the shared checks;
//! * [`zenoh_settings`] — the `[zenoh]` settings every process shares, and
//!   (feature `zenoh`) their `zenoh::Config`.
//!
//! The wire format is documented byte for byte, with a Python client, in the
//! crate's `README.md`.

pub mod cloud_to_edge;
pub mod config_error;
pub mod edge_to_cloud;
mod error;
pub mod grounding;
pub mod jpeg;
pub mod keys;
mod parse;
pub mod prompt;
pub mod relation;
pub mod ros2;
pub mod routing;
pub mod schema;
pub mod sensors;
mod wire;
pub mod zenoh_settings;

pub use config_error::ConfigError;
pub use error::GroundingError;
pub use grounding::{Grounding, ImageSize, PixelBox, PixelPoint};
pub use parse::{parse_grounding, MAX_RESPONSE_BYTES};
pub use relation::Relation;
pub use wire::{WireError, PROTOCOL_VERSION};
pub use zenoh_settings::{ZenohMode, ZenohSettings};

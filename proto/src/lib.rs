//! `fly0-proto`: the contract between the Fly0 edge, the cloud and the MLLM.
//!
//! Types and codecs only, no I/O:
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
//! * [`sensors`] — the camera, LiDAR and pose streams to the edge.
//!
//! The wire format is documented byte for byte, with a Python client, in the
//! crate's `README.md`.

pub mod cloud_to_edge;
pub mod edge_to_cloud;
mod error;
pub mod grounding;
pub mod jpeg;
pub mod keys;
mod parse;
pub mod prompt;
pub mod relation;
pub mod routing;
pub mod schema;
pub mod sensors;
mod wire;

pub use error::GroundingError;
pub use grounding::{Grounding, ImageSize, PixelBox, PixelPoint};
pub use parse::{parse_grounding, MAX_RESPONSE_BYTES};
pub use relation::Relation;
pub use wire::{WireError, PROTOCOL_VERSION};

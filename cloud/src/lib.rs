//! `fly0-cloud`: the Fly0 grounding service. It answers grounding queries
//! from drones over zenoh by asking an OpenAI-compatible multimodal model and
//! replying with a validated [`fly0_proto::Grounding`] or a typed rejection.
//!
//! It owns:
//!
//! * the sans-I/O decisions: coordinate profiles of model families
//!   ([`profile`]), JSON-mode negotiation and error-body classification
//!   ([`json_mode`]), deadline and retry arithmetic ([`deadline`]), the
//!   chat-completions wire format ([`chat`]);
//! * the pipeline from query to reply as a sans-I/O state machine
//!   ([`job`]: time and model calls are its inputs and outputs), and the
//!   [`grounder`] that drives it with the wall clock and the HTTP client,
//!   with its [`metrics`];
//! * thin adapters: the HTTP client ([`mllm`]), the zenoh queryable and
//!   liveliness token ([`service`]), the health and metrics endpoint
//!   ([`ops`]); and the [`config`].
//!
//! The contract itself (prompt, schema, parser, wire messages, keys) lives in
//! `fly0-proto` and is only used here.
//!
//! ```no_run
//! # async fn demo() -> fly0_cloud::Result<()> {
//! use std::sync::Arc;
//! use fly0_cloud::{Config, Grounder, Metrics, Service};
//! let config = Config::default();
//! let key = config.api_key(|name| std::env::var(name).ok());
//! let grounder = Arc::new(Grounder::new(&config, key, Arc::new(Metrics::default()))?);
//! let service = Service::open(&config, grounder).await?;
//! // … until shutdown:
//! service.close().await;
//! # Ok(()) }
//! ```

pub mod chat;
pub mod config;
pub mod deadline;
pub mod error;
pub mod grounder;
pub mod job;
#[cfg(test)]
mod job_tests;
pub mod json_mode;
pub mod metrics;
pub mod mllm;
pub mod ops;
pub mod pipeline;
pub mod pki;
pub mod profile;
pub mod reply;
pub mod router_config;
pub mod service;

pub use config::{ApiKey, Config};
pub use error::{Error, Result};
pub use grounder::{Grounded, Grounder};
pub use job::{GroundingJob, VirtualModel};
pub use json_mode::JsonMode;
pub use metrics::Metrics;
pub use pipeline::Pipeline;
pub use profile::CoordinateProfile;
pub use service::Service;

//! `fly0-chaos`: a fault-injecting TCP/UDP proxy between the Fly0 edge (drone) and
//! the cloud grounding service, driven by a Toxiproxy-compatible REST API.
//!
//! It owns:
//!
//! * the fault model, sans-I/O and seeded ([`link`], [`toxic`], [`rng`]): latency
//!   with uniform or normal jitter, bandwidth, loss (UDP drop, TCP retransmission
//!   delay with head-of-line blocking), blackhole, reset, and Toxiproxy's timeout,
//!   slicer, limit_data, reset_peer and slow_close;
//! * timelines ([`timeline`]): timed steps of toxics a proxy plays on its own;
//! * the socket pumps ([`proxy`]), thin and back-pressured;
//! * the registry ([`server::Chaos`]), the control API ([`api`]), its client
//!   ([`client`]), the config file ([`config`]), counters ([`metrics`]) and the event
//!   log ([`events`]).
//!
//! ```no_run
//! # async fn demo() -> fly0_chaos::Result<()> {
//! use fly0_chaos::{Chaos, ProxySpec, Toxic};
//! let chaos = Chaos::new(1);
//! let proxy = chaos
//!     .create_proxy(ProxySpec {
//!         name: "zenoh".into(),
//!         upstream: "127.0.0.1:7447".into(),
//!         ..ProxySpec::default()
//!     })
//!     .await?;
//! println!("edge connects to {}", proxy.listen);
//! let toxic = Toxic::from_json(br#"{"type":"latency","attributes":{"latency":100}}"#)?;
//! chaos.add_toxic("zenoh", toxic).await?;
//! # Ok(()) }
//! ```

pub mod api;
pub mod bench;
pub mod client;
pub mod config;
pub mod error;
pub mod events;
pub mod link;
pub mod metrics;
pub(crate) mod proxy;
pub mod rng;
pub mod server;
pub mod timeline;
pub mod toxic;

pub use error::{Error, Result};
/// The TCP proxy's read size: the largest chunk one `Link::on_data` call sees
/// (a lock-step model of the path offers messages in chunks of this size).
pub use proxy::tcp::READ_CHUNK as TCP_READ_CHUNK;
pub use server::{Chaos, ProxyPatch, ProxySpec, ProxyView, TimelineStatus};
pub use timeline::Scenario;
pub use toxic::{Protocol, Stream, Toxic, ToxicKind, ToxicSpec};

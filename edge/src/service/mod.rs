//! The `fly0-edge` service (feature `service`): the [`FlightLoop`] over real
//! I/O. Everything the drone decides is in the loop; this module opens the
//! sockets, reads the clock and moves bytes.
//!
//! ```text
//!  zenoh  fly0/uav/{uav}/sensor/{camera,lidar,vio} ──decode──┐
//!         fly0/uav/{uav}/mission (queryable) ────────────────┤
//!         grounding replies (get callbacks) ─────────────────┤ Input channel
//!  MAVLink reader thread (UDP datagrams, serial frames) ─────┤
//!  signal (SIGINT/SIGTERM) ── Shutdown ──────────────────────┘
//!                                                            ▼
//!          shell thread: stamp (monotonic clock) ─▶ FlightLoop.handle / poll
//!                  ◀─ LoopOutput: MAVLink ─▶ transport writer
//!                                 queries ─▶ get fly0/uav/{uav}/grounding/replica/{owner}
//!                                 status  ─▶ put fly0/uav/{uav}/status
//!                                 records ─▶ Recorder (MCAP)
//! ```
//!
//! * [`config`]: the TOML file and the flags laid over it;
//! * [`shell`]: the thread that owns the loop, and the exit;
//! * [`zenoh_io`]: the session, its declarations and the grounding `get`;
//! * [`replicas`]: the live cloud replicas and which one a query goes to;
//! * [`zenoh_error`]: the zenoh errors, typed.

pub mod config;
pub mod replicas;
pub mod shell;
pub mod zenoh_error;
pub mod zenoh_io;

use std::sync::mpsc;
use std::sync::Arc;

use thiserror::Error;

pub use config::{OnExit, Overrides, ServiceConfig, Settings};
pub use shell::Service;
pub use zenoh_io::{Inbox, Input};

use crate::flight_loop::{FlightLoop, LoopConfig, LoopCounters};
use crate::px4::{ConnectionAddress, LinkError, Transport};
use crate::recorder::{Recorder, RecorderError};
use fly0_proto::ConfigError;
use zenoh_error::IoError;
use zenoh_io::ZenohIo;

pub use crate::flight_loop::ExitAction;

/// Why the service could not start.
#[derive(Debug, Error)]
pub enum StartError {
    /// The configuration (the PX4 session's settings included: `px4.…`).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The PX4 link.
    #[error("PX4 link: {0}")]
    Link(#[from] LinkError),
    /// The zenoh session.
    #[error(transparent)]
    Zenoh(#[from] IoError),
    /// The flight recorder.
    #[error("flight recorder {path}: {source}")]
    Recorder {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: RecorderError,
    },
    /// A thread could not be started.
    #[error("cannot start a thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// The flight loop's settings from the service's (validated) settings.
pub fn loop_config(settings: &Settings) -> LoopConfig {
    let c = &settings.config;
    LoopConfig {
        uav: settings.uav.clone(),
        pilot: settings.pilot.clone(),
        px4: c.px4.clone(),
        max_estimate_age_s: c.sensors.max_estimate_age_s,
        status_rate_hz: c.timing.status_rate_hz,
        exit_timeout_s: c.timing.exit_timeout_s,
        pose_period_s: c.recorder.pose_period_s,
        map_period_s: c.recorder.map_period_s,
        recording: c.recorder.path.is_some(),
    }
}

/// Opens the recorder, the PX4 transport and the zenoh session. The
/// returned [`Inbox`] feeds the loop: send [`Input::Shutdown`] through it
/// to stop.
pub fn open(settings: &Settings) -> Result<(Service, Inbox), StartError> {
    let c = &settings.config;
    let zenoh_config = c.zenoh.to_zenoh()?;
    let counters = Arc::new(LoopCounters::default());
    let flight_loop = FlightLoop::new(loop_config(settings), counters.clone())?;
    let recorder = match &c.recorder.path {
        Some(path) => Some(
            Recorder::create(path, c.recorder.recorder_config()).map_err(|source| {
                StartError::Recorder {
                    path: path.clone(),
                    source,
                }
            })?,
        ),
        None => None,
    };
    let address: ConnectionAddress = c.px4.connection.parse().map_err(LinkError::from)?;
    let transport = Transport::open(&address)?;
    tracing::info!(
        connection = %c.px4.connection,
        local = ?transport.local_addr,
        "PX4 transport open"
    );
    let (tx, rx) = mpsc::channel();
    let inbox = Inbox::new(tx, c.sensors.max_queued, counters);
    let io = ZenohIo::open(zenoh_config, &settings.uav, inbox.clone())?;
    let service = Service::new(
        settings,
        flight_loop,
        (transport.reader, transport.writer),
        io,
        rx,
        recorder,
    )?;
    Ok((service, inbox))
}

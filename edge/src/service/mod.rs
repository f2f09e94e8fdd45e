//! The `fly0-edge` service: the pilot flown over real I/O.
//!
//! ```text
//!  zenoh  fly0/uav/{uav}/sensor/{camera,lidar,vio} ──decode──┐
//!         fly0/uav/{uav}/mission (queryable) ────────────────┤ Input channel
//!         grounding replies (get callbacks) ─────────────────┤
//!  signal (SIGINT/SIGTERM) ── Shutdown ──────────────────────┘
//!                                                            ▼
//!                          flight loop thread (50 Hz): Pilot.tick → Px4Link (MAVLink)
//!                                │  ├─ query ─▶ get fly0/uav/{uav}/grounding/replica/{owner}
//!                                │  └─ status ─▶ put fly0/uav/{uav}/status (10 Hz)
//!                                └─ Recorder (MCAP)
//! ```
//!
//! * [`config`]: the TOML file and the flags laid over it;
//! * [`sensors`]: sensor messages into pilot inputs (units, poses, stamps);
//! * [`mission`]: the mission request and its reply;
//! * [`status`]: the status publication and the service counters;
//! * [`zenoh_io`]: the session, its declarations and the grounding `get`;
//! * [`replicas`]: the live cloud replicas and which one a query goes to;
//! * [`run`]: the flight loop and the exit action.

pub mod config;
pub mod mission;
pub mod replicas;
pub mod run;
pub mod sensors;
pub mod status;
pub mod zenoh_io;

use std::sync::mpsc;
use std::sync::Arc;

use thiserror::Error;

pub use config::{OnExit, Overrides, ServiceConfig, ServiceConfigError, Settings};
pub use run::{ExitAction, Service};
pub use zenoh_io::{Inbox, Input};

use crate::px4::{LinkError, Px4Link};
use crate::recorder::{Recorder, RecorderError};
use status::ServiceCounters;
use zenoh_io::{IoError, ZenohIo};

/// Why the service could not start.
#[derive(Debug, Error)]
pub enum StartError {
    /// The configuration.
    #[error(transparent)]
    Config(#[from] ServiceConfigError),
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
}

/// Opens the recorder, the PX4 link and the zenoh session. The returned
/// [`Inbox`] feeds the loop: send [`Input::Shutdown`] through it to stop.
pub fn open(settings: &Settings) -> Result<(Service, Inbox), StartError> {
    let c = &settings.config;
    let zenoh_config = c.zenoh.to_zenoh()?;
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
    let link = Px4Link::open(c.px4.clone())?;
    tracing::info!(
        connection = %c.px4.connection,
        local = ?link.local_addr(),
        "PX4 link open"
    );
    let counters = Arc::new(ServiceCounters::default());
    let (tx, rx) = mpsc::channel();
    let inbox = Inbox::new(tx, c.sensors.max_queued, counters.clone());
    let io = ZenohIo::open(zenoh_config, &settings.uav, inbox.clone())?;
    let service = Service::new(settings, link, io, rx, counters, recorder);
    Ok((service, inbox))
}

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
//! * [`ros2_io`]: the ROS 2 sensor topics, the `/tf_static` mounts and the
//!   ROS 2 outputs (`sensors.source = "ros2-bridge" | "rmw-zenoh"`);
//! * [`systemd`]: `READY=1`, the watchdog's beats and `STOPPING=1`;
//! * [`zenoh_error`]: the zenoh errors, typed.

pub mod config;
pub mod replicas;
pub mod ros2_io;
pub mod shell;
pub mod systemd;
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
use config::MountSource;
use fly0_proto::ConfigError;
use zenoh_error::IoError;
use zenoh_io::{SensorInputs, ZenohIo};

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
    /// The sensor mounts on `/tf_static`.
    #[error("sensor mounts: {0}")]
    Mounts(#[from] ros2_io::MountError),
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
        // The ROS 2 outputs are made from the records as well.
        recording: c.recorder.path.is_some() || ros2_outputs(settings).is_some(),
    }
}

/// The ROS 2 key convention, when the sensors come from ROS 2.
fn ros2_convention(settings: &Settings) -> Option<fly0_proto::ros2::keys::Convention> {
    let c = &settings.config;
    c.ros2.convention(c.sensors.source)
}

/// The outputs' encoder, when the edge publishes ROS 2 outputs.
pub fn ros2_outputs(settings: &Settings) -> Option<crate::ros2::outputs::Ros2Outputs> {
    let c = &settings.config;
    (ros2_convention(settings).is_some() && c.ros2.publish_outputs)
        .then(|| crate::ros2::outputs::Ros2Outputs::new(c.ros2.frames.world.clone()))
}

/// Opens the recorder, the PX4 transport and the zenoh session. The
/// returned [`Inbox`] feeds the loop: send [`Input::Shutdown`] through it
/// to stop.
///
/// On a ROS 2 drone with `ros2.mounts = "tf-static"`, the camera and LiDAR
/// mounts are read from `/tf_static` first (up to `ros2.tf_wait_s`), and
/// replace the configured ones.
pub fn open(settings: &Settings) -> Result<(Service, Inbox), StartError> {
    let c = &settings.config;
    let zenoh_config = c.zenoh.to_zenoh()?;
    let session = ZenohIo::session(zenoh_config)?;
    let mut settings = settings.clone();
    let convention = ros2_convention(&settings);
    if let (Some(convention), MountSource::TfStatic) = (convention, c.ros2.mounts) {
        let mounts = ros2_io::wait_for_mounts(&session, &c.ros2, convention)?;
        settings.pilot.body_from_camera = mounts.body_from_camera;
        settings.pilot.body_from_lidar = mounts.body_from_lidar;
        settings.pilot.validate()?;
    }
    let settings = &settings;
    let c = &settings.config;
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
    let sensors = match convention {
        Some(convention) => SensorInputs::Ros2 {
            section: &c.ros2,
            convention,
        },
        None => SensorInputs::Fly0,
    };
    let trust = replicas::ReplicaTrust::from_list(&settings.config.cloud.replicas);
    let io = ZenohIo::declare(session, &settings.uav, inbox.clone(), sensors, trust)?;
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

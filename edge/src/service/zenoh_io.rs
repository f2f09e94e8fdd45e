//! The service's zenoh side: one session, three sensor subscribers, the
//! mission queryable, the status publisher and the grounding `get`s.
//!
//! Every callback decodes what it received and hands it to the flight loop
//! through one channel ([`Input`]); nothing here touches the pilot. Sensor
//! messages are decoded in the callback so that malformed ones are counted
//! and logged where they arrive; a loop that falls behind has at most
//! `max_queued` sensor messages waiting, the rest are dropped and counted.
//!
//! All calls are blocking (`zenoh::Wait`): they run on the loop thread or
//! in zenoh's own callback threads, never inside an async executor.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::Duration;

use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::{self, KeyId, Sensor};
use fly0_proto::sensors::{CameraMessage, LidarMessage, PoseMessage};
use zenoh::Wait;

use fly0_proto::ros2::keys::Convention;

use super::config::Ros2Section;
use super::replicas::{LiveReplicas, ReplicaTrust};
use super::ros2_io::{self, Ros2Publishers};
use super::zenoh_error::{io_error, IoError};
use crate::clock::monotonic_now;
use crate::flight_loop::{bump, LoopCounters, LoopInput, ReplyFailure};
use crate::time::Nanos;

/// What the zenoh side (and the MAVLink reader) hands to the shell.
#[derive(Debug)]
pub enum Input {
    /// An input for the flight loop and its receive time (edge clock).
    Loop(LoopInput, Nanos),
    /// A mission request, answered by the shell.
    Mission(zenoh::query::Query),
    /// Stop: run the exit action and return.
    Shutdown,
}

impl Input {
    fn is_sensor(&self) -> bool {
        matches!(
            self,
            Input::Loop(
                LoopInput::Camera(..) | LoopInput::Lidar(..) | LoopInput::Vio(..),
                _
            )
        )
    }
}

/// The sending side of the loop's channel with the sensor backlog guard.
#[derive(Debug, Clone)]
pub struct Inbox {
    tx: Sender<Input>,
    queued: Arc<AtomicUsize>,
    max_queued: usize,
    counters: Arc<LoopCounters>,
}

impl Inbox {
    /// An inbox feeding `tx`; at most `max_queued` sensor messages wait.
    pub fn new(tx: Sender<Input>, max_queued: usize, counters: Arc<LoopCounters>) -> Self {
        Inbox {
            tx,
            queued: Arc::new(AtomicUsize::new(0)),
            max_queued,
            counters,
        }
    }

    /// Hands `input` to the loop (a sensor message beyond the backlog is
    /// dropped and counted). A closed loop is not an error here: the
    /// service is shutting down.
    pub fn send(&self, input: Input) {
        if input.is_sensor() {
            if self.queued.load(Ordering::Relaxed) >= self.max_queued {
                if bump(&self.counters.sensor_backlog_dropped) == 0 {
                    tracing::warn!(
                        max_queued = self.max_queued,
                        "the flight loop is behind: dropping sensor messages (counted)"
                    );
                }
                return;
            }
            self.queued.fetch_add(1, Ordering::Relaxed);
        }
        // The loop owns the receiver for the whole run; a send fails only
        // after it has returned, when nothing needs the input any more.
        let _ = self.tx.send(input);
    }

    /// Called by the loop for every sensor message it takes.
    pub fn taken(&self, input: &Input) {
        if input.is_sensor() {
            self.queued.fetch_sub(1, Ordering::Relaxed);
        }
    }
}

/// Which sensor streams the edge subscribes to.
#[derive(Debug, Clone, Copy)]
pub enum SensorInputs<'a> {
    /// Fly0's own (`fly0/uav/{uav}/sensor/…`).
    Fly0,
    /// A ROS 2 sensor stack.
    Ros2 {
        /// Topics, frames and outputs.
        section: &'a Ros2Section,
        /// The bridge's or rmw_zenoh's keys.
        convention: Convention,
    },
}

/// The open session and what is declared on it.
pub struct ZenohIo {
    session: zenoh::Session,
    status: zenoh::pubsub::Publisher<'static>,
    uav: KeyId,
    replicas: LiveReplicas,
    inbox: Inbox,
    counters: Arc<LoopCounters>,
    ros2_outputs: Option<Ros2Publishers>,
    // Held to keep the declarations alive; undeclared on drop.
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _mission: zenoh::query::Queryable<()>,
}

impl std::fmt::Debug for ZenohIo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohIo")
            .field("uav", &self.uav)
            .field("replicas", &self.replicas.ids())
            .finish_non_exhaustive()
    }
}

/// Moved into a get's callback: zenoh drops the callback when the query
/// ends, so a query that ended with no reply is reported then.
struct Unanswered {
    inbox: Inbox,
    request_id: u64,
    answered: AtomicBool,
}

impl Drop for Unanswered {
    fn drop(&mut self) {
        if !self.answered.load(Ordering::Relaxed) {
            let input = LoopInput::Reply {
                request_id: self.request_id,
                result: Err(ReplyFailure::Unanswered),
            };
            self.inbox.send(Input::Loop(input, monotonic_now()));
        }
    }
}

pub(super) fn log_malformed(
    counter: &AtomicU64,
    sensor: &'static str,
    key: &str,
    error: &dyn std::fmt::Display,
) {
    if bump(counter) == 0 {
        tracing::warn!(%key, %error, "malformed {sensor} message dropped (later ones are counted, logged at debug)");
    } else {
        tracing::debug!(%key, %error, "malformed {sensor} message dropped");
    }
}

impl ZenohIo {
    /// Opens a session with `config`.
    pub fn session(config: zenoh::Config) -> Result<zenoh::Session, IoError> {
        zenoh::open(config)
            .wait()
            .map_err(io_error("opening the session"))
    }

    /// Declares everything for `uav` on `session`: the sensor subscribers
    /// of `sensors` (Fly0's own streams, or the ROS 2 topics with their
    /// output publishers), the mission queryable, the watch of the replicas
    /// `trust` names, and the status publisher.
    pub fn declare(
        session: zenoh::Session,
        uav: &KeyId,
        inbox: Inbox,
        sensors: SensorInputs<'_>,
        trust: ReplicaTrust,
    ) -> Result<Self, IoError> {
        let counters = inbox.counters.clone();
        let (mut subscribers, ros2_outputs) = match sensors {
            SensorInputs::Fly0 => (fly0_subscribers(&session, uav, &inbox, &counters)?, None),
            SensorInputs::Ros2 {
                section,
                convention,
            } => {
                let subscribers =
                    ros2_io::declare_inputs(&session, section, convention, &inbox, &counters)?;
                let outputs = section
                    .publish_outputs
                    .then(|| Ros2Publishers::declare(&session, section, convention))
                    .transpose()?;
                (subscribers, outputs)
            }
        };
        let mission_inbox = inbox.clone();
        let mission = session
            .declare_queryable(keys::mission(uav))
            .callback(move |query| mission_inbox.send(Input::Mission(query)))
            .wait()
            .map_err(io_error("declaring the mission queryable"))?;
        let (replicas, replica_watch) =
            LiveReplicas::new(trust, counters.clone()).watching(&session)?;
        subscribers.push(replica_watch);
        let status = session
            .declare_publisher(keys::status(uav))
            .wait()
            .map_err(io_error("declaring the status publisher"))?;
        tracing::info!(
            uav = %uav,
            zid = %session.zid(),
            mission = %keys::mission(uav),
            status = %keys::status(uav),
            "zenoh session open"
        );
        Ok(ZenohIo {
            session,
            status,
            uav: uav.clone(),
            replicas,
            inbox,
            counters,
            ros2_outputs,
            _subscribers: subscribers,
            _mission: mission,
        })
    }

    /// The inbox the callbacks feed (for the loop's bookkeeping).
    pub fn inbox(&self) -> &Inbox {
        &self.inbox
    }

    /// Sends a grounding query to the replica that owns it; its reply (or
    /// failure) comes back as `Input::Loop(LoopInput::Reply { .. })`, and a query that ends with no
    /// reply at all as [`ReplyFailure::Unanswered`]. `timeout` is zenoh's,
    /// the budget plus the link allowance: past it the pilot has given up
    /// anyway.
    pub fn ask(&self, query: &GroundingQuery, timeout: Duration) -> Result<(), IoError> {
        let request_id = query.request_id();
        let (payload, attachment) = query.encode();
        let key = self
            .replicas
            .key_for(&self.uav, request_id)
            .ok_or_else(|| IoError {
                what: "sending a grounding query",
                detail: "none of the trusted replicas ([cloud] replicas) is alive".into(),
            })?;
        tracing::debug!(request_id, %key, "grounding query");
        let end = Unanswered {
            inbox: self.inbox.clone(),
            request_id,
            answered: AtomicBool::new(false),
        };
        let inbox = self.inbox.clone();
        let counters = self.counters.clone();
        let asked = key.clone();
        self.session
            .get(key.as_str())
            .payload(payload.to_vec())
            .attachment(attachment)
            .timeout(timeout)
            .callback(move |reply| {
                let result = match reply.result() {
                    // zenoh passes a reply on any key that intersects the
                    // query's; only the key asked names the replica asked.
                    Ok(sample) if sample.key_expr().as_str() != asked => {
                        Err(ReplyFailure::Refused(format!(
                            "a reply on {} to a query on {asked}",
                            sample.key_expr()
                        )))
                    }
                    Ok(sample) => GroundingReply::decode(&sample.payload().to_bytes())
                        .map_err(|e| ReplyFailure::Malformed(e.to_string())),
                    Err(error) => {
                        let text = error.payload().try_to_string().map_or_else(
                            |_| format!("{} undecodable bytes", error.payload().len()),
                            |s| s.into_owned(),
                        );
                        if text == "Timeout" {
                            Err(ReplyFailure::Timeout)
                        } else {
                            Err(ReplyFailure::Error(text))
                        }
                    }
                };
                match &result {
                    Err(ReplyFailure::Malformed(_)) => {
                        bump(&counters.reply_malformed);
                    }
                    Err(ReplyFailure::Refused(_)) => {
                        bump(&counters.replies_refused);
                    }
                    _ => {}
                }
                end.answered.store(true, Ordering::Relaxed);
                let input = LoopInput::Reply { request_id, result };
                inbox.send(Input::Loop(input, monotonic_now()));
            })
            .wait()
            .map_err(io_error("sending a grounding query"))
    }

    /// The cloud replicas seen alive.
    pub fn replicas(&self) -> &LiveReplicas {
        &self.replicas
    }

    /// The ROS 2 output publishers, when the edge publishes them.
    pub fn ros2_outputs(&self) -> Option<&Ros2Publishers> {
        self.ros2_outputs.as_ref()
    }

    /// The session (for the start's `/tf_static` wait and tests).
    pub fn zenoh_session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Publishes one status payload.
    pub fn publish_status(&self, json: Vec<u8>) -> Result<(), IoError> {
        self.status
            .put(json)
            .wait()
            .map_err(io_error("publishing the status"))
    }

    /// Undeclares everything and closes the session.
    pub fn close(self) {
        let ZenohIo {
            session,
            status,
            _subscribers,
            _mission,
            ros2_outputs,
            ..
        } = self;
        drop(ros2_outputs);
        drop(_subscribers);
        drop(_mission);
        drop(status);
        if let Err(e) = session.close().wait() {
            tracing::warn!(error = %e, "closing the zenoh session");
        }
    }
}

/// The subscribers of Fly0's own sensor streams.
fn fly0_subscribers(
    session: &zenoh::Session,
    uav: &KeyId,
    inbox: &Inbox,
    counters: &Arc<LoopCounters>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, IoError> {
    let mut subscribers = Vec::new();
    for sensor in [Sensor::Camera, Sensor::Lidar, Sensor::Vio] {
        let key = keys::sensor(uav, sensor);
        let inbox = inbox.clone();
        let counters = counters.clone();
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let received = monotonic_now();
                let key = sample.key_expr().as_str();
                let input = match sensor {
                    Sensor::Camera => match CameraMessage::decode(&bytes) {
                        Ok(m) => Some((
                            Input::Loop(LoopInput::Camera(Box::new(m)), received),
                            &counters.camera_received,
                        )),
                        Err(e) => {
                            log_malformed(&counters.camera_malformed, "camera", key, &e);
                            None
                        }
                    },
                    Sensor::Lidar => match LidarMessage::decode(&bytes) {
                        Ok(m) => Some((
                            Input::Loop(LoopInput::Lidar(m), received),
                            &counters.lidar_received,
                        )),
                        Err(e) => {
                            log_malformed(&counters.lidar_malformed, "LiDAR", key, &e);
                            None
                        }
                    },
                    Sensor::Vio => match PoseMessage::decode(&bytes) {
                        Ok(m) => Some((
                            Input::Loop(LoopInput::Vio(m), received),
                            &counters.vio_received,
                        )),
                        Err(e) => {
                            log_malformed(&counters.vio_malformed, "VIO", key, &e);
                            None
                        }
                    },
                };
                if let Some((input, received_counter)) = input {
                    bump(received_counter);
                    inbox.send(input);
                }
            })
            .wait()
            .map_err(io_error("declaring a sensor subscriber"))?;
        subscribers.push(subscriber);
    }
    Ok(subscribers)
}

//! One flight of the whole system in lock-step virtual time, in one
//! process: the simulated world and vehicle, the edge's shipped
//! [`FlightLoop`] (pilot, PX4 offboard session, sensor intake), and the
//! cloud's grounding pipeline as library code calling the simulated MLLM
//! in-process.
//!
//! ```text
//!  World (250 Hz) ── MAVLink datagrams ─────────────▶ FlightLoop.handle
//!        │ LiDAR scan, VIO pose (as sensor messages) ─▶      │
//!        │ camera frame, rendered when capture_wanted ▶      │
//!        ▲                                           FlightLoop.poll (tick 50 Hz)
//!        └──────────── MAVLink bytes ◀──────────────────────┤
//!  Grounder (cloud lib) ◀──────── grounding query ◀──────────┘
//!     └─ LockstepModel (sim MLLM) ── reply delivered after the modelled
//!        latency + link delay ──▶ FlightLoop.handle (Reply)
//! ```
//!
//! The edge side is the code the `fly0-edge` service runs: the same type,
//! fed the same inputs (MAVLink telemetry with VIO drift, sensor messages
//! built by the same functions the live world publishes with, JPEG
//! queries), with virtual time instead of the wall clock. The
//! [`FlightLog`] records ground truth beside it for the metrics; a
//! [`Tape`] can keep every input for a replay.
//!
//! Time: the cloud's [`GroundingJob`](fly0_cloud::GroundingJob) runs in
//! virtual time ([`Grounder::ground_in_virtual_time`]): each model call takes the
//! simulated model's latency, and the job's own rules (deadline shedding
//! and abandonment, repair, retry backoff) decide what the reply is and
//! when it is ready, exactly as in the service.
//!
//! The link: a fixed one-way delay ([`FlightConfig::link_delay_s`]), and
//! with [`FlightConfig::network`] a `fly0-chaos` scenario on top of it,
//! played by the proxy's own fault model in virtual time
//! ([`NetworkPath`]): queries and replies are delayed, sliced, held and
//! lost as the scenario says, and the edge's own deadlines decide what a
//! missing or late reply means.

mod log;
mod model;
pub mod network;
mod tape;
#[cfg(test)]
mod tests;

pub use log::{EndReason, FlightLog, LogSample};
pub use model::LockstepModel;
pub use network::{NetworkCounters, NetworkPath};
pub use tape::{Tape, TapeError, TapeInput, TapeOutput, TapeStep};

use fly0_edge::geometry::Componentwise;
use std::sync::Arc;

use fly0_chaos::timeline::Timeline;
use fly0_cloud::{Config as CloudConfig, Grounder, Metrics};
use fly0_edge::flight_loop::{FlightLoop, LoopConfig, LoopInput, MissionRefusal};
use fly0_edge::pilot::{Pilot, PilotConfig};
use fly0_edge::time::{secs, Nanos};
use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::KeyId;
use nalgebra::Vector3;
use thiserror::Error;

use crate::mllm::SimMllm;
use crate::publish;
use crate::scene::Scene;
use crate::world::{World, WorldConfig};

/// Why a flight could not start.
#[derive(Debug, Error)]
pub enum FlightError {
    /// The edge refused the mission (its instruction or configuration).
    #[error("edge: {0}")]
    Mission(#[from] MissionRefusal),
    /// The PX4 session configuration.
    #[error("px4 session: {0}")]
    Px4(#[from] fly0_proto::ConfigError),
    /// The cloud pipeline configuration.
    #[error("cloud: {0}")]
    Cloud(#[from] fly0_cloud::Error),
    /// The UAV id is not a valid key segment.
    #[error("uav id: {0}")]
    Uav(#[from] fly0_proto::keys::KeyIdError),
}

/// What to fly.
#[derive(Debug, Clone)]
pub struct FlightSpec {
    /// The world.
    pub scene: Scene,
    /// Start on the ground (ENU, m).
    pub start_position_m: Vector3<f64>,
    /// Start heading (rad, ENU).
    pub start_yaw_rad: f64,
    /// The operator's instruction.
    pub instruction: String,
    /// Virtual time after which the flight is stopped (s).
    pub time_budget_s: f64,
    /// Seed of every noise source and of the model.
    pub seed: u64,
}

/// How the system is set up around the flight.
#[derive(Debug, Clone)]
pub struct FlightConfig {
    /// World rates, sensors, vehicle (start pose and seed come from the spec).
    pub world: WorldConfig,
    /// The edge.
    pub pilot: PilotConfig,
    /// The cloud (model name comes from the model).
    pub cloud: CloudConfig,
    /// One-way edge–cloud link delay (s).
    pub link_delay_s: f64,
    /// A network scenario on the edge–cloud link, from the flight's start
    /// (`None`: a clean link).
    pub network: Option<Arc<Timeline>>,
    /// Period of the log's samples (s).
    pub sample_period_s: f64,
    /// Which pose the camera and LiDAR messages carry.
    pub sensor_pose: SensorPose,
}

/// The pose a sensor message reaches the edge with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SensorPose {
    /// No header pose: the edge's flight loop associates its newest
    /// estimate (PX4 telemetry or VIO) no older than its age limit, as it
    /// does for a sensor driver that stamps no pose.
    #[default]
    Associated,
    /// The VIO-believed pose at the capture instant in the header, as the
    /// live world (`fly0-sim world`) publishes it.
    Header,
}

impl Default for FlightConfig {
    fn default() -> Self {
        FlightConfig {
            world: WorldConfig {
                // Frames are rendered when the pilot wants one.
                camera_rate_hz: 0.0,
                ..WorldConfig::default()
            },
            pilot: PilotConfig::default(),
            cloud: CloudConfig::default(),
            link_delay_s: 0.025,
            network: None,
            sample_period_s: 0.02,
            sensor_pose: SensorPose::default(),
        }
    }
}

/// The simulated UAV's id on the wire.
pub const SIM_UAV: &str = "sim-uav";

/// A reply on its way to the edge.
struct InFlight {
    arrives_at: Nanos,
    reply: GroundingReply,
}

/// A reply the cloud finishes at `ready_at`, to be put on the network
/// path then.
struct AtCloud {
    ready_at: Nanos,
    reply: GroundingReply,
}

/// A flight in progress.
pub struct Flight {
    spec: FlightSpec,
    config: FlightConfig,
    world: World,
    flight_loop: FlightLoop,
    grounder: Grounder,
    model: Arc<LockstepModel>,
    in_flight: Vec<InFlight>,
    /// With a network scenario: the path, and the replies not yet sent.
    network: Option<NetworkPath<GroundingQuery, GroundingReply>>,
    at_cloud: Vec<AtCloud>,
    next_sample: Nanos,
    log: FlightLog,
    tape: Option<Tape>,
}

impl std::fmt::Debug for Flight {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Flight")
            .field("instruction", &self.spec.instruction)
            .field("now", &self.world.now())
            .finish_non_exhaustive()
    }
}

impl Flight {
    /// Sets up the world, the edge and the cloud pipeline with `mllm`.
    pub fn new(spec: FlightSpec, config: FlightConfig, mllm: SimMllm) -> Result<Self, FlightError> {
        let world_config = WorldConfig {
            start_position_m: spec.start_position_m,
            start_yaw_rad: spec.start_yaw_rad,
            seed: spec.seed,
            ..config.world
        };
        let world = World::new(spec.scene.clone(), world_config);
        let pilot = PilotConfig {
            body_from_camera: world_config.camera.body_from_camera,
            body_from_lidar: world_config.lidar.body_from_lidar,
            ..config.pilot.clone()
        };
        let mut flight_loop =
            FlightLoop::new(LoopConfig::new(KeyId::new(SIM_UAV)?, pilot), Arc::default())?;
        flight_loop.start_mission(world.now(), &spec.instruction)?;
        let model = Arc::new(LockstepModel::new(mllm));
        let mut cloud = config.cloud.clone();
        cloud.mllm.model = model.model().to_owned();
        let grounder =
            Grounder::with_endpoint(&cloud, model.clone(), Arc::new(Metrics::default()))?;
        let log = FlightLog::new(&spec);
        let network = config
            .network
            .clone()
            .map(|timeline| NetworkPath::new(timeline, spec.seed, secs(config.link_delay_s)));
        Ok(Flight {
            world,
            flight_loop,
            grounder,
            model,
            in_flight: Vec::new(),
            network,
            at_cloud: Vec::new(),
            next_sample: 0,
            log,
            tape: None,
            spec,
            config,
        })
    }

    /// Keeps every input of the flight loop, as wire bytes, for a replay
    /// (see [`Tape`]).
    pub fn with_tape(mut self) -> Self {
        // Called before `run` (which consumes the flight), so the world is
        // still at the instant the mission was started.
        let mut tape = Tape::default();
        tape.start(self.world.now(), &self.spec.instruction);
        self.tape = Some(tape);
        self
    }

    /// The world (ground truth).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The edge's flight loop.
    pub fn flight_loop(&self) -> &FlightLoop {
        &self.flight_loop
    }

    /// The edge's pilot of this flight's mission.
    pub fn pilot(&self) -> &Pilot {
        mission_pilot(&self.flight_loop)
    }

    /// The log so far.
    pub fn log(&self) -> &FlightLog {
        &self.log
    }

    /// Flies until the mission ends, the vehicle collides, or the time
    /// budget runs out; `progress` is called at every log sample.
    pub fn run(self, progress: impl FnMut(&Flight)) -> FlightLog {
        self.run_taped(progress).0
    }

    /// [`Flight::run`], also returning the tape if one was kept.
    pub fn run_taped(mut self, mut progress: impl FnMut(&Flight)) -> (FlightLog, Option<Tape>) {
        let budget = secs(self.spec.time_budget_s);
        let reason = loop {
            self.step();
            if self.next_sample <= self.world.now() {
                self.sample();
                progress(&self);
            }
            if let Some(reason) = self.end_reason(budget) {
                break reason;
            }
        };
        if self.log.samples.last().map(|s| s.t_nanos) != Some(self.world.now()) {
            self.sample();
        }
        let pilot = mission_pilot(&self.flight_loop);
        self.log.finish(reason, &self.world, pilot);
        self.log.network = self.network.as_ref().map(NetworkPath::counters);
        (self.log, self.tape)
    }

    fn end_reason(&self, budget: Nanos) -> Option<EndReason> {
        let pilot = self.pilot();
        if self.world.metrics().collision_steps > 0 {
            Some(EndReason::Collision)
        } else if pilot.is_finished() {
            Some(EndReason::Mission(pilot.mode()))
        } else if self.world.now() >= budget {
            Some(EndReason::TimeBudget)
        } else {
            None
        }
    }

    /// One physics step, then the flight loop at the new instant: what the
    /// world produced goes in as the edge service would receive it (MAVLink
    /// datagrams, VIO poses, camera and LiDAR messages built by the live
    /// world's functions, with or without a header pose: [`SensorPose`]), a
    /// camera frame is rendered only when the loop's tick will use one, and
    /// what comes out goes back to the world (MAVLink) or to the cloud
    /// pipeline (queries).
    /// The VIO estimate of the body pose now, as the live world puts it in a
    /// sensor header; only built for the steps that send a scan or a frame.
    fn believed_pose(&self) -> fly0_edge::geometry::Pose {
        self.world.vio().estimate(&self.world.vehicle().pose())
    }

    fn step(&mut self) {
        let out = self.world.step();
        let now = self.world.now();
        let header = self.config.sensor_pose == SensorPose::Header;
        let mut inputs: Vec<LoopInput> = out.mavlink.into_iter().map(LoopInput::Datagram).collect();
        if let Some(scan) = &out.lidar {
            let mut message = publish::lidar_message(scan, &self.believed_pose());
            if !header {
                message.world_from_body = None;
            }
            inputs.push(LoopInput::Lidar(message));
        }
        if let Some((stamp, pose)) = &out.vio {
            inputs.push(LoopInput::Vio(publish::pose_message(*stamp, pose)));
        }
        self.network_step(now);
        let (due, waiting) = std::mem::take(&mut self.in_flight)
            .into_iter()
            .partition(|f| f.arrives_at <= now);
        self.in_flight = waiting;
        inputs.extend(due.into_iter().map(|f: InFlight| LoopInput::Reply {
            request_id: f.reply.request_id,
            result: Ok(f.reply),
        }));
        for input in inputs {
            self.hand(now, input);
        }
        if self.flight_loop.capture_wanted(now) {
            let frame = self.world.render_camera();
            let k = &self.config.world.camera.intrinsics;
            let mut message = publish::camera_message(&frame, k, &self.believed_pose());
            if !header {
                message.world_from_body = None;
            }
            self.hand(now, LoopInput::Camera(Box::new(message)));
        }
        self.flight_loop.poll(now);
        let output = self.flight_loop.take_output();
        if let Some(tape) = &mut self.tape {
            tape.poll(now, &output);
        }
        for bytes in &output.mavlink {
            self.world.receive(bytes);
        }
        let pilot = mission_pilot(&self.flight_loop);
        for decision in output.decisions {
            self.log.on_reply(decision.at, decision.handling);
        }
        for tick in &output.ticks {
            self.log.on_tick(now, tick, pilot);
        }
        for query in output.queries {
            self.send_query(now, query);
        }
    }

    /// With a network scenario, the path at `now`: what a released
    /// direction delivers, and the replies the cloud has finished since the
    /// last step go on the path at the instant each was ready.
    fn network_step(&mut self, now: Nanos) {
        let Some(network) = &mut self.network else {
            return;
        };
        let released = network.advance(now);
        let (mut ready, later): (Vec<AtCloud>, Vec<AtCloud>) = std::mem::take(&mut self.at_cloud)
            .into_iter()
            .partition(|r| r.ready_at <= now);
        self.at_cloud = later;
        // One stream: the replies go on it in the order they were ready.
        ready.sort_by_key(|r| r.ready_at);
        for (arrives_at, reply) in released.replies {
            self.in_flight.push(InFlight { arrives_at, reply });
        }
        for r in ready {
            let bytes = r.reply.encode().len();
            if let Some((arrives_at, reply)) = network.send_reply(r.ready_at, r.reply, bytes) {
                self.in_flight.push(InFlight { arrives_at, reply });
            }
        }
        for (receipt, query) in released.queries {
            self.ground(now, receipt, &query);
        }
    }

    /// A query leaves the edge: over the clean link it reaches the cloud a
    /// link delay later; over a network scenario when (and if) the path
    /// delivers it.
    fn send_query(&mut self, now: Nanos, query: GroundingQuery) {
        let receipt = match &mut self.network {
            None => Some((now + secs(self.config.link_delay_s), query)),
            Some(network) => {
                let (jpeg, meta) = query.encode();
                let bytes = jpeg.len() + meta.len();
                network.send_query(now, query, bytes)
            }
        };
        if let Some((receipt, query)) = receipt {
            self.ground(now, receipt, &query);
        }
    }

    /// One input into the loop (and onto the tape).
    fn hand(&mut self, now: Nanos, input: LoopInput) {
        if let Some(tape) = &mut self.tape {
            tape.input(&input);
        }
        self.flight_loop.handle(now, input);
    }

    /// Runs the cloud's grounding job in virtual time on a query that
    /// reaches the cloud at `receipt`: the job's model calls take the
    /// simulated model's latencies, and the reply leaves when the job
    /// finishes — over the clean link it arrives a link delay later, over a
    /// network scenario the path decides.
    fn ground(&mut self, now: Nanos, receipt: Nanos, query: &GroundingQuery) {
        let mut model: &LockstepModel = &self.model;
        let (grounded, ready_at) = self
            .grounder
            .ground_in_virtual_time(query, receipt, &mut model);
        self.log.on_query(now, ready_at - receipt);
        if self.network.is_some() {
            self.at_cloud.push(AtCloud {
                ready_at,
                reply: grounded.reply,
            });
        } else {
            self.in_flight.push(InFlight {
                arrives_at: ready_at + secs(self.config.link_delay_s),
                reply: grounded.reply,
            });
        }
    }

    fn sample(&mut self) {
        let period = secs(self.config.sample_period_s).max(1);
        self.next_sample = self.world.now() + period;
        let pilot = mission_pilot(&self.flight_loop);
        let anchor_true = pilot
            .core()
            .anchor()
            .map(|a| self.world.vio().true_point(a.position).to_array());
        self.log.sample(&self.world, pilot, anchor_true);
    }
}

/// The pilot of the flight's one mission, which [`Flight::new`] starts
/// before the loop sees any input (so it is there for the whole flight).
fn mission_pilot(flight_loop: &FlightLoop) -> &Pilot {
    flight_loop
        .pilot()
        .expect("Flight::new starts the flight's mission")
}

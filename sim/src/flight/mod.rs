//! One flight of the whole system in lock-step virtual time, in one
//! process: the simulated world and vehicle, the edge's [`Pilot`] and PX4
//! offboard session, and the cloud's grounding pipeline as library code
//! calling the simulated MLLM in-process.
//!
//! ```text
//!  World (250 Hz) ──MAVLink bytes──▶ OffboardSession ──state──▶ Pilot.tick (50 Hz)
//!        ▲                                   ▲                    │ │ │
//!        └──────────MAVLink bytes────────────┘◀──setpoint/commands┘ │ │
//!  World.scan_lidar (10 Hz) ──────────────────────────▶ Pilot.on_lidar │
//!  World.render_camera (on demand) ───────────────────▶ Pilot.on_camera│
//!  Grounder (cloud lib) ◀──────────── query ───────────────────────────┘
//!     └─ LockstepModel (sim MLLM) ── reply delivered after the modelled
//!        latency + link delay ──▶ Pilot.on_reply
//! ```
//!
//! Everything the edge believes comes through the same interfaces as in a
//! real flight (MAVLink telemetry with VIO drift, LiDAR points in the
//! sensor frame, JPEG queries); the [`FlightLog`] records ground truth
//! beside it for the metrics.
//!
//! Time: the grounder runs on a current-thread runtime and answers at once;
//! the model's latency is virtual. A model answer slower than the query's
//! budget is replaced by the `deadline_exceeded` rejection the cloud would
//! have sent when the budget ran out.

mod log;
mod model;
#[cfg(test)]
mod tests;

pub use log::{EndReason, FlightLog, LogSample};
pub use model::LockstepModel;

use std::sync::Arc;

use fly0_cloud::{Config as CloudConfig, Grounder, Metrics};
use fly0_edge::pilot::{CameraFrame, Pilot, PilotCommand, PilotConfig, Tick};
use fly0_edge::px4::wire::Encoder;
use fly0_edge::px4::{
    Command, Event, OffboardSession, Px4Config, Sequence, StartOrder, VehicleState,
};
use fly0_edge::time::{secs, Nanos};
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::KeyId;
use glam::DVec3;
use thiserror::Error;

use crate::mllm::SimMllm;
use crate::scene::Scene;
use crate::world::{World, WorldConfig};

/// Why a flight could not start.
#[derive(Debug, Error)]
pub enum FlightError {
    /// The edge refused the instruction or its configuration.
    #[error("edge: {0}")]
    Pilot(#[from] fly0_edge::pilot::PilotError),
    /// The PX4 session configuration.
    #[error("px4 session: {0}")]
    Px4(#[from] fly0_edge::px4::Px4ConfigError),
    /// The cloud pipeline configuration.
    #[error("cloud: {0}")]
    Cloud(#[from] fly0_cloud::Error),
    /// The UAV id is not a valid key segment.
    #[error("uav id: {0}")]
    Uav(#[from] fly0_proto::keys::KeyIdError),
    /// The async runtime for the cloud pipeline.
    #[error("runtime: {0}")]
    Runtime(#[from] std::io::Error),
}

/// What to fly.
#[derive(Debug, Clone)]
pub struct FlightSpec {
    /// The world.
    pub scene: Scene,
    /// Start on the ground (ENU, m).
    pub start_position_m: DVec3,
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
    /// Period of the log's samples (s).
    pub sample_period_s: f64,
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
            sample_period_s: 0.02,
        }
    }
}

/// The simulated UAV's id on the wire.
pub const SIM_UAV: &str = "sim-uav";

/// Pilot tick period: the planner's 50 Hz.
const TICK: Nanos = 20_000_000;

/// A reply on its way to the edge.
struct InFlight {
    arrives_at: Nanos,
    reply: GroundingReply,
}

/// A flight in progress.
pub struct Flight {
    spec: FlightSpec,
    config: FlightConfig,
    world: World,
    session: OffboardSession,
    encoder: Encoder,
    pilot: Pilot,
    grounder: Grounder,
    model: Arc<LockstepModel>,
    runtime: tokio::runtime::Runtime,
    in_flight: Option<InFlight>,
    next_tick: Nanos,
    next_sample: Nanos,
    log: FlightLog,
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
        let pilot_config = PilotConfig {
            body_from_camera: world_config.camera.body_from_camera,
            body_from_lidar: world_config.lidar.body_from_lidar,
            ..config.pilot.clone()
        };
        let uav = KeyId::new(SIM_UAV)?;
        let pilot = Pilot::new(&spec.instruction, uav, pilot_config)?;
        let model = Arc::new(LockstepModel::new(mllm));
        let mut cloud = config.cloud.clone();
        cloud.mllm.model = model.model().to_owned();
        let grounder =
            Grounder::with_endpoint(&cloud, model.clone(), Arc::new(Metrics::default()))?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()?;
        let log = FlightLog::new(&spec);
        Ok(Flight {
            session: OffboardSession::new(Px4Config::default())?,
            encoder: Encoder::new(1, 191),
            world,
            pilot,
            grounder,
            model,
            runtime,
            in_flight: None,
            next_tick: 0,
            next_sample: 0,
            log,
            spec,
            config,
        })
    }

    /// The world (ground truth).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The edge.
    pub fn pilot(&self) -> &Pilot {
        &self.pilot
    }

    /// The log so far.
    pub fn log(&self) -> &FlightLog {
        &self.log
    }

    /// Flies until the mission ends, the vehicle collides, or the time
    /// budget runs out; `progress` is called at every log sample.
    pub fn run(mut self, mut progress: impl FnMut(&Flight)) -> FlightLog {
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
        self.log.finish(reason, &self.world, &self.pilot);
        self.log
    }

    fn end_reason(&self, budget: Nanos) -> Option<EndReason> {
        if self.world.metrics().collision_steps > 0 {
            Some(EndReason::Collision)
        } else if self.pilot.is_finished() {
            Some(EndReason::Mission(self.pilot.mode()))
        } else if self.world.now() >= budget {
            Some(EndReason::TimeBudget)
        } else {
            None
        }
    }

    /// One physics step, and whatever the edge does at this instant.
    fn step(&mut self) {
        let now = self.world.now();
        for message in self.session.poll(now) {
            let bytes = self.encoder.encode(&message);
            self.world.receive(&bytes);
        }
        let out = self.world.step();
        let now = self.world.now();
        for datagram in &out.mavlink {
            self.session.handle_datagram(now, datagram);
        }
        for event in self.session.take_events() {
            // As the edge service does: a refused start is asked again later.
            if let Event::SequenceFinished {
                sequence: Sequence::StartOffboard(_),
                result: Err(error),
            } = event
            {
                tracing::warn!(?error, "PX4 refused the start sequence");
                self.pilot.on_start_refused(now);
            }
        }
        if let (Some(scan), Some(state)) = (out.lidar, self.session.vehicle_state()) {
            if let Err(error) =
                self.pilot
                    .on_lidar(&scan.points_in_lidar, &state.world_from_body, scan.stamp)
            {
                tracing::debug!(%error, "scan refused");
            }
        }
        if self.in_flight.as_ref().is_some_and(|f| f.arrives_at <= now) {
            if let Some(f) = self.in_flight.take() {
                self.log.on_reply(now, self.pilot.on_reply(now, &f.reply));
            }
        }
        if now >= self.next_tick {
            self.next_tick = now + TICK;
            self.tick(now);
        }
    }

    fn tick(&mut self, now: Nanos) {
        let state = self.session.vehicle_state();
        if let Some(state) = state.filter(|_| self.pilot.capture_wanted(now)) {
            self.capture(now, &state);
        }
        let tick = self
            .pilot
            .tick(now, state.as_ref(), self.session.link_status());
        self.apply(now, &tick);
        if let Some(query) = &tick.query {
            self.ground(now, query);
        }
        self.log.on_tick(now, &tick, &self.pilot);
    }

    fn capture(&mut self, now: Nanos, state: &VehicleState) {
        let frame = self.world.render_camera();
        let depth = match frame.depth_frame() {
            Ok(depth) => depth,
            Err(error) => {
                tracing::warn!(%error, "rendered frame has no usable depth");
                return;
            }
        };
        let frame = CameraFrame {
            stamp: now,
            rgb: frame.rgb,
            depth,
            intrinsics: self.config.world.camera.intrinsics,
            world_from_body: state.world_from_body,
        };
        if let Err(error) = self.pilot.on_camera(frame) {
            tracing::warn!(%error, "frame refused");
        }
    }

    fn apply(&mut self, now: Nanos, tick: &Tick) {
        match tick.setpoint {
            Some(setpoint) => self.session.set_setpoint(now, setpoint),
            None => self.session.stop_setpoints(),
        }
        for command in &tick.commands {
            match command {
                PilotCommand::StartOffboard => {
                    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
                    if let Err(error) = self.session.start_sequence(now, start) {
                        tracing::warn!(%error, "offboard start refused");
                        self.pilot.on_start_refused(now);
                    }
                }
                PilotCommand::Land => {
                    self.session.send_command(now, Command::Land);
                }
            }
        }
    }

    /// Runs the cloud pipeline on a query and schedules its reply.
    fn ground(&mut self, now: Nanos, query: &GroundingQuery) {
        let receipt = self.grounder.now_nanos();
        let mut reply = self
            .runtime
            .block_on(self.grounder.ground(query, receipt))
            .reply;
        let model_nanos = self.model.take_spent();
        let link = secs(self.config.link_delay_s);
        let budget = secs(f64::from(query.budget_ms()) / 1000.0);
        let cloud_nanos = if model_nanos > budget {
            reply.outcome = Outcome::Rejected {
                reason: RejectionReason::DeadlineExceeded,
                detail: format!(
                    "model call abandoned at the {} ms deadline",
                    query.budget_ms()
                ),
            };
            budget
        } else {
            model_nanos
        };
        self.log.on_query(now, cloud_nanos);
        self.in_flight = Some(InFlight {
            arrives_at: now + 2 * link + cloud_nanos,
            reply,
        });
    }

    fn sample(&mut self) {
        let period = secs(self.config.sample_period_s).max(1);
        self.next_sample = self.world.now() + period;
        let anchor_true = self
            .pilot
            .core()
            .anchor()
            .map(|a| self.world.vio().true_point(a.position).to_array());
        self.log.sample(&self.world, &self.pilot, anchor_true);
    }
}

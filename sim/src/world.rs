//! The simulated world in lock-step: scene, vehicle, autopilot, VIO and
//! sensors advanced by [`World::step`] in virtual time, one physics period
//! at a time. Nothing here reads a clock: the same scene, configuration and
//! inputs give the same outputs, bit for bit.
//!
//! One step (default 250 Hz):
//!
//! ```text
//!  queued MAVLink in ─▶ autopilot.handle_datagram(now)
//!  autopilot.poll(now, estimate) ─▶ MAVLink out + demand
//!  vehicle.step(dt, demand, estimate)      (true dynamics)
//!  now += dt; vio.advance(dt, truth)
//!  parry clearance of the 0.25 m body ─▶ min clearance, collisions
//!  LiDAR at 10 Hz, camera at the configured rate, VIO pose at 30 Hz
//! ```

use fly0_edge::geometry::Pose;
use fly0_edge::time::{secs, Nanos};
use nalgebra::Vector3;

use crate::autopilot::{Autopilot, AutopilotConfig, VehicleView};
use crate::camera::{render, CameraConfig, RgbdFrame};
use crate::collision::{Clearance, CollisionWorld};
use crate::lidar::{scan, LidarConfig, LidarScan};
use crate::scene::Scene;
use crate::trace::Tracer;
use crate::vehicle::{Vehicle, VehicleConfig, VehicleState};
use crate::vio::{Vio, VioConfig};

/// Everything that parameterises a world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldConfig {
    /// Physics and controller rate (Hz).
    pub physics_rate_hz: f64,
    /// LiDAR scan rate (Hz); 0 disables the LiDAR.
    pub lidar_rate_hz: f64,
    /// Camera frame rate (Hz); 0 disables the camera.
    pub camera_rate_hz: f64,
    /// VIO pose rate (Hz); 0 disables it.
    pub vio_rate_hz: f64,
    /// Camera.
    pub camera: CameraConfig,
    /// LiDAR.
    pub lidar: LidarConfig,
    /// VIO drift.
    pub vio: VioConfig,
    /// Vehicle and controller.
    pub vehicle: VehicleConfig,
    /// Autopilot.
    pub autopilot: AutopilotConfig,
    /// Where the vehicle starts, on the ground (m, ENU).
    pub start_position_m: Vector3<f64>,
    /// Its heading at the start (rad, ENU).
    pub start_yaw_rad: f64,
    /// Seed for every noise source (overrides the sensors' own seeds).
    pub seed: u64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            physics_rate_hz: 250.0,
            lidar_rate_hz: 10.0,
            camera_rate_hz: 0.5,
            vio_rate_hz: 30.0,
            camera: CameraConfig::default(),
            lidar: LidarConfig::default(),
            vio: VioConfig::default(),
            vehicle: VehicleConfig::default(),
            autopilot: AutopilotConfig::default(),
            start_position_m: Vector3::zeros(),
            start_yaw_rad: std::f64::consts::FRAC_PI_2,
            seed: 0,
        }
    }
}

/// What one step produced.
#[derive(Debug, Clone, Default)]
pub struct StepOutput {
    /// MAVLink datagrams from the autopilot.
    pub mavlink: Vec<Vec<u8>>,
    /// A LiDAR scan, when one was due.
    pub lidar: Option<LidarScan>,
    /// A camera frame, when one was due.
    pub camera: Option<RgbdFrame>,
    /// A VIO pose estimate (with its stamp), when one was due.
    pub vio: Option<(Nanos, Pose)>,
}

/// Safety figures of the flight so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightMetrics {
    /// Smallest obstacle clearance of the body while airborne (m).
    pub min_clearance_m: f64,
    /// Steps in which the body intersected an obstacle.
    pub collision_steps: u64,
    /// When the first collision happened.
    pub first_collision: Option<Nanos>,
    /// Path length flown (m, ground truth).
    pub path_length_m: f64,
}

/// The lock-step world.
pub struct World {
    config: WorldConfig,
    scene: Scene,
    tracer: Tracer,
    collision: CollisionWorld,
    vehicle: Vehicle,
    vio: Vio,
    autopilot: Autopilot,
    now: Nanos,
    dt: Nanos,
    inbox: Vec<Vec<u8>>,
    next_lidar: Nanos,
    next_camera: Nanos,
    next_vio: Nanos,
    lidar_scans: u64,
    metrics: FlightMetrics,
    last_clearance: Clearance,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("scene", &self.scene.name)
            .field("now", &self.now)
            .finish_non_exhaustive()
    }
}

fn period(rate_hz: f64) -> Option<Nanos> {
    (rate_hz.is_finite() && rate_hz > 0.0).then(|| secs(1.0 / rate_hz).max(1))
}

impl World {
    /// A world at time 0 with the vehicle on the ground, disarmed.
    pub fn new(scene: Scene, config: WorldConfig) -> Self {
        let mut config = config;
        config.camera.seed = config.seed;
        config.lidar.seed = config.seed;
        config.vio.seed = config.seed;
        let tracer = Tracer::new(&scene);
        let collision = CollisionWorld::new(&scene);
        let start = VehicleState::at_rest(config.start_position_m, config.start_yaw_rad);
        let vehicle = Vehicle::new(config.vehicle, start);
        let vio = Vio::new(config.vio);
        let autopilot = Autopilot::new(config.autopilot, vio.estimate_point(start.position));
        let last_clearance = collision.clearance(start.position, config.vehicle.body_radius_m, 0.0);
        World {
            dt: period(config.physics_rate_hz).unwrap_or(4_000_000),
            config,
            scene,
            tracer,
            collision,
            vehicle,
            vio,
            autopilot,
            now: 0,
            inbox: Vec::new(),
            next_lidar: 0,
            next_camera: 0,
            next_vio: 0,
            lidar_scans: 0,
            metrics: FlightMetrics {
                min_clearance_m: f64::INFINITY,
                collision_steps: 0,
                first_collision: None,
                path_length_m: 0.0,
            },
            last_clearance,
        }
    }

    /// Virtual time.
    pub fn now(&self) -> Nanos {
        self.now
    }

    /// The physics period.
    pub fn dt(&self) -> Nanos {
        self.dt
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The configuration in force (with the seed applied).
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The true vehicle state.
    pub fn vehicle(&self) -> &VehicleState {
        self.vehicle.state()
    }

    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    /// The estimator.
    pub fn vio(&self) -> &Vio {
        &self.vio
    }

    /// Safety figures so far.
    pub fn metrics(&self) -> FlightMetrics {
        self.metrics
    }

    /// Clearance after the last step.
    pub fn clearance(&self) -> Clearance {
        self.last_clearance
    }

    /// The parry world (for extra queries).
    pub fn collision(&self) -> &CollisionWorld {
        &self.collision
    }

    /// Queues a MAVLink datagram for the autopilot (delivered at the start
    /// of the next step).
    pub fn receive(&mut self, datagram: &[u8]) {
        self.inbox.push(datagram.to_vec());
    }

    fn scene_time(&self) -> f64 {
        self.now as f64 * 1e-9
    }

    fn view(&self) -> VehicleView {
        let s = self.vehicle.state();
        let est = self.vio.estimate(&s.pose());
        VehicleView {
            position: est.translation(),
            velocity: self.vio.estimate_vector(s.velocity),
            attitude: est.rotation(),
            angular_rate: s.angular_rate,
            landed: s.landed,
        }
    }

    /// Renders the camera now (whatever the schedule).
    pub fn render_camera(&self) -> RgbdFrame {
        let snapshot = self.tracer.at(self.scene_time());
        render(
            &self.config.camera,
            &snapshot,
            &self.vehicle.state().pose(),
            self.now,
        )
    }

    /// Scans the LiDAR now (whatever the schedule).
    pub fn scan_lidar(&mut self) -> LidarScan {
        let snapshot = self.tracer.at(self.scene_time());
        let s = scan(
            &self.config.lidar,
            &snapshot,
            &self.vehicle.state().pose(),
            self.now,
            self.lidar_scans,
        );
        self.lidar_scans += 1;
        s
    }

    /// Advances one physics period.
    pub fn step(&mut self) -> StepOutput {
        let view = self.view();
        for datagram in std::mem::take(&mut self.inbox) {
            self.autopilot.handle_datagram(self.now, &datagram, &view);
        }
        let (mavlink, demand) = self.autopilot.poll(self.now, &view);
        let before = self.vehicle.state().position;
        let dt_s = self.dt as f64 * 1e-9;
        self.vehicle.step(
            dt_s,
            &demand,
            (view.position, view.velocity, {
                let f = view.attitude * Vector3::x();
                f.y.atan2(f.x)
            }),
        );
        self.now += self.dt;
        let state = *self.vehicle.state();
        self.vio.advance(dt_s, state.position);
        self.metrics.path_length_m += (state.position - before).norm();
        let clearance = self.collision.clearance(
            state.position,
            self.config.vehicle.body_radius_m,
            self.scene_time(),
        );
        if !state.landed {
            self.metrics.min_clearance_m = self.metrics.min_clearance_m.min(clearance.obstacle_m);
        }
        if clearance.colliding() {
            self.metrics.collision_steps += 1;
            self.metrics.first_collision.get_or_insert(self.now);
        }
        self.last_clearance = clearance;
        let mut out = StepOutput {
            mavlink,
            ..StepOutput::default()
        };
        if let Some(p) = period(self.config.lidar_rate_hz) {
            if self.now >= self.next_lidar {
                self.next_lidar += p;
                out.lidar = Some(self.scan_lidar());
            }
        }
        if let Some(p) = period(self.config.camera_rate_hz) {
            if self.now >= self.next_camera {
                self.next_camera += p;
                out.camera = Some(self.render_camera());
            }
        }
        if let Some(p) = period(self.config.vio_rate_hz) {
            if self.now >= self.next_vio {
                self.next_vio += p;
                out.vio = Some((self.now, self.vio.measure(&state.pose(), self.now)));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::generate::generate;
    use crate::scene::SceneKind;
    use fly0_edge::camera::Intrinsics;

    fn small_world(seed: u64) -> World {
        let mut config = WorldConfig {
            camera_rate_hz: 4.0,
            seed,
            ..WorldConfig::default()
        };
        config.camera.intrinsics = Intrinsics {
            fx: 80.0,
            fy: 80.0,
            cx: 64.0,
            cy: 64.0,
            width: 128,
            height: 128,
        };
        World::new(generate(SceneKind::Street, 6).expect("scene"), config)
    }

    /// Same seed: the same sensor data and states, bit for bit; another
    /// seed: other noise.
    #[test]
    fn lockstep_is_deterministic_for_a_seed() {
        let run = |seed| {
            let mut w = small_world(seed);
            let mut frames = Vec::new();
            let mut scans = Vec::new();
            let mut vio = Vec::new();
            for _ in 0..250 {
                let out = w.step();
                frames.extend(out.camera.map(|f| {
                    (
                        f.rgb,
                        f.instance,
                        f.depth_m.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                    )
                }));
                scans.extend(out.lidar.map(|s| s.points_in_lidar));
                vio.extend(out.vio);
            }
            (frames, scans, vio, *w.vehicle())
        };
        let a = run(1);
        let b = run(1);
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1);
        assert_eq!(a.2, b.2);
        assert_eq!(a.3, b.3);
        // Steps end at 0.004 … 1.000 s; schedules start at the first step and
        // include t = 1 s.
        assert_eq!(a.0.len(), 5, "camera at 4 Hz for 1 s");
        assert_eq!(a.1.len(), 11, "LiDAR at 10 Hz for 1 s");
        assert_eq!(a.2.len(), 31, "VIO at 30 Hz for 1 s");
        let c = run(2);
        assert_ne!(a.1, c.1, "another seed, other range noise");
    }
}

//! Times a 30 s lock-step flight (physics 250 Hz, LiDAR 10 Hz, camera
//! 0.5 Hz, VIO 30 Hz) flown by the edge's `OffboardSession`, and the share
//! of each sensor. Not a test: run it in release on an idle machine.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example lockstep_timing
//! ```

use std::time::Instant;

use fly0_sim::world::{World, WorldConfig};

#[path = "common/setpoint_flight.rs"]
mod setpoint_flight;

fn run(config: WorldConfig) -> (f64, World) {
    let scene = setpoint_flight::campus();
    let started = Instant::now();
    let world = setpoint_flight::fly_30s(scene, config, |_, _| {});
    (started.elapsed().as_secs_f64(), world)
}

fn main() {
    let full = WorldConfig::default();
    let (t_full, world) = run(full);
    let (t_no_cam, _) = run(WorldConfig {
        camera_rate_hz: 0.0,
        ..full
    });
    let (t_bare, _) = run(WorldConfig {
        camera_rate_hz: 0.0,
        lidar_rate_hz: 0.0,
        ..full
    });
    println!(
        "30 s flight: {t_full:.3} s wall, {:.1}x real time",
        30.0 / t_full
    );
    println!("  physics + autopilot + VIO + clearance: {t_bare:.3} s");
    println!("  LiDAR (300 scans): {:.3} s", t_no_cam - t_bare);
    println!("  camera (15 frames): {:.3} s", t_full - t_no_cam);
    println!(
        "  final position {}, min clearance {:.2} m",
        world.vehicle().position,
        world.metrics().min_clearance_m
    );
}

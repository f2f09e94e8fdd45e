//! Times a 30 s lock-step flight (physics 250 Hz, LiDAR 10 Hz, camera
//! 0.5 Hz, VIO 30 Hz) flown by the edge's `OffboardSession`, and the share
//! of each sensor. Not a test: run it in release on an idle machine.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example lockstep_timing
//! ```

use std::time::Instant;

use fly0_edge::px4::wire::Encoder;
use fly0_edge::px4::{OffboardSession, Px4Config, Sequence, Setpoint, StartOrder};
use fly0_edge::time::secs;
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::SceneKind;
use fly0_sim::world::{World, WorldConfig};
use glam::DVec3;

fn run(config: WorldConfig) -> (f64, World) {
    let scene = generate(SceneKind::Campus, 1).expect("scene");
    let started = Instant::now();
    let mut world = World::new(scene, config);
    let mut session = OffboardSession::new(Px4Config::default()).expect("session");
    let mut encoder = Encoder::new(1, 191);
    let goal = DVec3::new(0.0, 4.0, 4.0);
    let mut flying = false;
    while world.now() < secs(30.0) {
        let now = world.now();
        if session.vehicle_state().is_some() && (!flying || now % 20_000_000 == 0) {
            session.set_setpoint(now, Setpoint::hold(goal, 1.57).expect("setpoint"));
            if !flying {
                let _ = session
                    .start_sequence(now, Sequence::StartOffboard(StartOrder::OffboardThenArm));
                flying = true;
            }
        }
        for m in session.poll(now) {
            world.receive(&encoder.encode(&m));
        }
        let out = world.step();
        for d in &out.mavlink {
            session.handle_datagram(world.now(), d);
        }
    }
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

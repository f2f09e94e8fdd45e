//! The 30 s lock-step flight the timing examples share: a campus (seed 1),
//! the edge's `OffboardSession` starting offboard at the first telemetry and
//! holding a setpoint 4 m north, 4 m up, re-sent at 50 Hz.

use fly0_edge::px4::wire::Encoder;
use fly0_edge::px4::{OffboardSession, Px4Config, Sequence, Setpoint, StartOrder};
use fly0_edge::time::{secs, Nanos};
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::{Scene, SceneKind};
use fly0_sim::world::{World, WorldConfig};
use nalgebra::Vector3;

/// The flight's scene.
pub fn campus() -> Scene {
    generate(SceneKind::Campus, 1).expect("scene")
}

/// Flies 30 s of virtual time in `scene`; `before_step(world, now)` runs
/// before every physics step. Returns the world at the end.
pub fn fly_30s(
    scene: Scene,
    config: WorldConfig,
    mut before_step: impl FnMut(&mut World, Nanos),
) -> World {
    let mut world = World::new(scene, config);
    let mut session = OffboardSession::new(Px4Config::default()).expect("session");
    let mut encoder = Encoder::new(1, 191);
    let goal = Vector3::new(0.0, 4.0, 4.0);
    let mut flying = false;
    while world.now() < secs(30.0) {
        let now = world.now();
        before_step(&mut world, now);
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
    world
}

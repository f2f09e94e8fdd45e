//! The edge's own PX4 offboard session (`fly0_edge::px4::OffboardSession`,
//! sans-I/O) flies the simulated vehicle in lock-step virtual time: the
//! bytes each side emits are handed to the other, nothing else. This checks
//! that the autopilot speaks the MAVLink the edge expects (heartbeats,
//! custom modes, acks, telemetry) and that the vehicle does what PX4 would.

use fly0_edge::px4::wire::Encoder;
use fly0_edge::px4::{
    AutoSubMode, Command, CommandOutcome, Event, FlightMode, OffboardSession, Px4Config, Sequence,
    Setpoint, StartOrder,
};
use fly0_edge::time::{secs, Nanos};
use fly0_sim::scene::{Class, Scene, SceneKind, SceneObject};
use fly0_sim::vio::VioConfig;
use fly0_sim::world::{World, WorldConfig};
use nalgebra::Vector3;

/// A yard with a building east, a tree north and a walker: obstacles near
/// the flight, none on its path.
fn yard() -> Scene {
    let mut walker = SceneObject::new(Class::Pedestrian, [-10.0, -6.0, 0.0], 0.0, [0.5, 0.4, 1.75]);
    walker.motion = Some(fly0_sim::scene::Motion {
        waypoints_m: vec![[10.0, -6.0]],
        speed_m_s: 1.2,
    });
    Scene {
        name: "yard".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [60.0, 60.0],
        objects: vec![
            SceneObject::new(Class::Building, [16.0, 4.0, 0.0], 0.0, [6.0, 10.0, 8.0]),
            SceneObject::new(Class::Tree, [2.0, 10.0, 0.0], 0.0, [3.0, 3.0, 6.0]),
            SceneObject::new(Class::LampPost, [6.0, 0.0, 0.0], 0.0, [0.6, 0.4, 5.0]),
            walker,
        ],
    }
}

struct Harness {
    world: World,
    session: OffboardSession,
    encoder: Encoder,
    events: Vec<(Nanos, Event)>,
    wire_log: Vec<u8>,
}

impl Harness {
    fn new(vio: VioConfig) -> Self {
        let scene = yard();
        let config = WorldConfig {
            camera_rate_hz: 0.0,
            vio,
            seed: 9,
            ..WorldConfig::default()
        };
        Harness {
            world: World::new(scene, config),
            session: OffboardSession::new(Px4Config::default()).expect("session"),
            encoder: Encoder::new(1, 191),
            events: Vec::new(),
            wire_log: Vec::new(),
        }
    }

    fn now(&self) -> Nanos {
        self.world.now()
    }

    fn step(&mut self) {
        let now = self.world.now();
        for message in self.session.poll(now) {
            let bytes = self.encoder.encode(&message);
            self.wire_log.extend(&bytes);
            self.world.receive(&bytes);
        }
        let out = self.world.step();
        for d in out.mavlink {
            self.wire_log.extend(&d);
            self.session.handle_datagram(self.world.now(), &d);
        }
        let now = self.world.now();
        self.events
            .extend(self.session.take_events().into_iter().map(|e| (now, e)));
    }

    fn run_for(&mut self, seconds: f64) {
        let end = self.now() + secs(seconds);
        while self.now() < end {
            self.step();
        }
    }

    /// Steps until `pred` holds, at most `seconds` of virtual time.
    fn run_until(&mut self, seconds: f64, what: &str, mut pred: impl FnMut(&Harness) -> bool) {
        let end = self.now() + secs(seconds);
        while !pred(self) {
            assert!(
                self.now() < end,
                "timed out waiting for {what}; events {:?}",
                self.events
            );
            self.step();
        }
    }

    fn sequence_ok(&self, sequence: Sequence) -> bool {
        self.events.iter().any(|(_, e)| {
            matches!(e, Event::SequenceFinished { sequence: s, result: Ok(()) } if *s == sequence)
        })
    }
}

/// Offboard take-off, a position setpoint, then land: the full sequence.
fn fly(vio: VioConfig) -> Harness {
    let mut h = Harness::new(vio);
    h.run_until(3.0, "vehicle state", |h| {
        h.session.vehicle_state().is_some()
    });
    let state = h.session.vehicle_state().expect("state");
    assert_eq!(
        state.mode,
        FlightMode::Position(fly0_edge::px4::PositionSubMode::Position)
    );
    assert!(!state.armed);
    assert!(state.position_enu.norm() < 0.1);
    // Hover 3 m above the start, then start offboard (stream ≥ 1.1 s, OFFBOARD, arm).
    let now = h.now();
    let hover =
        Setpoint::hold(Vector3::new(0.0, 0.0, 3.0), std::f64::consts::FRAC_PI_2).expect("sp");
    h.session.set_setpoint(now, hover);
    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
    h.session.start_sequence(now, start).expect("start");
    h.run_until(5.0, "offboard + armed", |h| h.sequence_ok(start));
    // The OFFBOARD command went out no earlier than 1.1 s after the stream began.
    h.run_until(8.0, "hover altitude", |h| {
        (h.world.vehicle().position.z - 3.0).abs() < 0.1
    });
    assert_eq!(
        h.world.autopilot().mode(),
        fly0_sim::autopilot::Mode::Offboard
    );
    // Fly to a point 8 m east, 4 m north, 4 m up, streaming at 50 Hz.
    let goal = Vector3::new(8.0, 4.0, 4.0);
    let end = h.now() + secs(12.0);
    while h.now() < end {
        let now = h.now();
        if now % 20_000_000 == 0 {
            let sp = Setpoint::hold(goal, 0.0).expect("sp");
            h.session.set_setpoint(now, sp);
        }
        h.step();
    }
    let reported = h.session.vehicle_state().expect("state");
    assert!(
        (reported.position_enu - goal).norm() < 0.15,
        "reported {}",
        reported.position_enu
    );
    assert!(reported.world_from_body.yaw_rad().abs() < 0.05);
    // Land: AUTO.LAND, touchdown, auto-disarm.
    let now = h.now();
    h.session.send_command(now, Command::Land);
    h.run_until(20.0, "landed and disarmed", |h| {
        !h.world.autopilot().armed()
    });
    assert!(h.world.vehicle().landed);
    assert!(h.events.iter().any(|(_, e)| matches!(
        e,
        Event::ModeChanged {
            to: FlightMode::Auto(AutoSubMode::Land),
            ..
        }
    )));
    assert!(h.events.iter().any(|(_, e)| matches!(
        e,
        Event::CommandFinished {
            command: Command::Land,
            outcome: CommandOutcome::Accepted,
            ..
        }
    )));
    assert!(h
        .events
        .iter()
        .any(|(_, e)| matches!(e, Event::ArmedChanged { armed: false })));
    h
}

#[test]
fn edge_session_flies_the_vehicle_offboard_and_lands() {
    let h = fly(VioConfig::perfect());
    let truth = h.world.vehicle().position;
    assert!(
        (truth.xy() - Vector3::new(8.0, 4.0, 0.0).xy()).norm() < 0.3,
        "{truth}"
    );
    let m = h.world.metrics();
    assert_eq!(m.collision_steps, 0);
    assert!(m.min_clearance_m > 0.5, "{m:?}");
    assert!(m.path_length_m > 9.0);
    let counters = h.world.autopilot().counters();
    assert_eq!(counters.bad_frames, 0);
    assert_eq!(counters.setpoints_refused, 0);
    assert!(counters.setpoints > 500);
    // The edge refused none of our telemetry.
    assert_eq!(
        h.session.counters().dropped(),
        0,
        "{:?}",
        h.session.counters()
    );
}

#[test]
fn with_vio_drift_truth_and_belief_differ_and_runs_are_deterministic() {
    let a = fly(VioConfig::default());
    let b = fly(VioConfig::default());
    assert_eq!(a.wire_log, b.wire_log, "same seed, same bytes");
    assert_eq!(a.world.vehicle(), b.world.vehicle());
    let (drift, _) = a.world.vio().drift();
    assert!(drift.norm() > 1e-3, "{drift}");
}

#[test]
fn auto_takeoff_then_offboard_then_rtl() {
    let mut h = Harness::new(VioConfig::perfect());
    h.run_until(3.0, "vehicle state", |h| {
        h.session.vehicle_state().is_some()
    });
    let now = h.now();
    let takeoff = Sequence::TakeOff {
        altitude_amsl_m: None,
    };
    h.session.start_sequence(now, takeoff).expect("takeoff");
    h.run_until(5.0, "take-off accepted", |h| h.sequence_ok(takeoff));
    h.run_until(10.0, "HOLD at 2.5 m", |h| {
        h.session
            .vehicle_state()
            .is_some_and(|s| s.mode == FlightMode::Auto(AutoSubMode::Loiter))
    });
    assert!((h.world.vehicle().position.z - 2.5).abs() < 0.3);
    let now = h.now();
    let sp = Setpoint::hold(Vector3::new(-3.0, 2.0, 3.0), 1.0).expect("sp");
    h.session.set_setpoint(now, sp);
    let start = Sequence::StartOffboard(StartOrder::ArmThenOffboard);
    h.session.start_sequence(now, start).expect("offboard");
    h.run_until(5.0, "offboard", |h| h.sequence_ok(start));
    h.run_for(6.0);
    assert!((h.world.vehicle().position - Vector3::new(-3.0, 2.0, 3.0)).norm() < 0.2);
    // Stop streaming: PX4 holds after 1 s (offboard loss).
    h.session.stop_setpoints();
    h.run_for(1.5);
    assert_eq!(h.world.autopilot().mode(), fly0_sim::autopilot::Mode::Hold);
    assert_eq!(h.world.autopilot().counters().offboard_losses, 1);
    let now = h.now();
    h.session.send_command(now, Command::ReturnToLaunch);
    h.run_until(40.0, "home and disarmed", |h| !h.world.autopilot().armed());
    let p = h.world.vehicle().position;
    assert!(p.xy().norm() < 0.6, "{p}");
    assert!(h.world.metrics().min_clearance_m > 0.3);
}

#[test]
fn flying_into_the_building_is_detected_as_a_collision() {
    let mut h = Harness::new(VioConfig::perfect());
    h.run_until(3.0, "vehicle state", |h| {
        h.session.vehicle_state().is_some()
    });
    let now = h.now();
    // The building's west face is at x = 13 m, 2 m high setpoint behind it.
    let through = Setpoint::hold(Vector3::new(20.0, 4.0, 3.0), 0.0).expect("sp");
    h.session.set_setpoint(now, through);
    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
    h.session.start_sequence(now, start).expect("start");
    h.run_until(5.0, "offboard", |h| h.sequence_ok(start));
    h.run_until(20.0, "a collision", |h| {
        h.world.metrics().first_collision.is_some()
    });
    let m = h.world.metrics();
    assert!(m.collision_steps > 0);
    assert_eq!(m.min_clearance_m, 0.0);
    // The body touches the face: its centre is within the body radius of x = 13.
    let x = h.world.vehicle().position.x;
    assert!((x - 13.0).abs() < 0.3, "x {x}");
    assert!(h.world.clearance().colliding());
}

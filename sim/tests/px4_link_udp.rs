//! Real time over UDP: the edge's `Px4Link` (its socket pump and wall
//! clock) flies the simulated vehicle run by `fly0_sim::realtime` on
//! 127.0.0.1. Every wait is bounded.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fly0_edge::px4::{
    AutoSubMode, Command, CommandOutcome, Event, FlightMode, Px4Config, Px4Link, Sequence,
    Setpoint, StartOrder,
};
use fly0_sim::autopilot::udp::UdpLink;
use fly0_sim::realtime::{run, RealtimeOptions};
use fly0_sim::scene::{Scene, SceneKind};
use fly0_sim::vio::VioConfig;
use fly0_sim::world::{World, WorldConfig};
use nalgebra::Vector3;

fn wait_for(link: &Px4Link, timeout: Duration, what: &str, mut pred: impl FnMut(&Event) -> bool) {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "timed out waiting for {what}");
        if let Some(e) = link.next_event(left.min(Duration::from_millis(100))) {
            if pred(&e) {
                return;
            }
        }
    }
}

fn wait_state(
    link: &Px4Link,
    timeout: Duration,
    what: &str,
    mut pred: impl FnMut(&fly0_edge::px4::VehicleState) -> bool,
) {
    let deadline = Instant::now() + timeout;
    loop {
        if link.vehicle_state().is_some_and(|s| pred(&s)) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {:?}",
            link.vehicle_state()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn px4_link_takes_off_flies_offboard_and_lands_over_udp() {
    let scene = Scene {
        name: "empty".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [40.0, 40.0],
        objects: Vec::new(),
    };
    let config = WorldConfig {
        camera_rate_hz: 0.0,
        lidar_rate_hz: 0.0,
        vio: VioConfig::perfect(),
        ..WorldConfig::default()
    };
    let mut world = World::new(scene, config);
    let local: SocketAddr = "127.0.0.1:0".parse().expect("addr");
    let mut udp = UdpLink::bind(local, None).expect("bind");
    let port = udp.local_addr().expect("addr").port();
    let stop = Arc::new(AtomicBool::new(false));
    let options = RealtimeOptions {
        speed: 1.0,
        duration_s: Some(90.0),
        frames_dir: None,
        stop: Some(stop.clone()),
    };
    let sim = std::thread::spawn(move || {
        let report = run(&mut world, &mut udp, &options).expect("run");
        (report, world.metrics(), world.autopilot().armed())
    });

    let link = Px4Link::open(Px4Config {
        connection: format!("udpout:127.0.0.1:{port}"),
        ..Px4Config::default()
    })
    .expect("open link");
    wait_for(&link, Duration::from_secs(10), "link", |e| {
        matches!(e, Event::LinkEstablished)
    });
    let takeoff = Sequence::TakeOff {
        altitude_amsl_m: None,
    };
    link.start_sequence(takeoff).expect("takeoff");
    wait_for(&link, Duration::from_secs(10), "take-off sequence", |e| {
        matches!(e, Event::SequenceFinished { result: Ok(()), .. })
    });
    wait_state(&link, Duration::from_secs(15), "hold at 2.5 m", |s| {
        s.mode == FlightMode::Auto(AutoSubMode::Loiter) && s.position_enu.z > 2.2
    });
    let goal = Vector3::new(3.0, -2.0, 3.5);
    link.set_setpoint(Setpoint::hold(goal, 0.0).expect("setpoint"));
    let start = Sequence::StartOffboard(StartOrder::ArmThenOffboard);
    link.start_sequence(start).expect("offboard");
    wait_for(&link, Duration::from_secs(10), "offboard sequence", |e| {
        matches!(e, Event::SequenceFinished { result: Ok(()), .. })
    });
    wait_state(&link, Duration::from_secs(15), "at the goal", |s| {
        s.mode == FlightMode::Offboard && (s.position_enu - goal).norm() < 0.2
    });
    // Telemetry rate: LOCAL_POSITION_NED refreshes the stamp at ≥ 30 Hz.
    let mut stamps = Vec::new();
    let until = Instant::now() + Duration::from_secs(1);
    while Instant::now() < until {
        if let Some(s) = link.vehicle_state() {
            if stamps.last() != Some(&s.stamp) {
                stamps.push(s.stamp);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        stamps.len() >= 30,
        "{} telemetry updates in 1 s",
        stamps.len()
    );
    link.send_command(Command::Land);
    wait_for(&link, Duration::from_secs(10), "land accepted", |e| {
        matches!(
            e,
            Event::CommandFinished {
                command: Command::Land,
                outcome: CommandOutcome::Accepted,
                ..
            }
        )
    });
    wait_state(
        &link,
        Duration::from_secs(20),
        "disarmed on the ground",
        |s| !s.armed && s.position_enu.z < 0.1,
    );
    link.close();
    stop.store(true, Ordering::Relaxed);
    let (report, metrics, armed) = sim.join().expect("sim thread");
    assert!(!armed);
    assert_eq!(metrics.collision_steps, 0);
    assert!(report.steps > 1000);
}

//! MAVSDK — a MAVLink client nobody here wrote — flies the real-time
//! simulated vehicle over UDP: arm, take-off, offboard, a position
//! setpoint, land (`mavsdk_flight.py` beside this file).
//!
//! Needs `FLY0_PYTHON` pointing at a python with the PyPI `mavsdk` package
//! (v4, the native binding; `./ci.sh` installs it from
//! `tools/python-requirements.txt`). Without it the test fails.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fly0_sim::autopilot::udp::UdpLink;
use fly0_sim::realtime::{run, RealtimeOptions};
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::SceneKind;
use fly0_sim::vio::VioConfig;
use fly0_sim::world::{World, WorldConfig};

fn python_with_mavsdk() -> String {
    common::python::python_with("mavsdk.plugins.offboard")
}

#[test]
fn mavsdk_arms_takes_off_flies_offboard_and_lands() {
    let python = python_with_mavsdk();
    // A free port for MAVSDK to listen on.
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("free port")
        .port();
    let scene = generate(SceneKind::Park, 2).expect("scene");
    let config = WorldConfig {
        camera_rate_hz: 0.0,
        vio: VioConfig::perfect(),
        ..WorldConfig::default()
    };
    let mut world = World::new(scene, config);
    let local: SocketAddr = "127.0.0.1:0".parse().expect("addr");
    let remote: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
    let mut udp = UdpLink::bind(local, Some(remote)).expect("bind");
    let stop = Arc::new(AtomicBool::new(false));
    let options = RealtimeOptions {
        speed: 1.0,
        duration_s: Some(120.0),
        frames_dir: None,
        stop: Some(stop.clone()),
    };
    let sim = std::thread::spawn(move || {
        let report = run(&mut world, &mut udp, &options).expect("run");
        (report, world.metrics(), *world.autopilot().counters())
    });

    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mavsdk_flight.py");
    let mut child = Command::new(&python)
        .arg(script)
        .arg(port.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the MAVSDK script");
    let deadline = Instant::now() + Duration::from_secs(110);
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            stop.store(true, Ordering::Relaxed);
            panic!("MAVSDK script did not finish within 110 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let output = child.wait_with_output().expect("output");
    stop.store(true, Ordering::Relaxed);
    let (_, metrics, counters) = sim.join().expect("sim thread");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        status.success(),
        "MAVSDK flight failed: {stderr}\n{stdout}\n{counters:?}"
    );
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).expect("report");
    eprintln!("MAVSDK report: {report}");
    assert_eq!(report["flight_mode_at_goal"], "OFFBOARD");
    assert_eq!(report["steps"].as_array().map(Vec::len), Some(6));
    assert_eq!(metrics.collision_steps, 0);
}

//! The `fly0-sim mllm` binary as a test server, and a frame to ground.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use fly0_edge::geometry::Pose;
use fly0_sim::camera::{render, CameraConfig};
use fly0_sim::mllm::calibrate::truth_box;
use fly0_sim::mllm::image::encode_jpeg;
use fly0_sim::scene::{object_id, Class, Scene, SceneKind, SceneObject};
use fly0_sim::trace::Tracer;
use fly0_tests::ChildGuard;
use nalgebra::Vector3;

/// The default profile's model name.
pub const MODEL: &str = "Qwen/Qwen2.5-VL-32B-Instruct";
/// Longest wait for the server or a reply.
pub const WAIT: Duration = Duration::from_secs(20);

/// The server child, killed on drop.
pub struct Server {
    // Held for its drop (kill and reap).
    _child: ChildGuard,
    /// Where it listens.
    pub addr: SocketAddr,
}

/// Starts the server on a free port with `extra` flags.
pub fn start(extra: &[&str]) -> Server {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fly0-sim"));
    command
        .args(["mllm", "--listen", "127.0.0.1:0", "--latency-scale", "0"])
        .args(extra)
        .stdout(Stdio::piped());
    let mut child = ChildGuard::spawn("fly0-sim mllm", &mut command).expect("start fly0-sim mllm");
    let stdout = child.child_mut().stdout.take().expect("stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    // On a panic the guard kills the server.
    let line = rx.recv_timeout(WAIT).unwrap_or_else(|_| {
        panic!(
            "the server printed no address within {WAIT:?}; its stderr:\n{}",
            child.stderr()
        )
    });
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|rest| rest.split('/').next())
        .and_then(|a| a.parse().ok())
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    Server {
        _child: child,
        addr,
    }
}

/// A red car 14 m ahead, seen from 2 m up: the JPEG and its instance box.
pub fn frame() -> (Vec<u8>, [f64; 4]) {
    let scene = Scene {
        name: "openai-client".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [100.0, 100.0],
        objects: vec![
            SceneObject::new(Class::Car, [14.0, 0.0, 0.0], 0.0, Class::Car.default_size()),
            SceneObject::new(
                Class::Tree,
                [18.0, -6.0, 0.0],
                0.0,
                Class::Tree.default_size(),
            ),
        ],
    };
    let tracer = Tracer::new(&scene);
    let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.0).unwrap();
    let camera = CameraConfig {
        threads: 2,
        ..CameraConfig::default()
    };
    let frame = render(&camera, &tracer.at(0.0), &body, 0);
    let jpeg = encode_jpeg(frame.width, frame.height, &frame.rgb, 85).unwrap();
    let (truth, _) = truth_box(&frame, object_id(0)).unwrap();
    (jpeg, truth)
}

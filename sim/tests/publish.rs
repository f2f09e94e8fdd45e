//! The simulator's sensors over real zenoh on loopback (scouting off),
//! received and decoded with `fly0_proto::sensors` as the edge does:
//!
//! * in process: the real-time loop (`run_with_sink`) drives a
//!   `SensorPublisher`; every frame and scan arrives, decodes, has its depth
//!   in millimetres and carries the VIO estimate of the body pose at
//!   capture — not the ground truth;
//! * the binary: `fly0-sim world --zenoh-connect …` publishes all three
//!   streams for its `--uav`, with the camera's 896×896 frames and K.
//!
//! Every wait is bounded.
#![allow(clippy::unwrap_used, missing_docs)]

use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fly0_edge::camera::Intrinsics;
use fly0_edge::geometry::Pose;
use fly0_edge::time::Nanos;
use fly0_proto::keys::{self, KeyId, Sensor};
use fly0_proto::sensors::{BodyPose, CameraMessage, LidarMessage, PoseMessage};
use fly0_proto::ZenohSettings;
use fly0_sim::autopilot::udp::UdpLink;
use fly0_sim::camera::CameraConfig;
use fly0_sim::publish::SensorPublisher;
use fly0_sim::realtime::{run_with_sink, RealtimeOptions, SensorSink};
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::SceneKind;
use fly0_sim::world::{StepOutput, World, WorldConfig};
use fly0_tests::{free_tcp_port, ChildGuard};
use nalgebra::Vector3;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

const T: Duration = Duration::from_secs(30);

fn listener(port: u16) -> zenoh::Session {
    let z = ZenohSettings {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    };
    zenoh::open(z.to_zenoh().unwrap()).wait().unwrap()
}

type Sub = Subscriber<FifoChannelHandler<Sample>>;

fn subscribe(session: &zenoh::Session, uav: &KeyId, sensor: Sensor) -> Sub {
    session
        .declare_subscriber(keys::sensor(uav, sensor))
        .wait()
        .unwrap()
}

/// Up to `n` payloads, waiting at most until `deadline`.
fn take(sub: &Sub, n: usize, deadline: Instant) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    while out.len() < n {
        let left = deadline.saturating_duration_since(Instant::now());
        match sub.recv_timeout(left) {
            Ok(Some(sample)) => out.push(sample.payload().to_bytes().into_owned()),
            _ => break,
        }
    }
    out
}

fn pose_of(b: &BodyPose) -> Pose {
    let [w, x, y, z] = b.rotation_wxyz;
    Pose::from_xyzw(Vector3::from(b.translation_m), [x, y, z, w]).unwrap()
}

/// What the world held at each published step: the estimate the header
/// must carry, the truth it must not, and the rendered depth.
#[derive(Default)]
struct Expected {
    frames: Vec<(Nanos, Pose, Pose, Vec<f32>)>,
    scans: Vec<(Nanos, Pose, usize)>,
    vio: usize,
}

struct Recording {
    publisher: SensorPublisher,
    expected: Expected,
}

impl SensorSink for Recording {
    fn on_step(&mut self, world: &World, out: &StepOutput) {
        let truth = world.vehicle().pose();
        let believed = world.vio().estimate(&truth);
        if let Some(f) = &out.camera {
            self.expected
                .frames
                .push((f.stamp, believed, truth, f.depth_m.clone()));
        }
        if let Some(s) = &out.lidar {
            self.expected
                .scans
                .push((s.stamp, believed, s.points_in_lidar.len()));
        }
        self.expected.vio += usize::from(out.vio.is_some());
        self.publisher.publish(world, out);
    }
}

fn small_world() -> World {
    let mut config = WorldConfig {
        camera_rate_hz: 4.0,
        seed: 5,
        camera: CameraConfig {
            intrinsics: Intrinsics {
                fx: 80.0,
                fy: 80.0,
                cx: 64.0,
                cy: 48.0,
                width: 128,
                height: 96,
            },
            threads: 1,
            ..CameraConfig::default()
        },
        ..WorldConfig::default()
    };
    config.lidar.points_per_scan = 2000;
    // A fast random walk: after a fraction of a second the estimate is
    // decimetres from the truth, so a header with the truth would show.
    config.vio.walk_xy_m_per_sqrt_s = 2.0;
    World::new(generate(SceneKind::Street, 6).unwrap(), config)
}

#[test]
fn realtime_loop_publishes_frames_scans_and_vio_with_the_estimated_pose() {
    let port = free_tcp_port().unwrap();
    let session = listener(port);
    let uav = KeyId::new("sim-pub").unwrap();
    let camera = subscribe(&session, &uav, Sensor::Camera);
    let lidar = subscribe(&session, &uav, Sensor::Lidar);
    let vio = subscribe(&session, &uav, Sensor::Vio);
    let z = ZenohSettings::peer_connecting_to(format!("tcp/127.0.0.1:{port}"));
    let mut publisher = SensorPublisher::open(&z, &uav).unwrap();
    let mut world = small_world();

    // Routing warm-up: VIO poses until the subscriber has one, so that the
    // run below is not published into the void.
    let deadline = Instant::now() + T;
    loop {
        let out = StepOutput {
            vio: Some((0, Pose::IDENTITY)),
            ..StepOutput::default()
        };
        publisher.publish(&world, &out);
        if vio
            .recv_timeout(Duration::from_millis(100))
            .ok()
            .flatten()
            .is_some()
        {
            break;
        }
        assert!(Instant::now() < deadline, "no route to the subscriber");
    }
    while vio.try_recv().ok().flatten().is_some() {}
    let warm_up = publisher.counters().vio;

    let mut link = UdpLink::bind("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let mut sink = Recording {
        publisher,
        expected: Expected::default(),
    };
    let options = RealtimeOptions {
        speed: 20.0,
        duration_s: Some(1.0),
        frames_dir: None,
        stop: None,
    };
    let report = run_with_sink(&mut world, &mut link, &options, Some(&mut sink)).unwrap();
    let Recording {
        publisher,
        expected,
    } = sink;
    let counters = publisher.counters();
    assert_eq!(counters.failed, 0);
    assert_eq!(counters.camera, report.frames);
    assert_eq!(counters.lidar, report.scans);
    assert_eq!(expected.frames.len(), 5, "camera at 4 Hz for 1 s");
    assert_eq!(expected.scans.len(), 11, "LiDAR at 10 Hz for 1 s");
    assert_eq!(counters.vio - warm_up, expected.vio as u64);

    let deadline = Instant::now() + T;
    let frames = take(&camera, expected.frames.len(), deadline);
    let scans = take(&lidar, expected.scans.len(), deadline);
    // Camera and LiDAR use blocking congestion control: all of them arrive.
    assert_eq!(frames.len(), expected.frames.len());
    assert_eq!(scans.len(), expected.scans.len());
    let mut drifted = 0;
    for (bytes, (stamp, believed, truth, depth_m)) in frames.iter().zip(&expected.frames) {
        let m = CameraMessage::decode(bytes).unwrap();
        assert_eq!(m.stamp_nanos, *stamp);
        assert_eq!((m.width, m.height), (128, 96));
        assert_eq!((m.k.fx, m.k.fy, m.k.cx, m.k.cy), (80.0, 80.0, 64.0, 48.0));
        assert_eq!(m.rgb.len(), 128 * 96 * 3);
        let mut valid = 0;
        for (&mm, &d) in m.depth_mm.iter().zip(depth_m) {
            if d.is_nan() {
                assert_eq!(mm, 0);
            } else {
                assert!((f64::from(mm) / 1000.0 - f64::from(d)).abs() <= 0.0005 + 1e-9);
                valid += 1;
            }
        }
        assert!(valid > 0, "a street frame has valid depth");
        let header = pose_of(&m.world_from_body.unwrap());
        assert!((header.translation() - believed.translation()).norm() < 1e-9);
        assert!(header.rotation().angle_to(&believed.rotation()) < 1e-9);
        if (header.translation() - truth.translation()).norm() > 0.01 {
            drifted += 1;
        }
    }
    assert!(
        drifted >= 4,
        "headers carry the drifting estimate, not the truth"
    );
    for (bytes, (stamp, believed, n)) in scans.iter().zip(&expected.scans) {
        let m = LidarMessage::decode(bytes).unwrap();
        assert_eq!(m.stamp_nanos, *stamp);
        assert_eq!(m.points.len(), *n);
        let header = pose_of(&m.world_from_body.unwrap());
        assert!((header.translation() - believed.translation()).norm() < 1e-9);
    }
    // VIO poses are sent with the drop policy; on loopback they arrive.
    // They were sent between the frames and scans already received: a short
    // wait is enough for any still in flight.
    let poses = take(&vio, expected.vio, Instant::now() + Duration::from_secs(2));
    eprintln!("VIO poses: {} of {} arrived", poses.len(), expected.vio);
    assert!(!poses.is_empty());
    for bytes in &poses {
        PoseMessage::decode(bytes).unwrap();
    }
    publisher.close();
}

#[test]
fn fly0_sim_world_publishes_its_sensors_on_zenoh() {
    let port = free_tcp_port().unwrap();
    let session = listener(port);
    let uav = KeyId::new("sim-cli").unwrap();
    let camera = subscribe(&session, &uav, Sensor::Camera);
    let lidar = subscribe(&session, &uav, Sensor::Lidar);
    let vio = subscribe(&session, &uav, Sensor::Vio);
    // Absorbs the autopilot's datagrams (nobody flies it here).
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let remote: SocketAddr = sink.local_addr().unwrap();
    let mut command = Command::new(env!("CARGO_BIN_EXE_fly0-sim"));
    command
        .args([
            "world",
            "--kind",
            "street",
            "--seed",
            "3",
            "--duration-s",
            "3",
        ])
        .args(["--camera-hz", "1", "--listen", "127.0.0.1:0"])
        .args(["--remote", &remote.to_string(), "--uav", uav.as_str()])
        .args(["--zenoh-connect", &format!("tcp/127.0.0.1:{port}")])
        .stdout(Stdio::piped());
    let mut child = ChildGuard::spawn("fly0-sim world", &mut command).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let frame = take(&camera, 1, deadline);
    let scan = take(&lidar, 1, deadline);
    let pose = take(&vio, 1, deadline);
    assert_eq!(
        frame.len(),
        1,
        "no camera frame from fly0-sim world; its stderr:\n{}",
        child.stderr()
    );
    let m = CameraMessage::decode(&frame[0]).unwrap();
    let k = CameraConfig::default().intrinsics;
    assert_eq!((m.width, m.height), (k.width, k.height));
    assert_eq!((m.k.fx, m.k.fy, m.k.cx, m.k.cy), (k.fx, k.fy, k.cx, k.cy));
    assert!(m.world_from_body.is_some());
    assert_eq!(scan.len(), 1, "no LiDAR scan from fly0-sim world");
    let s = LidarMessage::decode(&scan[0]).unwrap();
    assert!(!s.points.is_empty());
    assert_eq!(pose.len(), 1, "no VIO pose from fly0-sim world");
    PoseMessage::decode(&pose[0]).unwrap();

    // It stops by itself after --duration-s.
    let status = child.wait_exit(T).unwrap();
    assert!(status.success(), "{status}; stderr:\n{}", child.stderr());
    let mut out = String::new();
    let stdout = child.child_mut().stdout.as_mut().unwrap();
    std::io::Read::read_to_string(stdout, &mut out).unwrap();
    assert!(out.contains("published"), "{out}");
}

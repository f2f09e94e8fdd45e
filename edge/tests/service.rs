//! The real `fly0-edge` binary over real zenoh on loopback (scouting off):
//! the test plays the sensors, the operator and the cloud.
//!
//! * `sensors_missions_status_and_sigterm`: no vehicle (the pilot waits in
//!   `Idle`). Sensor messages reach the pilot, a malformed one is counted,
//!   a mission request gets its id and clauses, a bad one a typed error, a
//!   second one replaces the idle mission, the status shows it, SIGTERM
//!   exits 0 and leaves a finished MCAP file.
//! * `a_grounding_query_reaches_the_cloud_and_its_reply_is_applied`: with
//!   the pymavlink vehicle of `px4_vehicle.py` (needs `FLY0_PYTHON`), the
//!   pilot arms into OFFBOARD, takes off (a 0 m take-off: the scripted
//!   vehicle does not move) and sends a grounding query with the clause to
//!   the one cloud replica the test announces, on that replica's addressed
//!   key. The test drops the first query unanswered (as a replica that dies
//!   does): the edge counts it and asks again; the test answers the second
//!   and the status shows the reply applied; a second mission is refused as
//!   busy; SIGTERM hands the vehicle to PX4's hold (the script
//!   acknowledges) and exits 0; `fly0-edge replay` on its MCAP file
//!   reproduces the update's decision.
//!
//! Every wait is bounded; the child processes are killed on drop.
#![allow(clippy::unwrap_used, missing_docs)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, Timings};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::keys::{self, KeyId, Sensor};
use fly0_proto::sensors::{BodyPose, CameraMessage, LidarMessage, PinholeK, PoseMessage};
use fly0_proto::{Grounding, ImageSize, Relation};
use fly0_tests::{free_tcp_port, within, ChildGuard};
use serde_json::Value;

/// Upper bound of any single wait.
const T: Duration = Duration::from_secs(30);

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fly0-edge-service-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The test's zenoh peer, listening for the edge to connect.
async fn listener(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("connect/endpoints", "[]").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    within!(T, zenoh::open(c)).unwrap()
}

fn edge(port: u16, uav: &str, config: &PathBuf, extra: &[&str]) -> ChildGuard {
    edge_with_env(port, uav, config, extra, &[])
}

fn edge_with_env(
    port: u16,
    uav: &str,
    config: &PathBuf,
    extra: &[&str],
    env: &[(&str, String)],
) -> ChildGuard {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fly0-edge"));
    command.envs(env.iter().map(|(k, v)| (*k, v.as_str())));
    command
        .args(["run", "--config"])
        .arg(config)
        .args([
            "--uav",
            uav,
            "--zenoh-connect",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .args(extra)
        .env("RUST_LOG", "info,zenoh=warn")
        .stdin(Stdio::null());
    ChildGuard::spawn("fly0-edge", &mut command).unwrap()
}

/// The pose every message carries: 5 m east, 10 m north, 3 m up (where the
/// scripted vehicle reports itself).
fn pose() -> BodyPose {
    let yaw: f64 = 1.2708; // π/2 − 0.3, the script's NED heading in ENU
    BodyPose {
        translation_m: [5.0, 10.0, 3.0],
        rotation_wxyz: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
    }
}

/// A small RGB-D frame (64×48, everything 5 m away).
fn camera(with_pose: bool) -> Vec<u8> {
    let (w, h) = (64u32, 48u32);
    CameraMessage {
        stamp_nanos: 1_000_000_000_000, // the sender's clock: ignored by the edge
        world_from_body: with_pose.then(pose),
        width: w,
        height: h,
        k: PinholeK {
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        },
        rgb: (0..w * h * 3).map(|i| (i % 251) as u8).collect(),
        depth_mm: vec![5000; (w * h) as usize],
    }
    .encode()
}

fn lidar() -> Vec<u8> {
    LidarMessage {
        stamp_nanos: 7,
        world_from_body: Some(pose()),
        points: (0..200)
            .map(|i| {
                let a = i as f32 * 0.0314;
                [6.0 * a.cos(), 6.0 * a.sin(), 0.5]
            })
            .collect(),
    }
    .encode()
}

fn vio() -> Vec<u8> {
    PoseMessage {
        stamp_nanos: 7,
        world_from_body: pose(),
    }
    .encode()
}

/// The newest status the edge published, waiting until `accept` holds.
async fn status_until(
    statuses: &zenoh::pubsub::Subscriber<
        zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
    >,
    what: &str,
    accept: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + T;
    let mut last = Value::Null;
    while Instant::now() < deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(Ok(sample)) = tokio::time::timeout(left, statuses.recv_async()).await else {
            break;
        };
        let status: Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        if accept(&status) {
            return status;
        }
        last = status;
    }
    panic!("no status with {what} within {T:?}; last: {last:#}");
}

/// Sends a mission request, retrying while the edge's queryable is not yet
/// routed. `Ok(reply JSON)` or `Err(error JSON)`.
async fn mission(session: &zenoh::Session, uav: &KeyId, text: &str) -> Result<Value, Value> {
    let deadline = Instant::now() + T;
    loop {
        let replies = within!(
            T,
            session
                .get(keys::mission(uav))
                .payload(text.to_owned())
                .timeout(Duration::from_secs(5))
        )
        .unwrap();
        if let Ok(Ok(reply)) = tokio::time::timeout(T, replies.recv_async()).await {
            return match reply.result() {
                Ok(sample) => Ok(serde_json::from_slice(&sample.payload().to_bytes()).unwrap()),
                Err(error) => {
                    let bytes = error.payload().to_bytes();
                    match serde_json::from_slice(&bytes) {
                        Ok(v) => Err(v),
                        // zenoh's own "Timeout": not answered, ask again.
                        Err(_) => {
                            assert!(Instant::now() < deadline, "mission request never answered");
                            continue;
                        }
                    }
                }
            };
        }
        assert!(Instant::now() < deadline, "mission request never answered");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn config_file(dir: &std::path::Path, text: &str) -> PathBuf {
    let path = dir.join("edge.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensors_missions_status_and_sigterm() {
    let dir = scratch("idle");
    let port = free_tcp_port().unwrap();
    let session = listener(port).await;
    let uav = KeyId::new("uav-idle").unwrap();
    let statuses = within!(T, session.declare_subscriber(keys::status(&uav))).unwrap();
    let mcap = dir.join("flight.mcap");
    let config = config_file(&dir, "on_exit = \"land\"\n[loop]\nstatus_rate_hz = 10.0\n");
    // systemd's side of the notifications: a datagram socket, and a
    // watchdog of 200 ms (a beat every 100 ms).
    let notify_path = dir.join("notify");
    std::fs::remove_file(&notify_path).ok();
    let systemd = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    systemd
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let notified = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let into = notified.clone();
    std::thread::spawn(move || {
        let mut buffer = [0u8; 512];
        let deadline = Instant::now() + 3 * T;
        while Instant::now() < deadline {
            if let Ok(len) = systemd.recv(&mut buffer) {
                let text = String::from_utf8_lossy(&buffer[..len]).into_owned();
                let stop = text.starts_with("STOPPING=1");
                into.lock().unwrap().push(text);
                if stop {
                    break;
                }
            }
        }
    });
    // udpin on an ephemeral port: no vehicle will ever speak.
    let mut child = edge_with_env(
        port,
        uav.as_str(),
        &config,
        &[
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--record",
            mcap.to_str().unwrap(),
        ],
        &[
            ("NOTIFY_SOCKET", notify_path.display().to_string()),
            ("WATCHDOG_USEC", "200000".into()),
        ],
    );

    // Before any mission: status without a pilot.
    let s = status_until(&statuses, "no mission", |s| s["pilot"].is_null()).await;
    assert_eq!(s["uav"], "uav-idle");
    assert_eq!(s["link"], "waiting");
    assert!(s["vehicle"].is_null());

    let ok = mission(&session, &uav, "fly to the red car").await.unwrap();
    assert_eq!(ok["mission_id"], 1);
    let clauses = ok["clauses"].as_array().unwrap().clone();
    assert_eq!(clauses.len(), 1, "{ok}");
    let err = mission(&session, &uav, "   ").await.unwrap_err();
    assert_eq!(err["error"], "empty");
    let err = mission(&session, &uav, "").await.unwrap_err();
    assert_eq!(err["error"], "empty");

    // The mission waits in Idle without telemetry; a new one replaces it.
    let ok = mission(&session, &uav, "fly to the blue bench, then land")
        .await
        .unwrap();
    assert_eq!(ok["mission_id"], 2);
    let clauses: Vec<String> = ok["clauses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_owned())
        .collect();
    assert_eq!(clauses.len(), 2, "{ok}");
    let s = status_until(&statuses, "mission 2 in Idle", |s| s["mission_id"] == 2).await;
    assert_eq!(s["pilot"]["mode"], "Idle");
    assert_eq!(s["pilot"]["clause"], clauses[0].as_str());
    assert_eq!(s["pilot"]["clause_index"], 0);
    assert_eq!(s["pilot"]["clause_count"], 2);
    assert_eq!(
        s["pilot"]["instruction"],
        "fly to the blue bench, then land"
    );

    // Sensors: good ones reach the pilot, bad ones are counted.
    let camera_pub = within!(
        T,
        session.declare_publisher(keys::sensor(&uav, Sensor::Camera))
    )
    .unwrap();
    let lidar_pub = within!(
        T,
        session.declare_publisher(keys::sensor(&uav, Sensor::Lidar))
    )
    .unwrap();
    let vio_pub = within!(
        T,
        session.declare_publisher(keys::sensor(&uav, Sensor::Vio))
    )
    .unwrap();
    let deadline = Instant::now() + T;
    let mut truncated = camera(true);
    truncated.truncate(200);
    let s = loop {
        within!(T, vio_pub.put(vio())).unwrap();
        within!(T, camera_pub.put(camera(true))).unwrap();
        within!(T, camera_pub.put(camera(false))).unwrap(); // takes the VIO pose
        within!(T, lidar_pub.put(lidar())).unwrap();
        within!(T, camera_pub.put(truncated.clone())).unwrap();
        within!(T, lidar_pub.put(b"not a scan".to_vec())).unwrap();
        let s = status_until(&statuses, "a fresh status", |_| true).await;
        let c = &s["counters"];
        let p = &s["pilot"]["counters"];
        if c["camera_malformed"].as_u64() >= Some(1)
            && c["lidar_malformed"].as_u64() >= Some(1)
            && p["frames"].as_u64() >= Some(2)
            && p["scans"].as_u64() >= Some(1)
            && c["vio_received"].as_u64() >= Some(1)
        {
            break s;
        }
        assert!(Instant::now() < deadline, "sensor messages not seen: {s:#}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(s["pilot"]["counters"]["frames_refused"], 0, "{s:#}");
    assert_eq!(s["counters"]["vio_malformed"], 0);
    assert_eq!(s["pilot"]["mode"], "Idle", "still no vehicle");
    assert!(
        s["pilot"]["pending_request"].is_null(),
        "no query without a vehicle"
    );

    // The loop beats for systemd's watchdog while it runs.
    fly0_tests::wait_until("three watchdog beats", T, Duration::from_millis(20), || {
        let n = notified.lock().unwrap().clone();
        let beats = n.iter().filter(|m| m.as_str() == "WATCHDOG=1").count();
        (beats >= 3).then_some(()).ok_or(format!("{n:?}"))
    })
    .unwrap_or_else(|e| panic!("{e}"));

    child.sigterm().unwrap();
    let status = child.wait_exit(T).unwrap();
    assert_eq!(
        status.code(),
        Some(0),
        "SIGTERM with nothing flying exits 0; fly0-edge's stderr ended with:\n{}",
        child.stderr()
    );
    let what = "STOPPING=1 after READY=1 and the beats";
    fly0_tests::wait_until(what, T, Duration::from_millis(20), || {
        let n = notified.lock().unwrap().clone();
        let stopping = n.last().is_some_and(|m| m.starts_with("STOPPING=1"));
        (stopping && n[0].starts_with("READY=1"))
            .then_some(())
            .ok_or(format!("{n:?}"))
    })
    .unwrap_or_else(|e| panic!("{e}"));
    let bytes = std::fs::read(&mcap).unwrap();
    let magic = b"\x89MCAP0\r\n";
    assert!(bytes.starts_with(magic), "MCAP header");
    assert!(
        bytes.ends_with(magic),
        "MCAP finished (footer magic) on SIGTERM"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn python() -> String {
    match std::env::var("FLY0_PYTHON") {
        Ok(python) if !python.is_empty() => python,
        _ => panic!(
            "FLY0_PYTHON is not set: run ./ci.sh or set FLY0_PYTHON to a python with \
             pymavlink (see edge/tests/px4_conformance.rs)"
        ),
    }
}

/// The scripted PX4 (`px4_vehicle.py --listen`) and its port.
fn vehicle() -> (ChildGuard, ChildStdin, u16) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/px4_vehicle.py");
    let mut command = Command::new(python());
    command
        .args([
            script,
            "--scenario",
            "accept",
            "--listen",
            "--max-seconds",
            "90",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped());
    let mut child = ChildGuard::spawn("px4_vehicle.py", &mut command).unwrap();
    let stdin = child.child_mut().stdin.take().unwrap();
    let stdout = child.child_mut().stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut reader = BufReader::new(stdout);
        let mut line = String::new();
        let _ = reader.read_line(&mut line);
        let _ = tx.send(line);
        // Keep reading: the script prints its report when it stops.
        let _ = std::io::copy(&mut reader, &mut std::io::sink());
    });
    let line = rx.recv_timeout(T).unwrap_or_else(|_| {
        panic!(
            "vehicle script printed no port; stderr:\n{}",
            child.stderr()
        )
    });
    let port = line
        .trim()
        .strip_prefix("PORT ")
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"));
    (child, stdin, port)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_grounding_query_reaches_the_cloud_and_its_reply_is_applied() {
    let dir = scratch("flying");
    let (_vehicle, _vehicle_stdin, mav_port) = vehicle();
    let port = free_tcp_port().unwrap();
    let session = listener(port).await;
    let uav = KeyId::new("uav-fly").unwrap();
    let statuses = within!(T, session.declare_subscriber(keys::status(&uav))).unwrap();
    // One cloud replica: its token, and its addressed queryable only.
    let replica = KeyId::new("fake-cloud").unwrap();
    let _token = within!(
        T,
        session
            .liveliness()
            .declare_token(keys::cloud_replica(&replica))
    )
    .unwrap();
    let cloud = within!(
        T,
        session.declare_queryable(keys::grounding_at_replica_all_uavs(&replica))
    )
    .unwrap();
    // A replica the edge does not trust ([cloud] replicas): its token is
    // ignored, and it is never asked.
    let rogue = KeyId::new("rogue").unwrap();
    let _rogue_token = within!(
        T,
        session
            .liveliness()
            .declare_token(keys::cloud_replica(&rogue))
    )
    .unwrap();
    let rogue_cloud = within!(
        T,
        session.declare_queryable(keys::grounding_at_replica_all_uavs(&rogue))
    )
    .unwrap();
    // The scripted vehicle does not climb: a take-off of 0.1 ± 0.1 m is
    // complete at once, so the pilot goes straight to the clause.
    let config = config_file(
        &dir,
        "on_exit = \"hover\"\n[cloud]\nreplicas = [\"fake-cloud\"]\n\
         [core.mission]\ntakeoff_altitude_m = 0.1\ntakeoff_tolerance_m = 0.1\n",
    );
    let mcap = dir.join("flight.mcap");
    let mut child = edge(
        port,
        uav.as_str(),
        &config,
        &[
            "--mavlink",
            &format!("udpout:127.0.0.1:{mav_port}"),
            "--instruction",
            "fly to the red car",
            "--record",
            mcap.to_str().unwrap(),
        ],
    );
    let s = status_until(&statuses, "the launch mission", |s| s["mission_id"] == 1).await;
    let clause = s["pilot"]["clause"].as_str().unwrap().to_owned();

    // Frames at 5 Hz until the query comes (it needs one < 0.5 s old).
    let camera_pub = within!(
        T,
        session.declare_publisher(keys::sensor(&uav, Sensor::Camera))
    )
    .unwrap();
    let frames = tokio::spawn(async move {
        loop {
            let _ = camera_pub.put(camera(true)).await;
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    // The first query ends with no reply: the edge gives it up at once.
    let first = within!(T, cloud.recv_async()).unwrap();
    let addressed = keys::grounding_at_replica(&uav, &replica);
    assert_eq!(first.key_expr().as_str(), addressed);
    drop(first);
    let s = status_until(&statuses, "the unanswered query counted", |s| {
        s["pilot"]["counters"]["queries_unanswered"].as_u64() >= Some(1)
    })
    .await;
    assert_eq!(s["pilot"]["counters"]["replies"], 0, "{s:#}");

    let query = within!(T, cloud.recv_async()).unwrap();
    assert_eq!(query.key_expr().as_str(), addressed);
    let payload = query.payload().unwrap().to_bytes();
    let attachment = query.attachment().unwrap().to_bytes();
    let asked = GroundingQuery::decode(&payload, &attachment).unwrap();
    assert_eq!(asked.clause(), clause);
    assert_eq!(asked.uav(), &uav);
    assert_eq!(
        asked.image_size(),
        ImageSize {
            width: 896,
            height: 896
        }
    );
    assert_eq!(asked.budget_ms(), 1800);
    // Flying (hovering for its first grounding): another mission is
    // refused. Asked before the reply so the mission cannot have ended.
    let err = mission(&session, &uav, "land").await.unwrap_err();
    assert_eq!(err["error"], "busy", "{err}");
    let image = ImageSize {
        width: 896,
        height: 896,
    };
    let grounding = Grounding::new(
        [448.0, 448.0],
        [400.0, 400.0, 500.0, 500.0],
        Relation::Near,
        0.9,
        image,
    )
    .unwrap();
    let reply = GroundingReply {
        request_id: asked.request_id(),
        model: "test-cloud".into(),
        attempts: 1,
        timings: Timings::default(),
        outcome: Outcome::Grounded {
            image,
            grounding,
            second: None,
        },
    };
    // A reply on a wider key than the one asked first: discarded, counted;
    // then the reply on the key asked.
    let wider = format!("fly0/uav/{uav}/**");
    within!(T, query.reply(wider.as_str(), reply.encode())).unwrap();
    within!(T, query.reply(query.key_expr().clone(), reply.encode())).unwrap();
    drop(query);

    let s = status_until(&statuses, "the reply applied", |s| {
        s["pilot"]["counters"]["replies"].as_u64() >= Some(1)
    })
    .await;
    frames.abort();
    assert_eq!(s["counters"]["replies_refused"], 1, "{s:#}");
    assert!(
        s["counters"]["replica_tokens_refused"].as_u64() >= Some(1),
        "{s:#}"
    );
    assert!(
        rogue_cloud.try_recv().unwrap().is_none(),
        "the untrusted replica was asked"
    );
    assert_eq!(s["pilot"]["counters"]["replies_discarded"], 0, "{s:#}");
    assert_eq!(s["reply_to_decision"]["count"], 1, "{s:#}");
    assert!(
        s["reply_to_decision"]["p95_ms"].as_f64() >= Some(0.0),
        "{s:#}"
    );
    assert!(s["pilot"]["last_outcome"].is_string(), "{s:#}");
    assert_eq!(s["vehicle"]["armed"], true);
    assert_eq!(s["vehicle"]["mode"], "Offboard");
    assert_eq!(s["link"], "up");

    child.sigterm().unwrap();
    let status = child.wait_exit(T).unwrap();
    assert_eq!(
        status.code(),
        Some(0),
        "SIGTERM: PX4 acknowledged the hold, exit 0; fly0-edge's stderr ended with:\n{}",
        child.stderr()
    );

    // The recorded update replays to the same decision.
    let replay = Command::new(env!("CARGO_BIN_EXE_fly0-edge"))
        .arg("replay")
        .arg(&mcap)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&replay.stdout);
    assert_eq!(replay.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("1 missions, 1 updates: 1 of 1 anchor decisions match"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

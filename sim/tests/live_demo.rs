//! The live demo's path as a test: `fly0-sim world`, `fly0-sim mllm`,
//! `fly0-cloud serve` and `fly0-edge run` as separate processes, real
//! zenoh on loopback, real MAVLink over UDP, wall clock. One short
//! instruction; success is asserted from the world's ground truth (within
//! the episode's 5 m of the red car's front, no collision). The edge's
//! MCAP recording replays to the same anchor decisions.
//!
//! `fly0-edge` and `fly0-cloud` are looked up next to `fly0-sim` (a
//! workspace test run builds them; alone: `cargo build -p fly0-edge -p
//! fly0-cloud`). Every wait in `run_live` is bounded (readiness 30 s,
//! flight timeout below, SIGTERM grace 8 s) and the children are killed
//! on drop.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

mod common;

use fly0_edge::mission::Mode;
use fly0_sim::live::{run_live, LiveFlight, LiveOptions};

#[test]
fn live_demo_flies_to_the_front_of_the_red_car_with_real_processes() {
    let out = std::env::temp_dir().join(format!("fly0-live-demo-{}", std::process::id()));
    let options = demo_options(&out, false);
    let never = AtomicBool::new(false);
    let mut lines = 0;
    let result = run_live(&options, &never, |p| {
        lines += 1;
        eprintln!(
            "t={:5.1}s {} anchor {:?}",
            p.elapsed_s,
            p.mode(),
            p.anchor_distance_m()
        );
    })
    .unwrap_or_else(|e| panic!("live demo failed: {e}\nlogs in {}", out.display()));
    let m = &result.metrics;
    eprintln!("{m:?}\nedge {:?}", result.edge_usage);
    assert!(lines > 0, "no progress reported");
    assert_eq!(result.final_mode, Some(Mode::MissionComplete), "{m:?}");
    assert!(!m.collision, "collision: {m:?}");
    assert!(
        m.success,
        "not within {} m of the goal: error {:.2} m ({m:?})",
        5.0, m.navigation_error_m
    );
    assert!(m.semantic_queries > 0, "{m:?}");
    let latency = result
        .reply_to_decision
        .expect("the edge timed its decisions");
    assert!(
        latency.count > 0 && latency.p95_ms >= latency.p50_ms,
        "{latency:?}"
    );
    assert!(non_empty(&result.mcap), "{}", result.mcap.display());
    // Record → replay: every anchor decision of the flight comes out the same.
    let bytes = std::fs::read(&result.mcap).unwrap();
    let (records, cut) = fly0_edge::replay::read_mcap(&bytes).unwrap();
    assert_eq!(cut, None, "the edge finished its recording");
    let checks = fly0_edge::replay::replay_all(&records).unwrap();
    eprintln!("replay: {} updates", checks.len());
    assert!(!checks.is_empty(), "the flight recorded its updates");
    for check in &checks {
        assert!(check.matches(), "{check:#?}");
    }
    assert!(non_empty(&result.picture), "{}", result.picture.display());
    let _ = std::fs::remove_dir_all(&out);
}

/// The same flight on a ROS 2 drone: the world publishes only ROS 2
/// messages (bridge keys, CDR), the edge reads only those — its mounts from
/// `/tf_static`, each frame's pose from the odometry — and publishes its
/// ROS 2 outputs, which decode with `rosbags` (`ros2_outputs.py`).
#[test]
fn live_demo_flies_a_ros2_drone_and_its_ros2_outputs_decode_with_rosbags() {
    let python = common::python::python_with("rosbags");
    let out = std::env::temp_dir().join(format!("fly0-live-ros2-{}", std::process::id()));
    let options = demo_options(&out, true);
    let never = AtomicBool::new(false);
    let result = run_live(&options, &never, |_| {})
        .unwrap_or_else(|e| panic!("live ROS 2 demo failed: {e}\nlogs in {}", out.display()));
    let m = &result.metrics;
    assert_eq!(result.final_mode, Some(Mode::MissionComplete), "{m:?}");
    assert!(!m.collision && m.success, "{m:?}");
    let mut args = Vec::new();
    for capture in &result.ros2_outputs {
        assert!(
            capture.count > 0,
            "no {} message arrived: {:?}",
            capture.key,
            result.ros2_outputs
        );
        let file = capture.last.as_ref().unwrap();
        args.push(format!(
            "{}={}={}",
            capture.key,
            capture.type_name,
            file.display()
        ));
    }
    assert_eq!(args.len(), 5, "pose, anchor, goal, path, markers");
    let decoded = std::process::Command::new(python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/ros2_outputs.py"
        ))
        .args(&args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&decoded.stdout);
    assert!(
        decoded.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&decoded.stderr)
    );
    eprintln!("{stdout}");
    let _ = std::fs::remove_dir_all(&out);
}

/// The same flight over the fleet's secure link: the edge (as uav-1), the
/// cloud (as cloud-1) and this process (as the operator, following the
/// status) all go through a real `zenohd` with a TLS listener only, mutual
/// TLS and access control by common name, default deny — the router file
/// `fly0-cloud router-config` writes. The flight succeeds only if the
/// rules let the fleet's traffic through, and an intruder with the other
/// drone's key changes nothing of it.
#[test]
fn live_demo_flies_over_mutual_tls_with_access_control() {
    let zenohd = fly0_sim::live::secure::SecureOptions::find_zenohd();
    assert!(
        zenohd.is_file(),
        "no zenohd at {}: ./ci.sh installs it (FLY0_ZENOHD)",
        zenohd.display()
    );
    let out = std::env::temp_dir().join(format!("fly0-live-secure-{}", std::process::id()));
    let mut options = demo_options(&out, false);
    options.secure = Some(fly0_sim::live::secure::SecureOptions { zenohd });
    let never = AtomicBool::new(false);
    let mut last = None;
    // From the first progress on, an intruder with the other drone's key
    // tries everything at once: missions and camera frames for uav-1,
    // grounding queryables answering garbage (cloud-1's own key among
    // them), a replica token.
    let mut intruder = None;
    let result = run_live(&options, &never, |p| {
        last = p.status.clone();
        if intruder.is_none() {
            intruder = fly0_sim::live::secure::SecureFiles::of_flight(&out).map(Intruder::start);
        }
    })
    .unwrap_or_else(|e| panic!("secure live demo failed: {e}\nlogs in {}", out.display()));
    let intruder = intruder.expect("the intruder joined the flight");
    let tried = intruder.stop();
    assert!(tried.missions > 0 && tried.frames > 0, "{tried:?}");
    assert_eq!(
        tried.mission_replies, 0,
        "a mission reply reached the intruder: {tried:?}"
    );
    assert_eq!(
        tried.queries_answered, 0,
        "a grounding query reached the intruder: {tried:?}"
    );
    let m = &result.metrics;
    assert_eq!(
        result.final_mode,
        Some(Mode::MissionComplete),
        "{m:?}\nlogs in {}",
        out.display()
    );
    assert!(!m.collision && m.success, "{m:?}");
    assert!(
        result.statuses > 0,
        "the operator read the status through the router"
    );
    let status = last.expect("a status arrived");
    assert_eq!(
        status.mission_id,
        Some(1),
        "the intruder's missions never started"
    );
    assert!(
        status.last_mission_refusal.is_none(),
        "{:?}",
        status.last_mission_refusal
    );
    let counters = status.counters;
    // The router stopped the rogue token and the fake frames before the edge.
    assert_eq!(counters.replica_tokens_refused, 0, "{counters:?}");
    assert_eq!(counters.camera_malformed, 0, "{counters:?}");
    assert_eq!(counters.replies_refused, 0, "{counters:?}");
    assert!(counters.queries_sent > 0, "{counters:?}");
    let router = std::fs::read_to_string(out.join("pki/zenohd.json5")).unwrap();
    assert!(
        router.contains("\"default_permission\": \"deny\""),
        "{router}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// What the intruder tried and what came back to it.
#[derive(Debug, Default)]
struct Tried {
    missions: u64,
    mission_replies: u64,
    frames: u64,
    queries_answered: u64,
}

/// A hostile session with uav-2's certificate, on its own thread.
struct Intruder {
    stop: std::sync::Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Tried>,
}

impl Intruder {
    fn start(files: fly0_sim::live::secure::SecureFiles) -> Intruder {
        use fly0_proto::keys::{self, KeyId, Sensor};
        use std::sync::atomic::{AtomicU64, Ordering};
        use zenoh::Wait;
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let config = files
                .client(fly0_sim::live::secure::OTHER_UAV)
                .to_zenoh()
                .unwrap();
            let session = zenoh::open(config).wait().unwrap();
            let answered = std::sync::Arc::new(AtomicU64::new(0));
            let count = answered.clone();
            // On the plain key and on the trusted replica's own key.
            let replica = KeyId::new(fly0_sim::live::secure::REPLICA).unwrap();
            let _rogues: Vec<_> = [
                keys::GROUNDING_ALL_UAVS.to_owned(),
                keys::grounding_at_replica_all_uavs(&replica),
            ]
            .into_iter()
            .map(|key| {
                let count = count.clone();
                session
                    .declare_queryable(key)
                    .callback(move |query| {
                        count.fetch_add(1, Ordering::Relaxed);
                        let _ = query.reply(query.key_expr().clone(), b"{}".to_vec()).wait();
                    })
                    .wait()
                    .unwrap()
            })
            .collect();
            let _token = session
                .liveliness()
                .declare_token("fly0/cloud/replica/rogue")
                .wait()
                .unwrap();
            let uav = KeyId::new("uav-1").unwrap();
            let mut tried = Tried::default();
            while !flag.load(Ordering::Relaxed) {
                let replies = session
                    .get(keys::mission(&uav))
                    .payload("fly to the exit")
                    .timeout(Duration::from_millis(300))
                    .wait()
                    .unwrap();
                tried.missions += 1;
                // A refused query ends in zenoh's own timeout error.
                while let Ok(reply) = replies.recv() {
                    if reply.result().is_ok() {
                        tried.mission_replies += 1;
                    }
                }
                session
                    .put(keys::sensor(&uav, Sensor::Camera), b"not a frame".to_vec())
                    .wait()
                    .unwrap();
                tried.frames += 1;
                std::thread::sleep(Duration::from_millis(200));
            }
            tried.queries_answered = answered.load(Ordering::Relaxed);
            let _ = session.close().wait();
            tried
        });
        Intruder { stop, thread }
    }

    fn stop(self) -> Tried {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

/// The demo's first clause with real processes, written under `out`.
fn demo_options(out: &Path, ros2: bool) -> LiveOptions {
    let sim_exe = PathBuf::from(env!("CARGO_BIN_EXE_fly0-sim"));
    let bin_dir = sim_exe.parent().unwrap().to_path_buf();
    for name in ["fly0-edge", "fly0-cloud"] {
        assert!(
            bin_dir.join(name).is_file(),
            "{} missing: run `cargo build -p fly0-edge -p fly0-cloud` first",
            bin_dir.join(name).display()
        );
    }
    let _ = std::fs::remove_dir_all(out);
    LiveOptions {
        flight: LiveFlight::demo("fly to the front of the red car").unwrap(),
        profile: "qwen2.5-vl-32b".into(),
        out: out.to_owned(),
        timeout: Duration::from_secs(120),
        sim_exe,
        bin_dir,
        base_port: None,
        ros2,
        secure: None,
    }
}

fn non_empty(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.len() > 0)
}

/// `fly0-sim run --live` on one generated episode (the shortest of a seeded
/// set): the vehicle starts at the episode's start, the edge flies and asks
/// the cloud, the run is scored into `metrics.jsonl`, and the recording
/// replays. Success is not asserted: the episode is not chosen to be easy.
#[test]
fn a_generated_episode_flies_live_from_its_start_and_is_scored() {
    let sim_exe = PathBuf::from(env!("CARGO_BIN_EXE_fly0-sim"));
    let dir = std::env::temp_dir().join(format!("fly0-live-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let all = dir.join("episodes.jsonl");
    let generated = std::process::Command::new(&sim_exe)
        .args(["episodes", "--count", "30", "--seed", "7", "--out"])
        .arg(&all)
        .output()
        .unwrap();
    assert!(generated.status.success(), "{generated:?}");
    let mut episodes = fly0_sim::episode::load(&all).unwrap();
    episodes.sort_by(|a, b| a.reference_path_m.total_cmp(&b.reference_path_m));
    let episode = episodes.remove(0);
    let one = dir.join("one.jsonl");
    std::fs::write(&one, serde_json::to_string(&episode).unwrap() + "\n").unwrap();

    let out = dir.join("out");
    let run = std::process::Command::new(&sim_exe)
        .args(["run", "--live", "--episodes"])
        .arg(&one)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let metrics = fly0_sim::metrics::parse_jsonl(
        &std::fs::read_to_string(out.join("metrics.jsonl")).unwrap(),
    )
    .unwrap();
    assert_eq!(metrics.len(), 1);
    let m = &metrics[0];
    eprintln!("{}: {m:?}", episode.instruction);
    assert_eq!(m.episode_id, episode.id);
    assert!(m.semantic_queries > 0, "the edge flew and asked: {m:?}");
    assert!(out.join("summary.md").is_file());

    // The vehicle was placed at the episode's start.
    let flight = out.join(&episode.id);
    let truth = std::fs::read_to_string(flight.join("truth.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(truth.lines().next().unwrap()).unwrap();
    let at = first["position_m"].as_array().expect("a position");
    for (got, want) in at.iter().zip(episode.start.position_m) {
        let got = got.as_f64().unwrap();
        assert!(
            (got - want).abs() < 0.05,
            "start {at:?} vs {:?}",
            episode.start
        );
    }
    let bytes = std::fs::read(flight.join("flight.mcap")).unwrap();
    let (records, _) = fly0_edge::replay::read_mcap(&bytes).unwrap();
    let checks = fly0_edge::replay::replay_all(&records).unwrap();
    assert!(checks.iter().all(|c| c.matches()), "{checks:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

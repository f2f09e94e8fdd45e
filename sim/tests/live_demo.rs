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

use fly0_edge::mission::Mode;
use fly0_sim::live::{run_live, LiveOptions};

#[test]
fn live_demo_flies_to_the_front_of_the_red_car_with_real_processes() {
    let sim_exe = PathBuf::from(env!("CARGO_BIN_EXE_fly0-sim"));
    let bin_dir = sim_exe.parent().unwrap().to_path_buf();
    for name in ["fly0-edge", "fly0-cloud"] {
        assert!(
            bin_dir.join(name).is_file(),
            "{} missing: run `cargo build -p fly0-edge -p fly0-cloud` first",
            bin_dir.join(name).display()
        );
    }
    let out = std::env::temp_dir().join(format!("fly0-live-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let options = LiveOptions {
        instruction: "fly to the front of the red car".into(),
        profile: "qwen2.5-vl-32b".into(),
        out: out.clone(),
        timeout: Duration::from_secs(120),
        sim_exe,
        bin_dir,
        base_port: None,
    };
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

fn non_empty(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.len() > 0)
}

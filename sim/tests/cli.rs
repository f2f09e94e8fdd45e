//! The `fly0-sim` binary end to end: generate a scene, save it, load it,
//! render it to PNG; a corrupt file names its field; `world` runs for a
//! bounded time; `network-table` reads run folders; a bad `--core-config`
//! is refused before anything flies.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fly0-sim"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fly0-sim-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn generate_load_render_to_png() {
    let dir = scratch("render");
    let scene = dir.join("park-3.toml");
    let out = bin()
        .args(["generate", "--kind", "park", "--seed", "3", "--out"])
        .arg(&scene)
        .output()
        .expect("run generate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let loaded = fly0_sim::scene::file::load(&scene).expect("load");
    assert_eq!(
        loaded,
        fly0_sim::scene::generate::generate(fly0_sim::scene::SceneKind::Park, 3).expect("gen")
    );
    let frames = dir.join("frames");
    let out = bin()
        .args(["render", "--scene"])
        .arg(&scene)
        .args(["--out"])
        .arg(&frames)
        .args([
            "--x=-2",
            "--y=-3",
            "--z",
            "3",
            "--yaw-deg",
            "45",
            "--threads",
            "2",
        ])
        .output()
        .expect("run render");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["rgb.png", "depth.png", "instance.png"] {
        let bytes = std::fs::read(frames.join(name)).expect(name);
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
        // IHDR: 896 × 896.
        assert_eq!(
            u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]),
            896
        );
        assert_eq!(
            u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]),
            896
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn corrupt_scene_file_names_the_field() {
    let dir = scratch("corrupt");
    let scene = dir.join("bad.toml");
    std::fs::write(
        &scene,
        "format = \"fly0-scene/1\"\nname = \"bad\"\nextent_m = [10.0, 10.0]\n\n[[objects]]\nclass = \"bin\"\nposition_m = [1.0, 2.0]\nsize_m = [0.5, 0.5, -1.0]\n",
    )
    .expect("write");
    let out = bin()
        .args(["render", "--scene"])
        .arg(&scene)
        .args(["--out"])
        .arg(dir.join("frames"))
        .output()
        .expect("run render");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("objects[0].size_m[2]"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn world_runs_for_its_duration() {
    let out = bin()
        .args([
            "world",
            "--kind",
            "street",
            "--seed",
            "1",
            "--listen",
            "127.0.0.1:0",
            "--remote",
            "127.0.0.1:9",
            "--duration-s",
            "1",
            "--camera-hz",
            "0",
        ])
        .output()
        .expect("run world");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("250 steps"), "{stdout}");
    // Scans at 0, 0.1, …, 1.0 s.
    assert!(stdout.contains("11 scans"), "{stdout}");
}

fn metrics_line(id: &str, seed: u64, success: bool) -> String {
    serde_json::json!({
        "episode_id": id, "seed": seed, "instruction_type": "object_only", "relations": [],
        "compositional": false, "success": success, "success_2m": success,
        "navigation_error_m": if success { 1.0 } else { 9.0 }, "collision": false,
        "safety_abort": false, "timed_out": false, "spl": 0.5, "path_length_m": 10.0,
        "reference_path_m": 9.0, "path_ratio": 1.1, "min_clearance_m": 1.0, "near_miss": false,
        "jerk_rms_m_s3": null, "duration_s": 20.0, "replans_per_min": 10.0, "false_lock": false,
        "false_lock_events": 0, "longest_wrong_anchor_s": 0.0, "goal_age_p95_s": 1.0,
        "fallback_events": 0, "semantic_queries": 10, "hover_s": 3.0, "return_home_count": 0,
        "clauses_reached": 1
    })
    .to_string()
}

#[test]
fn network_table_reads_run_folders_and_a_bad_core_config_is_refused() {
    let dir = scratch("network-table");
    for (name, successes) in [
        ("r-normal", [true, true, true]),
        ("r-outage-10s", [true, false, false]),
    ] {
        std::fs::create_dir_all(dir.join(name)).unwrap();
        let lines: Vec<String> = successes
            .iter()
            .enumerate()
            .map(|(i, &s)| metrics_line(&format!("ep-{i}"), 0, s))
            .collect();
        std::fs::write(
            dir.join(name).join("metrics.jsonl"),
            lines.join("\n") + "\n",
        )
        .unwrap();
    }
    let out = bin()
        .arg("network-table")
        .arg(dir.join("r-normal"))
        .arg(dir.join("r-outage-10s"))
        .output()
        .expect("run network-table");
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        table.contains("| normal | 3 | 100.0 (43.9–100.0) | 62.9 | baseline |"),
        "{table}"
    );
    assert!(
        table.contains("| outage-10s | 3 | 33.3 (6.1–79.2) | 53.9 | -66.7 (p = 0.500, 3 pairs) |"),
        "{table}"
    );
    // A baseline that is not among the runs is refused by name.
    let out = bin()
        .args(["network-table", "--baseline", "delay-1s"])
        .arg(dir.join("r-normal"))
        .output()
        .expect("run network-table");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("delay-1s"));
    // A core config with a bad value fails before anything flies, naming the field.
    let episodes = dir.join("ep.jsonl");
    let generated = bin()
        .args(["episodes", "--count", "1", "--seed", "7", "--out"])
        .arg(&episodes)
        .output()
        .expect("run episodes");
    assert!(
        generated.status.success(),
        "{}",
        String::from_utf8_lossy(&generated.stderr)
    );
    let core = dir.join("core.toml");
    std::fs::write(&core, "[mission]\nwait_min_altitude_m = -1.0\n").unwrap();
    let out = bin()
        .args(["run", "--seeds", "1", "--episodes"])
        .arg(&episodes)
        .arg("--core-config")
        .arg(&core)
        .arg("--out")
        .arg(dir.join("r-bad"))
        .output()
        .expect("run run");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("wait_min_altitude_m"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

//! The `fly0-sim` binary end to end: generate a scene, save it, load it,
//! render it to PNG; a corrupt file names its field; `world` runs for a
//! bounded time.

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

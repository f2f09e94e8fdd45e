#![allow(clippy::unwrap_used, missing_docs)]
//! The edge reads a ROS 2 sensor stack it did not write: ROS 2 messages
//! serialised by `rosbags` (the real message definitions), published with
//! the PyPI zenoh client on zenoh-bridge-ros2dds keys or on rmw_zenoh keys
//! (with the type hashes rosbags computes and an rmw_zenoh attachment), read by
//! `fly0-edge ros2-probe` through the service's own subscribers and
//! decoders, and compared with the reference decode in Python
//! (`ros2_bridge.py` says what is checked).
//!
//! Needs `FLY0_PYTHON`, a python with `rosbags`, `eclipse-zenoh` and `numpy`
//! (`./ci.sh` sets it up); without it the test fails.

use std::process::Command;

fn probe_decodes_rosbags_messages(convention: &str) {
    let python = std::env::var("FLY0_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .expect("FLY0_PYTHON is not set: run ./ci.sh, or point it at a python with tools/python-requirements.txt");
    let dir = std::env::temp_dir().join(format!("fly0-{convention}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("edge.toml");
    let text =
        format!("[sensors]\nsource = \"{convention}\"\n[ros2]\ndomain_id = 0\ntf_wait_s = 10.0\n");
    std::fs::write(&config, text).unwrap();
    let port = fly0_tests::free_tcp_port().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/ros2_bridge.py");
    let out = Command::new(python)
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_fly0-edge"))
        .arg(&config)
        .arg(port.to_string())
        .arg(convention)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("every check passed"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rosbags_messages_on_bridge_keys_decode_to_the_reference() {
    probe_decodes_rosbags_messages("ros2-bridge");
}

#[test]
fn rosbags_messages_on_rmw_zenoh_keys_decode_to_the_reference() {
    probe_decodes_rosbags_messages("rmw-zenoh");
}

//! The flight recorder's files, read back by readers nobody here wrote: the
//! MCAP project's Python reader (PyPI `mcap`) and the Rust `mcap` crate's
//! streaming reader — a finished file, and one whose writer was killed with
//! SIGKILL mid-flight.
//!
//! Needs `FLY0_PYTHON`, a python with `mcap` (`./ci.sh` sets it up; by hand:
//! `~/.cache/fly0-venv/bin/pip install -r tools/python-requirements.txt`).
//! Without it the tests fail.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use fly0_edge::geometry::Pose;
use fly0_edge::recorder::{LogLevel, Recorder, RecorderConfig, Topic};
use fly0_edge::time::Nanos;
use fly0_proto::{Grounding, ImageSize, Relation};
use nalgebra::{UnitQuaternion, Vector3};

const S: Nanos = 1_000_000_000;
/// Set in the child process of the SIGKILL test: where to record.
const CHILD_ENV: &str = "FLY0_RECORDER_CHILD_FILE";

fn python() -> String {
    match std::env::var("FLY0_PYTHON") {
        Ok(python) if !python.is_empty() => python,
        _ => panic!(
            "FLY0_PYTHON is not set: run ./ci.sh or set FLY0_PYTHON to a python with \
             mcap (~/.cache/fly0-venv/bin/pip install -r tools/python-requirements.txt)"
        ),
    }
}

fn scratch_file(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fly0-recorder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

/// Runs a Python snippet with the file as `sys.argv[1]`; returns its stdout.
fn run_python(script: &str, file: &Path) -> String {
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .arg(file)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

fn pose_at(k: i64) -> Pose {
    Pose::new(
        Vector3::new(0.1 * k as f64, 0.0, 2.0),
        UnitQuaternion::identity(),
    )
    .expect("unit")
}

#[test]
fn a_finished_flight_reads_back_with_the_python_reader() {
    let path = scratch_file("finished.mcap");
    let mut rec = Recorder::create(&path, RecorderConfig::default()).expect("create");
    let grounding = Grounding::new(
        [448.0, 448.0],
        [400.0, 380.0, 500.0, 520.0],
        Relation::Behind,
        0.7,
        ImageSize::GROUNDING,
    )
    .expect("valid");
    let jpeg = fly0_proto::jpeg::header_only_jpeg_for_tests(896, 896);
    for k in 0..50 {
        rec.pose(k * S / 10, &pose_at(k)).expect("write");
    }
    rec.grounding_image(2 * S, &jpeg).expect("write");
    rec.grounding(2 * S, &grounding, None).expect("write");
    rec.trajectory(2 * S, &[Vector3::zeros(), Vector3::new(5.0, 0.0, 2.0)])
        .expect("write");
    rec.map(3 * S, [Vector3::new(4.0, 1.0, 1.0)])
        .expect("write");
    rec.log(4 * S, LogLevel::Info, "fly0_edge::test", "done")
        .expect("write");
    rec.finish().expect("finish");

    let script = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    print("channels", len(summary.channels))
    print("messages", summary.statistics.message_count)
    for schema, channel, message in reader.iter_messages(topics=["/fly0/grounding/annotations", "/fly0/pose", "/fly0/log"]):
        body = json.loads(message.data)
        if channel.topic == "/fly0/pose":
            print("pose", schema.name, message.log_time, body["pose"]["position"]["x"])
        elif channel.topic == "/fly0/log":
            print("log", schema.name, body["level"], body["message"])
        else:
            print("box", schema.name, body["points"][0]["points"][2]["x"], body["texts"][0]["text"])
"#;
    let out = run_python(script, &path);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], format!("channels {}", Topic::ALL.len()));
    assert_eq!(lines[1], "messages 55");
    let poses: Vec<_> = lines.iter().filter(|l| l.starts_with("pose ")).collect();
    assert_eq!(poses.len(), 50);
    assert_eq!(*poses[0], "pose foxglove.PoseInFrame 0 0.0");
    assert_eq!(*poses[49], "pose foxglove.PoseInFrame 4900000000 4.9");
    assert!(
        lines.contains(&"box foxglove.ImageAnnotations 500.0 behind c=0.70"),
        "{out}"
    );
    assert!(lines.contains(&"log foxglove.Log 2 done"), "{out}");
}

/// The writer of the SIGKILL test, as a child process: 10 Hz poses with a
/// little wall-clock pause each, printing the message count at each flush.
#[test]
#[ignore = "the child process of a_killed_recorder_leaves_a_file_readable_up_to_the_last_flush"]
fn recorder_child_writes_until_killed() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        panic!("run only as the child of the SIGKILL test ({CHILD_ENV} unset)");
    };
    let mut rec = Recorder::create(Path::new(&path), RecorderConfig::default()).expect("create");
    for k in 0..100_000 {
        let flushes = rec.counters().flushes;
        rec.pose(k * S / 10, &pose_at(k)).expect("write");
        if rec.counters().flushes > flushes {
            println!("flushed {}", rec.counters().messages);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_killed_recorder_leaves_a_file_readable_up_to_the_last_flush() {
    let path = scratch_file("killed.mcap");
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args([
            "--exact",
            "recorder_child_writes_until_killed",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("child starts");
    let stdout = child.stdout.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(n) = line.strip_prefix("flushed ") {
                if tx.send(n.parse::<usize>().expect("a count")).is_err() {
                    return;
                }
            }
        }
    });
    // Wait for the fourth flush (3 s of flight), then SIGKILL.
    let mut flushed = 0;
    for _ in 0..4 {
        flushed = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the child flushes");
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");

    // Rust's streaming reader: every message up to the last flush, then an
    // error where the file was cut.
    let bytes = std::fs::read(&path).expect("the file exists");
    let stream = mcap::MessageStream::new(&bytes).expect("header is intact");
    let rust_count = stream.take_while(Result::is_ok).count();
    assert!(rust_count >= flushed, "{rust_count} < {flushed}");

    // The Python reader, streaming, stops at the cut.
    let script = r#"
import sys
from mcap.stream_reader import StreamReader
from mcap.records import Message
n = 0
try:
    for record in StreamReader(open(sys.argv[1], "rb")).records:
        if isinstance(record, Message):
            n += 1
except Exception as e:
    pass
print(n)
"#;
    let python_count: usize = run_python(script, &path).trim().parse().expect("a count");
    assert!(python_count >= flushed, "{python_count} < {flushed}");
    // Both readers see the same cut. (How much a cut loses, at most one
    // flush period, is pinned by the recorder's unit tests; here the child
    // may have flushed again before the signal landed.)
    assert_eq!(python_count, rust_count);
}

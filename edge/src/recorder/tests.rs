use std::cell::RefCell;
use std::io::{self, Cursor, Seek, SeekFrom, Write};
use std::rc::Rc;

use fly0_proto::{Grounding, ImageSize};
use nalgebra::{UnitQuaternion, Vector3};
use serde_json::Value;

use super::*;
use crate::anchor::Anchor;
use crate::interface::RejectReason;
use crate::lift::LiftRejection;
use crate::mission::{Mode, TransitionReason};

/// A sink whose bytes the test can read while the recorder still owns it.
#[derive(Clone, Default)]
struct SharedSink(Rc<RefCell<Cursor<Vec<u8>>>>);

impl SharedSink {
    fn bytes(&self) -> Vec<u8> {
        self.0.borrow().get_ref().clone()
    }
}

impl Write for SharedSink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Seek for SharedSink {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

/// A disk that fills up after `capacity` bytes.
struct FullDisk {
    inner: Cursor<Vec<u8>>,
    capacity: usize,
}

impl Write for FullDisk {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.inner.get_ref().len() + buf.len() > self.capacity {
            return Err(io::Error::new(io::ErrorKind::StorageFull, "disk full"));
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Seek for FullDisk {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.inner.seek(pos)
    }
}

const S: Nanos = 1_000_000_000;

fn grounding(x1: f64) -> Grounding {
    Grounding::new(
        [x1 + 20.0, 120.0],
        [x1, 100.0, x1 + 40.0, 160.0],
        fly0_proto::Relation::Front,
        0.8,
        ImageSize::GROUNDING,
    )
    .expect("valid grounding")
}

/// Every message as (topic, log time, JSON), from a complete or truncated file.
fn read_messages(bytes: &[u8]) -> (Vec<(String, u64, Value)>, bool) {
    let mut out = Vec::new();
    let mut clean_end = true;
    let Ok(stream) = mcap::MessageStream::new(bytes) else {
        return (out, false);
    };
    for m in stream {
        match m {
            Ok(m) => out.push((
                m.channel.topic.clone(),
                m.log_time,
                serde_json::from_slice(&m.data).expect("every message is JSON"),
            )),
            Err(_) => {
                clean_end = false;
                break;
            }
        }
    }
    (out, clean_end)
}

fn report() -> UpdateReport {
    UpdateReport {
        outcome: UpdateOutcome::Anchor(AnchorDecision::Fused {
            alpha: 0.5,
            residual_m: 0.8,
        }),
        regrounding_requested: false,
        lifted: Vec::new(),
        raw_target: Some(Vector3::new(10.0, 2.0, 1.5)),
        goal: Some(Projected::Free(Vector3::new(10.0, 2.25, 1.5))),
        anchor: Some(Anchor {
            position: Vector3::new(9.8, 2.1, 1.5),
            refreshed_at: 3 * S,
        }),
    }
}

#[test]
fn every_topic_has_its_schema_and_reads_back() {
    let sink = SharedSink::default();
    let mut rec = Recorder::new(sink.clone(), RecorderConfig::default()).expect("valid");
    let jpeg = fly0_proto::jpeg::header_only_jpeg_for_tests(896, 896);
    let pose = Pose::new(
        Vector3::new(1.0, 2.0, 3.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5),
    )
    .expect("unit");
    rec.grounding_image(S, &jpeg).expect("write");
    rec.grounding(S, &grounding(100.0), Some(&grounding(300.0)))
        .expect("write");
    rec.outcome(S, &report()).expect("write");
    rec.trajectory(
        S,
        &[Vector3::zeros(), Vector3::x(), Vector3::new(2.0, 1.0, 0.0)],
    )
    .expect("write");
    rec.pose(S, &pose).expect("write");
    rec.map(
        S,
        [Vector3::new(1.0, 2.0, 3.0), Vector3::new(-1.0, 0.5, 2.0)],
    )
    .expect("write");
    rec.transition(&Transition {
        at: S,
        from: Mode::Tracking,
        to: Mode::Holding,
        clause_index: 0,
        reason: TransitionReason::VehicleReady,
    })
    .expect("write");
    rec.log(S, LogLevel::Warning, "fly0_edge::test", "hello")
        .expect("write");
    assert_eq!(rec.counters().messages, 9);
    rec.finish().expect("finish");

    let bytes = sink.bytes();
    let summary = mcap::Summary::read(&bytes)
        .expect("readable")
        .expect("has a summary");
    let mut topics: Vec<_> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    let mut want: Vec<_> = Topic::ALL.iter().map(|t| t.name().to_string()).collect();
    want.sort();
    assert_eq!(topics, want);
    for channel in summary.channels.values() {
        let topic = Topic::ALL
            .iter()
            .find(|t| t.name() == channel.topic)
            .expect("known");
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.name, topic.schema_name());
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(channel.message_encoding, "json");
        let text: Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
        assert_eq!(text["type"], "object");
    }

    let (messages, clean) = read_messages(&bytes);
    assert!(clean);
    assert_eq!(messages.len(), 9);
    let by_topic = |t: Topic| {
        &messages
            .iter()
            .find(|m| m.0 == t.name())
            .expect("written")
            .2
    };
    let image = by_topic(Topic::GroundingImage);
    let data = base64::engine::general_purpose::STANDARD
        .decode(image["data"].as_str().expect("base64 string"))
        .expect("valid base64");
    assert_eq!(data, jpeg);
    assert_eq!(image["format"], "jpeg");
    assert_eq!(image["timestamp"]["sec"], 1);
    let boxes = &by_topic(Topic::GroundingAnnotations)["points"];
    assert_eq!(boxes.as_array().map(Vec::len), Some(2));
    assert_eq!(boxes[0]["type"], 2);
    assert_eq!(boxes[1]["points"][2]["x"], 340.0);
    let outcome = by_topic(Topic::Outcome);
    assert_eq!(outcome["kind"], "fused");
    assert_eq!(outcome["goal"][1], 2.25);
    assert_eq!(outcome["anchor_refreshed_at_nanos"], 3 * S);
    let markers = &by_topic(Topic::Markers)["entities"][0]["spheres"];
    assert_eq!(markers.as_array().map(Vec::len), Some(3));
    let cloud = by_topic(Topic::Map);
    let points = base64::engine::general_purpose::STANDARD
        .decode(cloud["data"].as_str().expect("base64"))
        .expect("valid base64");
    assert_eq!(points.len(), 24);
    assert_eq!(
        f32::from_le_bytes([points[12], points[13], points[14], points[15]]),
        -1.0
    );
    let pose_msg = by_topic(Topic::Pose);
    assert_eq!(pose_msg["pose"]["position"]["z"], 3.0);
    assert!(
        (pose_msg["pose"]["orientation"]["z"]
            .as_f64()
            .expect("number")
            - 0.25f64.sin())
        .abs()
            < 1e-12
    );
    assert_eq!(by_topic(Topic::Mission)["to"], "Holding");
    assert_eq!(by_topic(Topic::Log)["level"], 3);
}

#[test]
fn a_rejection_records_its_reason() {
    let sink = SharedSink::default();
    let mut rec = Recorder::new(sink.clone(), RecorderConfig::default()).expect("valid");
    let rejected = UpdateReport {
        outcome: UpdateOutcome::Rejected(RejectReason::Lift(LiftRejection::OutsideCamera)),
        regrounding_requested: true,
        lifted: Vec::new(),
        raw_target: None,
        goal: None,
        anchor: None,
    };
    rec.outcome(2 * S, &rejected).expect("write");
    rec.finish().expect("finish");
    let (messages, _) = read_messages(&sink.bytes());
    let outcome = &messages[0].2;
    assert_eq!(outcome["kind"], "outside_camera");
    assert_eq!(outcome["rejected"], true);
    assert_eq!(outcome["regrounding_requested"], true);
    assert_eq!(
        outcome["detail"],
        RejectReason::Lift(LiftRejection::OutsideCamera).to_string()
    );
    assert!(outcome["goal"].is_null());
}

#[test]
fn chunks_close_by_stamp_and_a_cut_file_reads_up_to_the_last_flush() {
    let sink = SharedSink::default();
    let config = RecorderConfig {
        flush_period_s: 1.0,
        ..RecorderConfig::default()
    };
    let mut rec = Recorder::new(sink.clone(), config).expect("valid");
    let mut flushed_messages = 0;
    // 10 Hz poses for 3.05 s: flushes at 0.0, 1.0, 2.0 and 3.0 s.
    for k in 0..=30 {
        let pose =
            Pose::new(Vector3::new(k as f64, 0.0, 1.0), UnitQuaternion::identity()).expect("unit");
        let before = rec.counters().flushes;
        rec.pose(k * S / 10, &pose).expect("write");
        if rec.counters().flushes > before {
            flushed_messages = rec.counters().messages;
        }
    }
    assert_eq!(rec.counters().flushes, 4);
    assert_eq!(flushed_messages, 31);
    // Five more within the period: not yet flushed.
    for k in 31..36 {
        let pose =
            Pose::new(Vector3::new(k as f64, 0.0, 1.0), UnitQuaternion::identity()).expect("unit");
        rec.pose(k * S / 10, &pose).expect("write");
    }
    assert_eq!(rec.counters().flushes, 4);
    // What a SIGKILL now would leave: everything up to the last flush.
    let (messages, clean) = read_messages(&sink.bytes());
    assert!(!clean, "no footer yet");
    assert_eq!(messages.len() as u64, flushed_messages);
    assert_eq!(messages.last().map(|m| m.1), Some(3_000_000_000));
    rec.finish().expect("finish");
    let (messages, clean) = read_messages(&sink.bytes());
    assert!(clean);
    assert_eq!(messages.len(), 36);
}

#[test]
fn a_stamp_before_the_epoch_is_refused_and_counted() {
    let mut rec = Recorder::new(SharedSink::default(), RecorderConfig::default()).expect("valid");
    let err = rec
        .log(-1, LogLevel::Info, "t", "x")
        .expect_err("negative stamp");
    assert!(matches!(err, RecorderError::NegativeStamp(-1)));
    assert_eq!(rec.counters().dropped, 1);
    rec.log(0, LogLevel::Info, "t", "x")
        .expect("the recorder is still usable");
    assert_eq!(rec.counters().messages, 1);
    assert_eq!(
        fg::Time::from_nanos(5 * S + 7),
        Some(fg::Time { sec: 5, nsec: 7 })
    );
    assert_eq!(fg::Time::from_nanos(Nanos::MAX), None);
}

#[test]
fn a_full_disk_fails_once_then_refuses_and_counts() {
    let disk = FullDisk {
        inner: Cursor::new(Vec::new()),
        capacity: 64 << 10,
    };
    let mut rec = Recorder::new(disk, RecorderConfig::default()).expect("header fits");
    let jpeg = vec![0xAB; 16 << 10];
    let mut first_error = None;
    let mut k = 0;
    while first_error.is_none() && k < 100 {
        // Every image is a second apart: each write flushes.
        first_error = rec.grounding_image(k * S, &jpeg).err();
        k += 1;
    }
    assert!(matches!(
        first_error,
        Some(RecorderError::Mcap(_) | RecorderError::Io(_))
    ));
    assert!(rec.counters().messages >= 2);
    let err = rec
        .log(k * S, LogLevel::Info, "t", "x")
        .expect_err("closed");
    assert!(matches!(err, RecorderError::Failed));
    assert_eq!(rec.counters().dropped, 2);
    assert!(matches!(rec.finish(), Err(RecorderError::Failed)));
}

#[test]
fn configurations_that_cannot_work_are_refused() {
    for config in [
        RecorderConfig {
            flush_period_s: 0.0,
            ..RecorderConfig::default()
        },
        RecorderConfig {
            flush_period_s: f64::NAN,
            ..RecorderConfig::default()
        },
        RecorderConfig {
            chunk_size_bytes: 0,
            ..RecorderConfig::default()
        },
    ] {
        assert!(matches!(
            Recorder::new(SharedSink::default(), config),
            Err(RecorderError::Config(_))
        ));
    }
}

#[test]
fn every_schema_name_has_a_schema() {
    for topic in Topic::ALL {
        let schema = schema_of(topic.schema_name()).expect("schema");
        assert_eq!(schema["title"], topic.schema_name());
    }
    assert!(schema_of("foxglove.Unknown").is_none());
    let image = fg::schema("foxglove.CompressedImage").expect("known");
    assert_eq!(image["properties"]["data"]["contentEncoding"], "base64");
}

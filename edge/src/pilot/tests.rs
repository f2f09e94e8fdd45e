use super::*;
use crate::lift::DepthFrame;
use crate::px4::PositionSubMode;
use crate::test_support::intrinsics_896;
use fly0_proto::cloud_to_edge::{Outcome, RejectionReason, Timings};
use fly0_proto::{Grounding, ImageSize, Relation};
use nalgebra::Vector3;

const MS: Nanos = 1_000_000;
const W: u32 = 896;
const ALTITUDE: f64 = 2.5;

fn uav() -> KeyId {
    KeyId::new("test-uav").unwrap()
}

fn pilot(instruction: &str) -> Pilot {
    Pilot::new(instruction, uav(), PilotConfig::default()).unwrap()
}

fn vehicle(position: Vector3<f64>, armed: bool, mode: FlightMode, stamp: Nanos) -> VehicleState {
    VehicleState {
        position_enu: position,
        velocity_enu: Vector3::zeros(),
        world_from_body: Pose::from_position_yaw(position, 0.0).unwrap(),
        armed,
        mode,
        stamp,
    }
}

fn flying(position: Vector3<f64>, stamp: Nanos) -> VehicleState {
    vehicle(position, true, FlightMode::Offboard, stamp)
}

/// Rays in every direction from `center` to the ground or to a wall 20 m
/// away: known free space all around the UAV, in a world-aligned frame.
fn open_field(center: Vector3<f64>) -> Vec<Vector3<f32>> {
    let mut points = Vec::new();
    for el in -40..=30 {
        for az in 0..180 {
            let (el, az) = (f64::from(el).to_radians(), f64::from(az * 2).to_radians());
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let to_ground = (dir.z < 0.0).then(|| -center.z / dir.z);
            let to_wall = 20.0 / el.cos();
            let range = to_ground.map_or(to_wall, |g| g.min(to_wall));
            points.push((dir * range).map(|c| c as f32));
        }
    }
    points
}

fn frame(position: Vector3<f64>, stamp: Nanos, depth_m: f32) -> CameraFrame {
    CameraFrame {
        stamp,
        rgb: vec![90; (W * W * 3) as usize],
        depth: DepthFrame::new(W, W, vec![depth_m; (W * W) as usize]).unwrap(),
        intrinsics: intrinsics_896(),
        world_from_body: Pose::from_position_yaw(position, 0.0).unwrap(),
    }
}

fn reply(request_id: u64, relation: Relation) -> GroundingReply {
    let grounding = Grounding::new(
        [448.0, 448.0],
        [388.0, 388.0, 508.0, 508.0],
        relation,
        0.9,
        ImageSize::GROUNDING,
    )
    .unwrap();
    GroundingReply {
        request_id,
        model: "test".into(),
        attempts: 1,
        timings: Timings::default(),
        outcome: Outcome::Grounded {
            image: ImageSize::GROUNDING,
            grounding,
            second: None,
        },
    }
}

/// Ticks through start-up and take-off; returns the time of the last tick.
fn take_off(p: &mut Pilot) -> Nanos {
    take_off_tick(p).0
}

/// [`take_off`] with the tick that reached the altitude.
fn take_off_tick(p: &mut Pilot) -> (Nanos, Tick) {
    let ground = Vector3::zeros();
    let position_mode = FlightMode::Position(PositionSubMode::Position);
    let t = p.tick(
        0,
        Some(&vehicle(ground, false, position_mode, 0)),
        LinkStatus::Up,
    );
    assert_eq!(t.commands, vec![PilotCommand::StartOffboard]);
    let hold = t.setpoint.expect("warm-up stream");
    assert_eq!(hold.position_enu(), ground);
    let t = p.tick(20 * MS, Some(&flying(ground, 20 * MS)), LinkStatus::Up);
    assert_eq!(t.mission.unwrap().mode, Mode::TakingOff);
    assert!(t.commands.is_empty(), "offboard is asked for once");
    let up = Vector3::new(0.0, 0.0, ALTITUDE);
    let t = p.tick(40 * MS, Some(&flying(up, 40 * MS)), LinkStatus::Up);
    let out = t.mission.as_ref().unwrap();
    assert!(!matches!(out.mode, Mode::Idle | Mode::TakingOff), "{out:?}");
    (40 * MS, t)
}

/// Gives the pilot a frame at `here` and ticks: the query's request id.
fn send_query(p: &mut Pilot, now: Nanos, here: Vector3<f64>) -> u64 {
    p.on_camera(frame(here, now, 10.0)).unwrap();
    p.tick(now, Some(&flying(here, now)), LinkStatus::Up)
        .query
        .expect("a query is due")
        .request_id()
}

#[test]
fn nothing_is_sent_before_the_first_vehicle_state() {
    let mut p = pilot("fly to the front of the car");
    let t = p.tick(0, None, LinkStatus::Waiting);
    assert_eq!(t, Tick::empty());
    assert!(!p.capture_wanted(0));
}

#[test]
fn a_query_carries_the_clause_and_its_reply_is_lifted_with_its_own_capture() {
    let mut p = pilot("fly to the front of the car");
    let mut now = take_off(&mut p);
    assert_eq!(p.mode(), Mode::Hovering, "no anchor yet");
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let pose = Pose::from_position_yaw(here, 0.0).unwrap();
    p.on_lidar(&open_field(here), &pose, now).unwrap();
    assert!(p.capture_wanted(now));
    p.on_camera(frame(here, now, 10.0)).unwrap();
    now += 20 * MS;
    let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
    let query = t.query.expect("a query is due");
    assert_eq!(query.clause(), "fly to the front of the car");
    assert_eq!(query.image_size(), ImageSize::GROUNDING);
    assert_eq!(query.capture_stamp_nanos(), now - 20 * MS);
    assert_eq!(p.pending_request(), Some(query.request_id()));
    assert!(!p.capture_wanted(now), "one query at a time");
    // The UAV moves 5 m north and a newer frame arrives before the reply.
    let moved = Vector3::new(0.0, 5.0, ALTITUDE);
    now += 500 * MS;
    p.on_camera(frame(moved, now, 10.0)).unwrap();
    let handled = p.on_reply(now, &reply(query.request_id(), Relation::Front));
    let ReplyHandling::Applied(report) = handled else {
        panic!("{handled:?}");
    };
    // Lifted from the capture pose: camera 0.1 m ahead, 0.05 m up, 10 m deep.
    let object = report.lifted[0].object_world;
    assert!(
        (object - Vector3::new(10.1, 0.0, 2.55)).norm() < 0.05,
        "{object}"
    );
    assert_eq!(report.outcome.kind(), "accepted");
    // The mission tracks the anchor on the next tick.
    now += 20 * MS;
    let t = p.tick(now, Some(&flying(moved, now)), LinkStatus::Up);
    let out = t.mission.unwrap();
    assert_eq!(out.mode, Mode::Tracking);
    assert!(matches!(out.request, TrajectoryRequest::Track { .. }));
    assert!(t.setpoint.is_some());
    assert_eq!(p.counters().replies, 1);
}

#[test]
fn foreign_late_and_missing_replies_are_discarded_and_counted() {
    let mut p = pilot("fly to the front of the car");
    let mut now = take_off(&mut p);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let pose = Pose::from_position_yaw(here, 0.0).unwrap();
    p.on_lidar(&open_field(here), &pose, now).unwrap();
    p.on_camera(frame(here, now, 10.0)).unwrap();
    let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
    let id = t.query.unwrap().request_id();
    assert_eq!(
        p.on_reply(now, &reply(id + 7, Relation::Front)),
        ReplyHandling::Discarded(DiscardReason::WrongRequest {
            expected: id,
            got: id + 7
        })
    );
    // Past the budget plus the link allowance the query is given up.
    let wait = secs(2.1);
    now += wait + MS;
    let late = p.on_reply(now, &reply(id, Relation::Front));
    assert_eq!(
        late,
        ReplyHandling::Discarded(DiscardReason::Late {
            request_id: id,
            by_nanos: MS
        })
    );
    assert_eq!(p.pending_request(), None);
    assert_eq!(
        p.on_reply(now, &reply(id, Relation::Front)),
        ReplyHandling::Discarded(DiscardReason::NotPending { request_id: id })
    );
    let c = p.counters();
    assert_eq!(
        (c.replies, c.replies_discarded, c.deadline_misses),
        (0, 3, 1)
    );
    assert!(
        p.core().anchor().is_none(),
        "nothing discarded reached the anchor"
    );
}

#[test]
fn a_query_that_ends_unanswered_is_missed_at_once() {
    let mut p = pilot("fly to the front of the car");
    let now = take_off(&mut p);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let id = send_query(&mut p, now, here);
    assert!(!p.on_query_unanswered(now, id + 1), "not the pending query");
    assert_eq!(p.pending_request(), Some(id));
    let later = now + secs(0.1);
    assert!(p.on_query_unanswered(later, id));
    assert_eq!(p.pending_request(), None);
    let c = p.counters();
    assert_eq!((c.deadline_misses, c.queries_unanswered), (1, 1));
    assert!(!p.on_query_unanswered(later, id), "already given up");
    // The next query is wanted one elevated period (1 s) after the first
    // was sent, not after the 2.1 s deadline.
    let next = now + secs(1.0);
    let _ = p.tick(next, Some(&flying(here, next)), LinkStatus::Up);
    assert!(p.capture_wanted(next));
}

#[test]
fn a_query_with_no_reply_times_out_and_the_mission_hears_of_it() {
    let mut p = pilot("fly to the front of the car");
    let mut now = take_off(&mut p);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let id = send_query(&mut p, now, here);
    now += secs(2.0);
    let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
    assert_eq!(t.deadline_missed, None, "2.0 s is within 1.8 s + 0.3 s");
    now += secs(0.2);
    let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
    assert_eq!(t.deadline_missed, Some(id));
    assert_eq!(p.counters().deadline_misses, 1);
    // The miss asks for re-grounding: a fresh frame is wanted at once.
    assert!(p.capture_wanted(now));
}

#[test]
fn a_stale_frame_is_not_sent() {
    let mut p = pilot("fly to the front of the car");
    let mut now = take_off(&mut p);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    p.on_camera(frame(here, now, 10.0)).unwrap();
    now += secs(0.6);
    let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
    assert!(
        t.query.is_none(),
        "a 0.6 s old view is past max_capture_age_s"
    );
    assert!(p.capture_wanted(now));
}

#[test]
fn bad_frames_are_refused_and_the_previous_capture_kept() {
    let mut p = pilot("fly to the front of the car");
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    p.on_camera(frame(here, 100 * MS, 10.0)).unwrap();
    let mut short = frame(here, 200 * MS, 10.0);
    short.rgb.truncate(10);
    assert!(matches!(p.on_camera(short), Err(CaptureError::Camera(_))));
    assert!(matches!(
        p.on_camera(frame(here, 50 * MS, 10.0)),
        Err(CaptureError::OutOfOrder { .. })
    ));
    let mut mismatched = frame(here, 300 * MS, 10.0);
    mismatched.depth = DepthFrame::new(4, 4, vec![1.0; 16]).unwrap();
    assert!(matches!(
        p.on_camera(mismatched),
        Err(CaptureError::SizeMismatch { .. })
    ));
    assert_eq!(p.counters().frames, 1);
    assert_eq!(p.counters().frames_refused, 3);
}

#[test]
fn a_cloud_rejection_is_applied_as_a_reply_and_keeps_no_anchor() {
    let mut p = pilot("fly to the front of the car");
    let now = take_off(&mut p);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let id = send_query(&mut p, now, here);
    let mut rejected = reply(id, Relation::Front);
    rejected.outcome = Outcome::Rejected {
        reason: RejectionReason::InvalidOutput,
        detail: "prose".into(),
    };
    let ReplyHandling::Applied(report) = p.on_reply(now + MS, &rejected) else {
        panic!("a rejection is still a reply");
    };
    assert_eq!(report.outcome.kind(), "invalid_output");
    assert!(p.core().anchor().is_none());
    let status = p.status(now + MS);
    assert_eq!(status.last_outcome.as_deref(), Some("invalid_output"));
    let detail = status.last_detail.unwrap();
    assert!(detail.contains("prose"), "{detail}");
}

#[test]
fn a_land_request_goes_to_px4_once_and_stops_the_stream() {
    let mut p = pilot("land");
    let (mut now, first) = take_off_tick(&mut p);
    assert_eq!(p.mode(), Mode::Landing);
    assert_eq!(first.commands, vec![PilotCommand::Land]);
    assert_eq!(first.setpoint, None);
    let here = Vector3::new(0.0, 0.0, ALTITUDE);
    let mut lands = 1;
    for _ in 0..5 {
        now += 20 * MS;
        let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
        lands += t
            .commands
            .iter()
            .filter(|c| **c == PilotCommand::Land)
            .count();
        if lands > 0 {
            assert_eq!(t.setpoint, None);
        }
    }
    assert_eq!(lands, 1);
    // PX4 disarms on touch-down: the mission completes on the ground.
    now += 20 * MS;
    let ground = vehicle(Vector3::zeros(), false, FlightMode::Offboard, now);
    let out = p.tick(now, Some(&ground), LinkStatus::Up).mission.unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
}

#[test]
fn an_instruction_with_no_clause_is_refused() {
    assert!(matches!(
        Pilot::new("", uav(), PilotConfig::default()),
        Err(PilotError::Instruction(_))
    ));
    let config = PilotConfig {
        jpeg_quality: 0,
        ..PilotConfig::default()
    };
    let err = Pilot::new("land", uav(), config).unwrap_err();
    let PilotError::Config(err) = err else {
        panic!("not a config error: {err}");
    };
    assert_eq!(err.field(), Some("pilot.jpeg_quality"));
    assert_eq!(
        err.rule(),
        Some(&fly0_proto::config_error::Rule::InRange(
            fly0_proto::config_error::Interval::closed(1.0, 100.0)
        ))
    );
}

#[test]
fn recorded_updates_replay_to_the_same_decisions_and_a_changed_input_is_caught() {
    use crate::recorder::{Recorder, RecorderConfig};
    use crate::replay::{read_mcap, replay_all, CoreRecord, CoreStart};
    use base64::Engine;

    let mut p = pilot("fly to the front of the car");
    let mut now = take_off(&mut p);
    let mut inputs = Vec::new();
    for (step, depth_m) in [10.0, 10.2, 9.8, 14.0].into_iter().enumerate() {
        let here = Vector3::new(0.0, 0.5 * step as f64, ALTITUDE);
        let pose = Pose::from_position_yaw(here, 0.0).unwrap();
        p.on_lidar(&open_field(here), &pose, now).unwrap();
        p.on_camera(frame(here, now, depth_m)).unwrap();
        let t = p.tick(now, Some(&flying(here, now)), LinkStatus::Up);
        let id = t.query.expect("a query is due").request_id();
        now += 300 * MS;
        let handled = p.on_reply(now, &reply(id, Relation::Front));
        assert!(matches!(handled, ReplyHandling::Applied(_)), "{handled:?}");
        inputs.push(p.take_core_input().expect("the update is recorded"));
        assert!(p.take_core_input().is_none(), "taken once");
        now += secs(2.5);
    }
    let kinds: Vec<&str> = inputs.iter().map(|i| i.decision.kind.as_str()).collect();
    assert_eq!(kinds[0], "accepted", "{kinds:?}");
    assert!(
        inputs.iter().all(|i| !i.free_space.is_empty()),
        "projection asked the map"
    );
    assert!(
        inputs.iter().all(|i| i.capture.depth.len() == 1),
        "one crop per box"
    );

    // Through an MCAP file and back.
    let start = CoreStart {
        mission_id: 1,
        instruction: "fly to the front of the car".into(),
        config: p.config().core.clone(),
    };
    let mut rec =
        Recorder::new(std::io::Cursor::new(Vec::new()), RecorderConfig::default()).unwrap();
    rec.core_start(0, &start).unwrap();
    for input in &inputs {
        rec.core_input(now, input).unwrap();
    }
    let bytes = rec.finish().unwrap().into_inner();
    let (records, cut) = read_mcap(&bytes).unwrap();
    assert_eq!(cut, None);
    assert_eq!(records.len(), 5);
    let checks = replay_all(&records).unwrap();
    assert_eq!(checks.len(), 4);
    assert!(checks.iter().all(|c| c.matches()), "{checks:#?}");

    // Another depth under the second box: that decision differs.
    let mut changed = records.clone();
    let CoreRecord::Input(second) = &mut changed[2] else {
        panic!("an input");
    };
    let crop = &mut second.capture.depth[0];
    let far: Vec<u8> = (0..crop.width * crop.height)
        .flat_map(|_| 12.5f32.to_le_bytes())
        .collect();
    crop.depth_f32_le = base64::engine::general_purpose::STANDARD.encode(far);
    let checks = replay_all(&changed).unwrap();
    assert!(checks[0].matches());
    assert!(!checks[1].matches(), "{:?}", checks[1]);

    // A map answer missing from the tape: the replay says it asked.
    let mut changed = records.clone();
    let CoreRecord::Input(first) = &mut changed[1] else {
        panic!("an input");
    };
    first.free_space.clear();
    let checks = replay_all(&changed).unwrap();
    assert!(checks[0].unrecorded_questions > 0);
    assert!(!checks[0].matches());

    // An update with no core start before it is refused.
    assert!(replay_all(&records[1..]).is_err());
}

#[test]
fn a_refused_start_is_asked_again_after_the_retry_wait() {
    let mut p = pilot("fly to the front of the car");
    let ground = Vector3::zeros();
    let position_mode = FlightMode::Position(PositionSubMode::Position);
    let on_ground = |t: Nanos| vehicle(ground, false, position_mode, t);
    let t = p.tick(0, Some(&on_ground(0)), LinkStatus::Up);
    assert_eq!(t.commands, vec![PilotCommand::StartOffboard]);
    let t = p.tick(20 * MS, Some(&on_ground(20 * MS)), LinkStatus::Up);
    assert!(
        t.commands.is_empty(),
        "asked once while the answer is pending"
    );
    // PX4 says no at 1.2 s: nothing until 2 s later, then the same request.
    let refused = 1200 * MS;
    p.on_start_refused(refused);
    let before = refused + secs(START_RETRY_S) - 20 * MS;
    let t = p.tick(before, Some(&on_ground(before)), LinkStatus::Up);
    assert!(t.commands.is_empty(), "{:?}", t.commands);
    assert!(t.setpoint.is_some(), "the warm-up stream goes on");
    let after = refused + secs(START_RETRY_S);
    let t = p.tick(after, Some(&on_ground(after)), LinkStatus::Up);
    assert_eq!(t.commands, vec![PilotCommand::StartOffboard]);
    assert_eq!(p.counters().start_refusals, 1);
}

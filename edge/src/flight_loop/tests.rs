//! The loop driven in virtual time with PX4's MAVLink bytes: mission
//! refusals, sensor intake, the tick schedule and the exit.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType,
    ATTITUDE_QUATERNION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
};
use std::sync::atomic::Ordering;

use super::*;
use crate::px4::wire::decode;

const MS: Nanos = 1_000_000;

fn config() -> LoopConfig {
    LoopConfig {
        recording: true,
        ..LoopConfig::new(KeyId::new("loop-test").unwrap(), PilotConfig::default())
    }
}

fn flight_loop() -> FlightLoop {
    FlightLoop::new(config(), Arc::default()).unwrap()
}

/// PX4's side of the wire: system 1, component 1.
fn px4_datagram(message: &MavMessage) -> LoopInput {
    LoopInput::Datagram(Encoder::new(1, 1).encode(message))
}

fn heartbeat(armed: bool, mode: FlightMode) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.to_custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A vehicle hovering at 2.5 m, armed in OFFBOARD: heartbeat, position and
/// attitude.
fn flying() -> Vec<LoopInput> {
    vec![
        px4_datagram(&heartbeat(true, FlightMode::Offboard)),
        px4_datagram(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            z: -2.5,
            ..Default::default()
        })),
        px4_datagram(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            q1: 1.0,
            ..Default::default()
        })),
    ]
}

/// The MAVLink commands among `frames`.
fn commands(frames: &[Vec<u8>]) -> Vec<MavCmd> {
    frames
        .iter()
        .flat_map(|bytes| decode(bytes).frames)
        .filter_map(|frame| match frame.message {
            MavMessage::COMMAND_LONG(c) => Some(c.command),
            _ => None,
        })
        .collect()
}

/// Steps every 10 ms over `[from, to)` with the flying vehicle's telemetry
/// every 100 ms; returns the MAVLink sent.
fn fly(l: &mut FlightLoop, from: Nanos, to: Nanos) -> Vec<Vec<u8>> {
    let mut sent = Vec::new();
    for now in (from..to).step_by(10 * MS as usize) {
        let inputs = if now % (100 * MS) == 0 {
            flying()
        } else {
            Vec::new()
        };
        sent.extend(l.step(now, inputs).mavlink);
    }
    sent
}

#[test]
fn a_second_mission_is_refused_while_one_flies_and_counted() {
    let mut l = flight_loop();
    let first = l.start_mission(0, "fly to the red car").unwrap();
    assert_eq!(first.mission_id, 1);
    fly(&mut l, 0, 500 * MS);
    let mode = l.pilot().unwrap().mode();
    assert!(mode != Mode::Idle && !mode.is_terminal(), "{mode:?}");
    let refusal = l.start_mission(500 * MS, "land").unwrap_err();
    assert!(
        matches!(refusal, MissionRefusal::Busy { mission_id: 1, .. }),
        "{refusal:?}"
    );
    assert_eq!(l.counters().missions_refused.load(Ordering::Relaxed), 1);
    assert_eq!(l.counters().missions_started.load(Ordering::Relaxed), 1);
    // An unparsable request is refused the same way; the first flies on.
    assert_eq!(
        l.mission_request(510 * MS, b"  ").unwrap_err(),
        MissionRefusal::Empty
    );
    assert_eq!(l.counters().missions_refused.load(Ordering::Relaxed), 2);
    assert_eq!(l.mission_id(), Some(1));
    // The status names the last refusal, with its stable token; a request
    // over the length limit is refused before it is parsed.
    let refusal = l.status(520 * MS).last_mission_refusal.unwrap();
    assert_eq!(
        (refusal.stamp_nanos, refusal.error.as_str()),
        (510 * MS, "empty")
    );
    let long = vec![b'a'; super::mission::MAX_INSTRUCTION_BYTES + 1];
    assert!(matches!(
        l.mission_request(530 * MS, &long).unwrap_err(),
        MissionRefusal::TooLong(_)
    ));
    let refusal = l.status(540 * MS).last_mission_refusal.unwrap();
    assert_eq!(refusal.error, "too_long");
    assert!(refusal.detail.contains("2048"), "{}", refusal.detail);
    assert_eq!(l.mission_id(), Some(1));
}

#[test]
fn a_headerless_scan_without_a_recent_estimate_is_refused_and_counted() {
    let mut l = flight_loop();
    l.start_mission(0, "fly to the red car").unwrap();
    let scan = || LidarMessage {
        stamp_nanos: 0,
        world_from_body: None,
        points: vec![[3.0, 0.0, 0.0]],
    };
    l.step(0, [LoopInput::Lidar(scan())]);
    assert_eq!(l.counters().sensor_refused.load(Ordering::Relaxed), 1);
    // PX4 telemetry is an estimate: a scan 50 ms later takes its pose ...
    l.step(100 * MS, flying());
    l.step(150 * MS, [LoopInput::Lidar(scan())]);
    assert_eq!(l.counters().sensor_refused.load(Ordering::Relaxed), 1);
    assert!(l.pilot().unwrap().map().occupied_voxels().count() > 0);
    // ... one 300 ms after the last telemetry does not (limit 0.2 s).
    l.step(400 * MS, [LoopInput::Lidar(scan())]);
    assert_eq!(l.counters().sensor_refused.load(Ordering::Relaxed), 2);
}

#[test]
fn ticks_run_at_50_hz_and_a_late_poll_skips_the_missed_ones() {
    let mut l = flight_loop();
    l.start_mission(0, "fly to the red car").unwrap();
    let mut ticks = 0;
    for now in (0..1_000 * MS).step_by(MS as usize) {
        ticks += l.step(now, []).ticks.len();
    }
    assert_eq!(ticks, 50);
    assert_eq!(l.counters().tick_overruns.load(Ordering::Relaxed), 0);
    // The next tick is due at 1000 ms; a poll at 1070 ms runs one tick,
    // counts the overrun and schedules the next a period later.
    assert_eq!(l.next_deadline().min(1_000 * MS), 1_000 * MS);
    assert_eq!(l.step(1_070 * MS, []).ticks.len(), 1);
    assert_eq!(l.counters().tick_overruns.load(Ordering::Relaxed), 1);
    assert_eq!(l.step(1_080 * MS, []).ticks.len(), 0);
    assert_eq!(l.step(1_090 * MS, []).ticks.len(), 1);
}

#[test]
fn status_comes_at_the_configured_rate() {
    let mut l = flight_loop();
    let statuses = (0..1_000 * MS)
        .step_by(10 * MS as usize)
        .filter(|now| l.step(*now, []).status.is_some())
        .count();
    assert_eq!(statuses, 10);
}

#[test]
fn exit_with_no_vehicle_under_our_control_needs_nothing() {
    let mut l = flight_loop();
    l.begin_exit(0, OnExit::Hover);
    assert_eq!(l.exit_action(), Some(&ExitAction::NotNeeded));
    assert_eq!(
        l.start_mission(10 * MS, "fly to the red car").unwrap_err(),
        MissionRefusal::ShuttingDown
    );
    let out = l.close(20 * MS);
    assert!(out.status.is_some());
}

#[test]
fn hover_exit_asks_for_loiter_and_ends_on_the_acknowledgement() {
    let mut l = flight_loop();
    l.start_mission(0, "fly to the red car").unwrap();
    fly(&mut l, 0, 300 * MS);
    l.begin_exit(300 * MS, OnExit::Hover);
    let sent = fly(&mut l, 300 * MS, 400 * MS);
    assert!(
        commands(&sent).contains(&MavCmd::MAV_CMD_DO_SET_MODE),
        "{sent:?}"
    );
    assert_eq!(l.exit_action(), None);
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        result: MavResult::MAV_RESULT_ACCEPTED,
        progress: 0,
        result_param2: 0,
        target_system: config().px4.system_id,
        target_component: config().px4.component_id,
    });
    l.step(410 * MS, [px4_datagram(&ack)]);
    assert_eq!(l.exit_action(), Some(&ExitAction::Accepted(OnExit::Hover)));
}

#[test]
fn an_unacknowledged_exit_gives_up_after_its_timeout_in_loop_time() {
    let mut l = flight_loop();
    l.start_mission(0, "fly to the red car").unwrap();
    fly(&mut l, 0, 300 * MS);
    l.begin_exit(300 * MS, OnExit::Land);
    fly(&mut l, 300 * MS, 3_290 * MS);
    assert_eq!(l.exit_action(), None);
    fly(&mut l, 3_290 * MS, 3_310 * MS);
    assert!(
        matches!(
            l.exit_action(),
            Some(ExitAction::NotConfirmed(OnExit::Land, _))
        ),
        "{:?}",
        l.exit_action()
    );
}

#[test]
fn a_failed_reply_is_counted_and_a_malformed_one_is_not_an_error() {
    let mut l = flight_loop();
    l.start_mission(0, "fly to the red car").unwrap();
    let failed = |request_id, failure| LoopInput::Reply {
        request_id,
        result: Err(failure),
    };
    l.step(0, [failed(7, ReplyFailure::Unanswered)]);
    l.step(10 * MS, [failed(8, ReplyFailure::Malformed("{".into()))]);
    assert_eq!(l.counters().reply_errors.load(Ordering::Relaxed), 1);
}

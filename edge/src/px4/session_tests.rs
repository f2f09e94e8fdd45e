//! Ordering, retry, denial, gating and link-loss rules of the sans-I/O
//! session, driven with virtual time.

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType,
    ATTITUDE_QUATERNION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;

use super::command::{AbortReason, Command, CommandOutcome, Denial};
use super::config::Px4Config;
use super::mode::{AutoSubMode, FlightMode, PositionSubMode};
use super::session::{
    Event, LinkStatus, OffboardSession, Sequence, SequenceError, SequenceFailure, StartOrder,
};
use super::setpoint::{Setpoint, SetpointError, SetpointField, SETPOINT_TYPE_MASK};
use super::wire::Encoder;
use crate::time::Nanos;

const MS: Nanos = 1_000_000;
const S: Nanos = 1_000_000_000;

fn session() -> OffboardSession {
    OffboardSession::new(Px4Config::default()).unwrap()
}

fn px4() -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    }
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
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn posctl() -> FlightMode {
    FlightMode::Position(PositionSubMode::Position)
}

fn ack(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: 1,
        target_component: 191,
    })
}

fn hold() -> Setpoint {
    Setpoint::hold(Vector3::new(0.0, 0.0, 2.0), 0.0).unwrap()
}

/// A connected session at t = 0.
fn connected() -> OffboardSession {
    let mut s = session();
    s.handle_frame(0, px4(), &heartbeat(false, posctl()));
    s
}

/// Polls every `step` from `from` (inclusive) to `to` (exclusive), feeding a
/// vehicle heartbeat every 500 ms, and returns what was sent with its time.
fn drive(
    s: &mut OffboardSession,
    from: Nanos,
    to: Nanos,
    step: Nanos,
    mut hook: impl FnMut(&mut OffboardSession, Nanos),
) -> Vec<(Nanos, MavMessage)> {
    let mut sent = Vec::new();
    let mut now = from;
    while now < to {
        if now % (500 * MS) == 0 {
            s.handle_frame(now, px4(), &heartbeat(false, posctl()));
        }
        hook(s, now);
        sent.extend(s.poll(now).into_iter().map(|m| (now, m)));
        now += step;
    }
    sent
}

fn commands(sent: &[(Nanos, MavMessage)]) -> Vec<(Nanos, MavCmd, u8, f32)> {
    sent.iter()
        .filter_map(|(t, m)| match m {
            MavMessage::COMMAND_LONG(c) => Some((*t, c.command, c.confirmation, c.param2)),
            _ => None,
        })
        .collect()
}

fn setpoint_times(sent: &[(Nanos, MavMessage)]) -> Vec<Nanos> {
    sent.iter()
        .filter(|(_, m)| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)))
        .map(|(t, _)| *t)
        .collect()
}

fn finished(events: &[Event]) -> Vec<(Command, CommandOutcome)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::CommandFinished {
                command, outcome, ..
            } => Some((*command, *outcome)),
            _ => None,
        })
        .collect()
}

#[test]
fn heartbeat_is_an_onboard_controller_at_1_hz() {
    let mut s = session();
    let mut sent = Vec::new();
    for ms in 0..3000 {
        sent.extend(s.poll(ms * MS).into_iter().map(|m| (ms * MS, m)));
    }
    let beats: Vec<_> = sent
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::HEARTBEAT(h) => Some((*t, h.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(
        beats.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        vec![0, S, 2 * S]
    );
    let h = &beats[0].1;
    assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
    // Nothing but heartbeats while nobody is heard and nothing is asked.
    assert_eq!(sent.len(), 3);
}

#[test]
fn no_setpoints_until_the_vehicle_is_heard() {
    let mut s = session();
    s.set_setpoint(0, hold());
    for ms in 0..200 {
        for m in s.poll(ms * MS) {
            assert!(matches!(m, MavMessage::HEARTBEAT(_)), "{m:?}");
        }
    }
    s.handle_frame(200 * MS, px4(), &heartbeat(false, posctl()));
    let out = s.poll(200 * MS);
    assert!(out
        .iter()
        .any(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))));
    assert!(s.take_events().contains(&Event::SetpointStreamStarted));
}

#[test]
fn stream_is_50_hz_and_carries_the_type_mask() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    // Irregular 3 ms polling: the schedule must not drift.
    let sent = drive(&mut s, 0, 2 * S, 3 * MS, |_, _| {});
    let times = setpoint_times(&sent);
    assert!(
        (99..=101).contains(&times.len()),
        "{} setpoints in 2 s",
        times.len()
    );
    for (_, m) in &sent {
        if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = m {
            assert_eq!(sp.type_mask.bits(), SETPOINT_TYPE_MASK);
            assert_eq!((sp.target_system, sp.target_component), (1, 1));
            assert_eq!((sp.x, sp.y, sp.z), (0.0, 0.0, -2.0));
        }
    }
    assert_eq!(s.counters().setpoints_sent, times.len() as u64);
}

#[test]
fn offboard_is_not_requested_before_the_warmup() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    s.start_sequence(0, Sequence::StartOffboard(StartOrder::OffboardThenArm))
        .unwrap();
    // A silent vehicle: nothing is acknowledged.
    let sent = drive(&mut s, 0, 3 * S, MS, |_, _| {});
    let first_setpoint = setpoint_times(&sent)[0];
    let cmds = commands(&sent);
    let (t_offboard, cmd, _, main_mode) = cmds[0];
    assert_eq!(cmd, MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!(main_mode, 6.0);
    assert!(
        t_offboard - first_setpoint >= 1100 * MS,
        "OFFBOARD at {t_offboard}, stream since {first_setpoint}"
    );
    assert!(
        t_offboard - first_setpoint <= 1102 * MS,
        "and not much later"
    );
    // No ack: it is retried, and arming never starts.
    assert!(cmds
        .iter()
        .all(|&(_, c, _, _)| c == MavCmd::MAV_CMD_DO_SET_MODE));
}

#[test]
fn offboard_then_arm_sequence_succeeds_in_order() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    s.start_sequence(0, Sequence::StartOffboard(StartOrder::OffboardThenArm))
        .unwrap();
    let mut acked = Vec::new();
    let mut pending: Option<MavCmd> = None;
    let mut now = 0;
    let mut sent = Vec::new();
    while now < 3 * S {
        if now % (500 * MS) == 0 {
            s.handle_frame(now, px4(), &heartbeat(false, posctl()));
        }
        if let Some(cmd) = pending.take() {
            s.handle_frame(now, px4(), &ack(cmd, MavResult::MAV_RESULT_ACCEPTED));
            acked.push(cmd);
        }
        for m in s.poll(now) {
            if let MavMessage::COMMAND_LONG(c) = &m {
                pending = Some(c.command);
            }
            sent.push((now, m));
        }
        now += MS;
    }
    assert_eq!(
        acked,
        vec![
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
        ]
    );
    let events = s.take_events();
    assert!(events.contains(&Event::SequenceFinished {
        sequence: Sequence::StartOffboard(StartOrder::OffboardThenArm),
        result: Ok(()),
    }));
    assert_eq!(
        finished(&events),
        vec![
            (
                Command::SetMode(FlightMode::Offboard),
                CommandOutcome::Accepted
            ),
            (Command::Arm, CommandOutcome::Accepted),
        ]
    );
    // The stream keeps running after the switch.
    assert!(setpoint_times(&sent).last().is_some_and(|&t| t > 2900 * MS));
}

#[test]
fn offboard_needs_a_stream() {
    let mut s = connected();
    assert_eq!(
        s.start_sequence(0, Sequence::StartOffboard(StartOrder::ArmThenOffboard)),
        Err(SequenceError::NoSetpoint)
    );
    s.send_command(0, Command::SetMode(FlightMode::Offboard));
    let sent = drive(&mut s, 0, 100 * MS, MS, |_, _| {});
    assert!(commands(&sent).is_empty(), "never sent without a stream");
    assert_eq!(
        finished(&s.take_events()),
        vec![(
            Command::SetMode(FlightMode::Offboard),
            CommandOutcome::Aborted(AbortReason::NoSetpointStream)
        )]
    );
}

#[test]
fn stopping_the_stream_resets_the_warmup() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    drive(&mut s, 0, 2 * S, MS, |_, _| {});
    assert!(s.stream_age(2 * S).is_some_and(|age| age >= S));
    s.stop_setpoints();
    assert_eq!(s.stream_age(2 * S), None);
    s.set_setpoint(2 * S, hold());
    s.send_command(2 * S, Command::SetMode(FlightMode::Offboard));
    let sent = drive(&mut s, 2 * S, 4 * S, MS, |_, _| {});
    let restart = setpoint_times(&sent)[0];
    let (t, _, _, _) = commands(&sent)[0];
    assert!(t - restart >= 1100 * MS);
}

#[test]
fn missing_ack_is_retried_with_increasing_confirmation_then_times_out() {
    let mut s = connected();
    s.send_command(0, Command::Arm);
    let mut timeout_at = None;
    let sent = drive(&mut s, 0, 6 * S, MS, |s, now| {
        if timeout_at.is_none()
            && s.take_events()
                .iter()
                .any(|e| matches!(e, Event::CommandFinished { .. }))
        {
            timeout_at = Some(now);
        }
    });
    let cmds = commands(&sent);
    assert_eq!(
        cmds.iter().map(|&(t, _, c, _)| (t, c)).collect::<Vec<_>>(),
        vec![(0, 0), (S, 1), (2 * S, 2), (3 * S, 3)],
        "first send + 3 retries, 1 s apart, confirmation 0..3"
    );
    // The timeout is declared one ack-timeout after the last send.
    assert_eq!(timeout_at, Some(4 * S + MS));
    assert_eq!(s.counters().command_transmissions, 4);
}

#[test]
fn timeout_is_typed_with_the_attempt_count() {
    let mut s = connected();
    let ticket = s.send_command(0, Command::Land);
    drive(&mut s, 0, 5 * S, 10 * MS, |_, _| {});
    let events = s.take_events();
    assert!(events.contains(&Event::CommandFinished {
        ticket,
        command: Command::Land,
        outcome: CommandOutcome::Timeout { attempts: 4 },
    }));
}

#[test]
fn ack_after_a_retry_is_accepted_and_stops_the_retries() {
    let mut s = connected();
    s.send_command(0, Command::ReturnToLaunch);
    let sent = drive(&mut s, 0, 4 * S, MS, |s, now| {
        if now == 1500 * MS {
            s.handle_frame(
                now,
                px4(),
                &ack(
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
                    MavResult::MAV_RESULT_ACCEPTED,
                ),
            );
        }
    });
    assert_eq!(commands(&sent).len(), 2);
    assert_eq!(
        finished(&s.take_events()),
        vec![(Command::ReturnToLaunch, CommandOutcome::Accepted)]
    );
}

#[test]
fn denial_is_reported_and_stops_the_sequence() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    s.start_sequence(0, Sequence::StartOffboard(StartOrder::ArmThenOffboard))
        .unwrap();
    let sent = drive(&mut s, 0, 3 * S, MS, |s, now| {
        if now == 10 * MS {
            s.handle_frame(
                now,
                px4(),
                &ack(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    MavResult::MAV_RESULT_DENIED,
                ),
            );
        }
    });
    let cmds = commands(&sent);
    assert_eq!(
        cmds.len(),
        1,
        "no retry after a denial, no OFFBOARD request"
    );
    assert_eq!(cmds[0].1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    let events = s.take_events();
    assert!(events.contains(&Event::SequenceFinished {
        sequence: Sequence::StartOffboard(StartOrder::ArmThenOffboard),
        result: Err(SequenceFailure {
            command: Command::Arm,
            outcome: CommandOutcome::Denied(Denial::Denied),
        }),
    }));
    // A new sequence may start now.
    assert!(s
        .start_sequence(3 * S, Sequence::StartOffboard(StartOrder::ArmThenOffboard))
        .is_ok());
    assert_eq!(
        s.start_sequence(
            3 * S,
            Sequence::TakeOff {
                altitude_amsl_m: None
            }
        ),
        Err(SequenceError::Busy)
    );
}

#[test]
fn takeoff_sequence_arms_first() {
    let mut s = connected();
    s.start_sequence(
        0,
        Sequence::TakeOff {
            altitude_amsl_m: None,
        },
    )
    .unwrap();
    let sent = drive(&mut s, 0, 2 * S, MS, |s, now| {
        if now == 100 * MS {
            s.handle_frame(
                now,
                px4(),
                &ack(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    MavResult::MAV_RESULT_ACCEPTED,
                ),
            );
        }
        if now == 200 * MS {
            s.handle_frame(
                now,
                px4(),
                &ack(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED),
            );
        }
    });
    let cmds = commands(&sent);
    assert_eq!(cmds[0].1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(cmds[1].1, MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert!(cmds[1].0 >= 100 * MS, "take-off only after the arm ack");
    assert_eq!(cmds.len(), 2);
}

#[test]
fn in_progress_stops_retries_until_the_final_ack() {
    let mut s = connected();
    s.send_command(
        0,
        Command::Takeoff {
            altitude_amsl_m: None,
        },
    );
    let sent = drive(&mut s, 0, 6 * S, MS, |s, now| {
        if now == 100 * MS {
            s.handle_frame(
                now,
                px4(),
                &ack(
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    MavResult::MAV_RESULT_IN_PROGRESS,
                ),
            );
        }
        if now == 5 * S {
            s.handle_frame(
                now,
                px4(),
                &ack(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED),
            );
        }
    });
    assert_eq!(commands(&sent).len(), 1);
    assert_eq!(
        finished(&s.take_events()),
        vec![(
            Command::Takeoff {
                altitude_amsl_m: None
            },
            CommandOutcome::Accepted
        )]
    );
}

#[test]
fn acks_from_elsewhere_or_for_others_are_ignored() {
    let mut s = connected();
    s.send_command(0, Command::Arm);
    s.poll(0);
    let denied = ack(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavResult::MAV_RESULT_DENIED,
    );
    // From a GCS.
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    s.handle_frame(MS, gcs, &denied);
    // From the right vehicle, addressed to another system / component.
    let MavMessage::COMMAND_ACK(data) = denied.clone() else {
        unreachable!()
    };
    let to_other_system = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        target_system: 42,
        ..data.clone()
    });
    let to_other_component = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        target_component: 190,
        ..data.clone()
    });
    s.handle_frame(2 * MS, px4(), &to_other_system);
    s.handle_frame(3 * MS, px4(), &to_other_component);
    // An ack for a command that is not in flight.
    s.handle_frame(
        4 * MS,
        px4(),
        &ack(MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED),
    );
    assert!(finished(&s.take_events()).is_empty());
    let c = s.counters();
    assert_eq!(
        (c.foreign_source, c.not_for_us, c.unexpected_acks),
        (1, 2, 1)
    );
    // The real answer still counts (target 0 = broadcast is fine too).
    let broadcast = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        result: MavResult::MAV_RESULT_ACCEPTED,
        target_system: 0,
        target_component: 0,
        ..data
    });
    s.handle_frame(5 * MS, px4(), &broadcast);
    assert_eq!(
        finished(&s.take_events()),
        vec![(Command::Arm, CommandOutcome::Accepted)]
    );
}

#[test]
fn link_is_lost_after_3_s_of_silence_and_regained() {
    let mut s = session();
    s.poll(0);
    assert_eq!(s.link_status(), LinkStatus::Waiting);
    s.handle_frame(S, px4(), &heartbeat(false, posctl()));
    assert_eq!(s.link_status(), LinkStatus::Up);
    assert!(s.take_events().contains(&Event::LinkEstablished));
    // A GCS heartbeat is not the vehicle.
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    s.handle_frame(2 * S, gcs, &heartbeat(false, posctl()));
    s.poll(4 * S);
    assert_eq!(
        s.link_status(),
        LinkStatus::Up,
        "exactly 3 s is not yet lost"
    );
    s.poll(4 * S + 1);
    assert_eq!(s.link_status(), LinkStatus::Lost);
    assert!(s.take_events().contains(&Event::LinkLost {
        silent_for: 3 * S + 1
    }));
    // Lost is reported once.
    s.poll(5 * S);
    assert!(!s
        .take_events()
        .iter()
        .any(|e| matches!(e, Event::LinkLost { .. })));
    s.handle_frame(6 * S, px4(), &heartbeat(false, posctl()));
    assert_eq!(s.link_status(), LinkStatus::Up);
    assert!(s
        .take_events()
        .contains(&Event::LinkRegained { outage: 5 * S }));
}

#[test]
fn armed_and_mode_changes_are_events() {
    let mut s = session();
    s.handle_frame(0, px4(), &heartbeat(false, posctl()));
    s.handle_frame(S, px4(), &heartbeat(false, posctl()));
    s.handle_frame(
        2 * S,
        px4(),
        &heartbeat(true, FlightMode::Auto(AutoSubMode::Takeoff)),
    );
    let events = s.take_events();
    assert_eq!(
        events,
        vec![
            Event::LinkEstablished,
            Event::ArmedChanged { armed: false },
            Event::ModeChanged {
                from: None,
                to: posctl()
            },
            Event::ArmedChanged { armed: true },
            Event::ModeChanged {
                from: Some(posctl()),
                to: FlightMode::Auto(AutoSubMode::Takeoff)
            },
        ]
    );
    assert_eq!(s.armed(), Some(true));
    assert_eq!(s.mode(), Some(FlightMode::Auto(AutoSubMode::Takeoff)));
}

#[test]
fn nan_setpoint_is_refused_and_the_last_safe_one_streams() {
    let mut s = connected();
    s.update_setpoint(
        0,
        Vector3::new(1.0, 2.0, 3.0),
        Vector3::zeros(),
        Vector3::zeros(),
        0.0,
    )
    .unwrap();
    assert_eq!(
        s.update_setpoint(
            10 * MS,
            Vector3::new(f64::NAN, 2.0, 3.0),
            Vector3::zeros(),
            Vector3::zeros(),
            0.0
        ),
        Err(SetpointError::NonFinite(SetpointField::Position))
    );
    let sent = drive(&mut s, 0, 200 * MS, MS, |_, _| {});
    for (_, m) in &sent {
        if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = m {
            assert_eq!((sp.x, sp.y, sp.z), (2.0, 1.0, -3.0));
            assert!(sp.yaw.is_finite());
        }
    }
    assert_eq!(s.counters().setpoints_refused, 1);
}

#[test]
fn stale_setpoint_holds_position_without_feed_forward() {
    let mut s = connected();
    let moving = Setpoint::new(
        Vector3::new(1.0, 0.0, 2.0),
        Vector3::new(2.0, 0.0, 0.0),
        Vector3::new(0.5, 0.0, 0.0),
        0.0,
    )
    .unwrap();
    s.set_setpoint(0, moving);
    let sent = drive(&mut s, 0, S, MS, |_, _| {});
    let vx_at = |t: Nanos| {
        sent.iter().rev().find_map(|(at, m)| match m {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) if *at <= t => Some((sp.vy, sp.afy)),
            _ => None,
        })
    };
    // ENU x is NED y.
    assert_eq!(vx_at(400 * MS), Some((2.0, 0.5)));
    assert_eq!(vx_at(900 * MS), Some((0.0, 0.0)));
    let stale: Vec<_> = s
        .take_events()
        .into_iter()
        .filter(|e| *e == Event::SetpointStale)
        .collect();
    assert_eq!(stale.len(), 1);
}

#[test]
fn vehicle_state_is_converted_to_enu() {
    let mut s = connected();
    assert!(s.vehicle_state().is_none());
    s.handle_frame(
        10 * MS,
        px4(),
        &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 99,
            x: 10.0,
            y: 5.0,
            z: -3.0,
            vx: 1.0,
            vy: 2.0,
            vz: -0.5,
        }),
    );
    let yaw_ned = 0.3f64;
    s.handle_frame(
        20 * MS,
        px4(),
        &MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            q1: (yaw_ned / 2.0).cos() as f32,
            q4: (yaw_ned / 2.0).sin() as f32,
            ..Default::default()
        }),
    );
    let state = s.vehicle_state().unwrap();
    assert_eq!(state.position_enu, Vector3::new(5.0, 10.0, 3.0));
    assert_eq!(state.velocity_enu, Vector3::new(2.0, 1.0, 0.5));
    let yaw_enu = state.world_from_body.yaw_rad();
    assert!((yaw_enu - (std::f64::consts::FRAC_PI_2 - yaw_ned)).abs() < 1e-6);
    assert_eq!(state.stamp, 20 * MS);
    assert_eq!(state.mode, posctl());
    // A NaN position is refused and the state stays.
    s.handle_frame(
        30 * MS,
        px4(),
        &MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: f32::NAN,
            ..Default::default()
        }),
    );
    assert_eq!(s.vehicle_state().unwrap().position_enu, state.position_enu);
    assert_eq!(s.counters().rejected_telemetry, 1);
}

#[test]
fn bad_bytes_are_counted_by_reason() {
    let mut s = session();
    let mut encoder = Encoder::new(1, 1);
    let mut datagram = b"\x00junk".to_vec();
    datagram.extend(encoder.encode(&heartbeat(false, posctl())));
    let mut corrupt = encoder.encode(&heartbeat(false, posctl()));
    corrupt[11] ^= 0x55;
    datagram.extend(corrupt);
    // Unknown message id 150 (ardupilotmega), cleanly delimited.
    datagram.extend([0xFD, 1, 0, 0, 9, 1, 1, 150, 0, 0, 1, 0x12, 0x34]);
    s.handle_datagram(0, &datagram);
    s.handle_datagram(MS, &[]);
    s.handle_datagram(2 * MS, &[0xFD]);
    let c = s.counters();
    assert_eq!(c.frames_received, 1);
    assert!(c.garbage_bytes >= 5);
    assert!(c.bad_crc >= 1);
    assert_eq!(c.unknown_messages, 1);
    assert!(c.truncated >= 1);
    assert!(c.dropped() >= 8);
    assert_eq!(s.link_status(), LinkStatus::Up);
}

#[test]
fn time_going_backwards_is_clamped_not_a_panic() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    s.poll(S);
    s.poll(S / 2);
    s.handle_frame(0, px4(), &heartbeat(false, posctl()));
    s.poll(-5 * S);
    assert_eq!(s.link_status(), LinkStatus::Up);
    assert!(s.stream_age(0).is_some_and(|age| age >= 0));
}

#[test]
fn extreme_times_do_not_overflow() {
    for start in [Nanos::MIN, -1, Nanos::MAX - 10 * S, Nanos::MAX] {
        let mut s = session();
        s.handle_frame(start, px4(), &heartbeat(false, posctl()));
        s.set_setpoint(start, hold());
        s.send_command(start, Command::SetMode(FlightMode::Offboard));
        s.start_sequence(
            start,
            Sequence::TakeOff {
                altitude_amsl_m: None,
            },
        )
        .unwrap();
        for now in [start, start.saturating_add(S), Nanos::MAX, Nanos::MIN] {
            s.poll(now);
            let _ = s.next_deadline();
            let _ = s.stream_age(now);
        }
    }
}

#[test]
fn cancel_aborts_queue_and_sequence() {
    let mut s = connected();
    s.start_sequence(
        0,
        Sequence::TakeOff {
            altitude_amsl_m: None,
        },
    )
    .unwrap();
    s.send_command(0, Command::Land);
    s.poll(0);
    s.cancel_commands();
    let events = s.take_events();
    assert_eq!(
        finished(&events),
        vec![
            (
                Command::Arm,
                CommandOutcome::Aborted(AbortReason::Cancelled)
            ),
            (
                Command::Land,
                CommandOutcome::Aborted(AbortReason::Cancelled)
            ),
        ]
    );
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::SequenceFinished { result: Err(_), .. })));
    assert_eq!(s.pending_commands(), 0);
}

#[test]
fn next_deadline_tracks_the_stream_and_the_gate() {
    let mut s = connected();
    s.set_setpoint(0, hold());
    s.poll(0);
    assert_eq!(s.next_deadline(), 20 * MS);
    s.send_command(0, Command::SetMode(FlightMode::Offboard));
    s.poll(5 * MS);
    assert!(s.next_deadline() <= 20 * MS);
}

mod robustness {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Arbitrary datagrams, some of them valid frames from the vehicle
        /// with a corrupted byte, interleaved with polls at arbitrary times:
        /// never a panic, and the counters account for what was dropped.
        #[test]
        fn arbitrary_input_never_panics(
            datagrams in proptest::collection::vec(
                (proptest::collection::vec(any::<u8>(), 0..300), any::<i64>(), any::<u16>()),
                0..40,
            ),
        ) {
            let mut s = connected();
            s.set_setpoint(0, hold());
            s.send_command(0, Command::Arm);
            let mut encoder = Encoder::new(1, 1);
            for (mut bytes, now, flip) in datagrams {
                if flip % 3 == 0 {
                    let mut frame = encoder.encode(&heartbeat(flip % 2 == 0, posctl()));
                    let at = usize::from(flip) % frame.len();
                    frame[at] ^= 0xA5;
                    bytes.extend(frame);
                }
                s.handle_datagram(now, &bytes);
                let _ = s.poll(now);
                let _ = s.next_deadline();
            }
            let _ = s.take_events();
            let c = s.counters();
            prop_assert!(c.dropped() >= c.unknown_messages);
        }
    }
}

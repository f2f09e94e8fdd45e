use super::*;
use fly0_edge::px4::wire::Encoder as Wire;
use mavlink::dialects::common::{PositionTargetTypemask, COMMAND_LONG_DATA};
use mavlink::Message;
use proptest::prelude::*;

const STEP: Nanos = 4_000_000;

fn ground() -> VehicleView {
    VehicleView {
        position: Vector3::zeros(),
        velocity: Vector3::zeros(),
        attitude: UnitQuaternion::identity(),
        angular_rate: Vector3::zeros(),
        landed: true,
    }
}

fn airborne(z: f64) -> VehicleView {
    VehicleView {
        position: Vector3::new(0.0, 0.0, z),
        landed: false,
        ..ground()
    }
}

struct Gcs {
    wire: Wire,
}

impl Gcs {
    fn new() -> Self {
        Gcs {
            wire: Wire::new(1, 191),
        }
    }

    fn command(&mut self, command: MavCmd, p: [f32; 7]) -> Vec<u8> {
        self.wire
            .encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            }))
    }

    fn setpoint(&mut self, ned: [f32; 3], mask: u16) -> Vec<u8> {
        self.wire.encode(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: ned[0],
                y: ned[1],
                z: ned[2],
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ))
    }
}

fn messages(datagrams: &[Vec<u8>]) -> Vec<MavMessage> {
    datagrams
        .iter()
        .flat_map(|d| decode(d).frames.into_iter().map(|f| f.message))
        .collect()
}

fn acks(datagrams: &[Vec<u8>]) -> Vec<(MavCmd, MavResult)> {
    messages(datagrams)
        .into_iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
            _ => None,
        })
        .collect()
}

fn offboard_params() -> [f32; 7] {
    [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

#[test]
fn heartbeat_and_telemetry_rates() {
    let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
    let mut all = Vec::new();
    for i in 0..250 {
        let (out, demand) = ap.poll(i * STEP, &ground());
        assert_eq!(demand, Demand::Idle);
        all.extend(out);
    }
    let msgs = messages(&all);
    let heartbeats: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(heartbeats.len(), 1);
    assert_eq!(heartbeats[0].autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(heartbeats[0].mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(
        FlightMode::from_custom_mode(heartbeats[0].custom_mode),
        FlightMode::Position(PositionSubMode::Position)
    );
    let count = |name: &str| msgs.iter().filter(|m| m.message_name() == name).count();
    // One second at 250 Hz polling: 50 Hz telemetry.
    for name in ["LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ODOMETRY"] {
        assert!((49..=51).contains(&count(name)), "{name}: {}", count(name));
    }
    assert!(count("EXTENDED_SYS_STATE") >= 4);
}

#[test]
fn offboard_needs_a_second_of_setpoints() {
    let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
    let mut gcs = Gcs::new();
    let view = ground();
    ap.handle_datagram(
        0,
        &gcs.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard_params()),
        &view,
    );
    let (out, _) = ap.poll(0, &view);
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        )]
    );
    // Setpoints at 50 Hz: at 0.5 s still rejected, at 1.02 s accepted.
    let mut t = 0;
    let mut results = Vec::new();
    for i in 0..60 {
        t = i * 20_000_000;
        ap.handle_datagram(t, &gcs.setpoint([0.0, 0.0, -3.0], 0x0DF8), &view);
        if i == 25 || i == 51 {
            ap.handle_datagram(
                t,
                &gcs.command(MavCmd::MAV_CMD_DO_SET_MODE, offboard_params()),
                &view,
            );
        }
        let (out, _) = ap.poll(t, &view);
        results.extend(acks(&out));
    }
    assert_eq!(
        results,
        vec![
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            ),
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
        ]
    );
    assert_eq!(ap.mode(), Mode::Offboard);
    // Arm into offboard: the demand tracks the setpoint (3 m up, ENU).
    ap.handle_datagram(
        t,
        &gcs.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    let (out, demand) = ap.poll(t + STEP, &view);
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_ACCEPTED
        )]
    );
    match demand {
        Demand::Track(target) => {
            assert_eq!(target.position, Vector3::new(0.0, 0.0, 3.0));
            assert!(target.velocity.iter().any(|c| c.is_nan()));
        }
        Demand::Idle => panic!("armed offboard should track"),
    }
    // Setpoints stop: 1 s later the failsafe holds.
    let air = airborne(2.0);
    let mut t2 = t;
    for _ in 0..200 {
        t2 += STEP;
        let _ = ap.poll(t2, &air);
    }
    assert_eq!(ap.mode(), Mode::Offboard);
    for _ in 0..60 {
        t2 += STEP;
        let _ = ap.poll(t2, &air);
    }
    assert_eq!(ap.mode(), Mode::Hold);
    assert_eq!(ap.counters().offboard_losses, 1);
    // Disarming in the air is refused; forced disarm is not.
    ap.handle_datagram(
        t2,
        &gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]),
        &air,
    );
    let (out, _) = ap.poll(t2, &air);
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        )]
    );
    assert!(ap.armed());
    ap.handle_datagram(
        t2,
        &gcs.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &air,
    );
    let _ = ap.poll(t2, &air);
    assert!(!ap.armed());
}

#[test]
fn type_mask_is_honoured_and_bad_setpoints_refused() {
    let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
    let mut gcs = Gcs::new();
    let view = ground();
    // Velocity only (positions, accelerations, yaw rate ignored: 0x0DC7 | yaw? ).
    let velocity_only = 0b0000_1101_1100_0111;
    let bytes = gcs.setpoint([1.0, 2.0, 3.0], velocity_only);
    ap.handle_datagram(0, &bytes, &view);
    assert_eq!(ap.counters().setpoints, 1);
    let target = ap.stream.map(|s| s.target).expect("stored");
    assert!(target.position.iter().any(|c| c.is_nan()));
    assert_eq!(target.velocity, Vector3::zeros());
    assert!(target.acceleration.iter().any(|c| c.is_nan()));
    // NaN in a used field: refused, the previous one stays.
    let bytes = gcs.setpoint([f32::NAN, 2.0, 3.0], 0x0DF8);
    ap.handle_datagram(1, &bytes, &view);
    assert_eq!(ap.counters().setpoints_refused, 1);
    assert!(ap
        .stream
        .map(|s| s.target.position.iter().any(|c| c.is_nan()))
        .unwrap_or(false));
    // NaN in an ignored field is fine.
    let bytes = gcs.setpoint([f32::NAN, 2.0, 3.0], 0x0DF9);
    ap.handle_datagram(2, &bytes, &view);
    assert_eq!(ap.counters().setpoints, 2);
    // Force, and "ignore everything", are refused.
    ap.handle_datagram(3, &gcs.setpoint([0.0; 3], 0x0200), &view);
    ap.handle_datagram(4, &gcs.setpoint([0.0; 3], 0x01FF), &view);
    assert_eq!(ap.counters().setpoints_refused, 3);
    // Position NED (1, 2, -3) is ENU (2, 1, 3); yaw 0 (north) is ENU π/2.
    ap.handle_datagram(5, &gcs.setpoint([1.0, 2.0, -3.0], 0x0800), &view);
    let t = ap.stream.map(|s| s.target).expect("stored");
    assert_eq!(t.position, Vector3::new(2.0, 1.0, 3.0));
    assert!((t.yaw_rad.unwrap_or(0.0) - FRAC_PI_2).abs() < 1e-9);
}

#[test]
fn takeoff_land_rtl_and_refusals() {
    let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
    let mut gcs = Gcs::new();
    let view = ground();
    let nan7 = [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN];
    ap.handle_datagram(0, &gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, nan7), &view);
    let (out, _) = ap.poll(0, &view);
    assert_eq!(
        acks(&out),
        vec![(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_DENIED)]
    );
    ap.handle_datagram(
        1,
        &gcs.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    ap.handle_datagram(2, &gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, nan7), &view);
    let (out, demand) = ap.poll(3, &view);
    assert_eq!(
        acks(&out),
        vec![
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED
            ),
            (MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED)
        ]
    );
    assert_eq!(ap.mode(), Mode::Takeoff);
    match demand {
        Demand::Track(t) => {
            assert!((t.position.z - 2.5).abs() < 1e-9);
            assert!((t.max_speed_up_m_s - 1.5).abs() < 1e-9);
        }
        Demand::Idle => panic!("take-off should track"),
    }
    // Reaching the altitude switches to HOLD.
    let _ = ap.poll(4, &airborne(2.45));
    assert_eq!(ap.mode(), Mode::Hold);
    // Land, touch down, disarm 2 s later.
    ap.handle_datagram(
        5,
        &gcs.command(MavCmd::MAV_CMD_NAV_LAND, nan7),
        &airborne(2.4),
    );
    let (_, demand) = ap.poll(6, &airborne(2.4));
    assert_eq!(ap.mode(), Mode::Land);
    match demand {
        Demand::Track(t) => assert!((t.velocity.z + 0.7).abs() < 1e-9),
        Demand::Idle => panic!("landing should track"),
    }
    let _ = ap.poll(1_000_000_000, &ground());
    assert!(ap.armed());
    let _ = ap.poll(3_100_000_000, &ground());
    assert!(!ap.armed());
    // Unknown command, unsupported mode, a command for someone else.
    ap.handle_datagram(
        4_000_000_000,
        &gcs.command(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7]),
        &view,
    );
    ap.handle_datagram(
        4_000_000_000,
        &gcs.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    ap.handle_datagram(
        4_000_000_000,
        &gcs.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 99.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    let mut other = gcs
        .wire
        .encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 7,
            target_component: 1,
            ..Default::default()
        }));
    other.extend(b"garbage");
    ap.handle_datagram(4_000_000_000, &other, &view);
    let (out, _) = ap.poll(4_000_000_001, &view);
    assert_eq!(
        acks(&out),
        vec![
            (
                MavCmd::MAV_CMD_DO_SET_SERVO,
                MavResult::MAV_RESULT_UNSUPPORTED
            ),
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED),
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_UNSUPPORTED
            ),
        ]
    );
    assert_eq!(ap.counters().not_for_us, 1);
    assert!(ap.counters().bad_frames >= 1);
    assert!(!ap.armed());
    // RTL from the air climbs first.
    ap.handle_datagram(
        5_000_000_000,
        &gcs.command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]),
        &airborne(3.0),
    );
    assert_eq!(ap.mode(), Mode::Rtl(RtlPhase::Climb));
}

#[test]
fn commands_in_the_wrong_mode_are_refused() {
    let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
    let mut gcs = Gcs::new();
    let view = ground();
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    // AUTO.TAKEOFF while disarmed, then arming in AUTO.LAND.
    ap.handle_datagram(
        0,
        &gcs.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    ap.handle_datagram(0, &gcs.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]), &view);
    ap.handle_datagram(
        0,
        &gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
        &view,
    );
    // Arming with a parameter that is neither 0 nor 1, and a NaN mode.
    ap.handle_datagram(
        0,
        &gcs.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    ap.handle_datagram(
        0,
        &gcs.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        &view,
    );
    let (out, demand) = ap.poll(1, &view);
    assert_eq!(
        acks(&out),
        vec![
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            ),
            (MavCmd::MAV_CMD_NAV_LAND, MavResult::MAV_RESULT_ACCEPTED),
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            ),
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_DENIED
            ),
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED),
        ]
    );
    assert!(!ap.armed());
    assert_eq!(demand, Demand::Idle);
    assert_eq!(ap.counters().commands_refused, 4);
}

proptest! {
    /// Arbitrary bytes never panic the autopilot.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
        ap.handle_datagram(0, &bytes, &ground());
        let _ = ap.poll(1, &ground());
    }

    /// Setpoints with arbitrary floats and masks are either refused or
    /// give a target with no infinite component.
    #[test]
    fn arbitrary_setpoints_are_safe(x in any::<f32>(), y in any::<f32>(), z in any::<f32>(), mask in any::<u16>()) {
        let mut ap = Autopilot::new(AutopilotConfig::default(), Vector3::zeros());
        let mut gcs = Gcs::new();
        ap.handle_datagram(0, &gcs.setpoint([x, y, z], mask), &ground());
        if let Some(s) = ap.stream {
            for c in s.target.position.to_array() {
                prop_assert!(c.is_nan() || c.is_finite());
            }
        }
    }
}

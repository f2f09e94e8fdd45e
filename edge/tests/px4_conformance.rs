//! Conformance of the PX4 offboard link against pymavlink playing the
//! vehicle (`px4_vehicle.py` beside this file): real MAVLink 2 bytes over
//! UDP on 127.0.0.1, checked by a MAVLink implementation nobody here wrote.
//!
//! Needs `FLY0_PYTHON`, a python with `pymavlink` (`./ci.sh` sets it up;
//! by hand: `python3 -m venv ~/.cache/fly0-venv && ~/.cache/fly0-venv/bin/pip
//! install -r tools/python-requirements.txt && export
//! FLY0_PYTHON=~/.cache/fly0-venv/bin/python`). Without it the tests fail.
//!
//! Every wait is bounded; the vehicle script also stops itself after 60 s.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{ChildStdin, Command as Process, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use fly0_edge::px4::{
    AutoSubMode, Command, CommandOutcome, Denial, Event, FlightMode, LinkStatus, Px4Config,
    Px4Link, Sequence, SequenceFailure, SetpointError, SetpointField, StartOrder,
    SETPOINT_TYPE_MASK,
};
use fly0_tests::{wait_until, ChildGuard};
use nalgebra::Vector3;
use serde_json::Value;

const MAV_CMD_NAV_RETURN_TO_LAUNCH: u64 = 20;
const MAV_CMD_NAV_LAND: u64 = 21;
const MAV_CMD_NAV_TAKEOFF: u64 = 22;
const MAV_CMD_DO_SET_MODE: u64 = 176;
const MAV_CMD_COMPONENT_ARM_DISARM: u64 = 400;
const MAV_TYPE_ONBOARD_CONTROLLER: u64 = 18;
const MAV_AUTOPILOT_INVALID: u64 = 8;
const MAV_FRAME_LOCAL_NED: u64 = 1;
const MAV_RESULT_ACCEPTED: u64 = 0;
const MAV_RESULT_DENIED: u64 = 2;

const STARTUP: Duration = Duration::from_secs(20);
const STEP: Duration = Duration::from_secs(10);

fn python() -> String {
    match std::env::var("FLY0_PYTHON") {
        Ok(python) if !python.is_empty() => python,
        _ => panic!(
            "FLY0_PYTHON is not set: run ./ci.sh or set FLY0_PYTHON to a python with \
             pymavlink (python3 -m venv ~/.cache/fly0-venv && ~/.cache/fly0-venv/bin/pip \
             install -r tools/python-requirements.txt)"
        ),
    }
}

/// How the script reaches us.
enum Wiring {
    /// We listen (udpin); the script sends to this address.
    ConnectTo(SocketAddr),
    /// The script listens and tells its port; we send (udpout).
    Listen,
}

/// The pymavlink vehicle process; killed on drop whatever happens.
struct Vehicle {
    child: ChildGuard,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
}

impl Vehicle {
    fn spawn(scenario: &str, wiring: &Wiring) -> Vehicle {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/px4_vehicle.py");
        let mut process = Process::new(python());
        process
            .arg(script)
            .args(["--scenario", scenario, "--max-seconds", "60"]);
        match wiring {
            Wiring::ConnectTo(addr) => process.args(["--connect", &addr.to_string()]),
            Wiring::Listen => process.arg("--listen"),
        };
        process.stdin(Stdio::piped()).stdout(Stdio::piped());
        let mut child = ChildGuard::spawn("px4_vehicle.py", &mut process)
            .unwrap_or_else(|e| panic!("cannot start {} {script}: {e}", python()));
        let stdout = child.child_mut().stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stdin = child.child_mut().stdin.take();
        Vehicle {
            child,
            stdin,
            lines,
        }
    }

    fn line(&self, timeout: Duration) -> String {
        self.lines.recv_timeout(timeout).unwrap_or_else(|e| {
            panic!(
                "no output from the vehicle script within {timeout:?}: {e}; its stderr:\n{}",
                self.child.stderr()
            )
        })
    }

    /// The port the script listens on (`Wiring::Listen`).
    fn port(&self) -> u16 {
        let line = self.line(STARTUP);
        line.strip_prefix("PORT ")
            .and_then(|p| p.trim().parse().ok())
            .unwrap_or_else(|| panic!("expected 'PORT <n>', got {line:?}"))
    }

    /// Closes stdin and returns the script's JSON report.
    fn finish(mut self) -> Value {
        drop(self.stdin.take());
        let line = self.line(STEP);
        // Shown only when the test fails (or with --nocapture).
        eprintln!("vehicle report: {line}");
        // The report is what the test checks; a script still running after
        // it (slow to exit) is killed on drop.
        if let Ok(status) = self.child.wait_exit(STEP) {
            assert!(
                status.success(),
                "vehicle script failed: {status}; its stderr:\n{}",
                self.child.stderr()
            );
        }
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad report {line:?}: {e}"))
    }
}

fn open(connection: String) -> Px4Link {
    Px4Link::open(Px4Config {
        connection,
        ..Px4Config::default()
    })
    .expect("open the link")
}

/// Waits for an event matching `pred` (earlier events count too); every
/// event seen is kept in `seen`.
fn wait_for(
    link: &Px4Link,
    seen: &mut Vec<Event>,
    timeout: Duration,
    what: &str,
    pred: impl Fn(&Event) -> bool,
) -> Event {
    if let Some(event) = seen.iter().find(|e| pred(e)) {
        return *event;
    }
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "timed out waiting for {what}; events so far: {seen:#?}"
        );
        if let Some(event) = link.next_event(left) {
            seen.push(event);
            if pred(&event) {
                return event;
            }
        }
    }
}

fn sequence_result(
    link: &Px4Link,
    seen: &mut Vec<Event>,
    sequence: Sequence,
) -> Result<(), SequenceFailure> {
    let event = wait_for(
        link,
        seen,
        STEP,
        "the end of the sequence",
        |e| matches!(e, Event::SequenceFinished { sequence: s, .. } if *s == sequence),
    );
    match event {
        Event::SequenceFinished { result, .. } => result,
        _ => unreachable!(),
    }
}

fn command_outcome(link: &Px4Link, seen: &mut Vec<Event>, command: Command) -> CommandOutcome {
    let ticket = link.send_command(command);
    let event = wait_for(
        link,
        seen,
        STEP,
        "the command's end",
        |e| matches!(e, Event::CommandFinished { ticket: t, .. } if *t == ticket),
    );
    match event {
        Event::CommandFinished { outcome, .. } => outcome,
        _ => unreachable!(),
    }
}

fn f64_of(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// A command parameter: the script reports NaN ("use current") as null.
fn param(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `(command id, param1, param2, confirmation, result)` of every command
/// the vehicle received.
fn commands(report: &Value) -> Vec<(u64, f64, f64, u64, Option<u64>)> {
    report["commands"]
        .as_array()
        .expect("commands")
        .iter()
        .map(|c| {
            (
                c["command"].as_u64().expect("command"),
                param(&c["params"][0]),
                param(&c["params"][1]),
                c["confirmation"].as_u64().expect("confirmation"),
                c["result"].as_u64(),
            )
        })
        .collect()
}

fn command_time(report: &Value, index: usize) -> f64 {
    f64_of(&report["commands"][index]["t"])
}

fn assert_stream_conforms(report: &Value) {
    let sp = &report["setpoints"];
    assert_eq!(
        sp["type_masks"],
        serde_json::json!([SETPOINT_TYPE_MASK]),
        "{sp}"
    );
    assert_eq!(SETPOINT_TYPE_MASK, 0x0800);
    assert_eq!(sp["frames"], serde_json::json!([MAV_FRAME_LOCAL_NED]));
    assert_eq!(sp["targets"], serde_json::json!([[1, 1]]));
    assert_eq!(sp["sources"], serde_json::json!([[1, 191]]));
    assert_eq!(sp["non_finite"], 0, "a NaN reached the vehicle");
    let rate = f64_of(&sp["rate_hz"]);
    assert!(
        (35.0..=65.0).contains(&rate),
        "setpoint rate {rate} Hz, expected ~50 Hz"
    );
    let hb = &report["heartbeats"];
    assert_eq!(
        hb["types"],
        serde_json::json!([MAV_TYPE_ONBOARD_CONTROLLER])
    );
    assert_eq!(hb["autopilots"], serde_json::json!([MAV_AUTOPILOT_INVALID]));
    assert_eq!(hb["all_mavlink2"], true);
    let hb_rate = f64_of(&hb["rate_hz"]);
    assert!(
        hb_rate >= 0.9,
        "heartbeat rate {hb_rate} Hz, MAVLink wants >= 1 Hz"
    );
    assert_eq!(
        report["bad_data"], 0,
        "pymavlink could not parse something we sent"
    );
}

#[test]
fn accept_all_takeoff_offboard_rtl_land() {
    let link = open("udpin:127.0.0.1:0".to_owned());
    let vehicle = Vehicle::spawn(
        "accept",
        &Wiring::ConnectTo(link.local_addr().expect("a UDP link")),
    );
    let mut seen = Vec::new();
    wait_for(&link, &mut seen, STARTUP, "the first heartbeat", |e| {
        *e == Event::LinkEstablished
    });

    // Telemetry arrives in ENU: the script reports NED (10, 5, -3), velocity
    // (1, 2, -0.5), heading 0.3 rad east of north.
    let state = wait_until(
        "a complete vehicle state",
        STEP,
        Duration::from_millis(10),
        || link.vehicle_state(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!((state.position_enu - Vector3::new(5.0, 10.0, 3.0)).norm() < 1e-5);
    assert!((state.velocity_enu - Vector3::new(2.0, 1.0, 0.5)).norm() < 1e-5);
    let yaw = state.world_from_body.yaw_rad();
    assert!(
        (yaw - (std::f64::consts::FRAC_PI_2 - 0.3)).abs() < 1e-5,
        "yaw {yaw}"
    );
    assert!(!state.armed);
    assert_eq!(
        state.mode,
        FlightMode::Position(fly0_edge::px4::PositionSubMode::Position)
    );

    // PX4 auto take-off: arm, then take off.
    let takeoff = Sequence::TakeOff {
        altitude_amsl_m: None,
    };
    link.start_sequence(takeoff).expect("start take-off");
    assert_eq!(sequence_result(&link, &mut seen, takeoff), Ok(()));
    wait_for(
        &link,
        &mut seen,
        STEP,
        "AUTO_TAKEOFF in the heartbeat",
        |e| {
            matches!(
                e,
                Event::ModeChanged {
                    to: FlightMode::Auto(AutoSubMode::Takeoff),
                    ..
                }
            )
        },
    );
    wait_for(&link, &mut seen, STEP, "armed in the heartbeat", |e| {
        *e == Event::ArmedChanged { armed: true }
    });

    // Offboard: the stream starts now, so the gate must hold the request.
    link.update_setpoint(state.position_enu, Vector3::zeros(), Vector3::zeros(), yaw)
        .expect("valid setpoint");
    let start = Sequence::StartOffboard(StartOrder::OffboardThenArm);
    link.start_sequence(start).expect("start offboard");
    assert_eq!(sequence_result(&link, &mut seen, start), Ok(()));
    wait_for(&link, &mut seen, STEP, "OFFBOARD in the heartbeat", |e| {
        matches!(
            e,
            Event::ModeChanged {
                to: FlightMode::Offboard,
                ..
            }
        )
    });

    // A NaN setpoint is refused; the last safe one keeps streaming.
    assert_eq!(
        link.update_setpoint(
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
            yaw
        ),
        Err(SetpointError::NonFinite(SetpointField::Position))
    );
    std::thread::sleep(Duration::from_millis(500));

    assert_eq!(
        command_outcome(&link, &mut seen, Command::ReturnToLaunch),
        CommandOutcome::Accepted
    );
    assert_eq!(
        command_outcome(&link, &mut seen, Command::Land),
        CommandOutcome::Accepted
    );
    assert_eq!(
        command_outcome(&link, &mut seen, Command::Disarm),
        CommandOutcome::Accepted
    );

    // The noise the script sent was counted, not used.
    let counters = link.counters();
    assert!(counters.unknown_messages >= 1, "{counters:?}");
    assert!(
        counters.truncated + counters.garbage_bytes >= 1,
        "{counters:?}"
    );
    assert!(
        counters.not_for_us >= 1,
        "the ack addressed to system 42: {counters:?}"
    );
    assert!(
        counters.foreign_source >= 1,
        "the GCS heartbeat: {counters:?}"
    );
    assert_eq!(counters.setpoints_refused, 1);
    assert_eq!(link.link_status(), LinkStatus::Up);
    drop(link);

    let report = vehicle.finish();
    assert_stream_conforms(&report);
    let cmds = commands(&report);
    let ids: Vec<u64> = cmds.iter().map(|c| c.0).collect();
    assert_eq!(
        ids,
        vec![
            MAV_CMD_COMPONENT_ARM_DISARM,
            MAV_CMD_NAV_TAKEOFF,
            MAV_CMD_DO_SET_MODE,
            MAV_CMD_COMPONENT_ARM_DISARM,
            MAV_CMD_NAV_RETURN_TO_LAUNCH,
            MAV_CMD_NAV_LAND,
            MAV_CMD_COMPONENT_ARM_DISARM,
        ],
        "{cmds:?}"
    );
    assert_eq!(cmds[0].1, 1.0, "arm");
    assert_eq!(
        (cmds[2].1, cmds[2].2),
        (1.0, 6.0),
        "custom mode, main mode OFFBOARD"
    );
    assert_eq!(cmds[6].1, 0.0, "disarm");
    assert!(
        cmds.iter()
            .all(|c| c.3 == 0 && c.4 == Some(MAV_RESULT_ACCEPTED)),
        "every command answered at the first send: {cmds:?}"
    );
    // Arm before take-off (the script refuses take-off while disarmed, and
    // the order above shows it).
    assert!(command_time(&report, 0) < command_time(&report, 1));
    // The stream ran >= 1 s, as the vehicle saw it, before OFFBOARD.
    let first_setpoint = f64_of(&report["setpoints"]["first_t"]);
    let lead = command_time(&report, 2) - first_setpoint;
    assert!(
        lead >= 1.0,
        "OFFBOARD requested {lead:.3} s after the first setpoint"
    );
    // The last setpoint is the hold at the vehicle's position, in NED.
    let last = &report["setpoints"]["last_position"];
    assert!((f64_of(&last[0]) - 10.0).abs() < 1e-4 && (f64_of(&last[2]) + 3.0).abs() < 1e-4);
    assert!((f64_of(&report["setpoints"]["last_yaw"]) - 0.3).abs() < 1e-5);
}

#[test]
fn denied_arming_is_typed_and_stops_the_sequence_over_udpout() {
    let vehicle = Vehicle::spawn("deny-arm-once", &Wiring::Listen);
    let port = vehicle.port();
    let link = open(format!("udpout:127.0.0.1:{port}"));
    let mut seen = Vec::new();
    wait_for(&link, &mut seen, STARTUP, "the first heartbeat", |e| {
        *e == Event::LinkEstablished
    });
    link.update_setpoint(
        Vector3::new(0.0, 0.0, 2.0),
        Vector3::zeros(),
        Vector3::zeros(),
        0.0,
    )
    .expect("valid setpoint");

    let start = Sequence::StartOffboard(StartOrder::ArmThenOffboard);
    link.start_sequence(start).expect("start");
    assert_eq!(
        sequence_result(&link, &mut seen, start),
        Err(SequenceFailure {
            command: Command::Arm,
            outcome: CommandOutcome::Denied(Denial::Denied),
        })
    );
    // The refusal was once: the second attempt goes through.
    seen.clear();
    link.start_sequence(start).expect("restart");
    assert_eq!(sequence_result(&link, &mut seen, start), Ok(()));
    drop(link);

    let report = vehicle.finish();
    assert_stream_conforms(&report);
    let cmds = commands(&report);
    assert_eq!(
        cmds.iter().map(|c| (c.0, c.4)).collect::<Vec<_>>(),
        vec![
            (MAV_CMD_COMPONENT_ARM_DISARM, Some(MAV_RESULT_DENIED)),
            (MAV_CMD_COMPONENT_ARM_DISARM, Some(MAV_RESULT_ACCEPTED)),
            (MAV_CMD_DO_SET_MODE, Some(MAV_RESULT_ACCEPTED)),
        ],
        "no retry of a denial, no OFFBOARD after a failed arm"
    );
    let lead = command_time(&report, 2) - f64_of(&report["setpoints"]["first_t"]);
    assert!(
        lead >= 1.0,
        "OFFBOARD requested {lead:.3} s after the first setpoint"
    );
}

#[test]
fn silent_vehicle_gets_retries_with_increasing_confirmation_then_timeout() {
    let link = open("udpin:127.0.0.1:0".to_owned());
    let vehicle = Vehicle::spawn(
        "silent-arm",
        &Wiring::ConnectTo(link.local_addr().expect("a UDP link")),
    );
    let mut seen = Vec::new();
    wait_for(&link, &mut seen, STARTUP, "the first heartbeat", |e| {
        *e == Event::LinkEstablished
    });
    assert_eq!(
        command_outcome(&link, &mut seen, Command::Arm),
        CommandOutcome::Timeout { attempts: 4 }
    );
    // The queue moves on after a timeout.
    assert_eq!(
        command_outcome(&link, &mut seen, Command::Land),
        CommandOutcome::Accepted
    );
    drop(link);

    let report = vehicle.finish();
    let cmds = commands(&report);
    let arms: Vec<_> = cmds
        .iter()
        .filter(|c| c.0 == MAV_CMD_COMPONENT_ARM_DISARM)
        .map(|c| (c.3, c.4))
        .collect();
    assert_eq!(
        arms,
        vec![(0, None), (1, None), (2, None), (3, None)],
        "first send and 3 retries, confirmation 0..3, none answered"
    );
    assert_eq!(cmds.last().map(|c| (c.0, c.3)), Some((MAV_CMD_NAV_LAND, 0)));
}

#[test]
fn link_loss_and_recovery_are_reported() {
    let link = open("udpin:127.0.0.1:0".to_owned());
    let vehicle = Vehicle::spawn(
        "link-gap",
        &Wiring::ConnectTo(link.local_addr().expect("a UDP link")),
    );
    let mut seen = Vec::new();
    wait_for(&link, &mut seen, STARTUP, "the first heartbeat", |e| {
        *e == Event::LinkEstablished
    });
    let lost = wait_for(&link, &mut seen, STEP, "the link loss", |e| {
        matches!(e, Event::LinkLost { .. })
    });
    let Event::LinkLost { silent_for } = lost else {
        unreachable!()
    };
    assert!(silent_for > 3_000_000_000, "declared after {silent_for} ns");
    assert_eq!(link.link_status(), LinkStatus::Lost);
    let regained = wait_for(&link, &mut seen, STEP, "the link coming back", |e| {
        matches!(e, Event::LinkRegained { .. })
    });
    let Event::LinkRegained { outage } = regained else {
        unreachable!()
    };
    assert!(outage > 3_000_000_000, "outage {outage} ns");
    assert_eq!(link.link_status(), LinkStatus::Up);
    // Telemetry and GCS heartbeats kept coming during the gap: neither is a
    // vehicle heartbeat.
    assert!(link.counters().foreign_source >= 1);
    drop(link);
    let report = vehicle.finish();
    assert_eq!(report["scenario"], "link-gap");
}

//! The interface core and the mission state machine together, in virtual
//! time: a grounding reply becomes an anchor, the semantic link then dies,
//! and the UAV tracks, holds, hovers at 4 s and returns home at 10 s; when the
//! service comes back the mission recovers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use fly0_edge::camera::{forward_camera_mount, GroundingFraming};
use fly0_edge::clause::Instruction;
use fly0_edge::config::CoreConfig;
use fly0_edge::geometry::Pose;
use fly0_edge::interface::InterfaceCore;
use fly0_edge::lift::{Capture, DepthFrame};
use fly0_edge::mission::{AnchorInput, Mission, Mode, StepInput, StepOutput, TrajectoryRequest};
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};
use fly0_edge::test_support::intrinsics_896;
use fly0_edge::time::{secs, Nanos};
use fly0_proto::cloud_to_edge::{Outcome, RejectionReason};
use fly0_proto::{Grounding, ImageSize, Relation};
use nalgebra::{UnitQuaternion, Vector3};

const W: u32 = 896;
const FLYING: Vector3<f64> = Vector3::new(0.0, 0.0, 2.5);

/// Open ground with one 2 m block 9–11 m east, scanned from the flying position.
fn map() -> OccupancyMap {
    let mut points = Vec::new();
    for el in -30..=40 {
        for az in -90..=90 {
            let (el, az) = (f64::from(el).to_radians(), f64::from(az).to_radians());
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let mut t = if dir.z < 0.0 {
                -FLYING.z / dir.z
            } else {
                f64::INFINITY
            };
            if dir.x > 0.0 {
                let tx = 9.0 / dir.x;
                let p = FLYING + dir * tx;
                if p.y.abs() <= 1.0 && p.z <= 2.0 {
                    t = t.min(tx);
                }
            }
            if t < 30.0 {
                points.push((dir * t).map(|c| c as f32));
            }
        }
    }
    let mut map = OccupancyMap::new(OccupancyConfig::default()).unwrap();
    let lidar = Pose::new(FLYING, UnitQuaternion::identity()).unwrap();
    map.insert_scan(&points, &lidar, 0).unwrap();
    map.insert_scan(&[] as &[Vector3<f32>], &lidar, 1).unwrap();
    map
}

fn capture(depth: &DepthFrame, stamp: Nanos) -> Capture<'_> {
    Capture {
        depth,
        intrinsics: intrinsics_896(),
        framing: GroundingFraming::new(ImageSize {
            width: W,
            height: W,
        })
        .unwrap(),
        body_from_camera: forward_camera_mount(Vector3::zeros()).unwrap(),
        world_from_body: Pose::from_position_yaw(FLYING, 0.0).unwrap(),
        stamp,
    }
}

fn front_of_the_block() -> Outcome {
    let grounding = Grounding::new(
        [448.0, 520.0],
        [380.0, 448.0, 516.0, 600.0],
        Relation::Front,
        0.9,
        ImageSize::GROUNDING,
    )
    .unwrap();
    Outcome::Grounded {
        image: ImageSize::GROUNDING,
        grounding,
        second: None,
    }
}

struct Flight {
    mission: Mission,
    core: InterfaceCore,
    map: OccupancyMap,
    depth: DepthFrame,
}

impl Flight {
    fn new() -> Self {
        let config = CoreConfig::default();
        let instruction = Instruction::parse("fly to the front of the red car, then land").unwrap();
        Flight {
            mission: Mission::new(instruction, config.mission.clone()).unwrap(),
            core: InterfaceCore::new(&config).expect("valid config"),
            map: map(),
            depth: DepthFrame::new(W, W, vec![9.0; (W * W) as usize]).unwrap(),
        }
    }

    /// The first step, on the ground at the home position.
    fn take_off(&mut self) {
        let out = self
            .mission
            .step(&StepInput::new(0, Vector3::zeros()))
            .unwrap();
        assert_eq!(out.mode, Mode::TakingOff);
    }

    /// One mission step at `now`, optionally with a reply to a capture taken at `captured`.
    fn step(&mut self, now: Nanos, reply: Option<(Outcome, Nanos)>) -> StepOutput {
        let event = reply.map(|(outcome, captured)| {
            let report = self
                .core
                .process(&outcome, &capture(&self.depth, captured), &self.map);
            report.outcome.semantic_event()
        });
        let mut input = StepInput::new(now, FLYING);
        input.event = event;
        input.anchor = self.core.anchor().map(|a| AnchorInput {
            goal: a.position,
            stamp: a.refreshed_at,
        });
        self.mission.step(&input).unwrap()
    }
}

#[test]
fn anchor_hold_hover_return_home_and_recovery() {
    let mut flight = Flight::new();
    // On the ground at t = 0 (home), at take-off altitude from 0.1 s on.
    flight.take_off();
    let mut out = flight.step(secs(0.1), None);
    for t in 2..=5 {
        out = flight.step(secs(0.1 * f64::from(t)), None);
    }
    assert_eq!(out.mode, Mode::Hovering, "no anchor yet: {out:?}");
    assert!(out.grounding_wanted);

    // Capture at 1.0 s, reply at 1.6 s: the anchor's age counts from the capture.
    let out = flight.step(secs(1.6), Some((front_of_the_block(), secs(1.0))));
    let TrajectoryRequest::Track { goal } = out.request else {
        panic!("{out:?}")
    };
    assert_eq!(out.mode, Mode::Tracking);
    // Box centre (448, 524) at 9 m: 76/448·9 m below the camera, so g_obj ≈ (9, 0, 0.97)
    // and its front, 2 m towards the UAV, is ≈ (7, 0, 0.97).
    assert!(
        (goal - Vector3::new(7.0, 0.0, 0.973)).norm() < 0.3,
        "front of the block: {goal:?}"
    );

    // The link dies: missed deadlines at 3.6 s and 5.6 s.
    let mut modes = Vec::new();
    let mut t = 1.7;
    while t < 16.0 {
        let event = matches!((t * 10.0f64).round() as i64, 36 | 56);
        let mut input = StepInput::new(secs(t), FLYING);
        input.event = event.then_some(fly0_edge::mission::SemanticEvent::DeadlineMissed);
        input.anchor = flight.core.anchor().map(|a| AnchorInput {
            goal: a.position,
            stamp: a.refreshed_at,
        });
        let out = flight.mission.step(&input).unwrap();
        if let TrajectoryRequest::Track { .. } = out.request {
            assert!(
                t - 1.0 <= 4.0 + 1e-9,
                "never track an anchor older than 4 s (t = {t})"
            );
        }
        modes.push((t, out.mode));
        t += 0.1;
    }
    let mode_at = |at: f64| {
        modes
            .iter()
            .find(|(t, _)| (*t - at).abs() < 0.05)
            .map(|(_, m)| *m)
            .unwrap()
    };
    assert_eq!(mode_at(3.0), Mode::Tracking);
    assert_eq!(
        mode_at(4.5),
        Mode::Holding,
        "a missed deadline with a fresh anchor: hold"
    );
    assert_eq!(
        mode_at(5.2),
        Mode::Hovering,
        "anchor older than 4 s (captured at 1.0 s)"
    );
    assert_eq!(mode_at(11.4), Mode::Hovering, "service silent for 9.8 s");
    assert_eq!(
        mode_at(11.8),
        Mode::ReturningHome,
        "service silent for more than 10 s"
    );

    // The service returns with a fresh grounding: recovery to tracking.
    let out = flight.step(secs(16.5), Some((front_of_the_block(), secs(16.0))));
    assert_eq!(out.mode, Mode::Tracking, "{out:?}");
}

#[test]
fn model_failures_do_not_count_as_the_service_being_up() {
    let mut flight = Flight::new();
    flight.take_off();
    for t in 1..=5 {
        flight.step(secs(0.1 * f64::from(t)), None);
    }
    flight.step(secs(1.6), Some((front_of_the_block(), secs(1.0))));
    let failure = Outcome::Rejected {
        reason: RejectionReason::ModelError,
        detail: "HTTP 503".into(),
    };
    let mut last = None;
    for i in 0..12 {
        let now = secs(2.6 + f64::from(i));
        last = Some(flight.step(now, Some((failure.clone(), now - secs(0.5)))));
    }
    // 10 s after the last useful reply (1.6 s) the failsafe runs despite the error replies.
    assert_eq!(last.unwrap().mode, Mode::ReturningHome);
}

#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;
use crate::clause::Instruction;
use crate::time::secs;

/// Cruise position after take-off, far (> completion radius) from `GOAL`.
const AIR: Vector3<f64> = Vector3::new(0.0, 0.0, 2.5);
/// An anchor 30 m away.
const GOAL: Vector3<f64> = Vector3::new(30.0, 0.0, 2.5);

fn mission_with(text: &str, config: MissionConfig) -> Mission {
    Mission::new(Instruction::parse(text).unwrap(), config).unwrap()
}

fn mission(text: &str) -> Mission {
    mission_with(text, MissionConfig::default())
}

fn at(now: Nanos) -> StepInput {
    StepInput::new(now, AIR)
}

fn s(seconds: f64) -> Nanos {
    secs(seconds)
}

/// Takes off at t = 0 (ground) and reaches altitude at `t`; returns the
/// take-off output.
fn take_off(m: &mut Mission, t: Nanos) -> StepOutput {
    let out = m.step(&StepInput::new(0, Vector3::zeros())).unwrap();
    assert_eq!(out.mode, Mode::TakingOff);
    m.step(&at(t)).unwrap()
}

fn reason(out: &StepOutput) -> Option<TransitionReason> {
    out.transition.map(|t| t.reason)
}

fn accepted() -> SemanticEvent {
    SemanticEvent::Reply(ReplyOutcome::Accepted)
}

fn not_found() -> SemanticEvent {
    SemanticEvent::Reply(ReplyOutcome::Rejected {
        target_visible: false,
    })
}

#[test]
fn defaults_are_the_paper_constants() {
    let c = MissionConfig::default();
    assert_eq!(c.hold_s, 4.0, "T_hold");
    assert_eq!(c.fail_s, 10.0, "T_fail");
    assert_eq!(c.failsafe, FailsafeAction::ReturnHome);
    assert!(c.recover_from_failsafe);
    assert_eq!(c.clause.completion_radius_m, 1.5);
    assert_eq!(c.clause.not_visible_updates, 3);
    assert_eq!(c.takeoff_altitude_m, 2.5);
    assert_eq!(c.hover_clause_s, 3.0);
    c.validate().unwrap();
}

#[test]
fn bad_configs_are_refused() {
    let bad = [
        (
            MissionConfig {
                hold_s: 0.0,
                ..MissionConfig::default()
            },
            "hold_s",
        ),
        (
            MissionConfig {
                fail_s: f64::NAN,
                ..MissionConfig::default()
            },
            "fail_s",
        ),
        (
            MissionConfig {
                fail_s: 3.0,
                ..MissionConfig::default()
            },
            "fail_s",
        ),
        (
            MissionConfig {
                takeoff_altitude_m: -1.0,
                ..MissionConfig::default()
            },
            "takeoff_altitude_m",
        ),
        (
            MissionConfig {
                clause: crate::clause::ClauseTrackerConfig {
                    completion_radius_m: 0.0,
                    not_visible_updates: 3,
                },
                ..MissionConfig::default()
            },
            "clause.completion_radius_m",
        ),
    ];
    for (config, field) in bad {
        let instruction = Instruction::parse("fly to the tree").unwrap();
        let err = Mission::new(instruction, config).unwrap_err();
        assert_eq!(err.field(), Some(field), "{err}");
    }
}

#[test]
fn config_reads_partial_files_and_refuses_unknown_fields() {
    use serde::de::value::{Error, MapDeserializer};
    use serde::Deserialize;
    let partial = MapDeserializer::<_, Error>::new([("hold_s", 3.0), ("fail_s", 8.0)].into_iter());
    let c = MissionConfig::deserialize(partial).unwrap();
    assert_eq!((c.hold_s, c.fail_s), (3.0, 8.0));
    assert_eq!(c.takeoff_altitude_m, 2.5);
    let unknown = MapDeserializer::<_, Error>::new([("hold_secs", 3.0)].into_iter());
    assert!(MissionConfig::deserialize(unknown).is_err());
}

#[test]
fn idle_waits_for_the_vehicle_then_takes_off_to_altitude() {
    let mut m = mission("fly to the tree");
    let mut ground = StepInput::new(0, Vector3::zeros());
    ground.vehicle_ready = false;
    let out = m.step(&ground).unwrap();
    assert_eq!(
        (out.mode, out.request),
        (Mode::Idle, TrajectoryRequest::Idle)
    );
    assert!(out.transition.is_none());
    ground.vehicle_ready = true;
    let out = m.step(&ground).unwrap();
    assert_eq!(out.mode, Mode::TakingOff);
    assert_eq!(reason(&out), Some(TransitionReason::VehicleReady));
    assert_eq!(out.request, TrajectoryRequest::TakeOff { altitude_m: 2.5 });
    // 2.29 m is below altitude - tolerance (2.3 m).
    let out = m
        .step(&StepInput::new(s(1.0), Vector3::new(0.0, 0.0, 2.29)))
        .unwrap();
    assert_eq!(out.mode, Mode::TakingOff);
    let out = m
        .step(&StepInput::new(s(2.0), Vector3::new(0.0, 0.0, 2.3)))
        .unwrap();
    assert_eq!(out.mode, Mode::Hovering, "no anchor yet");
    assert!(matches!(
        reason(&out),
        Some(TransitionReason::TookOff { .. })
    ));
    assert!(out.refresh_requested && out.grounding_wanted);
    assert_eq!(m.home(), Vector3::zeros());
}

#[test]
fn fresh_anchor_is_tracked_and_the_hold_horizon_is_four_seconds() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, s(1.0));
    let t0 = s(2.0);
    let out = m
        .step(&at(t0).with_anchor(GOAL, t0).with_event(accepted()))
        .unwrap();
    assert_eq!(out.mode, Mode::Tracking);
    assert_eq!(out.request, TrajectoryRequest::Track { goal: GOAL });
    assert!(matches!(
        reason(&out),
        Some(TransitionReason::AnchorAccepted { .. })
    ));
    assert!(!out.refresh_requested);
    // Exactly 4 s old: still tracked.
    let out = m.step(&at(t0 + s(4.0)).with_anchor(GOAL, t0)).unwrap();
    assert_eq!(out.request, TrajectoryRequest::Track { goal: GOAL });
    // One nanosecond older: hover where the UAV is.
    let out = m.step(&at(t0 + s(4.0) + 1).with_anchor(GOAL, t0)).unwrap();
    assert_eq!(out.mode, Mode::Hovering);
    assert_eq!(out.request, TrajectoryRequest::Hover { at: AIR });
    match reason(&out) {
        Some(TransitionReason::AnchorStale { age_s: Some(age) }) => assert!(age > 4.0),
        other => panic!("unexpected {other:?}"),
    }
    assert!(out.refresh_requested);
}

#[test]
fn a_failed_update_holds_the_cached_anchor_and_requests_a_refresh() {
    for (event, miss) in [
        (SemanticEvent::DeadlineMissed, UpdateMiss::DeadlineMissed),
        (SemanticEvent::ServiceError, UpdateMiss::ServiceError),
        (
            SemanticEvent::Reply(ReplyOutcome::Tentative),
            UpdateMiss::Tentative,
        ),
        (
            SemanticEvent::Reply(ReplyOutcome::Rejected {
                target_visible: true,
            }),
            UpdateMiss::Rejected,
        ),
    ] {
        let mut m = mission("fly to the tree");
        take_off(&mut m, s(1.0));
        m.step(&at(s(2.0)).with_anchor(GOAL, s(2.0)).with_event(accepted()))
            .unwrap();
        let out = m
            .step(&at(s(4.0)).with_anchor(GOAL, s(2.0)).with_event(event))
            .unwrap();
        assert_eq!(out.mode, Mode::Holding, "{event:?}");
        assert_eq!(out.request, TrajectoryRequest::Track { goal: GOAL });
        assert_eq!(reason(&out), Some(TransitionReason::UpdateMissed { miss }));
        assert!(out.refresh_requested);
        // A refreshed anchor goes back to tracking.
        let goal = GOAL + Vector3::x();
        let out = m.step(&at(s(5.0)).with_anchor(goal, s(4.5))).unwrap();
        assert_eq!(out.mode, Mode::Tracking);
        assert_eq!(out.request, TrajectoryRequest::Track { goal });
        assert!(!out.refresh_requested);
    }
}

/// The hand-worked fallback timeline of the paper: anchor and reply at
/// t = 0 (relative), then silence. 0–4 s track/hold, > 4 s hover, > 10 s
/// return-to-home, the service comes back at 14 s with a fresh anchor.
#[test]
fn hand_worked_fallback_timeline() {
    let mut m = mission("fly to the front of the red car");
    let base = s(5.0);
    take_off(&mut m, base - s(1.0));
    let t = |rel: f64| base + s(rel);
    let anchored = |rel: f64| at(t(rel)).with_anchor(GOAL, base);
    use Mode::*;
    let steps: Vec<(f64, StepInput, Mode, TrajectoryRequest)> = vec![
        (
            0.0,
            anchored(0.0).with_event(accepted()),
            Tracking,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            1.0,
            anchored(1.0),
            Tracking,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            2.0,
            anchored(2.0).with_event(SemanticEvent::DeadlineMissed),
            Holding,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            3.0,
            anchored(3.0),
            Holding,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            3.5,
            anchored(3.5).with_event(SemanticEvent::DeadlineMissed),
            Holding,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            4.0,
            anchored(4.0),
            Holding,
            TrajectoryRequest::Track { goal: GOAL },
        ),
        (
            4.02,
            anchored(4.02),
            Hovering,
            TrajectoryRequest::Hover { at: AIR },
        ),
        (
            6.0,
            anchored(6.0).with_event(SemanticEvent::DeadlineMissed),
            Hovering,
            TrajectoryRequest::Hover { at: AIR },
        ),
        (
            9.0,
            anchored(9.0).with_event(SemanticEvent::DeadlineMissed),
            Hovering,
            TrajectoryRequest::Hover { at: AIR },
        ),
        (
            10.0,
            anchored(10.0),
            Hovering,
            TrajectoryRequest::Hover { at: AIR },
        ),
        (
            10.02,
            anchored(10.02),
            ReturningHome,
            TrajectoryRequest::ReturnHome {
                home: Vector3::zeros(),
            },
        ),
        (
            12.0,
            anchored(12.0).with_event(SemanticEvent::DeadlineMissed),
            ReturningHome,
            TrajectoryRequest::ReturnHome {
                home: Vector3::zeros(),
            },
        ),
        (
            14.0,
            at(t(14.0))
                .with_anchor(GOAL, t(13.2))
                .with_event(accepted()),
            Tracking,
            TrajectoryRequest::Track { goal: GOAL },
        ),
    ];
    let mut reasons = Vec::new();
    for (rel, input, mode, request) in steps {
        let out = m.step(&input).unwrap();
        assert_eq!((out.mode, out.request), (mode, request), "at t = {rel} s");
        if let Some(r) = reason(&out) {
            reasons.push((rel, r));
        }
    }
    let kinds: Vec<(f64, &str)> = reasons
        .iter()
        .map(|(rel, r)| {
            let k = match r {
                TransitionReason::AnchorAccepted { .. } => "accepted",
                TransitionReason::UpdateMissed { .. } => "missed",
                TransitionReason::AnchorStale { .. } => "stale",
                TransitionReason::ServiceLost { .. } => "lost",
                TransitionReason::ServiceRecovered { .. } => "recovered",
                _ => "other",
            };
            (*rel, k)
        })
        .collect();
    assert_eq!(
        kinds,
        [
            (0.0, "accepted"),
            (2.0, "missed"),
            (4.02, "stale"),
            (10.02, "lost"),
            (14.0, "recovered")
        ]
    );
    match reasons[3].1 {
        TransitionReason::ServiceLost { for_s } => assert!((for_s - 10.02).abs() < 1e-9),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn the_failsafe_can_be_an_assisted_landing_and_touchdown_is_terminal() {
    let config = MissionConfig {
        failsafe: FailsafeAction::Land,
        ..MissionConfig::default()
    };
    let mut m = mission_with("fly to the tree", config);
    take_off(&mut m, s(1.0));
    assert_eq!(
        m.step(&at(s(11.0))).unwrap().mode,
        Mode::Hovering,
        "10 s exactly"
    );
    let out = m.step(&at(s(11.5))).unwrap();
    assert_eq!(
        (out.mode, out.request),
        (Mode::Landing, TrajectoryRequest::Land)
    );
    assert!(m.failsafe_active());
    let mut down = at(s(20.0));
    down.landed = true;
    let out = m.step(&down).unwrap();
    assert_eq!(out.mode, Mode::Landed);
    assert_eq!(reason(&out), Some(TransitionReason::TouchedDown));
    assert_eq!(out.request, TrajectoryRequest::Idle);
    let out = m
        .step(
            &at(s(21.0))
                .with_anchor(GOAL, s(21.0))
                .with_event(accepted()),
        )
        .unwrap();
    assert_eq!(out.mode, Mode::Landed, "terminal");
    assert!(out.transition.is_none());
}

#[test]
fn service_silence_counts_from_take_off_when_nothing_ever_replied() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, s(1.0));
    assert_eq!(m.step(&at(s(11.0))).unwrap().mode, Mode::Hovering);
    let out = m.step(&at(s(11.0) + 1)).unwrap();
    assert_eq!(out.mode, Mode::ReturningHome);
    assert!(matches!(
        reason(&out),
        Some(TransitionReason::ServiceLost { .. })
    ));
}

#[test]
fn rejections_prove_the_service_is_up() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, 0);
    let rejected = SemanticEvent::Reply(ReplyOutcome::Rejected {
        target_visible: true,
    });
    for k in 1..=20 {
        let out = m
            .step(&at(s(2.0 * f64::from(k))).with_event(rejected))
            .unwrap();
        assert_eq!(out.mode, Mode::Hovering, "step {k}");
        assert!(out.refresh_requested);
    }
}

#[test]
fn service_errors_and_deadline_misses_do_not_prove_the_service_is_up() {
    for event in [SemanticEvent::ServiceError, SemanticEvent::DeadlineMissed] {
        let mut m = mission("fly to the tree");
        take_off(&mut m, 0);
        let mut last = Mode::Hovering;
        for k in 1..=6 {
            last = m
                .step(&at(s(2.0 * f64::from(k))).with_event(event))
                .unwrap()
                .mode;
        }
        assert_eq!(last, Mode::ReturningHome, "{event:?}");
    }
}

#[test]
fn recovery_needs_a_reply_after_the_failsafe_and_a_fresh_anchor() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, 0);
    assert_eq!(m.step(&at(s(10.5))).unwrap().mode, Mode::ReturningHome);
    // A reply without a fresh anchor: stay in the failsafe.
    let rejected = SemanticEvent::Reply(ReplyOutcome::Rejected {
        target_visible: false,
    });
    let out = m.step(&at(s(11.0)).with_event(rejected)).unwrap();
    assert_eq!(out.mode, Mode::ReturningHome);
    assert_eq!(
        m.clauses().not_visible_count(),
        0,
        "not counted in failsafe"
    );
    // Fresh anchor: recovered.
    let out = m
        .step(
            &at(s(12.0))
                .with_anchor(GOAL, s(11.5))
                .with_event(accepted()),
        )
        .unwrap();
    assert_eq!(out.mode, Mode::Tracking);
    assert!(matches!(
        reason(&out),
        Some(TransitionReason::ServiceRecovered { .. })
    ));
    assert!(!m.failsafe_active());

    let config = MissionConfig {
        recover_from_failsafe: false,
        ..MissionConfig::default()
    };
    let mut m = mission_with("fly to the tree", config);
    take_off(&mut m, 0);
    m.step(&at(s(10.5))).unwrap();
    let out = m
        .step(
            &at(s(12.0))
                .with_anchor(GOAL, s(11.5))
                .with_event(accepted()),
        )
        .unwrap();
    assert_eq!(out.mode, Mode::ReturningHome, "recovery disabled");
}

#[test]
fn entering_the_completion_radius_completes_the_clause() {
    let mut m = mission("fly to the tree, then fly to the bench");
    take_off(&mut m, 0);
    let goal = AIR + Vector3::new(1.51, 0.0, 0.0);
    let out = m.step(&at(s(1.0)).with_anchor(goal, s(1.0))).unwrap();
    assert_eq!((out.mode, out.clause_index), (Mode::Tracking, 0));
    let goal_in = AIR + Vector3::new(1.5, 0.0, 0.0);
    let out = m.step(&at(s(2.0)).with_anchor(goal_in, s(2.0))).unwrap();
    assert_eq!(out.clause_index, 1);
    assert_eq!(out.mode, Mode::Hovering, "new clause, no anchor yet");
    match reason(&out) {
        Some(TransitionReason::ClauseCompleted { index, distance_m }) => {
            assert_eq!(index, 0);
            assert!((distance_m - 1.5).abs() < 1e-9);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(out.refresh_requested);
}

#[test]
fn anchors_of_a_previous_clause_are_never_tracked() {
    let mut m = mission("fly to the tree, then fly to the bench");
    take_off(&mut m, 0);
    m.step(&at(s(1.0)).with_anchor(AIR, s(1.0))).unwrap();
    assert_eq!(m.clauses().index(), 1);
    // The anchor memory still holds the tree anchor (stamp 1 s): ignored.
    let out = m.step(&at(s(1.5)).with_anchor(AIR, s(1.0))).unwrap();
    assert_eq!(out.mode, Mode::Hovering);
    assert_eq!(out.anchor_age_s, None);
    // A capture stamped at the clause change is still the old clause's.
    let out = m.step(&at(s(1.7)).with_anchor(GOAL, s(1.0))).unwrap();
    assert_eq!(out.mode, Mode::Hovering);
    let out = m.step(&at(s(3.0)).with_anchor(GOAL, s(2.0))).unwrap();
    assert_eq!(out.mode, Mode::Tracking);
    assert_eq!(out.request, TrajectoryRequest::Track { goal: GOAL });
}

#[test]
fn three_consecutive_not_visible_updates_advance_the_clause() {
    let mut m = mission("fly to the tree, then fly to the bench");
    take_off(&mut m, 0);
    m.step(&at(s(1.0)).with_event(not_found())).unwrap();
    m.step(&at(s(2.0)).with_event(not_found())).unwrap();
    // A visible update resets the count.
    m.step(&at(s(3.0)).with_event(SemanticEvent::Reply(ReplyOutcome::Tentative)))
        .unwrap();
    m.step(&at(s(4.0)).with_event(not_found())).unwrap();
    // Deadline misses say nothing about visibility.
    m.step(&at(s(5.0)).with_event(SemanticEvent::DeadlineMissed))
        .unwrap();
    let out = m.step(&at(s(6.0)).with_event(not_found())).unwrap();
    assert_eq!(out.clause_index, 0, "two so far");
    let out = m.step(&at(s(7.0)).with_event(not_found())).unwrap();
    assert_eq!(out.clause_index, 1);
    assert_eq!(
        reason(&out),
        Some(TransitionReason::TargetNotVisible {
            index: 0,
            updates: 3
        })
    );
}

#[test]
fn the_last_clause_completes_the_mission_and_it_stays_complete() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, 0);
    let out = m.step(&at(s(1.0)).with_anchor(AIR, s(1.0))).unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
    assert_eq!(out.request, TrajectoryRequest::Hover { at: AIR });
    assert!(!out.grounding_wanted && !out.refresh_requested);
    let later = StepInput::new(s(30.0), AIR + Vector3::x());
    let out = m.step(&later).unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
    assert_eq!(out.request, TrajectoryRequest::Hover { at: AIR });
    assert!(out.transition.is_none());
}

#[test]
fn a_hover_clause_lasts_its_duration_or_the_default() {
    let mut m = mission("hover for 5 seconds, then hover, then fly to the tree");
    let out = take_off(&mut m, s(1.0));
    assert_eq!(out.mode, Mode::Loitering);
    assert_eq!(out.request, TrajectoryRequest::Hover { at: AIR });
    assert!(!out.grounding_wanted);
    assert_eq!(m.step(&at(s(5.99))).unwrap().clause_index, 0);
    let out = m.step(&at(s(6.0))).unwrap();
    assert_eq!(
        reason(&out),
        Some(TransitionReason::HoverElapsed { index: 0 })
    );
    assert_eq!((out.mode, out.clause_index), (Mode::Loitering, 1));
    assert_eq!(m.step(&at(s(8.99))).unwrap().clause_index, 1);
    let out = m.step(&at(s(9.0))).unwrap();
    assert_eq!(
        (out.mode, out.clause_index),
        (Mode::Hovering, 2),
        "default 3 s"
    );
    // The service clock starts only now that grounding is needed.
    assert_eq!(out.service_silent_s, Some(0.0));
}

#[test]
fn a_land_clause_lands_then_the_mission_takes_off_again_or_completes() {
    let mut m = mission("land, then fly to the tree, then land");
    let out = take_off(&mut m, s(1.0));
    assert_eq!(
        (out.mode, out.request),
        (Mode::Landing, TrajectoryRequest::Land)
    );
    let mut down = at(s(5.0));
    down.landed = true;
    let out = m.step(&down).unwrap();
    assert_eq!(out.mode, Mode::TakingOff);
    assert_eq!(
        reason(&out),
        Some(TransitionReason::ClauseLanded { index: 0 })
    );
    let out = m.step(&at(s(8.0))).unwrap();
    assert_eq!((out.mode, out.clause_index), (Mode::Hovering, 1));
    m.step(&at(s(9.0)).with_anchor(AIR, s(9.0))).unwrap();
    let out = m.step(&down_at(s(10.0))).unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
    assert_eq!(out.request, TrajectoryRequest::Idle);

    fn down_at(t: Nanos) -> StepInput {
        let mut i = StepInput::new(t, Vector3::zeros());
        i.landed = true;
        i
    }
}

#[test]
fn a_return_home_clause_ends_within_the_radius_of_home() {
    let mut m = mission("return home");
    let out = take_off(&mut m, s(1.0));
    // Take-off straight up: already above home.
    assert_eq!(out.mode, Mode::ReturningHome);
    let out = m
        .step(&StepInput::new(s(2.0), Vector3::new(1.0, 1.0, 2.5)))
        .unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
    assert_eq!(
        reason(&out),
        Some(TransitionReason::HomeReached { index: 0 })
    );

    let mut m = mission("fly to the tree, then return home");
    take_off(&mut m, s(1.0));
    let far = Vector3::new(20.0, 0.0, 2.5);
    let out = m
        .step(&StepInput::new(s(2.0), far).with_anchor(far, s(2.0)))
        .unwrap();
    assert_eq!(out.mode, Mode::ReturningHome);
    assert_eq!(
        out.request,
        TrajectoryRequest::ReturnHome {
            home: Vector3::zeros()
        }
    );
    let out = m
        .step(&StepInput::new(s(3.0), Vector3::new(1.6, 0.0, 2.5)))
        .unwrap();
    assert_eq!(out.mode, Mode::ReturningHome);
    let out = m
        .step(&StepInput::new(s(4.0), Vector3::new(1.5, 0.0, 2.5)))
        .unwrap();
    assert_eq!(out.mode, Mode::MissionComplete);
}

#[test]
fn manoeuvres_are_skipped_with_a_reason() {
    let mut m = mission("turn left, then fly to the tree");
    let out = take_off(&mut m, s(1.0));
    assert_eq!(out.mode, Mode::Hovering);
    assert!(!out.grounding_wanted);
    let out = m.step(&at(s(1.1))).unwrap();
    assert_eq!(
        reason(&out),
        Some(TransitionReason::ClauseSkipped { index: 0 })
    );
    assert_eq!((out.mode, out.clause_index), (Mode::Hovering, 1));
    assert!(out.grounding_wanted);
}

#[test]
fn losing_the_vehicle_link_aborts() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, s(1.0));
    let mut lost = at(s(2.0)).with_anchor(GOAL, s(2.0));
    lost.vehicle_link_ok = false;
    let out = m.step(&lost).unwrap();
    assert_eq!(
        (out.mode, out.request),
        (Mode::Aborted, TrajectoryRequest::Idle)
    );
    assert_eq!(reason(&out), Some(TransitionReason::VehicleLinkLost));
    let out = m.step(&at(s(3.0)).with_anchor(GOAL, s(3.0))).unwrap();
    assert_eq!(out.mode, Mode::Aborted);
    // In Idle a missing link just keeps the mission on the ground.
    let mut m = mission("fly to the tree");
    let mut idle = StepInput::new(0, Vector3::zeros());
    idle.vehicle_link_ok = false;
    assert_eq!(m.step(&idle).unwrap().mode, Mode::Idle);
}

#[test]
fn bad_input_is_refused_counted_and_changes_nothing() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, s(1.0));
    m.step(&at(s(5.0)).with_anchor(GOAL, s(4.0)).with_event(accepted()))
        .unwrap();
    let before = m.clone();
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let cases = [
        (
            at(s(4.0)),
            StepError::TimeWentBackwards {
                now: s(4.0),
                last: s(5.0),
            },
        ),
        (
            at(s(6.0)).with_anchor(GOAL, s(7.0)),
            StepError::AnchorFromFuture {
                stamp: s(7.0),
                now: s(6.0),
            },
        ),
        (
            at(s(6.0)).with_anchor(GOAL, s(3.0)),
            StepError::AnchorWentBackwards {
                stamp: s(3.0),
                last: s(4.0),
            },
        ),
        (StepInput::new(s(6.0), nan), StepError::NonFinitePosition),
        (
            at(s(6.0)).with_anchor(nan, s(6.0)),
            StepError::NonFiniteAnchor,
        ),
    ];
    for (k, (input, error)) in cases.iter().enumerate() {
        assert_eq!(m.step(input), Err(*error));
        assert_eq!(m.state, before.state);
        assert_eq!(m.tracker, before.tracker);
        assert_eq!(m.rejected_steps(), k as u64 + 1);
        assert_eq!(m.last_rejection(), Some(*error));
    }
    // The same time again is fine.
    assert_eq!(
        m.step(&at(s(5.0)).with_anchor(GOAL, s(4.0))).unwrap().mode,
        Mode::Tracking
    );
}

#[test]
fn extreme_timestamps_do_not_overflow() {
    let mut m = mission("fly to the tree");
    m.step(&StepInput::new(Nanos::MIN, Vector3::zeros()))
        .unwrap();
    m.step(&StepInput::new(Nanos::MIN, AIR)).unwrap();
    let out = m
        .step(&at(Nanos::MAX).with_anchor(GOAL, Nanos::MIN))
        .unwrap();
    assert_eq!(out.mode, Mode::ReturningHome, "silent since take-off");
    assert!(out.anchor_age_s.unwrap() > 1e9);
    assert!(out.service_silent_s.unwrap() > 1e9);
    let out = m.step(&at(Nanos::MAX).with_event(accepted())).unwrap();
    assert_eq!(out.mode, Mode::ReturningHome, "no fresh anchor");
}

// ---------------------------------------------------------------- proptest

#[derive(Debug, Clone)]
struct Op {
    dt_ms: i64,
    anchor: u8,
    latency_ms: i64,
    event: u8,
    near: bool,
    ready: bool,
    link_ok: bool,
    landed: bool,
}

fn op() -> impl Strategy<Value = Op> {
    (
        -50i64..1500,
        0u8..12,
        0i64..2500,
        0u8..12,
        proptest::bool::weighted(0.1),
        proptest::bool::weighted(0.9),
        proptest::bool::weighted(0.998),
        proptest::bool::weighted(0.03),
    )
        .prop_map(
            |(dt_ms, anchor, latency_ms, event, near, ready, link_ok, landed)| Op {
                dt_ms,
                anchor,
                latency_ms,
                event,
                near,
                ready,
                link_ok,
                landed,
            },
        )
}

const INSTRUCTIONS: [&str; 5] = [
    "fly to the front of the red car, then hover above the bushes",
    "fly to the tree",
    "hover for 2 seconds, then fly between the tree and the bench, then land",
    "turn left, fly to the car, return home, then fly to the gate",
    "land on the pad, then circle the fountain",
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Over random event sequences: `Track` only ever carries the input
    /// anchor no older than `hold_s`; every mode or clause change comes with
    /// a transition and its reason; refused steps change nothing; nothing
    /// panics.
    #[test]
    fn never_tracks_a_stale_anchor_and_every_change_has_a_reason(
        which in 0usize..INSTRUCTIONS.len(),
        start_ms in 0i64..1_000_000,
        ops in proptest::collection::vec(op(), 1..250),
    ) {
        let mut m = mission(INSTRUCTIONS[which]);
        let hold = secs(m.config().hold_s);
        let mut now = start_ms * 1_000_000;
        let mut anchor: Option<AnchorInput> = None;
        let mut position = Vector3::zeros();
        let mut prev_mode = m.mode();
        let mut prev_index = m.clauses().index();
        for o in ops {
            now += o.dt_ms * 1_000_000;
            let captured = now - o.latency_ms * 1_000_000;
            match o.anchor {
                // Usually monotonic stamps, sometimes a regression (refused).
                0..=2 => anchor = Some(AnchorInput {
                    goal: Vector3::new(f64::from(o.event) * 3.0, 5.0, 2.5),
                    stamp: if o.anchor == 2 {
                        captured
                    } else {
                        anchor.map_or(captured, |a| a.stamp.max(captured))
                    },
                }),
                3 => anchor = None,
                4 => if let Some(a) = anchor.as_mut() { a.stamp = now + 1_000_000 },
                _ => {}
            }
            position = if prev_mode == Mode::Idle {
                Vector3::zeros()
            } else if o.near {
                anchor.map_or(position, |a| a.goal)
            } else if prev_mode == Mode::TakingOff {
                Vector3::new(position.x, position.y, 2.5)
            } else {
                position + Vector3::new(0.3, -0.2, 0.0)
            };
            let event = match o.event {
                0 => Some(SemanticEvent::Reply(ReplyOutcome::Accepted)),
                1 => Some(SemanticEvent::Reply(ReplyOutcome::Tentative)),
                2 => Some(SemanticEvent::Reply(ReplyOutcome::Rejected { target_visible: true })),
                3 | 4 => Some(SemanticEvent::Reply(ReplyOutcome::Rejected { target_visible: false })),
                5 => Some(SemanticEvent::DeadlineMissed),
                6 => Some(SemanticEvent::ServiceError),
                _ => None,
            };
            let input = StepInput {
                now,
                position,
                anchor,
                event,
                vehicle_ready: o.ready,
                vehicle_link_ok: o.link_ok,
                landed: o.landed,
            };
            let before = m.clone();
            match m.step(&input) {
                Ok(out) => {
                    if let TrajectoryRequest::Track { goal } = out.request {
                        let a = anchor.unwrap();
                        prop_assert_eq!(goal, a.goal);
                        prop_assert!(now - a.stamp <= hold, "tracked an anchor {} ns old", now - a.stamp);
                        prop_assert!(matches!(out.mode, Mode::Tracking | Mode::Holding));
                    }
                    if matches!(out.mode, Mode::Tracking | Mode::Holding) {
                        let tracks = matches!(out.request, TrajectoryRequest::Track { .. });
                        prop_assert!(tracks);
                    }
                    if out.mode != prev_mode || out.clause_index != prev_index {
                        let t = out.transition;
                        prop_assert!(t.is_some(), "{:?} -> {:?} without a reason", prev_mode, out.mode);
                        let t = t.unwrap();
                        prop_assert_eq!(t.from, prev_mode);
                        prop_assert_eq!(t.to, out.mode);
                        prop_assert_eq!(t.clause_index, out.clause_index);
                    }
                    if let Some(t) = out.transition {
                        prop_assert_eq!(t.to, out.mode);
                        prop_assert_eq!(t.at, now);
                    }
                    if prev_mode.is_terminal() {
                        prop_assert_eq!(out.mode, prev_mode);
                    }
                    prev_mode = out.mode;
                    prev_index = out.clause_index;
                }
                Err(_) => {
                    prop_assert_eq!(&m.state, &before.state);
                    prop_assert_eq!(&m.tracker, &before.tracker);
                    prop_assert_eq!(m.rejected_steps(), before.rejected_steps() + 1);
                    // Keep the generator's clock and anchor consistent.
                    now = before.state.last_now.unwrap_or(now);
                    anchor = anchor.filter(|a| a.stamp <= now && before.state.newest_anchor_stamp.is_none_or(|s| a.stamp >= s));
                }
            }
        }
    }

    /// The same inputs give the same outputs (lock-step determinism).
    #[test]
    fn deterministic(ops in proptest::collection::vec(op(), 1..120)) {
        let run = || {
            let mut m = mission(INSTRUCTIONS[0]);
            let mut now = 0i64;
            let mut outs = Vec::new();
            for o in &ops {
                now += o.dt_ms.max(0) * 1_000_000;
                let mut input = StepInput::new(now, Vector3::new(0.0, 0.0, 2.5));
                if o.anchor < 2 {
                    input = input.with_anchor(Vector3::new(8.0, 0.0, 2.5), now);
                }
                if o.event == 0 {
                    input = input.with_event(SemanticEvent::Reply(ReplyOutcome::Accepted));
                }
                outs.push(m.step(&input));
            }
            outs
        };
        prop_assert_eq!(run(), run());
    }
}

#[test]
fn a_waiting_hover_is_held_above_the_ground_traffic() {
    let mut m = mission("fly to the tree");
    take_off(&mut m, s(1.0));
    let t0 = s(2.0);
    m.step(&at(t0).with_anchor(GOAL, t0).with_event(accepted()))
        .unwrap();
    // The anchor goes stale while the UAV is down at 1.2 m by a car: it
    // waits 2.3 m above the take-off point, straight above where it was.
    let low = Vector3::new(12.0, -3.0, 1.2);
    let stale = StepInput::new(t0 + s(4.5), low).with_anchor(GOAL, t0);
    let out = m.step(&stale).unwrap();
    assert_eq!(out.mode, Mode::Hovering);
    assert_eq!(
        out.request,
        TrajectoryRequest::Hover {
            at: Vector3::new(12.0, -3.0, 2.3)
        }
    );
    // Higher up it waits where it is; with the floor at 0 it waits low.
    let mut high = mission("fly to the tree");
    take_off(&mut high, s(1.0));
    high.step(&at(t0).with_anchor(GOAL, t0).with_event(accepted()))
        .unwrap();
    let up = Vector3::new(12.0, -3.0, 4.0);
    let out = high
        .step(&StepInput::new(t0 + s(4.5), up).with_anchor(GOAL, t0))
        .unwrap();
    assert_eq!(out.request, TrajectoryRequest::Hover { at: up });
    let config = MissionConfig {
        wait_min_altitude_m: 0.0,
        ..MissionConfig::default()
    };
    let mut off = mission_with("fly to the tree", config);
    take_off(&mut off, s(1.0));
    off.step(&at(t0).with_anchor(GOAL, t0).with_event(accepted()))
        .unwrap();
    let out = off.step(&stale).unwrap();
    assert_eq!(out.request, TrajectoryRequest::Hover { at: low });
}

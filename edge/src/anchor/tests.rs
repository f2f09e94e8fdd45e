use super::*;
use proptest::prelude::*;

const SEC: Nanos = 1_000_000_000;

fn bbox() -> PixelBox {
    PixelBox {
        x1: 400.0,
        y1: 400.0,
        x2: 500.0,
        y2: 500.0,
    }
}

fn candidate(x: f64, weight: f64, confidence: f64, stamp: Nanos) -> Candidate {
    // The object 2 m beyond its goal, as for `front`.
    Candidate {
        position: Vector3::new(x, 0.0, 2.0),
        object: Vector3::new(x, 2.0, 2.0),
        weight,
        confidence,
        bbox: bbox(),
        viewpoint: Vector3::new(0.0, -10.0, 2.0),
        stamp,
    }
}

fn memory_at(x: f64) -> AnchorMemory {
    memory_with(x, 0.9)
}

/// A memory whose first anchor came with model confidence `c`. With
/// c ≤ 0.45 the first candidate cannot take part in the repeated-object test.
fn memory_with(x: f64, c: f64) -> AnchorMemory {
    let mut memory = AnchorMemory::new(AnchorConfig::default());
    assert_eq!(
        memory.update(candidate(x, 0.9, c, 0)),
        AnchorDecision::Accepted
    );
    memory
}

fn anchor_x(memory: &AnchorMemory) -> f64 {
    memory.anchor().unwrap().position.x
}

#[test]
fn first_candidate_becomes_the_anchor() {
    let memory = memory_at(5.0);
    assert_eq!(
        memory.anchor().unwrap().position,
        Vector3::new(5.0, 0.0, 2.0)
    );
    assert_eq!(memory.anchor().unwrap().refreshed_at, 0);
}

#[test]
fn fusion_weight_is_w_clipped_to_alpha_bounds() {
    for (w, alpha) in [(0.5, 0.5), (0.1, 0.2), (0.95, 0.8), (0.2, 0.2), (0.8, 0.8)] {
        let mut memory = memory_at(0.0);
        let decision = memory.update(candidate(2.0, w, 0.9, SEC));
        assert_eq!(
            decision,
            AnchorDecision::Fused {
                alpha,
                residual_m: 2.0
            },
            "w = {w}"
        );
        assert!((anchor_x(&memory) - 2.0 * alpha).abs() < 1e-12);
        assert_eq!(memory.anchor().unwrap().refreshed_at, SEC);
    }
}

#[test]
fn a_jump_away_from_the_boundary_in_an_unambiguous_scene_is_fused() {
    // c = 0.40: not near 0.55 ± 0.10, and too low for the repeated test.
    let mut memory = memory_with(0.0, 0.40);
    let decision = memory.update(candidate(10.0, 0.5, 0.40, SEC));
    assert!(matches!(decision, AnchorDecision::Fused { .. }));
    assert!((anchor_x(&memory) - 5.0).abs() < 1e-12);
}

#[test]
fn a_jump_near_the_decision_boundary_is_tentative() {
    // |c − 0.55| ≤ 0.10: 0.45 and 0.65 are on the boundary; 0.66 is not.
    for (c, tentative) in [
        (0.55, true),
        (0.45, true),
        (0.65, true),
        (0.66, false),
        (0.44, false),
    ] {
        let mut memory = memory_with(0.0, 0.40);
        let decision = memory.update(candidate(3.5, 0.5, c, SEC));
        assert_eq!(
            matches!(decision, AnchorDecision::Tentative { .. }),
            tentative,
            "c = {c}"
        );
        if tentative {
            assert_eq!(anchor_x(&memory), 0.0, "the anchor is kept");
            assert_eq!(
                memory.anchor().unwrap().refreshed_at,
                0,
                "a tentative update does not refresh it"
            );
        }
    }
}

#[test]
fn the_jump_threshold_is_three_metres() {
    let mut memory = memory_at(0.0);
    assert!(matches!(
        memory.update(candidate(3.0, 0.5, 0.55, SEC)),
        AnchorDecision::Fused { .. }
    ));
    let mut memory = memory_at(0.0);
    assert!(matches!(
        memory.update(candidate(3.01, 0.5, 0.55, SEC)),
        AnchorDecision::Tentative { .. }
    ));
}

#[test]
fn jump_tentative_confirm_sequence() {
    let mut memory = memory_at(0.0);
    assert!(matches!(
        memory.update(candidate(8.0, 0.5, 0.55, SEC)),
        AnchorDecision::Tentative { .. }
    ));
    assert!(memory.has_tentative());
    // The next update agrees within τ_agree = 1 m: confirmed, anchor = mean.
    let decision = memory.update(candidate(8.8, 0.5, 0.55, 2 * SEC));
    assert_eq!(
        decision,
        AnchorDecision::Confirmed {
            by: Confirmation::Consecutive
        }
    );
    assert!((anchor_x(&memory) - 8.4).abs() < 1e-12);
    assert_eq!(memory.anchor().unwrap().refreshed_at, 2 * SEC);
    assert!(!memory.has_tentative());
}

#[test]
fn disagreeing_follow_ups_keep_the_anchor() {
    let mut memory = memory_at(0.0);
    memory.update(candidate(8.0, 0.5, 0.55, SEC));
    // 1.2 m away from the tentative one: not confirmed, a new tentative.
    let decision = memory.update(candidate(9.2, 0.5, 0.55, 2 * SEC));
    assert!(matches!(decision, AnchorDecision::Tentative { .. }));
    assert_eq!(anchor_x(&memory), 0.0);
}

#[test]
fn a_second_viewpoint_confirms_after_the_chain_is_broken() {
    let mut memory = memory_at(0.0);
    memory.update(candidate(8.0, 0.5, 0.55, SEC));
    memory.note_rejected_update();
    // Same viewpoint, agreeing, but not consecutive: still only tentative.
    let same_view = candidate(8.3, 0.5, 0.55, 2 * SEC);
    assert!(matches!(
        memory.update(same_view),
        AnchorDecision::Tentative { .. }
    ));
    memory.note_rejected_update();
    // From 1.2 m away (≥ 1 m baseline) it confirms.
    let mut moved = candidate(8.5, 0.5, 0.55, 3 * SEC);
    moved.viewpoint += Vector3::new(1.2, 0.0, 0.0);
    assert_eq!(
        memory.update(moved),
        AnchorDecision::Confirmed {
            by: Confirmation::SecondViewpoint
        }
    );
    assert!((anchor_x(&memory) - 8.4).abs() < 1e-12);
}

#[test]
fn a_short_motion_is_not_a_second_viewpoint() {
    let mut memory = memory_at(0.0);
    memory.update(candidate(8.0, 0.5, 0.55, SEC));
    memory.note_rejected_update();
    let mut moved = candidate(8.5, 0.5, 0.55, 2 * SEC);
    moved.viewpoint += Vector3::new(0.9, 0.0, 0.0);
    assert!(matches!(
        memory.update(moved),
        AnchorDecision::Tentative { .. }
    ));
}

#[test]
fn unconfirmed_tentatives_expire() {
    let mut memory = memory_at(0.0);
    memory.update(candidate(8.0, 0.5, 0.55, SEC));
    memory.note_rejected_update();
    let mut moved = candidate(8.2, 0.5, 0.55, 12 * SEC);
    moved.viewpoint += Vector3::new(2.0, 0.0, 0.0);
    assert!(
        matches!(memory.update(moved), AnchorDecision::Tentative { .. }),
        "expired after 10 s"
    );
}

#[test]
fn a_confident_jump_is_itself_a_competing_candidate() {
    // Two confident candidates 10 m apart mark the phrase repeated, so the
    // jump is held back even though c is far from the boundary.
    let mut memory = memory_at(0.0);
    let decision = memory.update(candidate(10.0, 0.9, 0.9, SEC));
    assert!(matches!(
        decision,
        AnchorDecision::Tentative {
            repeated: true,
            near_boundary: false,
            ..
        }
    ));
}

#[test]
fn competing_candidates_mark_the_phrase_repeated() {
    // 2 m apart, both c > 0.45.
    let mut memory = memory_at(0.0);
    assert!(!memory.repeated());
    memory.update(candidate(2.0, 0.9, 0.9, SEC));
    assert!(memory.repeated());
    // Now a confident jump is tentative too.
    assert!(matches!(
        memory.update(candidate(9.0, 0.9, 0.9, 2 * SEC)),
        AnchorDecision::Tentative {
            repeated: true,
            near_boundary: false,
            ..
        }
    ));
    memory.reset();
    assert!(!memory.repeated() && memory.anchor().is_none());
}

#[test]
fn repeated_needs_both_confident_and_a_real_difference() {
    // 1.4 m apart with the same box: not repeated.
    let mut memory = memory_at(0.0);
    memory.update(candidate(1.4, 0.9, 0.9, SEC));
    assert!(!memory.repeated());
    // 2 m apart but one has c = 0.45 (not above 0.45): not repeated.
    let mut memory = AnchorMemory::new(AnchorConfig::default());
    memory.update(candidate(0.0, 0.9, 0.45, 0));
    memory.update(candidate(2.0, 0.9, 0.9, SEC));
    assert!(!memory.repeated());
    // Close in 3D but disjoint boxes (IoU < 0.3): repeated.
    let mut memory = memory_at(0.0);
    let mut other = candidate(0.2, 0.9, 0.9, SEC);
    other.bbox = PixelBox {
        x1: 600.0,
        y1: 400.0,
        x2: 700.0,
        y2: 500.0,
    };
    memory.update(other);
    assert!(memory.repeated());
    // Boxes overlapping with IoU 1/3 (> 0.3): not repeated.
    let mut memory = memory_at(0.0);
    let mut other = candidate(0.2, 0.9, 0.9, SEC);
    other.bbox = PixelBox {
        x1: 450.0,
        y1: 400.0,
        x2: 550.0,
        y2: 500.0,
    };
    memory.update(other);
    assert!(!memory.repeated());
}

#[test]
fn the_repeated_cache_rolls_over_ten_seconds() {
    // 10.1 s later the first candidate has left the cache.
    let mut memory = memory_at(0.0);
    memory.update(candidate(2.0, 0.9, 0.9, 10_100_000_000));
    assert!(!memory.repeated());
    // 9.9 s later it is still there.
    let mut memory = memory_at(0.0);
    memory.update(candidate(2.0, 0.9, 0.9, 9_900_000_000));
    assert!(memory.repeated());
}

#[test]
fn repeated_thresholds_hold_on_both_sides() {
    let config = AnchorConfig::default();
    assert_eq!(config.repeated_separation_m, 1.5);
    assert_eq!(config.repeated_iou, 0.3);
    assert_eq!(config.repeated_min_confidence, 0.45);
    assert_eq!(config.repeated_window_s, 10.0);
    // Separation 1.5 m: 1.49 m is the same object, 1.51 m another.
    for (dx, repeated) in [(1.49, false), (1.51, true)] {
        let mut memory = memory_at(0.0);
        memory.update(candidate(dx, 0.9, 0.9, SEC));
        assert_eq!(memory.repeated(), repeated, "dx {dx}");
    }
    // Confidence floor 0.45 on the second candidate: 0.44 does not count,
    // 0.46 does.
    for (c, repeated) in [(0.44, false), (0.46, true)] {
        let mut memory = memory_at(0.0);
        memory.update(candidate(2.0, 0.9, c, SEC));
        assert_eq!(memory.repeated(), repeated, "c {c}");
    }
    // IoU 0.3: boxes of 100 × 100 shifted by s overlap with
    // IoU = (100 − s) / (100 + s); s = 53 gives 0.307, s = 55 gives 0.290.
    for (shift, repeated) in [(53.0, false), (55.0, true)] {
        let mut memory = memory_at(0.0);
        let mut other = candidate(0.2, 0.9, 0.9, SEC);
        other.bbox = PixelBox {
            x1: 400.0 + shift,
            y1: 400.0,
            x2: 500.0 + shift,
            y2: 500.0,
        };
        memory.update(other);
        assert_eq!(memory.repeated(), repeated, "shift {shift}");
    }
}

#[test]
fn the_repeated_test_compares_objects_not_goals() {
    // Goals 3 m apart (the viewpoint moved around a `front` target) but the
    // same object: not repeated.
    let mut memory = memory_at(0.0);
    let mut moved = candidate(3.0, 0.9, 0.9, SEC);
    moved.object = Vector3::new(0.0, 2.0, 2.0);
    memory.update(moved);
    assert!(!memory.repeated());
    // Goals together but objects 2 m apart: repeated.
    let mut memory = memory_at(0.0);
    let mut other = candidate(0.0, 0.9, 0.9, SEC);
    other.object = Vector3::new(2.0, 2.0, 2.0);
    memory.update(other);
    assert!(memory.repeated());
}

proptest! {
    #[test]
    fn one_fused_update_moves_the_anchor_at_most_alpha_max_of_the_residual(
        start in prop::array::uniform3(-20.0f64..20.0),
        target in prop::array::uniform3(-20.0f64..20.0),
        weight in 0.0f64..1.0,
        confidence in 0.0f64..1.0,
    ) {
        let mut memory = AnchorMemory::new(AnchorConfig::default());
        let mut first = candidate(0.0, 0.9, 0.9, 0);
        first.position = Vector3::from(start);
        memory.update(first);
        let mut next = candidate(0.0, weight, confidence, SEC);
        next.position = Vector3::from(target);
        let before = memory.anchor().unwrap().position;
        let residual = (next.position - before).norm();
        let decision = memory.update(next);
        let moved = (memory.anchor().unwrap().position - before).norm();
        match decision {
            AnchorDecision::Fused { alpha, .. } => {
                prop_assert!((0.2..=0.8).contains(&alpha));
                prop_assert!(moved <= 0.8 * residual + 1e-9);
                prop_assert!(moved >= 0.2 * residual - 1e-9);
            }
            AnchorDecision::Tentative { .. } => prop_assert_eq!(moved, 0.0),
            other => prop_assert!(false, "unexpected {:?}", other),
        }
    }
}

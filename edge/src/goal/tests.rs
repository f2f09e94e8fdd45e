use super::*;
use std::f64::consts::FRAC_PI_2;

const OBJECT: Vector3<f64> = Vector3::new(10.0, 0.0, 1.0);

/// UAV at the origin, 2 m up, facing east (yaw 0) towards the object.
fn frame() -> RelationFrame {
    RelationFrame::freeze(Vector3::new(0.0, 0.0, 2.0), 0.0, OBJECT)
}

fn point(relation: Relation) -> Vector3<f64> {
    point_of(relation, OBJECT)
}

fn point_of(relation: Relation, object: Vector3<f64>) -> Vector3<f64> {
    match raw_target(relation, object, None, &frame(), &GoalConfig::default()) {
        Ok(RawTarget::Point(p)) => p,
        other => panic!("{relation}: {other:?}"),
    }
}

fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
    (a - b).norm() < 1e-9
}

#[test]
fn frame_axes_are_the_papers() {
    let f = frame();
    assert!(close(f.forward, Vector3::x()));
    assert!(close(f.left, Vector3::y()), "e_l = [−sin ψ, cos ψ, 0]");
    assert!(
        close(f.visible, -Vector3::x()),
        "e_vis points from the object to the UAV"
    );
}

#[test]
fn each_relation_follows_the_offset_table() {
    assert!(close(point(Relation::None), OBJECT));
    assert!(close(point(Relation::Inside), OBJECT));
    assert!(close(point(Relation::Front), Vector3::new(8.0, 0.0, 1.0)));
    assert!(close(point(Relation::Behind), Vector3::new(12.0, 0.0, 1.0)));
    assert!(close(point(Relation::Left), Vector3::new(10.0, 2.0, 1.0)));
    assert!(close(point(Relation::Right), Vector3::new(10.0, -2.0, 1.0)));
    assert!(close(point(Relation::Above), Vector3::new(10.0, 0.0, 2.5)));
    assert!(close(point(Relation::Near), Vector3::new(8.5, 0.0, 1.0)));
    assert!(close(
        point_of(Relation::Below, Vector3::new(10.0, 0.0, 3.0)),
        Vector3::new(10.0, 0.0, 2.0)
    ));
}

#[test]
fn front_is_the_visible_side_not_the_objects_own() {
    // Seen from the north-east, front is towards the north-east.
    let f = RelationFrame::freeze(Vector3::new(20.0, 10.0, 2.0), -2.0, OBJECT);
    let raw = raw_target(Relation::Front, OBJECT, None, &f, &GoalConfig::default()).unwrap();
    let expected = OBJECT + 2.0 * Vector3::new(10.0, 10.0, 0.0).normalize();
    assert_eq!(raw, RawTarget::Point(expected));
}

#[test]
fn left_uses_the_heading_frozen_at_grounding_time() {
    // Facing north at grounding time: left is west, whatever the UAV does later.
    let f = RelationFrame::freeze(Vector3::new(10.0, -10.0, 2.0), FRAC_PI_2, OBJECT);
    let raw = raw_target(Relation::Left, OBJECT, None, &f, &GoalConfig::default()).unwrap();
    let RawTarget::Point(p) = raw else { panic!() };
    assert!(close(p, Vector3::new(8.0, 0.0, 1.0)));
}

#[test]
fn left_and_right_start_at_the_side_of_the_grounded_region() {
    let f = frame();
    // A 6 m wide object: its left side is 3 m out along e_l (north), its
    // right side 3 m south; the 2 m standoff is added beyond that.
    let left = relation_origin(Relation::Left, OBJECT, 3.0, &f);
    assert!(close(left, Vector3::new(10.0, 3.0, 1.0)), "{left:?}");
    assert!(close(
        point_of(Relation::Left, left),
        Vector3::new(10.0, 5.0, 1.0)
    ));
    let right = relation_origin(Relation::Right, OBJECT, 3.0, &f);
    assert!(close(
        point_of(Relation::Right, right),
        Vector3::new(10.0, -5.0, 1.0)
    ));
    // Every other relation starts at g_obj, and a width that is not a
    // length (NaN, negative) moves nothing.
    for r in [
        Relation::Front,
        Relation::Behind,
        Relation::Above,
        Relation::None,
    ] {
        assert_eq!(relation_origin(r, OBJECT, 3.0, &f), OBJECT);
    }
    assert_eq!(
        relation_origin(Relation::Left, OBJECT, f64::NAN, &f),
        OBJECT
    );
    assert_eq!(relation_origin(Relation::Left, OBJECT, -1.0, &f), OBJECT);
}

#[test]
fn targets_are_clamped_to_the_altitude_band() {
    // The front of a car whose centroid is 0.5 m up is flown at 0.8 m.
    assert_eq!(
        point_of(Relation::Front, Vector3::new(10.0, 0.0, 0.5)).z,
        0.8
    );
    // Above a 7 m lamp: 8.5 m, clamped to 8 m.
    assert_eq!(
        point_of(Relation::Above, Vector3::new(10.0, 0.0, 7.0)).z,
        8.0
    );
}

#[test]
fn below_is_refused_under_the_minimum_altitude() {
    let err = raw_target(
        Relation::Below,
        Vector3::new(10.0, 0.0, 1.7),
        None,
        &frame(),
        &GoalConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(err, GoalRejection::BelowMinimumAltitude { .. }));
    assert!(raw_target(
        Relation::Below,
        Vector3::new(10.0, 0.0, 1.8),
        None,
        &frame(),
        &GoalConfig::default()
    )
    .is_ok());
}

#[test]
fn between_is_the_midpoint_of_two_referents() {
    let second = Vector3::new(10.0, 4.0, 3.0);
    let raw = raw_target(
        Relation::Between,
        OBJECT,
        Some(second),
        &frame(),
        &GoalConfig::default(),
    )
    .unwrap();
    assert_eq!(raw, RawTarget::Point(Vector3::new(10.0, 2.0, 2.0)));
    let err = raw_target(
        Relation::Between,
        OBJECT,
        None,
        &frame(),
        &GoalConfig::default(),
    )
    .unwrap_err();
    assert_eq!(err, GoalRejection::MissingSecondReferent);
}

#[test]
fn around_is_eight_points_on_a_ring_starting_on_the_incoming_side() {
    let raw = raw_target(
        Relation::Around,
        OBJECT,
        None,
        &frame(),
        &GoalConfig::default(),
    )
    .unwrap();
    let RawTarget::Ring(candidates) = raw else {
        panic!()
    };
    assert_eq!(candidates.len(), 8);
    assert!(
        close(candidates[0], Vector3::new(7.5, 0.0, 1.0)),
        "{:?}",
        candidates[0]
    );
    for c in &candidates {
        let horizontal = Vector3::new(c.x - OBJECT.x, c.y - OBJECT.y, 0.0);
        assert!((horizontal.norm() - 2.5).abs() < 1e-9);
        assert_eq!(c.z, OBJECT.z);
    }
    // All eight distinct directions, 45° apart.
    let mut angles: Vec<f64> = candidates
        .iter()
        .map(|c| (c.y - OBJECT.y).atan2(c.x - OBJECT.x))
        .collect();
    angles.sort_by(f64::total_cmp);
    for pair in angles.windows(2) {
        assert!((pair[1] - pair[0] - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
    }
    // Neighbours of the incoming side come next, one on each side.
    assert!((candidates[1] - candidates[0]).norm() < 2.0);
    assert!((candidates[2] - candidates[0]).norm() < 2.0);
}

#[test]
fn straight_above_the_object_the_visible_side_is_behind_the_heading() {
    let f = RelationFrame::freeze(Vector3::new(10.0, 0.0, 6.0), 0.0, OBJECT);
    assert!(close(f.visible, -Vector3::x()));
}

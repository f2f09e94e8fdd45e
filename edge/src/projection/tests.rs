use super::*;
use crate::geometry::Pose;
use crate::occupancy::{OccupancyConfig, OccupancyMap};
use nalgebra::Vector3;

/// A map given by a predicate, for exact tests of the search; it has seen
/// everything.
struct Predicate<F: Fn(Vector3<f64>) -> bool>(F);

impl<F: Fn(Vector3<f64>) -> bool> FreeSpace for Predicate<F> {
    fn is_navigable(&self, p: Vector3<f64>) -> bool {
        (self.0)(p)
    }

    fn is_observed(&self, _: Vector3<f64>) -> bool {
        true
    }
}

/// A map that has seen only the points `seen` admits, none of them free.
struct Unseen<F: Fn(Vector3<f64>) -> bool>(F);

impl<F: Fn(Vector3<f64>) -> bool> FreeSpace for Unseen<F> {
    fn is_navigable(&self, _: Vector3<f64>) -> bool {
        false
    }

    fn is_observed(&self, p: Vector3<f64>) -> bool {
        (self.0)(p)
    }
}

fn projector() -> Projector {
    Projector::new(&GoalConfig::default())
}

#[test]
fn lattice_covers_the_six_metre_ball_at_quarter_metre_spacing() {
    let p = projector();
    // Lattice points in a ball of 24 steps: ≈ 4/3·π·24³ ≈ 57 906.
    assert!(
        (57_000..59_000).contains(&p.lattice_len()),
        "{}",
        p.lattice_len()
    );
}

#[test]
fn a_free_raw_target_is_kept() {
    let raw = Vector3::new(3.0, 4.0, 2.0);
    let goal = projector()
        .project(raw, None, &Predicate(|_| true))
        .unwrap();
    assert_eq!(goal, raw);
}

#[test]
fn a_blocked_target_moves_to_the_nearest_free_lattice_point() {
    // Everything within 1.1 m of the raw target is blocked.
    let raw = Vector3::new(0.0, 0.0, 3.0);
    let map = Predicate(move |p: Vector3<f64>| (p - raw).norm() > 1.1);
    let goal = projector().project(raw, None, &map).unwrap();
    // The nearest lattice points beyond 1.1 m (4.4 steps) are at √20 steps.
    assert!(
        ((goal - raw).norm() - 20f64.sqrt() * 0.25).abs() < 1e-9,
        "{goal:?}"
    );
}

#[test]
fn no_free_point_within_six_metres_rejects() {
    let raw = Vector3::new(0.0, 0.0, 3.0);
    let map = Predicate(move |p: Vector3<f64>| (p - raw).norm() > 6.1);
    let err = projector()
        .resolve(&RawTarget::Point(raw), None, &map)
        .unwrap_err();
    assert_eq!(err, GoalRejection::NoFreeGoal { radius_m: 6.0 });
    let map = Predicate(move |p: Vector3<f64>| (p - raw).norm() > 5.9);
    assert!(matches!(
        projector().resolve(&RawTarget::Point(raw), None, &map),
        Ok(Projected::Free(_))
    ));
}

#[test]
fn a_target_the_map_has_not_seen_is_flown_towards_and_a_seen_one_is_rejected() {
    let raw = Vector3::new(20.0, 0.0, 3.0);
    // Nothing near it is free: unseen, it is kept as the goal …
    let goal = projector().resolve(&RawTarget::Point(raw), None, &Unseen(|_| false));
    assert_eq!(goal, Ok(Projected::Unobserved(raw)));
    // … but a blocked target the map has seen has no goal.
    let goal = projector().resolve(&RawTarget::Point(raw), None, &Unseen(|_| true));
    assert_eq!(goal, Err(GoalRejection::NoFreeGoal { radius_m: 6.0 }));
    // Only the raw target's own voxel decides: seen neighbours do not.
    let goal = projector().resolve(
        &RawTarget::Point(raw),
        None,
        &Unseen(move |p: Vector3<f64>| p != raw),
    );
    assert_eq!(goal, Ok(Projected::Unobserved(raw)));
}

#[test]
fn an_unseen_ring_keeps_its_incoming_side_candidate() {
    let ring: Vec<Vector3<f64>> = (0..8)
        .map(|i| Vector3::new(20.0 + f64::from(i), 0.0, 2.0))
        .collect();
    let goal = projector().resolve(&RawTarget::Ring(ring.clone()), None, &Unseen(|_| false));
    assert_eq!(goal, Ok(Projected::Unobserved(ring[0])));
}

#[test]
fn goals_stay_in_the_altitude_band() {
    // Free everywhere, but the raw target is at 0.3 m: the goal rises to 0.8 m.
    let goal = projector()
        .project(Vector3::new(0.0, 0.0, 0.3), None, &Predicate(|_| true))
        .unwrap();
    assert!((goal.z - 0.8).abs() < 1e-9, "{goal:?}");
    let goal = projector()
        .project(Vector3::new(0.0, 0.0, 9.0), None, &Predicate(|_| true))
        .unwrap();
    assert!((goal.z - 8.0).abs() < 1e-9);
}

#[test]
fn the_smoothness_term_breaks_ties_towards_the_anchor() {
    let raw = Vector3::new(0.0, 0.0, 3.0);
    let east = raw + Vector3::new(1.0, 0.0, 0.0);
    let west = raw - Vector3::new(1.0, 0.0, 0.0);
    let map =
        Predicate(move |p: Vector3<f64>| (p - east).norm() < 1e-6 || (p - west).norm() < 1e-6);
    assert_eq!(
        projector().project(raw, Some(Vector3::new(20.0, 0.0, 3.0)), &map),
        Some(east)
    );
    assert_eq!(
        projector().project(raw, Some(Vector3::new(-20.0, 0.0, 3.0)), &map),
        Some(west)
    );
}

#[test]
fn the_smoothness_term_is_small() {
    // A free point 0.25 m from the raw target beats one 2 m away that sits on
    // the anchor: 0.25 + 0.1·2.0 < 2.0.
    let raw = Vector3::new(0.0, 0.0, 3.0);
    let near = raw + Vector3::new(0.0, 0.25, 0.0);
    let on_anchor = raw + Vector3::new(2.0, 0.0, 0.0);
    let map =
        Predicate(move |p: Vector3<f64>| (p - near).norm() < 1e-6 || (p - on_anchor).norm() < 1e-6);
    assert_eq!(projector().project(raw, Some(on_anchor), &map), Some(near));
}

#[test]
fn around_picks_the_free_candidate_nearest_the_incoming_side() {
    let ring: Vec<Vector3<f64>> = (0..8)
        .map(|i| Vector3::new(f64::from(i), 0.0, 2.0))
        .collect();
    // Candidate 0 (incoming side) blocked; 1 and 2 free: 1 and 2 are each one
    // step away, the anchor decides; 3 is two steps away.
    let blocked = ring[0];
    let map = Predicate(move |p: Vector3<f64>| (p - blocked).norm() > 1e-6);
    let goal = projector().resolve(&RawTarget::Ring(ring.clone()), Some(ring[2]), &map);
    assert_eq!(goal, Ok(Projected::Free(ring[2])));
    let goal = projector().resolve(&RawTarget::Ring(ring.clone()), Some(ring[1]), &map);
    assert_eq!(goal, Ok(Projected::Free(ring[1])));
    // All blocked: the incoming-side candidate is projected.
    let ring_copy = ring.clone();
    let map = Predicate(move |p: Vector3<f64>| ring_copy.iter().all(|c| (p - *c).norm() > 1e-6));
    let goal = projector()
        .resolve(&RawTarget::Ring(ring.clone()), None, &map)
        .unwrap()
        .position();
    assert!(((goal - ring[0]).norm() - 0.25).abs() < 1e-9);
}

#[test]
fn unknown_space_of_a_real_map_is_never_projected_into() {
    // A map with no scan: no lattice point is free, so the raw target is
    // only flown towards, and says so.
    let map = OccupancyMap::new(OccupancyConfig::default()).unwrap();
    let raw = Vector3::new(1.0, 0.0, 2.0);
    assert_eq!(projector().project(raw, None, &map), None);
    let goal = projector().resolve(&RawTarget::Point(raw), None, &map);
    assert_eq!(goal, Ok(Projected::Unobserved(raw)));
}

#[test]
fn on_a_real_map_the_goal_is_known_free_and_outside_inflation() {
    let mut map = OccupancyMap::new(OccupancyConfig::default()).unwrap();
    // A wall 6 m east of the sensor, rays fanned over it: free space before the wall.
    let lidar = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.0).unwrap();
    let mut points = Vec::new();
    for i in -40..=40 {
        for j in -20..=20 {
            points.push(Vector3::<f32>::new(6.0, i as f32 * 0.1, j as f32 * 0.08));
        }
    }
    map.insert_scan(&points, &lidar, 0).unwrap();
    // Raw target on the wall: pushed back into free space, out of the 0.45 m inflation.
    let Ok(Projected::Free(goal)) =
        projector().resolve(&RawTarget::Point(Vector3::new(6.0, 0.0, 2.0)), None, &map)
    else {
        panic!("the wall is seen: the goal must be projected");
    };
    assert!(map.is_navigable(goal));
    assert!(goal.x < 6.0 - 0.45, "{goal:?}");
    assert!(map.distance_to_obstacle(goal, 2.0) >= 0.45);
}

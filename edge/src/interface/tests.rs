use super::*;
use crate::camera::forward_camera_mount;
use crate::camera::GroundingFraming;
use crate::config::CoreConfig;
use crate::geometry::Pose;
use crate::lift::DepthFrame;
use crate::occupancy::{OccupancyConfig, OccupancyMap, VoxelState};
use crate::test_support::intrinsics_896;
use fly0_proto::ImageSize;
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;

const W: u32 = 896;
const UAV: Vector3<f64> = Vector3::new(0.0, 0.0, 2.0);

/// An axis-aligned box obstacle.
#[derive(Debug, Clone, Copy)]
struct Block {
    min: Vector3<f64>,
    max: Vector3<f64>,
}

/// Distance along a unit ray to a block, if hit (slab test).
fn hit(block: &Block, origin: Vector3<f64>, dir: Vector3<f64>) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for axis in 0..3 {
        let (o, d) = (origin[axis], dir[axis]);
        let (lo, hi) = (block.min[axis], block.max[axis]);
        if d.abs() < 1e-12 {
            if o < lo || o > hi {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo - o) / d, (hi - o) / d);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

/// A LiDAR sweep from `origin` over a ground plane and blocks (1° steps,
/// −30° to +60° elevation), points in a world-aligned sensor frame.
fn sweep(blocks: &[Block], origin: Vector3<f64>) -> Vec<Vector3<f32>> {
    let mut points = Vec::new();
    for el in -30..=60 {
        for az in 0..360 {
            let (el, az) = (f64::from(el).to_radians(), f64::from(az).to_radians());
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let ground = (dir.z < 0.0).then(|| -origin.z / dir.z);
            let nearest = blocks
                .iter()
                .filter_map(|b| hit(b, origin, dir))
                .chain(ground)
                .fold(f64::INFINITY, f64::min);
            if nearest < 30.0 {
                points.push((dir * nearest).map(|c| c as f32));
            }
        }
    }
    points
}

fn mapped(blocks: &[Block]) -> OccupancyMap {
    let mut map = OccupancyMap::new(OccupancyConfig::default()).unwrap();
    let lidar = Pose::new(UAV, UnitQuaternion::identity()).unwrap();
    map.insert_scan(&sweep(blocks, UAV), &lidar, 0).unwrap();
    map
}

/// A block 9–11 m east of the UAV, 2 m wide, 3 m tall.
fn car() -> Block {
    Block {
        min: Vector3::new(9.0, -1.0, 0.0),
        max: Vector3::new(11.0, 1.0, 3.0),
    }
}

/// Forward-looking camera at the body origin.
fn body_from_camera() -> Pose {
    forward_camera_mount(Vector3::zeros()).unwrap()
}

fn plane(depth_m: f32) -> DepthFrame {
    DepthFrame::new(W, W, vec![depth_m; (W * W) as usize]).unwrap()
}

fn capture<'a>(depth: &'a DepthFrame, stamp: Nanos) -> Capture<'a> {
    Capture {
        depth,
        intrinsics: intrinsics_896(),
        framing: GroundingFraming::new(ImageSize {
            width: W,
            height: W,
        })
        .unwrap(),
        body_from_camera: body_from_camera(),
        world_from_body: Pose::from_position_yaw(UAV, 0.0).unwrap(),
        stamp,
    }
}

fn grounded(relation: Relation, centre: [f64; 2], confidence: f64) -> Outcome {
    let g = Grounding::new(
        centre,
        [
            centre[0] - 60.0,
            centre[1] - 60.0,
            centre[0] + 60.0,
            centre[1] + 60.0,
        ],
        relation,
        confidence,
        ImageSize::GROUNDING,
    )
    .unwrap();
    Outcome::Grounded {
        image: ImageSize::GROUNDING,
        grounding: g,
        second: None,
    }
}

/// The first update of a fresh core: a confident grounding of `relation` at
/// the image centre, seen on a wall of depth 9 m.
fn first_update(relation: Relation, map: &OccupancyMap) -> UpdateReport {
    let depth = plane(9.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    core.process(
        &grounded(relation, [448.0, 448.0], 0.9),
        &capture(&depth, 0),
        map,
    )
}

#[test]
fn front_of_an_object_is_accepted_at_the_hand_computed_goal() {
    let map = mapped(&[car()]);
    let report = first_update(Relation::Front, &map);
    assert_eq!(report.outcome.kind(), "accepted", "{report:?}");
    // g_obj = camera + 9 m forward = (9, 0, 2); front = +2 e_vis = (7, 0, 2).
    let lifted = report.lifted[0];
    assert!((lifted.object_world - Vector3::new(9.0, 0.0, 2.0)).norm() < 2e-3);
    let raw = report.raw_target.unwrap();
    assert!((raw - Vector3::new(7.0, 0.0, 2.0)).norm() < 2e-3);
    // The 120 px box at 9 m with f = 448 px: 60 · 9 / 448 m to each side.
    assert!((lifted.half_width_m - 60.0 * 9.0 / 448.0).abs() < 2e-3);
    let Some(Projected::Free(goal)) = report.goal else {
        panic!("{report:?}");
    };
    assert!((goal - raw).norm() < 0.3, "{goal:?}");
    assert!(map.is_navigable(goal));
    assert_eq!(report.anchor.unwrap().position, goal);
    assert!(!report.regrounding_requested);
    assert_eq!(report.outcome.target_visible(), Some(true));
}

#[test]
fn left_of_an_object_is_two_metres_beyond_its_grounded_side() {
    let map = mapped(&[car()]);
    let report = first_update(Relation::Left, &map);
    // g_obj (9, 0, 2); the box reaches 60 · 9 / 448 ≈ 1.21 m to the left
    // (north, facing east); 2 m beyond that.
    let raw = report.raw_target.unwrap();
    let want = Vector3::new(9.0, 60.0 * 9.0 / 448.0 + 2.0, 2.0);
    assert!((raw - want).norm() < 2e-3, "{raw:?}");
    assert_eq!(report.outcome.kind(), "accepted", "{report:?}");
}

#[test]
fn behind_an_obstacle_is_projected_into_seen_free_space() {
    let map = mapped(&[car()]);
    let report = first_update(Relation::Behind, &map);
    // The raw target (11, 0, 2) is the unseen back of the block.
    assert_eq!(map.state(Vector3::new(11.0, 0.0, 2.0)), VoxelState::Unknown);
    match report.outcome {
        UpdateOutcome::Anchor(AnchorDecision::Accepted) => {
            let Some(Projected::Free(goal)) = report.goal else {
                panic!("{report:?}");
            };
            assert!(map.is_navigable(goal));
            assert!((goal - report.raw_target.unwrap()).norm() <= 6.0);
        }
        UpdateOutcome::Rejected(RejectReason::Goal(GoalRejection::NoFreeGoal { .. })) => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_object_beyond_the_map_window_is_flown_towards_and_projected_once_seen() {
    // Seen 25 m ahead: the 30 m window around the UAV ends 15 m out, so
    // nothing near the object can be known free.
    let map = mapped(&[]);
    let depth = plane(25.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let report = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&depth, 0),
        &map,
    );
    assert_eq!(report.outcome.kind(), "accepted", "{report:?}");
    let raw = report.raw_target.unwrap();
    assert!(
        (raw - Vector3::new(23.0, 0.0, 2.0)).norm() < 1e-2,
        "{raw:?}"
    );
    assert!(!map.contains(raw));
    assert_eq!(report.goal, Some(Projected::Unobserved(raw)));
    assert_eq!(report.anchor.unwrap().position, raw);
    // The same view from 12 m closer, with the map around it seen: the
    // goal is projected into free space and fused into the anchor.
    let closer = Vector3::new(12.0, 0.0, UAV.z);
    let mut seen = OccupancyMap::new(OccupancyConfig::default()).unwrap();
    seen.recenter(closer).unwrap();
    let lidar = Pose::new(closer, UnitQuaternion::identity()).unwrap();
    seen.insert_scan(&sweep(&[], closer), &lidar, 0).unwrap();
    let depth = plane(13.0);
    let mut near = capture(&depth, 1);
    near.world_from_body = Pose::from_position_yaw(closer, 0.0).unwrap();
    let report = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &near,
        &seen,
    );
    let Some(Projected::Free(goal)) = report.goal else {
        panic!("{report:?}");
    };
    assert!(seen.is_navigable(goal));
    assert_eq!(report.outcome.kind(), "fused", "{report:?}");
}

#[test]
fn a_cloud_rejection_keeps_the_anchor() {
    let map = mapped(&[car()]);
    let depth = plane(9.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let first = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&depth, 0),
        &map,
    );
    let rejected = Outcome::Rejected {
        reason: RejectionReason::InvalidOutput,
        detail: "missing required field \"box\"".into(),
    };
    let report = core.process(&rejected, &capture(&depth, 1), &map);
    assert_eq!(report.outcome.kind(), "invalid_output");
    assert_eq!(report.anchor, first.anchor);
    assert_eq!(report.outcome.target_visible(), None);
}

#[test]
fn nan_depth_is_an_unreliable_update_that_asks_for_regrounding() {
    let map = mapped(&[car()]);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let good = plane(9.0);
    let first = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&good, 0),
        &map,
    );
    let sky = plane(f32::NAN);
    let report = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&sky, 1),
        &map,
    );
    assert_eq!(report.outcome.kind(), "invalid_depth_ratio");
    assert!(report.regrounding_requested);
    assert_eq!(report.anchor, first.anchor);
}

#[test]
fn low_confidence_means_not_visible() {
    let map = mapped(&[car()]);
    let depth = plane(9.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let report = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.2),
        &capture(&depth, 0),
        &map,
    );
    assert_eq!(report.outcome.kind(), "low_confidence");
    assert_eq!(report.outcome.target_visible(), Some(false));
    assert!(report.anchor.is_none());
}

#[test]
fn captures_going_backwards_are_refused() {
    let map = mapped(&[car()]);
    let depth = plane(9.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&depth, 10),
        &map,
    );
    let report = core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&depth, 5),
        &map,
    );
    assert!(matches!(
        report.outcome,
        UpdateOutcome::Rejected(RejectReason::OutOfOrder { stamp: 5, last: 10 })
    ));
}

#[test]
fn between_needs_both_referents_and_flies_to_their_midpoint() {
    let map = mapped(&[]);
    let depth = plane(8.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let Outcome::Grounded {
        grounding: left, ..
    } = grounded(Relation::Between, [248.0, 448.0], 0.9)
    else {
        unreachable!()
    };
    let Outcome::Grounded {
        grounding: right, ..
    } = grounded(Relation::Between, [648.0, 448.0], 0.8)
    else {
        unreachable!()
    };
    let only_one = Outcome::Grounded {
        image: ImageSize::GROUNDING,
        grounding: left,
        second: None,
    };
    let report = core.process(&only_one, &capture(&depth, 0), &map);
    assert_eq!(report.outcome.kind(), "missing_second_grounding");
    let both = Outcome::Grounded {
        image: ImageSize::GROUNDING,
        grounding: left,
        second: Some(right),
    };
    let report = core.process(&both, &capture(&depth, 1), &map);
    assert_eq!(report.outcome.kind(), "accepted", "{report:?}");
    // Referents at y = ±200/448·8 m; midpoint straight ahead at 8 m.
    let raw = report.raw_target.unwrap();
    assert!((raw - Vector3::new(8.0, 0.0, 2.0)).norm() < 2e-3, "{raw:?}");
}

#[test]
fn a_reply_for_another_image_size_is_refused() {
    let map = mapped(&[]);
    let depth = plane(8.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let Outcome::Grounded { grounding, .. } = grounded(Relation::None, [448.0, 448.0], 0.9) else {
        unreachable!()
    };
    let other = Outcome::Grounded {
        image: ImageSize {
            width: 1000,
            height: 1000,
        },
        grounding,
        second: None,
    };
    let report = core.process(&other, &capture(&depth, 0), &map);
    assert_eq!(report.outcome.kind(), "image_mismatch");
}

#[test]
fn reset_clause_forgets_the_anchor() {
    let map = mapped(&[car()]);
    let depth = plane(9.0);
    let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    core.process(
        &grounded(Relation::Front, [448.0, 448.0], 0.9),
        &capture(&depth, 0),
        &map,
    );
    assert!(core.anchor().is_some());
    core.reset_clause();
    assert!(core.anchor().is_none() && !core.repeated_object());
}

fn any_relation() -> impl Strategy<Value = Relation> {
    prop::sample::select(
        Relation::ALL
            .iter()
            .copied()
            .filter(|r| *r != Relation::Between)
            .collect::<Vec<_>>(),
    )
}

fn any_block() -> impl Strategy<Value = Block> {
    (
        4.0f64..14.0,
        -8.0f64..8.0,
        0.5f64..3.0,
        0.5f64..3.0,
        0.5f64..6.0,
    )
        .prop_map(|(x, y, sx, sy, h)| Block {
            min: Vector3::new(x, y, 0.0),
            max: Vector3::new(x + sx, y + sy, h),
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn produced_goals_are_known_free_outside_inflation_and_in_the_band_or_unseen(
        blocks in prop::collection::vec(any_block(), 0..6),
        relation in any_relation(),
        u in 200.0f64..700.0,
        v in 200.0f64..700.0,
        depth_m in 2.0f32..20.0,
    ) {
        let map = mapped(&blocks);
        let depth = plane(depth_m);
        let mut core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
        let report = core.process(&grounded(relation, [u, v], 0.9), &capture(&depth, 0), &map);
        match report.goal {
            Some(Projected::Free(goal)) => {
                prop_assert_eq!(map.state(goal), VoxelState::Free);
                prop_assert!(!map.is_inflated_occupied(goal));
                prop_assert!(map.distance_to_obstacle(goal, 1.0) > 0.45 - 0.2 * 3f64.sqrt() / 2.0);
                prop_assert!((0.8..=8.0).contains(&goal.z));
            }
            // Flown towards only: the map knows nothing there.
            Some(Projected::Unobserved(goal)) => {
                prop_assert_eq!(map.state(goal), VoxelState::Unknown);
                prop_assert!((0.8..=8.0).contains(&goal.z));
            }
            None => {
            prop_assert!(matches!(report.outcome, UpdateOutcome::Rejected(_)));
            }
        }
    }
}

#[test]
fn a_configuration_that_cannot_work_is_refused_at_construction() {
    let mut config = CoreConfig::default();
    config.lift.patch_min_px = 97.0;
    config.lift.patch_max_px = 21.0;
    assert!(InterfaceCore::new(&config).is_err());
    let mut config = CoreConfig::default();
    config.goal.lattice_m = 0.0;
    assert!(InterfaceCore::new(&config).is_err());
}

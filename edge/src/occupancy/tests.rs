//! Unit and property tests of the occupancy map. Each names the rule it pins.

use super::*;
use proptest::prelude::*;

const R_INFLATE: f64 = 0.45;

fn default_map() -> OccupancyMap {
    OccupancyMap::new(OccupancyConfig::default()).expect("default config is valid")
}

/// 6 m × 6 m × 4 m at 0.2 m (30 × 30 × 20), vertically centred: small enough
/// for brute-force checks.
fn small_config() -> OccupancyConfig {
    OccupancyConfig {
        window_size_m: Vector3::new(6.0, 6.0, 4.0),
        window_floor_z_m: None,
        max_range_m: 10.0,
        ..OccupancyConfig::default()
    }
}

fn small_map() -> OccupancyMap {
    OccupancyMap::new(small_config()).expect("small config is valid")
}

fn pose(at: Vector3<f64>, yaw_rad: f64) -> Pose {
    Pose::from_position_yaw(at, yaw_rad).expect("finite pose")
}

/// Every world voxel of the window with its raw stored value.
fn raw_window(map: &OccupancyMap) -> Vec<(Vector3<i32>, i8, u16)> {
    let mut out = Vec::new();
    map.window.for_each(|w| {
        let slot = map.slot_of_voxel(w).expect("window voxel has a slot");
        out.push((w, map.log_odds[slot], map.inflation[slot]));
    });
    out
}

/// Inflation counters recomputed from scratch from the occupied voxels.
fn brute_inflation(map: &OccupancyMap) -> Vec<u16> {
    let mut counts = vec![0u16; map.inflation.len()];
    let k = map.kernel.extent();
    for o in map.occupied_voxels() {
        for dz in -k..=k {
            for dy in -k..=k {
                for dx in -k..=k {
                    let d = Vector3::<i32>::new(dx, dy, dz);
                    if !map.kernel.contains(d) {
                        continue;
                    }
                    if let Some(slot) = map.slot_of_voxel(o + d) {
                        counts[slot] += 1;
                    }
                }
            }
        }
    }
    counts
}

fn assert_inflation_consistent(map: &OccupancyMap) {
    assert_eq!(
        map.inflation,
        brute_inflation(map),
        "inflation counters drifted"
    );
    assert_eq!(map.occupied_count(), map.occupied_voxels().count());
}

fn occupied_centres(map: &OccupancyMap) -> Vec<Vector3<f64>> {
    map.occupied_voxels().map(|v| map.voxel_center(v)).collect()
}

/// A scan of `n` points scattered around the sensor, in the LiDAR frame.
fn scattered_scan(seed: u64, n: usize, reach_m: f32) -> Vec<Vector3<f32>> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| Vector3::<f32>::new(next(), next(), next() * 0.6) * reach_m)
        .collect()
}

// ----- configuration --------------------------------------------------------

#[test]
fn default_config_has_the_papers_constants() {
    let c = OccupancyConfig::default();
    assert_eq!(c.voxel_size_m, 0.2);
    assert_eq!(c.window_size_m, Vector3::new(30.0, 30.0, 8.0));
    assert_eq!(c.inflation_radius_m, 0.45);
    let map = default_map();
    assert_eq!(map.voxel_size_m(), 0.2);
    assert_eq!(map.dims(), Vector3::<i32>::new(150, 150, 40));
    assert!(
        (map.window_size_m() - Vector3::new(30.0, 30.0, 8.0))
            .abs()
            .max()
            < 1e-9
    );
    assert_eq!(map.inflation_kernel_len(), 117);
    assert_eq!(map.occupied_count(), 0);
    assert_eq!(map.last_stamp(), None);
}

#[test]
fn config_validation_names_the_bad_field() {
    use fly0_proto::config_error::{Interval, Rule};
    // The field and the rule of the refusal, so that each case can only
    // pass for the reason it names.
    let with = |f: fn(&mut OccupancyConfig)| {
        let mut c = OccupancyConfig::default();
        f(&mut c);
        let err = OccupancyMap::new(c).expect_err("refused");
        let field = err.field().map(str::to_owned);
        (field, err.rule().cloned())
    };
    let is = |field: &str, rule: Rule| (Some(field.to_owned()), Some(rule));
    let other = |(field, rule): (Option<String>, Option<Rule>)| {
        (field, matches!(rule, Some(Rule::Other(_))))
    };
    let named = |field: &str| (Some(field.to_owned()), true);
    assert_eq!(
        with(|c| c.voxel_size_m = 0.0),
        is("voxel_size_m", Rule::PositiveFinite)
    );
    assert_eq!(
        with(|c| c.voxel_size_m = -0.2),
        is("voxel_size_m", Rule::PositiveFinite)
    );
    assert_eq!(
        with(|c| c.voxel_size_m = f64::NAN),
        is("voxel_size_m", Rule::PositiveFinite)
    );
    assert_eq!(
        with(|c| c.window_size_m.z = f64::INFINITY),
        is("window_size_m.z", Rule::PositiveFinite)
    );
    assert_eq!(
        with(|c| c.inflation_radius_m = -0.1),
        is("inflation_radius_m", Rule::NonNegativeFinite)
    );
    assert_eq!(
        with(|c| c.min_range_m = 40.0),
        is("min_range_m", Rule::Below("max_range_m (30)".into()))
    );
    assert_eq!(
        other(with(|c| c.window_size_m = Vector3::repeat(1.0e4))),
        named("window_size_m")
    );
    assert_eq!(
        other(with(|c| c.window_size_m.z = 0.1)),
        named("window_size_m")
    );
    assert_eq!(
        other(with(|c| c.inflation_radius_m = 5.0)),
        named("inflation_radius_m")
    );
    assert_eq!(
        other(with(|c| c.window_floor_z_m = Some(f64::NAN))),
        named("window_floor_z_m")
    );
    assert_eq!(
        with(|c| c.trace_threads = 0),
        is("trace_threads", Rule::AtLeast("1".into()))
    );
    assert_eq!(
        with(|c| c.prob_hit = 1.0),
        is("prob_hit", Rule::InRange(Interval::open(0.0, 1.0)))
    );
    assert_eq!(
        with(|c| c.prob_hit = 0.45),
        is("prob_hit", Rule::Above("0.5".into()))
    );
    assert_eq!(other(with(|c| c.clamp_max = 0.999)), named("clamp_max"));
    assert_eq!(
        other(with(|c| c.occupancy_threshold = 0.05)),
        named("occupancy_threshold")
    );
}

#[test]
fn config_deserializes_with_defaults_and_rejects_unknown_fields() {
    use serde::de::value::{Error as DeError, MapDeserializer};
    use serde::Deserialize;
    let partial: MapDeserializer<'_, _, DeError> =
        MapDeserializer::new(vec![("voxel_size_m", 0.1f64), ("max_range_m", 25.0)].into_iter());
    let c = OccupancyConfig::deserialize(partial).expect("known fields parse");
    assert_eq!(c.voxel_size_m, 0.1);
    assert_eq!(c.max_range_m, 25.0);
    assert_eq!(
        c.inflation_radius_m, 0.45,
        "missing fields take the defaults"
    );
    let unknown: MapDeserializer<'_, _, DeError> =
        MapDeserializer::new(vec![("voxel_size", 0.1f64)].into_iter());
    assert!(OccupancyConfig::deserialize(unknown).is_err());
}

// ----- window placement and recentring ---------------------------------------

#[test]
fn window_is_centred_horizontally_and_clamped_at_the_floor() {
    let mut map = default_map();
    map.recenter(Vector3::new(10.05, -3.0, 2.0))
        .expect("finite centre");
    let (lo, hi) = map.window_bounds_m();
    assert!(
        (lo - Vector3::new(-5.0, -18.0, -0.4)).abs().max() < 1e-9,
        "{lo}"
    );
    assert!(
        (hi - Vector3::new(25.0, 12.0, 7.6)).abs().max() < 1e-9,
        "{hi}"
    );
    assert_eq!(map.center(), Vector3::new(10.05, -3.0, 2.0));
    assert!(map.contains(lo) && !map.contains(hi));
    assert!(
        !map.contains(Vector3::new(0.0, 0.0, -0.5)),
        "below the floor"
    );

    // Above 3.6 m the window follows the UAV: ±4 m.
    map.recenter(Vector3::new(10.05, -3.0, 6.0))
        .expect("finite centre");
    let (lo, hi) = map.window_bounds_m();
    assert!((lo.z - 2.0).abs() < 1e-9 && (hi.z - 10.0).abs() < 1e-9);

    // Without a floor the window is centred vertically too.
    let mut free = OccupancyMap::new(OccupancyConfig {
        window_floor_z_m: None,
        ..OccupancyConfig::default()
    })
    .expect("valid");
    free.recenter(Vector3::new(0.0, 0.0, 2.0))
        .expect("finite centre");
    let (lo, hi) = free.window_bounds_m();
    assert!((lo.z + 2.0).abs() < 1e-9 && (hi.z - 6.0).abs() < 1e-9);

    assert!(map.recenter(Vector3::new(f64::NAN, 0.0, 0.0)).is_err());
    assert!(map.recenter(Vector3::new(1e300, 0.0, 0.0)).is_err());
    assert_eq!(
        map.center(),
        Vector3::new(10.05, -3.0, 6.0),
        "refused centre changes nothing"
    );
}

#[test]
fn recentre_keeps_overlap_and_clears_only_what_scrolled_out() {
    let mut map = small_map();
    for (i, seed) in (0..6u64).enumerate() {
        let sensor = Vector3::new(0.5 * i as f64 - 1.0, 0.3, 0.1);
        map.insert_scan(
            &scattered_scan(seed, 300, 3.5),
            &pose(sensor, 0.4),
            i as i64,
        )
        .expect("monotonic stamps");
    }
    assert!(map.occupied_count() > 100);
    let before = raw_window(&map);
    let old = map.window;

    // Shift by (+5, -2, +1) voxels.
    let report = map
        .recenter(Vector3::new(1.0, -0.4, 0.2))
        .expect("finite centre");
    assert_eq!(report.shift_voxels, Vector3::<i32>::new(5, -2, 1));
    let new = map.window;
    let stay = old.intersection(&new);
    assert_eq!(report.voxels_cleared, old.volume() - stay.volume());
    for &(w, stored, _) in &before {
        if stay.contains(w) {
            let slot = map.slot_of_voxel(w).expect("still inside");
            assert_eq!(
                map.log_odds[slot], stored,
                "voxel {w} that stayed was touched"
            );
        }
    }
    new.for_each(|w| {
        if !old.contains(w) {
            assert_eq!(
                map.voxel_state(w),
                VoxelState::Unknown,
                "scrolled-in voxel {w}"
            );
        }
    });
    assert_inflation_consistent(&map);

    // Back again: what scrolled out is gone, what stayed is still there.
    map.recenter(Vector3::zeros()).expect("finite centre");
    assert_eq!(map.window, old);
    for &(w, stored, _) in &before {
        let slot = map.slot_of_voxel(w).expect("inside again");
        if stay.contains(w) {
            assert_eq!(map.log_odds[slot], stored);
        } else {
            assert_eq!(
                map.log_odds[slot], UNKNOWN,
                "voxel {w} scrolled out and back"
            );
        }
    }
    assert_inflation_consistent(&map);

    // Sub-voxel moves change nothing; a jump beyond the window clears all.
    let snapshot = raw_window(&map);
    let report = map
        .recenter(Vector3::new(0.05, -0.05, 0.0))
        .expect("finite centre");
    assert_eq!(report, RecenterReport::default());
    assert_eq!(raw_window(&map), snapshot);
    let report = map
        .recenter(Vector3::new(100.0, 0.0, 0.0))
        .expect("finite centre");
    assert_eq!(report.voxels_cleared, old.volume());
    assert_eq!(map.occupied_count(), 0);
    assert!(map.inflation.iter().all(|&c| c == 0));
    assert!(raw_window(&map).iter().all(|&(_, v, _)| v == UNKNOWN));
}

// ----- ray casting -----------------------------------------------------------

#[test]
fn single_ray_marks_path_free_and_endpoint_occupied() {
    let mut map = default_map();
    let sensor = Vector3::new(0.13, -0.27, 2.05);
    let world_from_lidar = pose(sensor, 0.3);
    map.recenter(sensor).expect("finite centre");
    let p_lidar = Vector3::<f32>::new(6.0, 2.5, -1.0);
    let report = map
        .insert_scan(&[p_lidar], &world_from_lidar, 1)
        .expect("first scan");
    let end = world_from_lidar.transform_point(p_lidar.map(f64::from));
    assert_eq!(report.inserted, 1);
    assert_eq!(map.state(end), VoxelState::Occupied);
    assert_eq!(map.occupied_count(), 1);

    // Every sample of the segment short of the end voxel is free.
    let end_voxel = map.voxel_of(end);
    for i in 0..=1000 {
        let p = sensor.lerp(&end, f64::from(i) / 1000.0);
        if map.voxel_of(p) != end_voxel {
            assert_eq!(map.state(p), VoxelState::Free, "sample {i} at {p}");
        }
    }
    // Exactly the DDA's voxels were updated: one per step plus the start.
    let steps = (map.voxel_of(end).expect("in window") - map.voxel_of(sensor).expect("in window"))
        .abs()
        .sum() as usize;
    assert_eq!(report.voxels_updated, steps + 1);
    // Beyond the endpoint and beside the ray nothing is known.
    let dir = (end - sensor).normalize();
    assert_eq!(map.state(end + dir * 0.5), VoxelState::Unknown);
    assert_eq!(
        map.state(sensor.lerp(&end, 0.5) + Vector3::z() * 0.6),
        VoxelState::Unknown
    );
    let p = map.occupancy_probability(end).expect("observed");
    assert!(
        (p - 0.7).abs() < 0.01,
        "one hit from unknown gives ~prob_hit, got {p}"
    );
}

#[test]
fn max_range_casts_free_without_endpoint() {
    let mut map = OccupancyMap::new(OccupancyConfig {
        max_range_m: 2.0,
        ..small_config()
    })
    .expect("valid");
    let sensor = Vector3::new(-2.5, 0.1, 0.1);
    let report = map
        .insert_scan(&[Vector3::<f32>::new(4.0, 0.0, 0.0)], &pose(sensor, 0.0), 0)
        .expect("first scan");
    assert_eq!(report.beyond_max_range, 1);
    assert_eq!(report.inserted, 0);
    assert_eq!(map.occupied_count(), 0);
    assert_eq!(map.state(sensor + Vector3::x() * 1.9), VoxelState::Free);
    assert_eq!(map.state(sensor + Vector3::x() * 2.3), VoxelState::Unknown);
    assert_eq!(map.state(sensor + Vector3::x() * 4.0), VoxelState::Unknown);
}

#[test]
fn ray_leaving_the_window_is_clipped_to_it() {
    let mut map = default_map();
    let sensor = Vector3::new(0.1, 0.1, 2.1);
    let report = map
        .insert_scan(
            &[Vector3::<f32>::new(20.0, 0.0, 0.0)],
            &pose(sensor, 0.0),
            0,
        )
        .expect("first scan");
    assert_eq!(report.out_of_window, 1);
    assert_eq!(map.occupied_count(), 0);
    assert_eq!(map.state(Vector3::new(14.9, 0.1, 2.1)), VoxelState::Free);
    assert_eq!(
        map.state(Vector3::new(15.1, 0.1, 2.1)),
        VoxelState::Unknown,
        "outside"
    );
    // Straight up: clipped at the window's top (7.6 m).
    let report = map
        .insert_scan(
            &[Vector3::<f32>::new(0.0, 0.0, 12.0)],
            &pose(sensor, 0.0),
            1,
        )
        .expect("later scan");
    assert_eq!(report.out_of_window, 1);
    assert_eq!(map.state(Vector3::new(0.1, 0.1, 7.5)), VoxelState::Free);
}

#[test]
fn sensor_outside_the_window_casts_the_part_inside() {
    let mut map = small_map(); // x in [-3, 3)
    let sensor = Vector3::new(-5.0, 0.1, 0.1);
    let report = map
        .insert_scan(
            &[Vector3::<f32>::new(6.05, 0.0, 0.0)],
            &pose(sensor, 0.0),
            0,
        )
        .expect("first scan");
    assert_eq!(report.inserted, 1);
    assert_eq!(
        map.state(Vector3::new(1.05, 0.1, 0.1)),
        VoxelState::Occupied
    );
    assert_eq!(map.state(Vector3::new(-2.9, 0.1, 0.1)), VoxelState::Free);
    assert_eq!(map.state(Vector3::new(0.5, 0.1, 0.1)), VoxelState::Free);
    // A ray that misses the window entirely changes nothing.
    let before = raw_window(&map);
    let report = map
        .insert_scan(&[Vector3::<f32>::new(0.0, 5.0, 0.0)], &pose(sensor, 0.0), 1)
        .expect("later scan");
    assert_eq!(report.out_of_window, 1);
    assert_eq!(report.voxels_updated, 0);
    assert_eq!(raw_window(&map), before);
}

#[test]
fn hit_wins_over_miss_within_a_scan_and_clamps_bound_memory() {
    let mut map = small_map();
    let sensor = Vector3::new(-2.5, 0.1, 0.1);
    let world_from_lidar = pose(sensor, 0.0);
    let near = Vector3::<f32>::new(2.0, 0.0, 0.0); // ends in voxel V
    let far = Vector3::<f32>::new(4.0, 0.0, 0.0); // passes through V
    let v = sensor + Vector3::x() * 2.0;
    map.insert_scan(&[far, near], &world_from_lidar, 0)
        .expect("scan");
    assert_eq!(
        map.state(v),
        VoxelState::Occupied,
        "hit beats the miss of the far ray"
    );

    // Clamping: after many hits, exactly 9 miss scans free the voxel
    // (112 -> 112 - 13k <= 0), and after many misses 3 hit scans re-occupy it.
    let mut stamp = 1;
    for _ in 0..50 {
        map.insert_scan(&[near], &world_from_lidar, stamp)
            .expect("scan");
        stamp += 1;
    }
    for k in 1..=9 {
        map.insert_scan(&[far], &world_from_lidar, stamp)
            .expect("scan");
        stamp += 1;
        let want = if k < 9 {
            VoxelState::Occupied
        } else {
            VoxelState::Free
        };
        assert_eq!(map.state(v), want, "after {k} miss scans");
    }
    for _ in 0..50 {
        map.insert_scan(&[far], &world_from_lidar, stamp)
            .expect("scan");
        stamp += 1;
    }
    for k in 1..=3 {
        map.insert_scan(&[near], &world_from_lidar, stamp)
            .expect("scan");
        stamp += 1;
        let want = if k < 3 {
            VoxelState::Free
        } else {
            VoxelState::Occupied
        };
        assert_eq!(map.state(v), want, "after {k} hit scans");
    }
    assert_inflation_consistent(&map);
}

// ----- bad input -------------------------------------------------------------

#[test]
fn empty_and_non_finite_input_is_counted_not_fatal() {
    let mut map = small_map();
    let world_from_lidar = pose(Vector3::new(0.1, 0.1, 0.1), 0.0);
    let report = map
        .insert_scan(&[], &world_from_lidar, 5)
        .expect("empty is fine");
    assert_eq!(report, ScanReport::default());
    assert_eq!(map.last_stamp(), Some(5));

    let points = [
        Vector3::<f32>::new(f32::NAN, 0.0, 0.0),
        Vector3::<f32>::new(1.0, f32::INFINITY, 0.0),
        Vector3::<f32>::new(0.0, 0.0, f32::NEG_INFINITY),
        Vector3::<f32>::zeros(),                  // driver's "no return"
        Vector3::<f32>::new(1.0e30, 1.0e30, 0.0), // finite but absurd
        Vector3::<f32>::new(1.5, 0.0, 0.0),
    ];
    let report = map
        .insert_scan(&points, &world_from_lidar, 6)
        .expect("scan");
    assert_eq!(report.points, 6);
    assert_eq!(report.skipped_non_finite, 3);
    assert_eq!(report.too_close, 1);
    assert_eq!(report.beyond_max_range, 1);
    assert_eq!(report.inserted, 1);
    assert_eq!(
        report.inserted
            + report.skipped_non_finite
            + report.too_close
            + report.beyond_max_range
            + report.out_of_window,
        report.points
    );
    assert_eq!(map.occupied_count(), 1);
}

#[test]
fn backwards_stamp_is_refused_and_leaves_the_map_unchanged() {
    let mut map = small_map();
    let world_from_lidar = pose(Vector3::new(0.1, 0.1, 0.1), 0.0);
    map.insert_scan(&scattered_scan(1, 50, 2.5), &world_from_lidar, 100)
        .expect("first scan");
    let before = raw_window(&map);
    let err = map.insert_scan(&scattered_scan(2, 50, 2.5), &world_from_lidar, 99);
    assert_eq!(
        err,
        Err(ScanError::StampWentBackwards {
            stamp_nanos: 99,
            last_nanos: 100
        })
    );
    assert_eq!(raw_window(&map), before);
    assert_eq!(map.last_stamp(), Some(100));
    assert!(map.marks.is_clear());
    // The same stamp again is not "backwards".
    assert!(map.insert_scan(&[], &world_from_lidar, 100).is_ok());
}

#[test]
fn queries_do_not_panic_on_non_finite_input() {
    let map = default_map();
    for p in [
        Vector3::new(f64::NAN, 0.0, 0.0),
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(1e300),
    ] {
        assert_eq!(map.state(p), VoxelState::Unknown);
        assert!(!map.is_navigable(p) && !map.is_inflated_occupied(p) && !map.contains(p));
        assert_eq!(map.distance_to_non_free(p, 1.0), 0.0);
        assert!(map.nearest_obstacle(p, 1.0).is_none());
    }
    assert_eq!(
        map.distance_to_obstacle(Vector3::repeat(f64::NAN), 1.0),
        0.0
    );
    assert_eq!(map.distance_to_obstacle(Vector3::zeros(), f64::NAN), 0.0);
    assert_eq!(map.distance_to_obstacle(Vector3::zeros(), -1.0), 0.0);
    let capped = map.distance_to_obstacle(Vector3::zeros(), 50.0);
    assert!(
        (capped - 2.0).abs() < 1e-12,
        "capped at the table radius, got {capped}"
    );
    assert!(map.slice_z(f64::NAN).is_none());
}

// ----- navigability and inflation --------------------------------------------

#[test]
fn unknown_is_never_navigable() {
    let mut map = default_map();
    let sensor = Vector3::new(0.1, 0.1, 2.1);
    for p in [
        sensor,
        Vector3::new(3.0, -4.0, 1.0),
        Vector3::new(100.0, 0.0, 2.0),
    ] {
        assert_eq!(map.state(p), VoxelState::Unknown);
        assert!(!map.is_navigable(p), "unknown {p} must not be navigable");
    }
    map.insert_scan(&[Vector3::<f32>::new(5.0, 0.0, 0.0)], &pose(sensor, 0.0), 0)
        .expect("scan");
    let obstacle = sensor + Vector3::x() * 5.0;
    assert!(
        map.is_navigable(sensor + Vector3::x() * 2.0),
        "known free, clear"
    );
    assert!(!map.is_navigable(obstacle), "occupied");
    assert!(
        !map.is_navigable(obstacle - Vector3::x() * 0.4),
        "free but inflated"
    );
    assert_eq!(
        map.state(obstacle + Vector3::x() * 1.0),
        VoxelState::Unknown
    );
    assert!(
        !map.is_navigable(obstacle + Vector3::x() * 1.0),
        "shadow is unknown"
    );
    assert!(
        !map.is_navigable(sensor + Vector3::new(2.0, 1.0, 0.0)),
        "beside the ray"
    );
    assert!(
        !map.is_navigable(Vector3::new(40.0, 0.0, 2.0)),
        "outside the window"
    );
}

#[test]
fn inflation_radius_is_0_45_m_from_occupied_voxel_centres() {
    let mut map = default_map();
    let sensor = Vector3::new(0.1, 0.1, 2.1); // a voxel centre
    let c = Vector3::new(3.1, 0.1, 2.1); // the endpoint voxel's centre
    map.insert_scan(&[(c - sensor).map(|c| c as f32)], &pose(sensor, 0.0), 0)
        .expect("scan");
    let centres = occupied_centres(&map);
    assert_eq!(centres.len(), 1);
    assert!((centres[0] - c).norm() < 1e-9);

    for dir in [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::z()] {
        assert!(
            map.is_inflated_occupied(c + dir * 0.40),
            "0.40 m along {dir}"
        );
        assert!(
            !map.is_inflated_occupied(c + dir * 0.60),
            "0.60 m along {dir}"
        );
    }
    assert!(map.is_inflated_occupied(c + Vector3::repeat(1.0).normalize() * 0.44));
    assert!(map.is_inflated_occupied(c));
    // On the ray: 0.4 m short of the obstacle is free but not navigable,
    // 0.6 m short is navigable.
    assert_eq!(map.state(c - Vector3::x() * 0.4), VoxelState::Free);
    assert!(!map.is_navigable(c - Vector3::x() * 0.4));
    assert!(map.is_navigable(c - Vector3::x() * 0.6));

    // Dense check of the guarantee: within 0.45 m always inflated; beyond
    // 0.45 m + a voxel diagonal never.
    let diag = 0.2 * 3f64.sqrt();
    let mut inside = 0;
    for i in -9..=9 {
        for j in -9..=9 {
            for k in -9..=9 {
                let p = c + Vector3::new(f64::from(i), f64::from(j), f64::from(k)) * 0.0731;
                let d = (p - c).norm();
                if d <= R_INFLATE {
                    inside += 1;
                    assert!(map.is_inflated_occupied(p), "{d} m");
                } else if d > R_INFLATE + diag {
                    assert!(!map.is_inflated_occupied(p), "{d} m");
                }
            }
        }
    }
    assert!(inside > 500);
}

#[test]
fn slice_shows_a_layer_in_world_order() {
    let mut map = default_map();
    let sensor = Vector3::new(0.1, 0.1, 2.1);
    map.insert_scan(&[Vector3::<f32>::new(3.0, 0.0, 0.0)], &pose(sensor, 0.0), 0)
        .expect("scan");
    let slice = map.slice_z(2.1).expect("inside");
    assert_eq!((slice.nx, slice.ny), (150, 150));
    assert_eq!(slice.z_voxel, 10);
    let (ix, iy) = (15 + 75, 75); // x = 3.1 m, y = 0.1 m
    let cell = slice.cell(ix, iy).expect("in slice");
    assert_eq!(cell.state, VoxelState::Occupied);
    assert!(cell.inflated);
    assert!((slice.cell_center_m(ix, iy) - Vector2::new(3.1, 0.1)).norm() < 1e-9);
    assert_eq!(slice.cell(75, 75).map(|c| c.state), Some(VoxelState::Free));
    assert!(slice.cell(150, 0).is_none());
    assert!(map.slice_z(9.0).is_none());
}

// ----- distance --------------------------------------------------------------

fn filled_small_map(seed: u64) -> OccupancyMap {
    let mut map = small_map();
    for i in 0..4u64 {
        let sensor = Vector3::new(0.7 * i as f64 - 1.0, -0.5, 0.1);
        map.insert_scan(
            &scattered_scan(seed + i, 80, 3.0),
            &pose(sensor, 0.2),
            i as i64,
        )
        .expect("monotonic");
    }
    map
}

#[test]
fn distance_matches_brute_force() {
    let map = filled_small_map(11);
    let centres = occupied_centres(&map);
    assert!(!centres.is_empty());
    let (lo, hi) = map.window_bounds_m();
    let cap = 1.5;
    let mut n_capped = 0;
    for i in 0..400 {
        let t = Vector3::new(
            (f64::from(i) * 0.618_034).fract(),
            (f64::from(i) * 0.754_877).fract(),
            (f64::from(i) * 0.569_840).fract(),
        );
        // Also probe a margin outside the window.
        let p = lo - Vector3::repeat(0.5) + (hi - lo + Vector3::repeat(1.0)).component_mul(&t);
        let brute = centres.iter().map(|c| (p - *c).norm()).fold(cap, f64::min);
        let got = map.distance_to_obstacle(p, cap);
        assert!(
            (got - brute).abs() < 1e-9,
            "at {p}: got {got}, brute force {brute}"
        );
        n_capped += usize::from(brute == cap);
        if got <= R_INFLATE && map.contains(p) {
            assert!(
                map.is_inflated_occupied(p),
                "distance {got} but not inflated"
            );
        }
        match map.nearest_obstacle(p, cap) {
            Some((c, d)) => {
                assert!((d - got).abs() < 1e-9 && ((p - c).norm() - d).abs() < 1e-9);
                assert!(map.is_occupied(c));
            }
            None => assert_eq!(got, cap),
        }
    }
    assert!(n_capped < 400, "some queries must see an obstacle");
}

#[test]
fn distance_to_non_free_counts_unknown_and_outside() {
    let map = filled_small_map(5);
    let cap = 1.0;
    let margin = (cap / map.voxel_size_m()) as i32 + 1;
    let mut candidates = Vec::new();
    map.window.expanded(margin).for_each(|w| {
        if map.voxel_state(w) != VoxelState::Free {
            candidates.push(map.voxel_center(w));
        }
    });
    let mut checked = 0;
    for i in 0..300 {
        let p = Vector3::new(
            -2.9 + 5.8 * (f64::from(i) * 0.618_034).fract(),
            -2.9 + 5.8 * (f64::from(i) * 0.754_877).fract(),
            -1.9 + 3.8 * (f64::from(i) * 0.569_840).fract(),
        );
        let brute = candidates
            .iter()
            .map(|c| (p - *c).norm())
            .fold(cap, f64::min);
        let got = map.distance_to_non_free(p, cap);
        assert!(
            (got - brute).abs() < 1e-9,
            "at {p}: got {got}, brute force {brute}"
        );
        checked += usize::from(got > 0.0);
    }
    assert!(checked > 0);
    assert_eq!(
        map.distance_to_non_free(Vector3::new(10.0, 0.0, 0.0), cap),
        0.0
    );
}

// ----- properties ------------------------------------------------------------

#[derive(Debug, Clone)]
enum Op {
    Scan {
        sensor: Vector3<f64>,
        yaw: f64,
        seed: u64,
        n: usize,
    },
    Recenter(Vector3<f64>),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => (
            (-3.5f64..3.5, -3.5f64..3.5, -2.5f64..2.5),
            -3.2f64..3.2,
            any::<u64>(),
            1usize..120,
        )
            .prop_map(|((x, y, z), yaw, seed, n)| Op::Scan {
                sensor: Vector3::new(x, y, z),
                yaw,
                seed,
                n,
            }),
        1 => (-2.0f64..2.0, -2.0f64..2.0, -1.0f64..1.0)
            .prop_map(|(x, y, z)| Op::Recenter(Vector3::new(x, y, z))),
    ]
}

fn run_ops(ops: &[Op]) -> OccupancyMap {
    let mut map = small_map();
    for (stamp, op) in ops.iter().enumerate() {
        match op {
            Op::Scan {
                sensor,
                yaw,
                seed,
                n,
            } => {
                let scan = scattered_scan(*seed, *n, 3.0);
                map.insert_scan(&scan, &pose(*sensor, *yaw), stamp as i64)
                    .expect("monotonic stamps");
            }
            Op::Recenter(c) => {
                map.recenter(*c).expect("finite centre");
            }
        }
    }
    map
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Goal projection's safety rule: a navigable point is known free and no
    /// occupied voxel centre lies within the inflation radius of it.
    #[test]
    fn navigable_implies_free_and_clear_of_obstacles(
        ops in proptest::collection::vec(op(), 1..8),
        probes in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0), 200),
    ) {
        let map = run_ops(&ops);
        let centres = occupied_centres(&map);
        let (lo, hi) = map.window_bounds_m();
        for (u, v, w) in probes {
            let p = lo + (hi - lo).component_mul(&Vector3::new(u, v, w));
            let nearest = centres.iter().map(|c| (p - *c).norm()).fold(f64::INFINITY, f64::min);
            if map.is_navigable(p) {
                prop_assert_eq!(map.state(p), VoxelState::Free);
                prop_assert!(nearest > R_INFLATE, "navigable {} is {} m from an obstacle", p, nearest);
            }
            if nearest <= R_INFLATE {
                prop_assert!(map.is_inflated_occupied(p));
            }
        }
    }

    /// The incrementally maintained inflation counters always equal a
    /// from-scratch recomputation, through scans and recentres.
    #[test]
    fn inflation_counters_match_recomputation(ops in proptest::collection::vec(op(), 1..10)) {
        let map = run_ops(&ops);
        prop_assert_eq!(&map.inflation, &brute_inflation(&map));
        prop_assert_eq!(map.occupied_count(), map.occupied_voxels().count());
        prop_assert!(map.marks.is_clear());
    }
}

#[test]
fn tracing_threads_do_not_change_the_result() {
    let scan = synthetic::livox_like_scan(12_000, 4).expect("valid pose");
    let run = |threads: usize| {
        let mut map = OccupancyMap::new(OccupancyConfig {
            trace_threads: threads,
            ..OccupancyConfig::default()
        })
        .expect("valid");
        map.recenter(scan.world_from_lidar.translation())
            .expect("finite centre");
        let mut reports = Vec::new();
        for stamp in 0..3 {
            reports.push(
                map.insert_scan(&scan.points_in_lidar, &scan.world_from_lidar, stamp)
                    .expect("monotonic"),
            );
        }
        assert!(map.marks.is_clear() && map.extra_marks.iter().all(|m| m.is_clear()));
        (raw_window(&map), reports)
    };
    let single = run(1);
    assert!(single.1[0].became_occupied > 100);
    assert_eq!(run(2), single);
    assert_eq!(run(3), single);
    assert!(OccupancyMap::new(OccupancyConfig {
        trace_threads: 0,
        ..OccupancyConfig::default()
    })
    .is_err());
}

/// Where two maps' stored state first differs, and in how many slots.
fn state_difference(a: &OccupancyMap, b: &OccupancyMap) -> Option<String> {
    let differing: Vec<usize> = (0..a.log_odds.len())
        .filter(|&s| a.log_odds[s] != b.log_odds[s] || a.inflation[s] != b.inflation[s])
        .collect();
    let &first = differing.first()?;
    Some(format!(
        "{} slots differ; first: slot {first} (local {:?}) log-odds {} vs {}, inflation {} vs {}",
        differing.len(),
        a.ring.local_of_slot(first).as_slice(),
        a.log_odds[first],
        b.log_odds[first],
        a.inflation[first],
        b.inflation[first],
    ))
}

/// Inserts each scan (recentring on its pose first) into a map with the
/// shipped insertion and into one with the frozen pre-batching insertion
/// (`reference.rs`), and requires the same report and the same log-odds,
/// inflation counters and occupied count after every scan.
fn assert_matches_reference(config: &OccupancyConfig, scans: &[(Vec<Vector3<f32>>, Pose)]) {
    let mut shipped = OccupancyMap::new(config.clone()).expect("valid config");
    let mut frozen = OccupancyMap::new(config.clone()).expect("valid config");
    let mut updated = 0;
    for (i, (points, pose)) in scans.iter().enumerate() {
        let stamp = i as Nanos * 100_000_000;
        shipped.recenter(pose.translation()).expect("finite centre");
        frozen.recenter(pose.translation()).expect("finite centre");
        let got = shipped
            .insert_scan(points, pose, stamp)
            .expect("monotonic stamps");
        let want = reference::insert_scan(&mut frozen, points, pose, stamp);
        assert_eq!(got, want, "report of scan {i}");
        if let Some(diff) = state_difference(&shipped, &frozen) {
            panic!("scan {i}: {diff}");
        }
        assert_eq!(shipped.occupied, frozen.occupied, "occupied after scan {i}");
        assert!(shipped.marks.is_clear() && shipped.extra_marks.iter().all(|m| m.is_clear()));
        updated += got.voxels_updated;
    }
    assert!(updated > 0, "the scans must reach the map");
}

/// [`assert_matches_reference`] at every instruction-set level this CPU has.
fn assert_matches_reference_at_every_isa(
    config: &OccupancyConfig,
    scans: &[(Vec<Vector3<f32>>, Pose)],
) {
    let levels = isa::Isa::available();
    assert_eq!(levels.first(), Some(&isa::Isa::Baseline));
    for level in levels {
        isa::forced(level, || assert_matches_reference(config, scans));
    }
}

/// A scan inserted again and again, then from poses that move the window.
fn bench_sequence(scan: &synthetic::SyntheticScan) -> Vec<(Vec<Vector3<f32>>, Pose)> {
    let mut scans = vec![(scan.points_in_lidar.clone(), scan.world_from_lidar); 3];
    for (k, step) in [
        Vector3::new(0.7, 0.0, 0.0),
        Vector3::new(-0.3, 1.9, 0.4),
        Vector3::new(2.5, -2.5, 3.0),
    ]
    .into_iter()
    .enumerate()
    {
        let at = scan.world_from_lidar.translation() + step;
        let moved = Pose::from_position_yaw(at, 0.3 * k as f64).expect("finite pose");
        scans.push((scan.points_in_lidar.clone(), moved));
    }
    scans
}

/// The 20 000-point benchmark scan: a fresh map, then the same scan again
/// (steady state), then from poses that move the window, with one and two
/// tracing threads, at every instruction-set level.
#[test]
fn insertion_matches_the_frozen_reference_on_the_bench_scan() {
    let scans = bench_sequence(&synthetic::livox_like_scan(20_000, 1).expect("valid pose"));
    for threads in [1, 2] {
        let config = OccupancyConfig {
            trace_threads: threads,
            ..OccupancyConfig::default()
        };
        assert_matches_reference_at_every_isa(&config, &scans);
    }
}

/// The 65 536-point spinning benchmark scan (64 rings × 1024 columns), the
/// same sequence, one tracing thread.
#[test]
fn insertion_matches_the_frozen_reference_on_the_spinning_bench_scan() {
    let scan = synthetic::spinning_scan(64, 1024, 16.6, 1).expect("valid pose");
    assert_matches_reference_at_every_isa(&OccupancyConfig::default(), &bench_sequence(&scan));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Random scans into a small window, the sensor inside or outside it,
    /// with non-finite, too-close and out-of-range points mixed in.
    #[test]
    fn insertion_matches_the_frozen_reference_on_random_scans(
        seed in any::<u64>(),
        n in 1usize..3000,
        sensor in proptest::array::uniform3(-6.0f64..6.0),
        yaw in -3.2f64..3.2,
        reach in 0.5f32..14.0,
    ) {
        let mut points = scattered_scan(seed, n, reach);
        points.extend([
            Vector3::new(f32::NAN, 1.0, 0.0),
            Vector3::new(0.01, 0.0, 0.0),
            Vector3::new(40.0, -3.0, 1.0),
            Vector3::new(0.0, 0.0, -2.0),
        ]);
        let at = Vector3::from(sensor);
        let moved = pose(at, yaw);
        // The window stays at the origin for the first scan, so the sensor
        // may be outside it; then it follows the sensor.
        let config = small_config();
        let mut shipped = small_map();
        let mut frozen = small_map();
        let level = *isa::Isa::available().last().expect("the baseline is always available");
        let got = isa::forced(level, || shipped.insert_scan(&points, &moved, 0)).expect("first scan");
        let want = reference::insert_scan(&mut frozen, &points, &moved, 0);
        prop_assert_eq!(got, want);
        prop_assert!(state_difference(&shipped, &frozen).is_none(), "{:?}", state_difference(&shipped, &frozen));
        assert_matches_reference_at_every_isa(&config, &[(points.clone(), moved), (points, pose(at * 0.5, -yaw))]);
    }
}

use super::bspline::Kinematics;
use super::cost::{self, rho, Weights};
use super::scenes::{ScanPattern, Scene, Shape, SplitMix};
use super::solve::{limit_ratio, Solver};
use super::*;
use crate::mission::TrajectoryRequest;
use crate::occupancy::{OccupancyConfig, OccupancyMap};
use crate::time::{secs, Nanos};
use nalgebra::Vector3;
use proptest::prelude::*;

const START: Vector3<f64> = Vector3::new(0.0, 0.0, 2.0);
const T0: Nanos = 1_000_000_000;
const CYCLE: Nanos = 20_000_000;

fn map_of(scene: &Scene, viewpoints: &[Vector3<f64>]) -> OccupancyMap {
    let mut map = OccupancyMap::new(OccupancyConfig::default()).expect("default map config");
    map.recenter(START).expect("finite centre");
    let pattern = ScanPattern::default();
    for (i, v) in viewpoints.iter().enumerate() {
        // Two scans per viewpoint so that thin surfaces settle as occupied.
        for k in 0..2 {
            scene
                .insert_scan(&mut map, *v, &pattern, (2 * i + k) as Nanos)
                .expect("stamps increase");
        }
    }
    map
}

/// A planner that tolerates the static test maps' old stamps.
fn static_planner() -> Planner {
    Planner::new(PlannerConfig {
        max_map_age_s: 1e6,
        ..PlannerConfig::default()
    })
    .expect("valid config")
}

fn state_at(p: Vector3<f64>) -> VehicleState {
    VehicleState {
        position: p,
        velocity: Vector3::zeros(),
        yaw_rad: 0.0,
    }
}

#[derive(Debug, Default)]
struct Flight {
    setpoints: Vec<(Nanos, Setpoint)>,
    outcomes: Vec<PlanOutcome>,
    reached_at: Option<Nanos>,
    final_position: Vector3<f64>,
}

/// One flight of [`fly`]: from `start`, executing `request`, until the
/// vehicle rests at `goal` or `max_s` seconds have passed.
struct Trip {
    start: Vector3<f64>,
    request: TrajectoryRequest,
    goal: Vector3<f64>,
    max_s: f64,
    rescan: Option<ScanPattern>,
}

impl Trip {
    /// `request` from `start`, resting at `goal`, on the initial map.
    fn new(
        start: Vector3<f64>,
        request: TrajectoryRequest,
        goal: Vector3<f64>,
        max_s: f64,
    ) -> Self {
        Trip {
            start,
            request,
            goal,
            max_s,
            rescan: None,
        }
    }

    /// Tracking `goal` from [`START`].
    fn to(goal: Vector3<f64>, max_s: f64) -> Self {
        Trip::new(START, track(goal), goal, max_s)
    }

    /// With a scan from the current position every 100 ms.
    fn rescanning(self, pattern: ScanPattern) -> Self {
        Trip {
            rescan: Some(pattern),
            ..self
        }
    }
}

/// Flies `request` following the setpoints ideally (state = setpoint),
/// stepping at 50 Hz and sampling setpoints at 100 Hz. With `rescan`, a scan
/// from the current position is inserted at 10 Hz and reported. Every
/// setpoint is checked against the map of its moment: not inflated (after
/// leaving an inflated start), speed and acceleration within the limits.
fn fly(planner: &mut Planner, map: &mut OccupancyMap, scene: &Scene, trip: Trip) -> Flight {
    let Trip {
        start,
        request,
        goal,
        max_s,
        rescan,
    } = trip;
    let mut flight = Flight::default();
    let mut state = state_at(start);
    let c = planner.config().clone();
    let mut escaping = map.is_inflated_occupied(start);
    let steps = (max_s / 0.02) as i64;
    let t_start = planner.last_now.map_or(T0, |t| t + CYCLE);
    for k in 0..steps {
        let now = t_start + k * CYCLE;
        let mut updated = false;
        if let Some(pattern) = &rescan {
            if k % 5 == 0 {
                scene
                    .insert_scan(map, state.position, pattern, now)
                    .expect("stamps increase");
                updated = true;
            }
        }
        let out = planner
            .step(now, &state, &request, map, updated)
            .expect("valid input");
        flight.outcomes.push(out);
        for sub in 1..=2 {
            let t = now + sub * CYCLE / 2;
            let sp = planner.setpoint(t).expect("a trajectory is active");
            let inflated = map.is_inflated_occupied(sp.position);
            if !inflated {
                escaping = false;
            }
            if rescan.is_none() {
                assert!(
                    escaping || !inflated,
                    "setpoint in inflated space at t = {:.2} s: {sp:?}\n{out:?}",
                    to_secs(t - t_start)
                );
            } else {
                // With live scans an obstacle can appear inside the braking
                // distance: hold the paper's failure threshold instead
                // (clearance to the true surfaces ≥ 0.3 m).
                assert!(
                    clear_of(scene, sp.position, 0.3),
                    "clearance < 0.3 m: {sp:?}\n{out:?}"
                );
            }
            assert!(!scene.is_solid(sp.position), "inside a solid: {sp:?}");
            let tol = 1.0 + c.limit_tolerance + 1e-6;
            assert!(
                sp.velocity.norm() <= c.max_velocity_m_s * tol,
                "speed {} at {:.2} s",
                sp.velocity.norm(),
                to_secs(t - t_start)
            );
            assert!(
                sp.acceleration.norm() <= c.max_acceleration_m_s2 * tol,
                "acceleration {} at {:.2} s: {out:?}",
                sp.acceleration.norm(),
                to_secs(t - t_start)
            );
            assert!(sp.yaw_rate.abs() <= c.max_yaw_rate_rad_s + 1e-9);
            flight.setpoints.push((t, sp));
            state = VehicleState {
                position: sp.position,
                velocity: sp.velocity,
                yaw_rad: sp.yaw_rad,
            };
        }
        if flight.reached_at.is_none()
            && (state.position - goal).norm() < 0.05
            && state.velocity.norm() < 0.05
        {
            flight.reached_at = Some(now);
            break;
        }
    }
    flight.final_position = state.position;
    flight
}

/// No solid within `r` of `p` (sampled on 26 directions and the centre).
fn clear_of(scene: &Scene, p: Vector3<f64>, r: f64) -> bool {
    (-1..=1).all(|x| {
        (-1..=1).all(|y| {
            (-1..=1).all(|z| {
                let d = Vector3::new(f64::from(x), f64::from(y), f64::from(z))
                    .try_normalize(0.0)
                    .unwrap_or_default();
                !scene.shapes.iter().any(|s| s.contains(p + d * r))
            })
        })
    })
}

fn track(goal: Vector3<f64>) -> TrajectoryRequest {
    TrajectoryRequest::Track { goal }
}

fn assert_reached(flight: &Flight, goal: Vector3<f64>) {
    assert!(
        flight.reached_at.is_some(),
        "did not reach {goal}: ended at {} after {} steps; last outcomes {:?}",
        flight.final_position,
        flight.outcomes.len(),
        flight
            .outcomes
            .iter()
            .filter(|o| o.action != PlanAction::Kept)
            .rev()
            .take(4)
            .collect::<Vec<_>>()
    );
}

fn failures(flight: &Flight) -> usize {
    flight
        .outcomes
        .iter()
        .filter(|o| !matches!(o.action, PlanAction::Kept | PlanAction::Replanned))
        .count()
}

// ----- cost terms -----------------------------------------------------------

#[test]
fn rho_is_cubic_only_for_positive_arguments() {
    assert_eq!(rho(-1.0), 0.0);
    assert_eq!(rho(0.0), 0.0);
    assert!((rho(0.3) - 0.027).abs() < 1e-15);
    assert!((rho(2.0) - 8.0).abs() < 1e-15);
}

#[test]
fn smoothness_on_hand_computed_points() {
    let x = |v: f64| Vector3::new(v, 0.0, 0.0);
    // One unit third difference: J_s = 1, gradient 2·(−1, 3, −3, 1).
    let q = [x(0.0), x(0.0), x(0.0), x(1.0)];
    let mut g = [Vector3::zeros(); 4];
    assert!((cost::smoothness(&q, &mut g) - 1.0).abs() < 1e-12);
    let expected = [-2.0, 6.0, -6.0, 2.0];
    for (gi, e) in g.iter().zip(expected) {
        assert!(
            (gi.x - e).abs() < 1e-12 && gi.y == 0.0 && gi.z == 0.0,
            "{g:?}"
        );
    }
    // Quadratic control points have zero third differences...
    let quad: Vec<Vector3<f64>> = (0..8).map(|i| x(f64::from(i * i))).collect();
    let mut g = vec![Vector3::zeros(); 8];
    assert_eq!(cost::smoothness(&quad, &mut g), 0.0);
    // ...cubic ones a constant 6 per difference: 5 differences × 36.
    let cubic: Vec<Vector3<f64>> = (0..8)
        .map(|i| Vector3::new(0.0, f64::from(i * i * i), 0.0))
        .collect();
    assert!((cost::smoothness(&cubic, &mut g) - 5.0 * 36.0).abs() < 1e-9);
}

#[test]
fn collision_on_hand_computed_points() {
    // A plane obstacle: d(p) = p.x, ∇d = +x.
    let q = [
        Vector3::new(0.2, 0.0, 0.0),  // z = 0.3 → 0.027
        Vector3::new(0.5, 0.0, 0.0),  // z = 0   → 0
        Vector3::new(0.8, 0.0, 0.0),  // z < 0   → 0
        Vector3::new(-0.1, 0.0, 0.0), // z = 0.6 → 0.216
    ];
    let plane = |p: Vector3<f64>| (p.x, Vector3::x());
    let mut g = [Vector3::zeros(); 4];
    let j = cost::collision(&q, 0..4, 0.5, plane, &mut g);
    assert!((j - 0.243).abs() < 1e-12, "{j}");
    assert!((g[0] - Vector3::new(-3.0 * 0.09, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(g[1], Vector3::zeros());
    assert_eq!(g[2], Vector3::zeros());
    assert!((g[3] - Vector3::new(-3.0 * 0.36, 0.0, 0.0)).norm() < 1e-12);
    // Only the free range counts.
    let mut g = [Vector3::zeros(); 4];
    let j = cost::collision(&q, 1..3, 0.5, plane, &mut g);
    assert_eq!(j, 0.0);
}

#[test]
fn feasibility_on_hand_computed_points() {
    let x = |v: f64| Vector3::new(v, 0.0, 0.0);
    let mut g = [Vector3::zeros(); 3];
    // v = (2, 2) with v_max = 1: 2 × (4 − 1)²; a = 0.
    let j = cost::feasibility(&[x(0.0), x(2.0), x(4.0)], 1.0, 1.0, 1.0, &mut g);
    assert!((j - 18.0).abs() < 1e-12, "{j}");
    // v = (0, 3), a = 3 with limits 1: (9 − 1)² + (9 − 1)².
    let mut g = [Vector3::zeros(); 3];
    let j = cost::feasibility(&[x(0.0), x(0.0), x(3.0)], 1.0, 1.0, 1.0, &mut g);
    assert!((j - 128.0).abs() < 1e-12, "{j}");
    // Within the limits: nothing; dt scales v by 1/dt and a by 1/dt².
    let mut g = [Vector3::zeros(); 3];
    let j = cost::feasibility(&[x(0.0), x(0.3), x(0.6)], 0.1, 4.0, 3.0, &mut g);
    assert_eq!(j, 0.0);
    let j = cost::feasibility(&[x(0.0), x(0.5), x(1.0)], 0.1, 4.0, 3.0, &mut g);
    assert!((j - (25.0f64 - 16.0).powi(2) * 2.0).abs() < 1e-9, "{j}");
}

fn gradient_check_map() -> OccupancyMap {
    let scene = Scene {
        shapes: vec![
            Shape::Cylinder {
                x: 3.0,
                y: 0.3,
                radius: 0.3,
                height: 9.0,
            },
            Shape::Box {
                min: Vector3::new(5.0, -2.0, 0.0),
                max: Vector3::new(5.4, -0.6, 9.0),
            },
        ],
    };
    map_of(&scene, &[START])
}

#[test]
fn total_gradient_matches_finite_differences() {
    let map = gradient_check_map();
    let mut field = field::ClearanceField::default();
    field.sync(&map);
    let inflation = map.config().inflation_radius_m;
    let w = Weights {
        smoothness: 1.0,
        collision: 10.0,
        feasibility: 1.0,
        safe_distance_m: 0.5,
        max_velocity_m_s: 4.0,
        max_acceleration_m_s2: 3.0,
    };
    let cap = inflation + w.safe_distance_m;
    // A wavy line past the obstacles, fast enough to exceed the limits.
    let q: Vec<Vector3<f64>> = (0..14)
        .map(|i| {
            let s = f64::from(i) * 0.55;
            Vector3::new(s, 0.4 * (s * 1.3).sin() - 0.5, 2.0 + 0.1 * (s * 2.1).cos())
        })
        .collect();
    let free = 3..11;
    let dt = 0.12;
    let mut grad = vec![Vector3::zeros(); q.len()];
    let (j, terms) = cost::total(
        &q,
        free.clone(),
        dt,
        &w,
        |p| field.clearance(&map, p, inflation, cap),
        &mut grad,
    );
    assert!(
        terms.collision > 0.0,
        "test points must be near obstacles: {terms:?}"
    );
    assert!(
        terms.feasibility > 0.0 && terms.smoothness > 0.0,
        "{terms:?}"
    );
    let h = 1e-6;
    let mut scratch = vec![Vector3::zeros(); q.len()];
    for i in free {
        for axis in 0..3 {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[i][axis] += h;
            qm[i][axis] -= h;
            let (jp, _) = cost::total(
                &qp,
                3..11,
                dt,
                &w,
                |p| field.clearance(&map, p, inflation, cap),
                &mut scratch,
            );
            let (jm, _) = cost::total(
                &qm,
                3..11,
                dt,
                &w,
                |p| field.clearance(&map, p, inflation, cap),
                &mut scratch,
            );
            let fd = (jp - jm) / (2.0 * h);
            let an = grad[i][axis];
            assert!(
                (fd - an).abs() <= 1e-4 * (1.0 + an.abs()),
                "point {i} axis {axis}: analytic {an}, numeric {fd} (J = {j})"
            );
        }
    }
}

#[test]
fn field_distance_matches_the_map_query() {
    let map = gradient_check_map();
    let mut field = field::ClearanceField::default();
    field.sync(&map);
    let mut rng = SplitMix(5);
    let mut near = 0;
    for _ in 0..3000 {
        let p = Vector3::new(
            rng.range(1.0, 7.0),
            rng.range(-3.0, 2.0),
            rng.range(0.0, 4.0),
        );
        let cap = 1.2;
        let expected = map.distance_to_obstacle(p, cap);
        let got = field.nearest(&map, p, cap).map_or(cap, |(_, d)| d);
        assert!(
            (expected - got).abs() < 1e-9,
            "{p}: map {expected}, field {got}"
        );
        near += usize::from(got < cap);
    }
    assert!(near > 300, "too few points near obstacles: {near}");
    // A map update (new stamp) drops the cached bins.
    let mut map = map;
    let before = field.nearest(&map, Vector3::new(8.0, 0.0, 2.0), 1.0);
    assert!(before.is_none());
    let wall = Scene {
        shapes: vec![Shape::Box {
            min: Vector3::new(8.4, -2.0, 0.0),
            max: Vector3::new(8.8, 2.0, 9.0),
        }],
    };
    for k in 0..2 {
        wall.insert_scan(&mut map, START, &ScanPattern::default(), 100 + k)
            .expect("stamps increase");
    }
    field.sync(&map);
    let after = field.nearest(&map, Vector3::new(8.0, 0.0, 2.0), 1.0);
    assert!(after.is_some_and(|(_, d)| d < 0.6), "{after:?}");
}

// ----- segment checks -------------------------------------------------------

fn voxel_xy(p: Vector3<f64>, voxel_m: f64) -> (i64, i64) {
    (
        (p.x / voxel_m).floor() as i64,
        (p.y / voxel_m).floor() as i64,
    )
}

#[test]
fn the_voxel_walk_visits_a_corner_that_half_voxel_samples_step_over() {
    // The chord crosses y = 0.2 at x = 0.19 and x = 0.2 at y = 0.21: it
    // clips the corner of voxel (0, 1) over 14 mm.
    let (a, b, voxel) = (
        Vector3::new(0.1, 0.11, 0.1),
        Vector3::new(0.3, 0.31, 0.1),
        0.2,
    );
    let sampled: Vec<(i64, i64)> = (0..=3)
        .map(|k| voxel_xy(a + (b - a) * (f64::from(k) / 3.0), voxel))
        .collect();
    assert!(!sampled.contains(&(0, 1)), "{sampled:?}");
    let walked: Vec<(i64, i64)> = guide::voxel_walk(a, b, voxel)
        .iter()
        .map(|(_, p)| voxel_xy(*p, voxel))
        .collect();
    assert_eq!(walked, [(0, 0), (0, 0), (0, 1), (1, 1), (1, 1)]);
}

#[test]
fn the_voxel_walk_steps_one_face_at_a_time_with_rising_fractions() {
    let mut rng = SplitMix(11);
    for _ in 0..200 {
        let mut point = || {
            Vector3::new(
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
                rng.range(0.0, 2.0),
            )
        };
        let (a, b) = (point(), point());
        let walk = guide::voxel_walk(a, b, 0.2);
        assert_eq!(walk.first().map(|w| w.1), Some(a));
        assert_eq!(walk.last().map(|w| w.1), Some(b));
        for pair in walk.windows(2) {
            assert!(pair[0].0 <= pair[1].0, "{pair:?}");
            let (u, v) = ((pair[0].1 / 0.2).floor(), (pair[1].1 / 0.2).floor());
            let steps = (u - v).abs().sum();
            assert!(steps <= 1.0, "{a} -> {b}: {u} to {v} skips a voxel");
        }
    }
}

// ----- solver ---------------------------------------------------------------

#[test]
fn time_reallocation_brings_the_limits_back() {
    let map = map_of(&Scene::default(), &[START]);
    let config = PlannerConfig::default();
    let start = Kinematics {
        position: START,
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
    };
    // 1.2 m per 0.15 s knot = 8 m/s: twice v_max.
    let dt = 0.15;
    let goal = START + Vector3::new(14.4, 0.0, 0.0);
    let mut q: Vec<Vector3<f64>> = (0..15)
        .map(|i| START + Vector3::new(1.2 * f64::from(i), 0.0, 0.0))
        .collect();
    q[..3].copy_from_slice(&bspline::start_control_points(&start, dt));
    let n = q.len();
    for p in &mut q[n - 3..] {
        *p = goal;
    }
    let mut solver = Solver::default();
    let (spline, report) = solver
        .solve(&map, &config, &start, q, dt, InitialGuess::Cold, None)
        .expect("feasible after re-allocation");
    assert!(report.reallocations >= 1, "{report:?}");
    assert!(spline.knot_span_s() > dt);
    let (ratio, _, _) = limit_ratio(&spline, &config);
    assert!(ratio <= 1.0 + config.limit_tolerance, "{ratio} {report:?}");
    // Still starts at rest at the start and ends at rest at the goal.
    let s0 = spline.evaluate(0.0);
    assert!((s0.position - START).norm() < 1e-9 && s0.velocity.norm() < 1e-9);
    let e = spline.evaluate(spline.duration_s());
    assert!((e.position - goal).norm() < 1e-9 && e.velocity.norm() < 1e-9);
}

// ----- flights on synthetic maps --------------------------------------------

#[test]
fn wall_with_a_gap() {
    let scene = Scene::wall_with_gap();
    let mut map = map_of(&scene, &[START, Vector3::new(8.0, 0.0, 2.0)]);
    let goal = Vector3::new(8.0, 0.0, 2.0);
    let mut planner = static_planner();
    let flight = fly(&mut planner, &mut map, &scene, Trip::to(goal, 20.0));
    assert_reached(&flight, goal);
    // It went through the gap (y ∈ [0.8, 3.2] at x = 4.2).
    let crossing = flight
        .setpoints
        .iter()
        .find(|(_, s)| s.position.x > 4.2)
        .expect("crossed the wall");
    assert!(
        crossing.1.position.y > 0.8 && crossing.1.position.y < 3.2,
        "{crossing:?}"
    );
    assert_eq!(failures(&flight), 0);
}

#[test]
fn pillar_forest() {
    for seed in [1, 2, 3] {
        let scene = Scene::pillar_forest(seed);
        let views = [
            START,
            Vector3::new(6.0, 0.0, 2.0),
            Vector3::new(13.0, 0.0, 2.0),
        ];
        let mut map = map_of(&scene, &views);
        let goal = Vector3::new(13.0, 0.0, 2.0);
        if !map.is_navigable(goal) {
            continue;
        }
        let mut planner = static_planner();
        let flight = fly(&mut planner, &mut map, &scene, Trip::to(goal, 25.0));
        assert_reached(&flight, goal);
    }
}

#[test]
fn narrow_corridor() {
    let scene = Scene::narrow_corridor();
    let views = [
        START,
        Vector3::new(5.0, 0.0, 2.0),
        Vector3::new(11.0, 3.0, 2.0),
    ];
    let mut map = map_of(&scene, &views);
    let goal = Vector3::new(11.0, 3.0, 2.0);
    let mut planner = static_planner();
    let flight = fly(&mut planner, &mut map, &scene, Trip::to(goal, 25.0));
    assert_reached(&flight, goal);
    // Through the corridor: |y| < 1 while inside it.
    for (_, s) in &flight.setpoints {
        if s.position.x > 2.4 && s.position.x < 8.0 {
            assert!(s.position.y.abs() < 1.0, "{s:?}");
        }
    }
}

#[test]
fn goal_behind_an_obstacle_with_live_scans() {
    let scene = Scene::goal_behind_obstacle();
    let pattern = ScanPattern {
        step_deg: 2.0,
        ..ScanPattern::default()
    };
    let mut map = OccupancyMap::new(OccupancyConfig::default()).expect("valid");
    map.recenter(START).expect("finite");
    scene
        .insert_scan(&mut map, START, &pattern, 0)
        .expect("first scan");
    let goal = Vector3::new(9.0, 0.0, 2.0);
    assert_ne!(map.state(goal), VoxelState::Free, "the goal starts hidden");
    let mut planner = Planner::new(PlannerConfig::default()).expect("valid");
    let flight = fly(
        &mut planner,
        &mut map,
        &scene,
        Trip::to(goal, 30.0).rescanning(pattern),
    );
    assert_reached(&flight, goal);
    let first = flight.outcomes[0].goal.expect("goal resolved");
    assert!(matches!(first.status, GoalStatus::Unknown), "{first:?}");
}

#[test]
fn replans_when_an_obstacle_appears_ahead() {
    for report_update in [true, false] {
        let open = Scene::default();
        let mut map = map_of(&open, &[START]);
        let goal = Vector3::new(12.0, 0.0, 2.0);
        let mut planner = static_planner();
        let mut state = state_at(START);
        let mut now = T0;
        // Fly for 1 s in open space.
        for _ in 0..50 {
            planner
                .step(now, &state, &track(goal), &map, false)
                .expect("valid");
            now += CYCLE;
            let sp = planner.setpoint(now).expect("active");
            state = VehicleState {
                position: sp.position,
                velocity: sp.velocity,
                yaw_rad: sp.yaw_rad,
            };
        }
        let old = planner.active().expect("active").clone();
        // A block appears across the path 3 m ahead.
        let x0 = state.position.x + 3.0;
        let block = Scene {
            shapes: vec![Shape::Box {
                min: Vector3::new(x0, -1.5, 0.0),
                max: Vector3::new(x0 + 0.6, 1.5, 9.0),
            }],
        };
        for k in 0..2 {
            block
                .insert_scan(&mut map, state.position, &ScanPattern::default(), 10 + k)
                .expect("stamps increase");
        }
        let blocked = (0..200).any(|k| {
            let t = now + k * 20_000_000;
            map.is_inflated_occupied(old.sample(t).position)
        });
        assert!(blocked, "the old trajectory must cross the new block");
        let out = planner
            .step(now, &state, &track(goal), &map, report_update)
            .expect("valid");
        assert_eq!(out.action, PlanAction::Replanned, "{out:?}");
        if report_update {
            assert_eq!(out.trigger, Some(ReplanTrigger::MapUpdated));
        } else {
            assert!(
                matches!(out.trigger, Some(ReplanTrigger::ClearanceViolation { .. })),
                "{out:?}"
            );
        }
        let new = planner.active().expect("active");
        let end = new.end();
        let mut t = now;
        while t <= end {
            assert!(
                !map.is_inflated_occupied(new.sample(t).position),
                "new trajectory collides at {t}"
            );
            t += 10_000_000;
        }
        // And it goes on to the goal around the block.
        let flight = fly(
            &mut planner,
            &mut map,
            &block,
            Trip::new(state.position, track(goal), goal, 20.0),
        );
        assert_reached(&flight, goal);
    }
}

#[test]
fn goal_inside_an_obstacle_moves_to_the_nearest_free_point() {
    let scene = Scene::goal_behind_obstacle();
    // Seen from all four sides, so its inside is sealed by observed faces.
    let views = [
        START,
        Vector3::new(9.0, 0.0, 2.0),
        Vector3::new(5.0, 6.0, 2.0),
        Vector3::new(5.0, -6.0, 2.0),
    ];
    let map = map_of(&scene, &views);
    let goal = Vector3::new(4.1, 0.0, 2.0); // just inside the block's front face
    let mut planner = static_planner();
    let out = planner
        .step(T0, &state_at(START), &track(goal), &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Replanned, "{out:?}");
    let g = out.goal.expect("resolved");
    assert_eq!(g.status, GoalStatus::InObstacle);
    let GoalAdjustment::MovedOutOfObstacle { moved_m } = g.adjustment else {
        panic!("{g:?}");
    };
    assert!(moved_m > 0.3 && moved_m <= 1.5, "{g:?}");
    assert!(map.is_navigable(g.planned));
    assert!(g.planned.x < 4.0, "moved to the approach side: {g:?}");
    let end = planner.active().expect("active").end_position();
    assert!((end - g.planned).norm() < 1e-9);

    // Deep inside (no navigable point within 1.5 m): stop short on the way.
    let deep = Vector3::new(5.0, 0.0, 2.0);
    let mut planner = static_planner();
    let out = planner
        .step(T0, &state_at(START), &track(deep), &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Replanned, "{out:?}");
    let g = out.goal.expect("resolved");
    // The block's inside was never seen: unknown, unreachable through its shell.
    assert_eq!(g.status, GoalStatus::Unknown);
    assert!(
        matches!(g.adjustment, GoalAdjustment::StoppedShort { .. }),
        "{g:?}"
    );
    assert!(map.is_navigable(g.planned) && g.planned.x < 4.0, "{g:?}");
    let end = planner.active().expect("active").end_position();
    assert!(map.is_navigable(end), "{end}");
}

#[test]
fn goal_in_unknown_space_stops_at_the_last_known_free_point() {
    // No max-range returns: open space beyond the walls stays unknown.
    let scene = Scene {
        shapes: vec![Shape::Box {
            min: Vector3::new(-10.0, -10.0, 0.0),
            max: Vector3::new(10.0, 10.0, 0.2),
        }],
    };
    let pattern = ScanPattern {
        max_range_returns: false,
        ..ScanPattern::default()
    };
    let mut map = OccupancyMap::new(OccupancyConfig::default()).expect("valid");
    map.recenter(START).expect("finite");
    scene
        .insert_scan(&mut map, START, &pattern, 0)
        .expect("scan");
    // Upward rays see nothing: above ~4.5 m nothing is known.
    let goal = Vector3::new(1.0, 0.0, 6.5);
    assert_eq!(map.state(goal), VoxelState::Unknown);
    let mut planner = static_planner();
    let out = planner
        .step(T0, &state_at(START), &track(goal), &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Replanned, "{out:?}");
    let g = out.goal.expect("resolved");
    assert_eq!(g.status, GoalStatus::Unknown);
    assert!(
        matches!(g.adjustment, GoalAdjustment::StoppedShort { .. }),
        "{g:?}"
    );
    let traj = planner.active().expect("active");
    assert!(!traj.reaches_goal());
    assert!(
        map.is_navigable(traj.end_position()),
        "rests in known free space"
    );
}

#[test]
fn bad_input_is_refused_and_keeps_the_trajectory() {
    let map = map_of(&Scene::default(), &[START]);
    let mut planner = static_planner();
    let goal = Vector3::new(5.0, 0.0, 2.0);
    planner
        .step(T0, &state_at(START), &track(goal), &map, false)
        .expect("valid");
    let before = planner.active().expect("active").clone();
    let nan_state = VehicleState {
        position: Vector3::new(f64::NAN, 0.0, 2.0),
        ..state_at(START)
    };
    assert_eq!(
        planner.step(T0 + CYCLE, &nan_state, &track(goal), &map, true),
        Err(PlanError::NonFiniteState)
    );
    assert_eq!(
        planner.step(
            T0 + CYCLE,
            &state_at(START),
            &track(Vector3::repeat(f64::INFINITY)),
            &map,
            true
        ),
        Err(PlanError::NonFiniteGoal)
    );
    assert_eq!(
        planner.step(
            T0 + CYCLE,
            &state_at(START),
            &TrajectoryRequest::TakeOff {
                altitude_m: f64::NAN
            },
            &map,
            true
        ),
        Err(PlanError::NonFiniteGoal)
    );
    assert_eq!(
        planner.step(T0 - 1, &state_at(START), &track(goal), &map, true),
        Err(PlanError::TimeWentBackwards {
            now: T0 - 1,
            last: T0
        })
    );
    assert_eq!(planner.active(), Some(&before));
    // A goal 1e9 m away, or a take-off to 1e6 m: refused, not flown at.
    let far = planner.step(
        T0 + CYCLE,
        &state_at(START),
        &track(Vector3::new(1e9, 0.0, 2.0)),
        &map,
        true,
    );
    assert!(matches!(far, Err(PlanError::GoalTooFar { distance_m }) if distance_m > 1e8));
    let high = planner.step(
        T0 + CYCLE,
        &state_at(START),
        &TrajectoryRequest::TakeOff { altitude_m: 1e6 },
        &map,
        true,
    );
    assert!(matches!(high, Err(PlanError::GoalTooFar { .. })));
    // Just inside the bound is accepted as input.
    let edge = Vector3::new(START.x + MAX_GOAL_DISTANCE_M - 1.0, START.y, START.z);
    assert!(planner
        .step(T0 + CYCLE, &state_at(START), &track(edge), &map, true)
        .is_ok());
    assert_eq!(planner.counters().rejected_inputs, 6);
}

#[test]
fn no_collision_free_plan_brakes_to_hover() {
    // The UAV is boxed in a 1.2 m room: all of it is inflated, nowhere to go.
    let wall = |min: Vector3<f64>, max: Vector3<f64>| Shape::Box { min, max };
    let (i, o) = (0.6, 0.9);
    let room = Scene {
        shapes: vec![
            wall(Vector3::new(-o, -o, 0.0), Vector3::new(o, -i, TALL)),
            wall(Vector3::new(-o, i, 0.0), Vector3::new(o, o, TALL)),
            wall(Vector3::new(-o, -o, 0.0), Vector3::new(-i, o, TALL)),
            wall(Vector3::new(i, -o, 0.0), Vector3::new(o, o, TALL)),
            wall(Vector3::new(-o, -o, 2.6), Vector3::new(o, o, 2.9)),
        ],
    };
    let map = map_of(&room, &[START]);
    let mut planner = static_planner();
    let moving = VehicleState {
        position: START,
        velocity: Vector3::new(0.6, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let goal = Vector3::new(8.0, 0.0, 2.0);
    let out = planner
        .step(T0, &moving, &track(goal), &map, false)
        .expect("valid");
    assert!(matches!(out.action, PlanAction::SafeStop(_)), "{out:?}");
    let traj = planner.active().expect("braking");
    assert_eq!(traj.kind(), TrajectoryKind::SafeStop);
    let a_max = planner.config().max_acceleration_m_s2;
    let mut t = T0;
    while t <= traj.end() + secs(0.5) {
        let sp = traj.sample(t);
        assert!(sp.acceleration.norm() <= a_max * 1.05, "{sp:?}");
        assert!(sp.velocity.x >= -1e-9, "never reverses: {sp:?}");
        t += 10_000_000;
    }
    let end = traj.sample(traj.end());
    assert!(end.velocity.norm() < 1e-9);
    // One knot coasting (0.6 m/s × 0.15 s) + v²/(2 a_max) = 0.15 m.
    assert!((end.position.x - 0.15).abs() < 0.01, "{end:?}");
    // It keeps retrying, and keeps hovering.
    let out = planner
        .step(
            T0 + secs(0.2),
            &state_at(end.position),
            &track(goal),
            &map,
            false,
        )
        .expect("valid");
    assert_eq!(out.trigger, Some(ReplanTrigger::Retry));
    assert!(matches!(out.action, PlanAction::SafeStop(_)), "{out:?}");
}

const TALL: f64 = super::scenes::TALL_M;

#[test]
fn stale_map_brakes() {
    let map = map_of(&Scene::default(), &[START]); // stamps 0 and 1 ns
    let mut planner = Planner::new(PlannerConfig::default()).expect("valid");
    let goal = Vector3::new(5.0, 0.0, 2.0);
    let out = planner
        .step(secs(0.1), &state_at(START), &track(goal), &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Replanned);
    // 1 s later without a scan: the next step notices and brakes.
    let later = secs(1.2);
    let sp = planner.setpoint(later).expect("active");
    let s = VehicleState {
        position: sp.position,
        velocity: sp.velocity,
        yaw_rad: sp.yaw_rad,
    };
    let out = planner
        .step(later, &s, &track(goal), &map, false)
        .expect("valid");
    assert_eq!(out.trigger, Some(ReplanTrigger::MapStale));
    assert!(
        matches!(
            out.action,
            PlanAction::SafeStop(PlanFailure::MapStale { .. })
        ),
        "{out:?}"
    );
    assert_eq!(
        planner.active().map(Trajectory::kind),
        Some(TrajectoryKind::SafeStop)
    );
}

#[test]
fn hover_take_off_land_and_return_home_requests() {
    let scene = Scene::default();
    let ground = Vector3::new(0.0, 0.0, 0.1);
    let views = [
        START,
        Vector3::new(0.0, 0.0, 0.5),
        Vector3::new(0.0, 0.0, 3.0),
        Vector3::new(3.0, 1.0, 3.0),
    ];
    let mut map = map_of(&scene, &views);
    assert!(
        map.is_inflated_occupied(ground),
        "the ground inflates the start"
    );
    let mut planner = static_planner();
    // Take-off: straight up to 2.5 m from inside the ground's inflation.
    let climb = Vector3::new(0.0, 0.0, 2.5);
    let f = fly(
        &mut planner,
        &mut map,
        &scene,
        Trip::new(
            ground,
            TrajectoryRequest::TakeOff { altitude_m: 2.5 },
            climb,
            15.0,
        ),
    );
    assert_reached(&f, climb);
    let vz_max = f
        .setpoints
        .iter()
        .map(|(_, s)| s.velocity.z)
        .fold(0.0, f64::max);
    assert!(
        vz_max <= planner.config().vertical_speed_m_s * 1.05,
        "{vz_max}"
    );
    assert!(f
        .setpoints
        .iter()
        .all(|(_, s)| s.position.xy().norm() < 0.05));
    // Hover somewhere else, then return home (home at the ground: flies at
    // home.z + 2.5 m), then land.
    let at = Vector3::new(3.0, 1.0, 3.0);
    let f = fly(
        &mut planner,
        &mut map,
        &scene,
        Trip::new(climb, TrajectoryRequest::Hover { at }, at, 10.0),
    );
    assert_reached(&f, at);
    let home = Vector3::new(0.0, 0.0, 0.0);
    let rth = Vector3::new(0.0, 0.0, 3.0); // max(3.0, 0 + 2.5)
    let f = fly(
        &mut planner,
        &mut map,
        &scene,
        Trip::new(at, TrajectoryRequest::ReturnHome { home }, rth, 10.0),
    );
    assert_reached(&f, rth);
    let touchdown = Vector3::new(0.0, 0.0, 0.0);
    let mut state = state_at(rth);
    let mut now = T0 + secs(100.0);
    let out = planner
        .step(now, &state, &TrajectoryRequest::Land, &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Replanned);
    for _ in 0..500 {
        now += CYCLE;
        let out = planner
            .step(now, &state, &TrajectoryRequest::Land, &map, true)
            .expect("valid");
        assert_eq!(out.action, PlanAction::Kept, "landing is not replanned");
        let sp = planner.setpoint(now).expect("active");
        assert!(sp.velocity.z >= -planner.config().vertical_speed_m_s * 1.05);
        state.position = sp.position;
    }
    assert!(
        (state.position - touchdown).norm() < 1e-6,
        "{}",
        state.position
    );
    // Idle drops the trajectory.
    let out = planner
        .step(now + CYCLE, &state, &TrajectoryRequest::Idle, &map, false)
        .expect("valid");
    assert_eq!(out.action, PlanAction::Idle);
    assert!(planner.setpoint(now).is_none());
}

#[test]
fn yaw_points_at_the_goal_within_the_rate_limit() {
    let map = map_of(&Scene::default(), &[START]);
    let mut planner = Planner::new(PlannerConfig {
        yaw_mode: YawMode::AtGoal,
        max_yaw_rate_rad_s: 0.5,
        max_map_age_s: 1e6,
        ..PlannerConfig::default()
    })
    .expect("valid");
    // Goal to the north-west; facing east.
    let goal = Vector3::new(-3.0, 3.0, 2.0);
    planner
        .step(T0, &state_at(START), &track(goal), &map, false)
        .expect("valid");
    let traj = planner.active().expect("active");
    let mut prev = traj.sample(T0).yaw_rad;
    assert!(prev.abs() < 1e-9, "starts at the current yaw");
    for k in 1..300 {
        let sp = traj.sample(T0 + k * 10_000_000);
        assert!(sp.yaw_rate.abs() <= 0.5 + 1e-9);
        assert!(trajectory::wrap_angle(sp.yaw_rad - prev).abs() <= 0.5 * 0.01 + 1e-9);
        prev = sp.yaw_rad;
    }
    let expected = 3.0f64.atan2(-3.0);
    assert!((traj.sample(T0 + secs(6.0)).yaw_rad - expected).abs() < 1e-6);
}

#[test]
fn warm_start_reuses_the_previous_spline_and_is_deterministic() {
    let scene = Scene::wall_with_gap();
    let map = map_of(&scene, &[START, Vector3::new(8.0, 0.0, 2.0)]);
    let goal = Vector3::new(5.5, 2.0, 2.0);
    let run = || {
        let mut planner = static_planner();
        let first = planner
            .step(T0, &state_at(START), &track(goal), &map, false)
            .expect("valid");
        let now = T0 + secs(0.5);
        let sp = planner.setpoint(now).expect("active");
        let s = VehicleState {
            position: sp.position,
            velocity: sp.velocity,
            yaw_rad: sp.yaw_rad,
        };
        let second = planner
            .step(now, &s, &track(goal), &map, true)
            .expect("valid");
        (first, second, planner.active().cloned())
    };
    let (first, second, traj) = run();
    let first = first.solve.expect("solved");
    let second = second.solve.expect("solved");
    assert_eq!(first.initial_guess, InitialGuess::Cold);
    assert_eq!(second.initial_guess, InitialGuess::WarmShift, "{second:?}");
    assert!(
        second.initial_cost < first.initial_cost,
        "{first:?} {second:?}"
    );
    let (_, _, again) = run();
    assert_eq!(traj, again, "same inputs, same trajectory");
}

// ----- property -------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    #[test]
    fn no_setpoint_lies_in_an_inflated_voxel(seed in 0u64..1_000_000, gx in 4.0f64..12.0, gy in -10.0f64..10.0, gz in 1.0f64..5.0) {
        let start = START;
        let scene = Scene::cluttered(seed, &[start]);
        let map = map_of(&scene, &[start, Vector3::new(gx, gy, gz)]);
        let goal = Vector3::new(gx, gy, gz);
        prop_assume!(!map.is_inflated_occupied(start));
        let mut planner = static_planner();
        let mut state = state_at(start);
        for k in 0..250 {
            let now = T0 + k * CYCLE;
            planner.step(now, &state, &track(goal), &map, false).expect("valid input");
            for sub in 1..=2 {
                let sp = planner.setpoint(now + sub * CYCLE / 2).expect("active");
                prop_assert!(!map.is_inflated_occupied(sp.position), "inflated setpoint {:?} (seed {})", sp, seed);
                state = VehicleState { position: sp.position, velocity: sp.velocity, yaw_rad: sp.yaw_rad };
            }
        }
    }
}

//! Planner benchmarks on a cluttered 30 × 30 × 8 m map (default window,
//! 60 random blocks and pillars) with the default 7.5 m horizon.
//!
//! * `replan/warm`: the replans of a flight across the map (map-update
//!   trigger, warm start from the previous spline), replayed one at a time.
//! * `replan/cold`: a first plan from rest to a goal 10–14 m away.
//! * `distance/field` vs `distance/map_query`: the distance term's source,
//!   per query, at the points the optimiser visits.
//!
//! Besides criterion's estimates it prints the median and P95 of
//! individually timed replans (the targets are a median and a P95), and the
//! success rate of ideal-tracking flights over random cluttered maps.

use criterion::Criterion;
use fly0_edge::mission::TrajectoryRequest;
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};
use fly0_edge::planner::field::ClearanceField;
use fly0_edge::planner::scenes::{ScanPattern, Scene, SplitMix};
use fly0_edge::planner::{PlanAction, Planner, PlannerConfig, VehicleState};
use fly0_edge::time::{secs, Nanos};
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::{Duration, Instant};

const CYCLE: Nanos = 20_000_000;

fn map_of(scene: &Scene, views: &[Vector3<f64>]) -> OccupancyMap {
    let mut map = OccupancyMap::new(OccupancyConfig::default()).expect("default config");
    map.recenter(Vector3::new(0.0, 0.0, 2.0)).expect("finite");
    for (i, v) in views.iter().enumerate() {
        for k in 0..2 {
            scene
                .insert_scan(&mut map, *v, &ScanPattern::default(), (2 * i + k) as Nanos)
                .expect("stamps increase");
        }
    }
    map
}

fn planner() -> Planner {
    Planner::new(PlannerConfig {
        max_map_age_s: 1e6,
        ..PlannerConfig::default()
    })
    .expect("valid config")
}

fn state(p: Vector3<f64>, v: Vector3<f64>, yaw: f64) -> VehicleState {
    VehicleState {
        position: p,
        velocity: v,
        yaw_rad: yaw,
    }
}

struct Episode {
    map: OccupancyMap,
    start: Vector3<f64>,
    goal: Vector3<f64>,
}

fn episode(seed: u64) -> Episode {
    let mut rng = SplitMix(seed ^ 0x5EED);
    let start = Vector3::new(-10.0, rng.range(-8.0, 8.0), rng.range(1.5, 3.0));
    let goal = Vector3::new(10.0, rng.range(-8.0, 8.0), rng.range(1.5, 3.0));
    let scene = Scene::cluttered(seed, &[start, goal]);
    let views = [
        start,
        (start + goal) * 0.5,
        goal,
        Vector3::new(0.0, 8.0, 2.0),
        Vector3::new(0.0, -8.0, 2.0),
    ];
    Episode {
        map: map_of(&scene, &views),
        start,
        goal,
    }
}

/// Flies an episode with ideal tracking; returns the (planner before the
/// step, now, state) of every replan, and whether the goal was reached
/// without a setpoint in inflated space.
fn fly(ep: &Episode, record: bool) -> (Vec<(Planner, Nanos, VehicleState)>, bool) {
    let mut p = planner();
    let mut s = state(ep.start, Vector3::zeros(), 0.0);
    let request = TrajectoryRequest::Track { goal: ep.goal };
    let mut out = Vec::new();
    let mut clean = true;
    for k in 0..2000 {
        let now = secs(1.0) + k * CYCLE;
        // A map update every 5th cycle (10 Hz) triggers a replan.
        let updated = k % 5 == 0;
        if record && updated && k > 0 {
            out.push((p.clone(), now, s));
        }
        let o = p
            .step(now, &s, &request, &ep.map, updated)
            .expect("valid input");
        if matches!(o.action, PlanAction::SafeStop(_)) {
            clean = false;
        }
        let Some(sp) = p.setpoint(now + CYCLE) else {
            return (out, false);
        };
        if ep.map.is_inflated_occupied(sp.position) {
            clean = false;
        }
        s = state(sp.position, sp.velocity, sp.yaw_rad);
        if (s.position - ep.goal).norm() < 0.05 && s.velocity.norm() < 0.05 {
            return (out, clean);
        }
    }
    (out, false)
}

fn percentiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() as f64 - 1.0) * q).round() as usize];
    (at(0.5), at(0.95), v[v.len() - 1])
}

fn main() {
    let mut c = Criterion::default()
        .configure_from_args()
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));

    // Success over random cluttered maps, and the replans of those flights.
    let mut replans = Vec::new();
    let mut reached = 0;
    let episodes = 12;
    for seed in 0..episodes {
        let ep = episode(seed);
        if !ep.map.is_navigable(ep.goal) || ep.map.is_inflated_occupied(ep.start) {
            continue;
        }
        let (r, ok) = fly(&ep, true);
        reached += usize::from(ok);
        replans.push((ep, r));
    }
    let flown = replans.len();
    println!("flights: {reached}/{flown} reached the goal with no setpoint in inflated space and no safe stop");

    // Individually timed warm replans (map-update trigger).
    let mut times_us = Vec::new();
    for (ep, rs) in &replans {
        for (p, now, s) in rs {
            let mut p = p.clone();
            let request = TrajectoryRequest::Track { goal: ep.goal };
            let t = Instant::now();
            let o = p
                .step(*now, s, &request, &ep.map, true)
                .expect("valid input");
            times_us.push(t.elapsed().as_secs_f64() * 1e6);
            black_box(o);
        }
    }
    let (med, p95, max) = percentiles(times_us.clone());
    println!(
        "warm replans (map update, {} replans): median {med:.0} us, P95 {p95:.0} us, max {max:.0} us",
        times_us.len()
    );

    // Individually timed cold first plans.
    let mut cold_us = Vec::new();
    for (ep, _) in &replans {
        for k in 0..10 {
            let mut p = planner();
            let s = state(ep.start, Vector3::zeros(), 0.0);
            let request = TrajectoryRequest::Track { goal: ep.goal };
            let t = Instant::now();
            let o = p
                .step(secs(1.0) + k, &s, &request, &ep.map, true)
                .expect("valid input");
            cold_us.push(t.elapsed().as_secs_f64() * 1e6);
            black_box(o);
        }
    }
    let (med, p95, max) = percentiles(cold_us);
    println!(
        "cold first plans (A* guide + solve): median {med:.0} us, P95 {p95:.0} us, max {max:.0} us"
    );

    let (ep0, rs0) = &replans[0];
    let mut group = c.benchmark_group("replan");
    let mut i = 0;
    group.bench_function("warm", |b| {
        b.iter(|| {
            let (p, now, s) = &rs0[i % rs0.len()];
            i += 1;
            let mut p = p.clone();
            let request = TrajectoryRequest::Track { goal: ep0.goal };
            black_box(
                p.step(*now, s, &request, &ep0.map, true)
                    .expect("valid input"),
            )
        })
    });
    group.bench_function("cold", |b| {
        b.iter(|| {
            let mut p = planner();
            let s = state(ep0.start, Vector3::zeros(), 0.0);
            let request = TrajectoryRequest::Track { goal: ep0.goal };
            black_box(
                p.step(secs(1.0), &s, &request, &ep0.map, true)
                    .expect("valid input"),
            )
        })
    });
    group.finish();

    // The distance term's source, per query, along the planned trajectories.
    let points: Vec<Vector3<f64>> = rs0
        .iter()
        .filter_map(|(p, _, _)| p.active().map(|a| a.spline().control_points().to_vec()))
        .flatten()
        .collect();
    let cap = 0.95; // inflation 0.45 + d_safe 0.5
    let mut group = c.benchmark_group("distance");
    group.bench_function("field", |b| {
        b.iter(|| {
            // A fresh field each iteration: the lazy bin scans are included.
            let mut field = ClearanceField::default();
            field.sync(&ep0.map);
            let mut acc = 0.0;
            for p in &points {
                acc += field.nearest(&ep0.map, *p, cap).map_or(cap, |(_, d)| d);
            }
            black_box(acc)
        })
    });
    group.bench_function("map_query", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &points {
                acc += ep0.map.distance_to_obstacle(*p, cap);
            }
            black_box(acc)
        })
    });
    group.finish();
    println!(
        "distance/map_query iterates {} control points per iteration",
        points.len()
    );
    c.final_summary();
}

//! Criterion benchmarks of the ring-buffer occupancy map (`fly0_edge::occupancy`).
//!
//! * `insert_scan/steady`: one 20 000-point Livox-Mid-360-like scan
//!   (`synthetic::livox_like_scan`) into a map that already holds it: the
//!   10 Hz steady state.
//! * `insert_scan/fresh`: the same scan into an empty map (every endpoint
//!   voxel turns occupied and inflates its neighbours).
//! * `recenter/1_voxel`: the window scrolls by one voxel along x and back.
//! * `queries/*`: per batch of 1 000 query points spread over the populated
//!   part of the window (throughput is reported per point).
//!
//! Run: `cargo bench -p fly0-edge --bench occupancy`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use fly0_edge::occupancy::synthetic::{livox_like_scan, SyntheticScan};
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};
use nalgebra::Vector3;

const POINTS: usize = 20_000;
const QUERIES: usize = 1_000;

struct Fixture {
    scan: SyntheticScan,
    empty: OccupancyMap,
    filled: OccupancyMap,
    probes: Vec<Vector3<f64>>,
}

fn fixture() -> Result<Fixture, Box<dyn std::error::Error>> {
    let scan = livox_like_scan(POINTS, 1)?;
    let mut empty = OccupancyMap::new(OccupancyConfig::default())?;
    empty.recenter(scan.world_from_lidar.translation())?;
    let mut filled = empty.clone();
    for stamp in 0..3 {
        filled.insert_scan(&scan.points_in_lidar, &scan.world_from_lidar, stamp)?;
    }
    // Probe points: along the rays at 30 %..100 % of their length (near and
    // on surfaces, in free space, in shadows), in window coordinates.
    let origin = scan.world_from_lidar.translation();
    let probes = (0..QUERIES)
        .map(|i| {
            let p = scan.points_in_lidar[(i * 7919) % POINTS];
            let end = scan.world_from_lidar.transform_point(p.map(f64::from));
            origin.lerp(&end, 0.3 + 0.7 * ((i as f64 * 0.618_034) % 1.0))
        })
        .collect();
    Ok(Fixture {
        scan,
        empty,
        filled,
        probes,
    })
}

fn benches(c: &mut Criterion) {
    let f = match fixture() {
        Ok(f) => f,
        Err(e) => {
            eprintln!("occupancy bench fixture failed: {e}");
            return;
        }
    };
    let points: &[Vector3<f32>] = &f.scan.points_in_lidar;
    let pose = f.scan.world_from_lidar;

    let mut group = c.benchmark_group("insert_scan");
    group
        .sample_size(40)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(8));
    group.throughput(Throughput::Elements(POINTS as u64));
    let mut map = f.filled.clone();
    let mut stamp = 100;
    group.bench_function("steady", |b| {
        b.iter(|| {
            stamp += 1;
            black_box(map.insert_scan(points, &pose, stamp))
        })
    });
    group.bench_function("fresh", |b| {
        b.iter_batched(
            || f.empty.clone(),
            |mut m| black_box(m.insert_scan(points, &pose, 0)).map(|_| m),
            BatchSize::LargeInput,
        )
    });
    group.finish();

    let mut group = c.benchmark_group("recenter");
    let mut map = f.filled.clone();
    let center = pose.translation();
    let mut flip = false;
    group.bench_function("1_voxel", |b| {
        b.iter(|| {
            flip = !flip;
            let dx = if flip { 0.2 } else { 0.0 };
            black_box(map.recenter(center + Vector3::new(dx, 0.0, 0.0)))
        })
    });
    group.finish();

    let mut group = c.benchmark_group("queries");
    group.throughput(Throughput::Elements(QUERIES as u64));
    let map = &f.filled;
    let probes = &f.probes;
    group.bench_function("is_navigable", |b| {
        b.iter(|| {
            probes
                .iter()
                .filter(|&&p| map.is_navigable(black_box(p)))
                .count()
        })
    });
    group.bench_function("state", |b| {
        b.iter(|| {
            probes
                .iter()
                .map(|&p| map.state(black_box(p)) as u32)
                .sum::<u32>()
        })
    });
    for max_m in [0.5, 1.0, 2.0] {
        group.bench_function(format!("distance_to_obstacle_{max_m}m"), |b| {
            b.iter(|| {
                probes
                    .iter()
                    .map(|&p| map.distance_to_obstacle(black_box(p), max_m))
                    .sum::<f64>()
            })
        });
    }
    group.finish();
}

criterion_group!(occupancy, benches);
criterion_main!(occupancy);

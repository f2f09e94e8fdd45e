//! Interface-core benchmarks: ROI aggregation on the largest patch, and a
//! full semantic update (lift → relation → projection → anchor) in a
//! cluttered map. Besides criterion's estimates, prints the median and P95
//! of individually timed updates, since the target is a P95.

use criterion::{BatchSize, Criterion};
use fly0_edge::camera::{forward_camera_mount, GroundingFraming};
use fly0_edge::config::CoreConfig;
use fly0_edge::geometry::Pose;
use fly0_edge::interface::InterfaceCore;
use fly0_edge::lift::{roi_statistics, Capture, DepthFrame, LiftConfig, PixelRect, RoiScratch};
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};
use fly0_edge::test_support::intrinsics_896;
use fly0_proto::cloud_to_edge::Outcome;
use fly0_proto::{Grounding, ImageSize, Relation};
use nalgebra::{UnitQuaternion, Vector3};
use std::hint::black_box;
use std::time::Instant;

const W: u32 = 896;
const UAV: Vector3<f64> = Vector3::new(0.0, 0.0, 2.0);

/// Deterministic xorshift noise in [0, 1).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A depth frame of a surface at ~9 m with 5 cm noise and 10 % dropouts.
fn noisy_depth() -> DepthFrame {
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    let data = (0..W * W)
        .map(|_| {
            if noise.next() < 0.1 {
                f32::NAN
            } else {
                (9.0 + 0.05 * (noise.next() - 0.5)) as f32
            }
        })
        .collect();
    DepthFrame::new(W, W, data).expect("size matches")
}

/// A cluttered 30 m window: ground plus 40 pillars and blocks, one sweep.
fn cluttered_map() -> OccupancyMap {
    let mut noise = Noise(42);
    let mut blocks = Vec::new();
    for _ in 0..40 {
        let (x, y) = (noise.next() * 28.0 - 14.0, noise.next() * 28.0 - 14.0);
        if (x.abs() < 2.0 && y.abs() < 2.0) || (x > 6.0 && x < 12.0 && y.abs() < 3.0) {
            continue; // keep the UAV and the target's front clear
        }
        let size = Vector3::new(
            0.3 + noise.next() * 2.0,
            0.3 + noise.next() * 2.0,
            1.0 + noise.next() * 6.0,
        );
        let min = Vector3::new(x, y, 0.0);
        blocks.push((min, min + size));
    }
    blocks.push((Vector3::new(9.0, -1.0, 0.0), Vector3::new(11.0, 1.0, 1.5))); // the target
    let mut points = Vec::new();
    for el in -7..=52 {
        for az in 0..360 {
            let (el, az) = (f64::from(el).to_radians(), f64::from(az).to_radians());
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let mut nearest = if dir.z < 0.0 {
                -UAV.z / dir.z
            } else {
                f64::INFINITY
            };
            for (min, max) in &blocks {
                nearest = nearest.min(slab(*min, *max, UAV, dir));
            }
            if nearest < 30.0 {
                points.push((dir * nearest).map(|c| c as f32));
            }
        }
    }
    let mut map = OccupancyMap::new(OccupancyConfig::default()).expect("default config is valid");
    let lidar = Pose::new(UAV, UnitQuaternion::identity()).expect("unit quaternion");
    for stamp in 0..3 {
        map.insert_scan(&points, &lidar, stamp)
            .expect("stamps increase");
    }
    map
}

fn slab(min: Vector3<f64>, max: Vector3<f64>, origin: Vector3<f64>, dir: Vector3<f64>) -> f64 {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for axis in 0..3 {
        let inv = 1.0 / dir[axis];
        let (a, b) = (
            (min[axis] - origin[axis]) * inv,
            (max[axis] - origin[axis]) * inv,
        );
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    if t0 <= t1 {
        t0
    } else {
        f64::INFINITY
    }
}

fn capture(depth: &DepthFrame) -> Capture<'_> {
    Capture {
        depth,
        intrinsics: intrinsics_896(),
        framing: GroundingFraming::new(ImageSize {
            width: W,
            height: W,
        })
        .expect("non-empty"),
        body_from_camera: forward_camera_mount(Vector3::zeros()).expect("unit quaternion"),
        world_from_body: Pose::from_position_yaw(UAV, 0.0).expect("finite"),
        stamp: 10,
    }
}

fn reply(relation: Relation) -> Outcome {
    let grounding = Grounding::new(
        [448.0, 448.0],
        [300.0, 300.0, 600.0, 600.0],
        relation,
        0.85,
        ImageSize::GROUNDING,
    )
    .expect("valid grounding");
    Outcome::Grounded {
        image: ImageSize::GROUNDING,
        grounding,
        second: None,
    }
}

fn benches(c: &mut Criterion, depth: &DepthFrame, map: &OccupancyMap) {
    let config = LiftConfig::default();
    let rect = PixelRect {
        x0: 400,
        y0: 400,
        x1: 497,
        y1: 497,
    };
    let mut scratch = RoiScratch::new();
    c.bench_function("roi_statistics_97x97", |b| {
        b.iter(|| roi_statistics(black_box(depth), rect, &config, &mut scratch))
    });
    let core = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    let capture = capture(depth);
    for relation in [Relation::Front, Relation::Behind, Relation::Around] {
        let outcome = reply(relation);
        c.bench_function(&format!("semantic_update_{relation}"), |b| {
            b.iter_batched(
                || core.clone(),
                |mut core| core.process(&outcome, &capture, map),
                BatchSize::LargeInput,
            )
        });
    }
}

/// Median and P95 of timed samples, µs.
fn median_p95(mut samples: Vec<f64>) -> (f64, f64) {
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
    (at(0.5), at(0.95))
}

/// Times individual ROI aggregations and updates and prints median and P95.
fn percentiles(depth: &DepthFrame, map: &OccupancyMap) {
    let config = LiftConfig::default();
    let rect = PixelRect {
        x0: 400,
        y0: 400,
        x1: 497,
        y1: 497,
    };
    let mut scratch = RoiScratch::new();
    let roi: Vec<f64> = (0..2000)
        .map(|_| {
            let start = Instant::now();
            black_box(roi_statistics(
                black_box(depth),
                rect,
                &config,
                &mut scratch,
            ));
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    let n = roi.len();
    let (median, p95) = median_p95(roi);
    println!("roi_statistics_97x97: median {median:.1} µs, P95 {p95:.1} µs over {n} runs");
    let capture = capture(depth);
    let base = InterfaceCore::new(&CoreConfig::default()).expect("default config is valid");
    for relation in [Relation::Front, Relation::Behind, Relation::Around] {
        let outcome = reply(relation);
        let samples: Vec<f64> = (0..2000)
            .map(|_| {
                let mut core = base.clone();
                let start = Instant::now();
                let report = core.process(&outcome, &capture, map);
                let elapsed = start.elapsed().as_secs_f64() * 1e6;
                black_box(report);
                elapsed
            })
            .collect();
        let n = samples.len();
        let (median, p95) = median_p95(samples);
        let kind = base.clone().process(&outcome, &capture, map).outcome.kind();
        println!(
            "semantic_update_{relation} ({kind}): median {median:.1} µs, P95 {p95:.1} µs over {n} runs"
        );
    }
}

fn main() {
    let depth = noisy_depth();
    let map = cluttered_map();
    let mut criterion = Criterion::default().configure_from_args();
    benches(&mut criterion, &depth, &map);
    criterion.final_summary();
    percentiles(&depth, &map);
}

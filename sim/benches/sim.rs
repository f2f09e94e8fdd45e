//! Simulator throughput on one core:
//!
//! * `camera/render_896`: one 896×896 RGB-D frame of a generated campus;
//! * `lidar/scan_20k`: one 20 000-beam LiDAR scan of the same scene;
//! * `mllm/segment_896`: the simulated model's segmenter on one 896×896
//!   calibration frame (JPEG-decoded, as the model receives it);
//! * `lockstep/flight_30s`: 30 s of virtual flight (physics 250 Hz, LiDAR
//!   10 Hz, camera 0.5 Hz, VIO 30 Hz) with the edge's `OffboardSession`
//!   taking off and flying a setpoint; speed-up = 30 s / the time shown.

use criterion::{criterion_group, criterion_main, Criterion};
use fly0_edge::geometry::Pose;
use fly0_edge::px4::wire::Encoder;
use fly0_edge::px4::{OffboardSession, Px4Config, Sequence, Setpoint, StartOrder};
use fly0_edge::time::secs;
use fly0_sim::camera::{render, CameraConfig};
use fly0_sim::lidar::{scan, LidarConfig};
use fly0_sim::mllm::calibrate::case_for;
use fly0_sim::mllm::image::{decode_jpeg, encode_jpeg, RgbImage};
use fly0_sim::mllm::segment::segment;
use fly0_sim::rng::Rng;
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::SceneKind;
use fly0_sim::trace::Tracer;
use fly0_sim::world::{World, WorldConfig};
use nalgebra::Vector3;
use std::hint::black_box;

fn sensors(c: &mut Criterion) {
    let scene = generate(SceneKind::Campus, 1).expect("scene");
    let tracer = Tracer::new(&scene);
    let body = Pose::from_position_yaw(Vector3::new(0.0, -5.0, 3.0), std::f64::consts::FRAC_PI_2)
        .expect("pose");
    let camera = CameraConfig::default();
    let lidar = LidarConfig::default();
    let mut group = c.benchmark_group("camera");
    group.sample_size(10);
    group.bench_function("render_896", |b| {
        b.iter(|| black_box(render(&camera, &tracer.at(1.0), &body, 0)))
    });
    group.finish();
    let mut group = c.benchmark_group("lidar");
    group.sample_size(20);
    group.bench_function("scan_20k", |b| {
        b.iter(|| black_box(scan(&lidar, &tracer.at(1.0), &body, 0, 3)))
    });
    group.finish();
}

/// The first calibration frame of a campus that shows its object well,
/// through the edge's JPEG setting.
fn calibration_image() -> RgbImage {
    let scene = generate(SceneKind::Campus, 1).expect("scene");
    let tracer = Tracer::new(&scene);
    let camera = CameraConfig::default();
    let mut rng = Rng::stream(0, 0xBE9C);
    for index in 0..scene.objects.len() {
        if let Some(case) = case_for(&scene, &tracer, &camera, index, &mut rng).expect("case") {
            let f = &case.frame;
            let jpeg = encode_jpeg(f.width, f.height, &f.rgb, 85).expect("jpeg");
            return decode_jpeg(&jpeg).expect("decode");
        }
    }
    panic!("no object of the campus gives a calibration frame");
}

fn mllm(c: &mut Criterion) {
    let image = calibration_image();
    let mut group = c.benchmark_group("mllm");
    group.sample_size(20);
    group.bench_function("segment_896", |b| b.iter(|| black_box(segment(&image))));
    group.finish();
}

fn flight_30s() -> Vector3<f64> {
    let scene = generate(SceneKind::Campus, 1).expect("scene");
    let mut world = World::new(scene, WorldConfig::default());
    let mut session = OffboardSession::new(Px4Config::default()).expect("session");
    let mut encoder = Encoder::new(1, 191);
    let goal = Vector3::new(0.0, 4.0, 4.0);
    let mut started = false;
    while world.now() < secs(30.0) {
        let now = world.now();
        if !started && session.vehicle_state().is_some() {
            session.set_setpoint(now, Setpoint::hold(goal, 1.57).expect("sp"));
            let _ =
                session.start_sequence(now, Sequence::StartOffboard(StartOrder::OffboardThenArm));
            started = true;
        }
        if started && now % 20_000_000 == 0 {
            session.set_setpoint(now, Setpoint::hold(goal, 1.57).expect("sp"));
        }
        for m in session.poll(now) {
            world.receive(&encoder.encode(&m));
        }
        let out = world.step();
        for d in &out.mavlink {
            session.handle_datagram(world.now(), d);
        }
        black_box(&out);
    }
    world.vehicle().position
}

fn lockstep(c: &mut Criterion) {
    let mut group = c.benchmark_group("lockstep");
    group.sample_size(10);
    group.bench_function("flight_30s", |b| b.iter(|| black_box(flight_30s())));
    group.finish();
}

criterion_group!(benches, sensors, mllm, lockstep);
criterion_main!(benches);

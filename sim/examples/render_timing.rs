//! Times the 896 × 896 RGB-D render on one thread (the `camera/render_896`
//! frame: campus seed 1, body at (0, −5, 3) m facing north, scene time
//! 1 s) and prints a fingerprint of many frames, so that two builds of the
//! renderer can be compared pixel for pixel. Not a test: run it in release.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example render_timing            # timing (30 frames)
//! cargo run --release -p fly0-sim --example render_timing -- hash    # fingerprints
//! cargo run --release -p fly0-sim --example render_timing -- flight  # the flight's frames
//! ```
//!
//! `flight` flies the 30 s lock-step flight of `lockstep_timing` with the
//! camera off and times `World::render_camera` every 2 s of it (the 15
//! frames the flight renders at 0.5 Hz, from the ground to the hover).
//!
//! `hash` renders 40 random poses in each generated scene kind (positions
//! across the scene, heights 0.4–20 m, pitch −70°…+40°, some roll, moving
//! objects at several times, depth noise on) and prints one FNV-1a hash of
//! colour, depth bits and ids per scene kind and one over all.

use std::time::Instant;

use fly0_edge::time::secs;
use fly0_sim::world::WorldConfig;

#[path = "common/setpoint_flight.rs"]
mod setpoint_flight;

use fly0_edge::geometry::Pose;
use fly0_sim::camera::{render, CameraConfig, RgbdFrame};
use fly0_sim::rng::Rng;
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::SceneKind;
use fly0_sim::trace::Tracer;
use nalgebra::{UnitQuaternion, Vector3};

/// FNV-1a over bytes.
fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn frame_hash(h: u64, frame: &RgbdFrame) -> u64 {
    let h = fnv(h, &frame.rgb);
    let depth: Vec<u8> = frame
        .depth_m
        .iter()
        .flat_map(|d| d.to_bits().to_le_bytes())
        .collect();
    let h = fnv(h, &depth);
    let ids: Vec<u8> = frame
        .instance
        .iter()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    fnv(h, &ids)
}

fn hashes() {
    let mut all = 0xcbf2_9ce4_8422_2325u64;
    for kind in [SceneKind::Campus, SceneKind::Park, SceneKind::Street] {
        let scene = generate(kind, 4).expect("scene");
        let tracer = Tracer::new(&scene);
        let mut rng = Rng::new(11);
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for i in 0..40 {
            let [ex, ey] = scene.extent_m;
            let position = Vector3::new(
                rng.range(-0.4 * ex, 0.4 * ex),
                rng.range(-0.4 * ey, 0.4 * ey),
                rng.range(0.4, 20.0),
            );
            let rotation =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.range(-3.2, 3.2))
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rng.range(-0.7, 1.2))
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rng.range(-0.3, 0.3));
            let body = Pose::new(position, rotation).expect("pose");
            let config = CameraConfig {
                seed: i,
                ..CameraConfig::default()
            };
            let frame = render(&config, &tracer.at(i as f64 * 0.9), &body, i as i64 * 7);
            h = frame_hash(h, &frame);
        }
        println!("{kind:?}: {h:016x}");
        all = fnv(all, &h.to_le_bytes());
    }
    println!("all: {all:016x}");
}

/// The 15 camera frames of the lock-step flight, timed one by one.
fn flight() {
    let mut ms = Vec::new();
    let config = WorldConfig {
        camera_rate_hz: 0.0,
        ..WorldConfig::default()
    };
    setpoint_flight::fly_30s(setpoint_flight::campus(), config, |world, now| {
        if now % secs(2.0) == 0 {
            let started = Instant::now();
            std::hint::black_box(world.render_camera());
            ms.push(started.elapsed().as_secs_f64() * 1e3);
        }
    });
    let total: f64 = ms.iter().sum();
    let line: Vec<String> = ms.iter().map(|t| format!("{t:.1}")).collect();
    println!("flight frames (ms): {}", line.join(" "));
    ms.sort_by(f64::total_cmp);
    println!(
        "{} frames: total {total:.0} ms, median {:.1} ms",
        ms.len(),
        ms[ms.len() / 2]
    );
}

fn main() {
    match std::env::args().nth(1).as_deref() {
        Some("hash") => return hashes(),
        Some("flight") => return flight(),
        _ => {}
    }
    let scene = generate(SceneKind::Campus, 1).expect("scene");
    let tracer = Tracer::new(&scene);
    let body = Pose::from_position_yaw(Vector3::new(0.0, -5.0, 3.0), std::f64::consts::FRAC_PI_2)
        .expect("pose");
    let config = CameraConfig::default();
    let mut ms: Vec<f64> = (0..30)
        .map(|_| {
            let started = Instant::now();
            let frame = render(&config, &tracer.at(1.0), &body, 0);
            std::hint::black_box(&frame);
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    println!(
        "render 896x896, 1 thread, 30 frames: median {:.1} ms, min {:.1} ms, max {:.1} ms",
        ms[15], ms[0], ms[29]
    );
}

//! ROS 2 sensor decoding against Fly0's own encoding, in the same run
//! (targets: a 20 000-point `PointCloud2` ≤ 0.3 ms, an 896 × 896 `rgb8`
//! `Image` ≤ 0.5 ms, medians on the development machine).
//!
//! Each case is the whole path from payload bytes to Fly0's arrays: CDR
//! decode plus the conversion (`xyz`, `rgb`, `depth_mm`), against
//! `LidarMessage::decode` / `CameraMessage::decode` of the same data.

use criterion::{criterion_group, criterion_main, Criterion};
use fly0_proto::ros2::msgs::{Header, Image, PointCloud2, PointField, Time};
use fly0_proto::ros2::Ros2Message;
use fly0_proto::sensors::{CameraMessage, LidarMessage, PinholeK};
use std::hint::black_box;

const POINTS: usize = 20_000;
const SIDE: u32 = 896;

fn header() -> Header<'static> {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 0,
        },
        frame_id: "lidar_link",
    }
}

/// A Livox-like cloud: x y z intensity as float32 (16 bytes a point).
fn cloud_points() -> Vec<[f32; 3]> {
    (0..POINTS)
        .map(|i| {
            let a = i as f32 * 0.0031;
            [20.0 * a.cos(), 20.0 * a.sin(), (i % 40) as f32 * 0.1 - 2.0]
        })
        .collect()
}

fn lidar(c: &mut Criterion) {
    let points = cloud_points();
    let mut data = Vec::with_capacity(POINTS * 16);
    for p in &points {
        for v in [p[0], p[1], p[2], 100.0] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let fields = PointField::xyzi_float32();
    let ros = PointCloud2 {
        header: header(),
        height: 1,
        width: POINTS as u32,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * POINTS as u32,
        data: &data,
        is_dense: true,
    }
    .encode();
    let own = LidarMessage {
        stamp_nanos: 0,
        world_from_body: None,
        points,
    }
    .encode();
    let mut group = c.benchmark_group("lidar_20k");
    group.bench_function("ros2_pointcloud2", |b| {
        b.iter(|| {
            PointCloud2::decode(black_box(&ros))
                .and_then(|c| c.xyz())
                .map(|c| c.points.len())
        })
    });
    group.bench_function("fly0_lidar_message", |b| {
        b.iter(|| LidarMessage::decode(black_box(&own)).map(|m| m.points.len()))
    });
    group.finish();
}

fn camera(c: &mut Criterion) {
    let pixels = (SIDE * SIDE) as usize;
    let rgb: Vec<u8> = (0..pixels * 3).map(|i| (i % 251) as u8).collect();
    let depth_mm: Vec<u16> = (0..pixels).map(|i| (i % 20_000) as u16).collect();
    let depth_bytes: Vec<u8> = depth_mm.iter().flat_map(|d| d.to_le_bytes()).collect();
    let colour = Image {
        header: header(),
        height: SIDE,
        width: SIDE,
        encoding: "rgb8",
        is_bigendian: 0,
        step: 3 * SIDE,
        data: &rgb,
    };
    let depth = Image {
        encoding: "16UC1",
        step: 2 * SIDE,
        data: &depth_bytes,
        ..colour
    };
    let (colour, depth) = (colour.encode(), depth.encode());
    let own = CameraMessage {
        stamp_nanos: 0,
        world_from_body: None,
        width: SIDE,
        height: SIDE,
        k: PinholeK {
            fx: 600.0,
            fy: 600.0,
            cx: 448.0,
            cy: 448.0,
        },
        rgb,
        depth_mm,
    }
    .encode();
    let mut group = c.benchmark_group("camera_896");
    group.bench_function("ros2_image_rgb8", |b| {
        b.iter(|| {
            Image::decode(black_box(&colour))
                .and_then(|i| i.rgb())
                .map(|v| v.len())
        })
    });
    group.bench_function("ros2_image_16uc1", |b| {
        b.iter(|| {
            Image::decode(black_box(&depth))
                .and_then(|i| i.depth_mm())
                .map(|v| v.len())
        })
    });
    group.bench_function("fly0_camera_message_rgbd", |b| {
        b.iter(|| CameraMessage::decode(black_box(&own)).map(|m| m.rgb.len()))
    });
    group.finish();
}

criterion_group!(benches, lidar, camera);
criterion_main!(benches);

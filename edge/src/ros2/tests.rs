use fly0_proto::ros2::msgs::*;
use fly0_proto::ros2::Ros2Message;
use nalgebra::{UnitQuaternion, Vector3 as V3};

use super::input::{InputTiming, Ros2Input, Ros2InputError};
use super::mounts::StaticTransforms;
use super::outputs::{OutputTopic, Ros2Outputs};
use super::Ros2Frames;
use crate::flight_loop::Record;
use crate::geometry::Pose as EdgePose;

const MS: i64 = 1_000_000;

fn header(frame_id: &str, nanos: i64) -> Header<'_> {
    Header {
        stamp: Time::from_nanos(nanos),
        frame_id,
    }
}

fn input() -> Ros2Input {
    Ros2Input::new(Ros2Frames::default(), InputTiming::default())
}

fn colour(nanos: i64) -> Vec<u8> {
    let px: Vec<u8> = (0..12).collect();
    Image {
        header: header("camera_color_optical_frame", nanos),
        height: 2,
        width: 2,
        encoding: "rgb8",
        is_bigendian: 0,
        step: 6,
        data: &px,
    }
    .encode()
}

fn depth(nanos: i64, width: u32) -> Vec<u8> {
    let mm: Vec<u8> = (0..2 * width as u16)
        .flat_map(|v| (1000 + v).to_le_bytes())
        .collect();
    Image {
        header: header("camera_color_optical_frame", nanos),
        height: 2,
        width,
        encoding: "16UC1",
        is_bigendian: 0,
        step: 2 * width,
        data: &mm,
    }
    .encode()
}

fn info(width: u32) -> Vec<u8> {
    CameraInfo {
        header: header("camera_color_optical_frame", 0),
        height: 2,
        width,
        distortion_model: "plumb_bob",
        d: vec![0.0; 5],
        k: [2.0, 0.0, 1.0, 0.0, 2.5, 1.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [0.0; 12],
        binning_x: 0,
        binning_y: 0,
    }
    .encode()
}

fn odometry(nanos: i64, x: f64, yaw_rad: f64) -> Vec<u8> {
    let (s, c) = (yaw_rad / 2.0).sin_cos();
    Odometry {
        header: header("odom", nanos),
        child_frame_id: "base_link",
        pose: Pose {
            position: Vector3 { x, y: 0.0, z: 2.0 },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: s,
                w: c,
            },
        },
        pose_covariance: [0.0; 36],
    }
    .encode()
}

#[test]
fn colour_and_depth_pair_in_either_order_with_the_camera_info() {
    let mut ros = input();
    ros.camera_info(&info(2)).unwrap();
    assert_eq!(ros.colour(&colour(100 * MS)).unwrap(), None);
    let frame = ros
        .depth(&depth(100 * MS + 2 * MS, 2))
        .unwrap()
        .expect("paired");
    assert_eq!(
        (frame.width, frame.height, frame.stamp_nanos),
        (2, 2, 100 * MS)
    );
    assert_eq!(frame.rgb, (0..12).collect::<Vec<u8>>());
    assert_eq!(frame.depth_mm, vec![1000, 1001, 1002, 1003]);
    assert_eq!(
        (frame.k.fx, frame.k.fy, frame.k.cx, frame.k.cy),
        (2.0, 2.5, 1.0, 1.0)
    );
    assert_eq!(frame.world_from_body, None, "no odometry yet");
    // Depth first this time.
    assert_eq!(ros.depth(&depth(200 * MS, 2)).unwrap(), None);
    assert!(ros.colour(&colour(200 * MS)).unwrap().is_some());
    // 10 ms apart is two frames, not one.
    assert_eq!(ros.colour(&colour(300 * MS)).unwrap(), None);
    assert_eq!(ros.depth(&depth(310 * MS, 2)).unwrap(), None);
}

#[test]
fn images_that_never_pair_are_counted_and_do_not_pile_up() {
    let mut ros = input();
    ros.camera_info(&info(2)).unwrap();
    for i in 0..10 {
        assert_eq!(ros.colour(&colour(i * 100 * MS)).unwrap(), None);
    }
    assert_eq!(ros.unpaired(), 6, "four wait, the older six were overtaken");
    assert!(ros.depth(&depth(900 * MS, 2)).unwrap().is_some());
}

#[test]
fn mismatched_frames_sizes_and_intrinsics_are_refused() {
    let mut ros = input();
    let bytes = colour(0);
    let wrong = Image::decode(&bytes).unwrap();
    let other = Image {
        header: header("camera_link", 0),
        ..wrong
    }
    .encode();
    assert!(matches!(
        ros.colour(&other),
        Err(Ros2InputError::Frame {
            topic: "colour",
            ..
        })
    ));
    // No camera info yet.
    ros.colour(&colour(0)).unwrap();
    assert!(matches!(
        ros.depth(&depth(0, 2)),
        Err(Ros2InputError::Size { .. })
    ));
    ros.camera_info(&info(3)).unwrap();
    ros.colour(&colour(MS)).unwrap();
    assert!(matches!(
        ros.depth(&depth(MS, 2)),
        Err(Ros2InputError::Size {
            what: "camera info",
            ..
        })
    ));
    ros.camera_info(&info(2)).unwrap();
    ros.colour(&colour(2 * MS)).unwrap();
    assert!(matches!(
        ros.depth(&depth(2 * MS, 3)),
        Err(Ros2InputError::Size {
            what: "aligned depth",
            ..
        })
    ));
    let info_bytes = info(2);
    let skewed = CameraInfo {
        k: [2.0, 0.1, 1.0, 0.0, 2.5, 1.0, 0.0, 0.0, 1.0],
        ..CameraInfo::decode(&info_bytes).unwrap()
    };
    let distorted = CameraInfo {
        d: vec![0.1, -0.05, 0.0, 0.0, 0.0],
        ..CameraInfo::decode(&info_bytes).unwrap()
    };
    assert!(matches!(
        ros.camera_info(&distorted.encode()),
        Err(Ros2InputError::Distorted { .. })
    ));
    assert!(matches!(
        ros.camera_info(&skewed.encode()),
        Err(Ros2InputError::Intrinsics(_))
    ));
    let mut cut = colour(0);
    cut.truncate(30);
    assert!(matches!(ros.colour(&cut), Err(Ros2InputError::Decode(_))));
    let mut bad = odometry(0, 0.0, 0.0);
    let o = Odometry::decode(&bad).unwrap();
    bad = Odometry {
        pose: Pose {
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 2.0,
            },
            ..o.pose
        },
        ..o
    }
    .encode();
    assert!(matches!(ros.odometry(&bad), Err(Ros2InputError::Pose(_))));
    let plain = odometry(0, 0.0, 0.0);
    let o = Odometry::decode(&plain).unwrap();
    let child = Odometry {
        child_frame_id: "imu_link",
        ..o
    }
    .encode();
    assert!(matches!(
        ros.odometry(&child),
        Err(Ros2InputError::Frame {
            topic: "odometry child",
            ..
        })
    ));
}

#[test]
fn a_frame_takes_the_pose_interpolated_at_its_stamp() {
    let mut ros = input();
    ros.camera_info(&info(2)).unwrap();
    ros.odometry(&odometry(0, 0.0, 0.0)).unwrap();
    let estimate = ros.odometry(&odometry(50 * MS, 1.0, 1.0)).unwrap();
    assert_eq!(estimate.stamp_nanos, 50 * MS);
    ros.colour(&colour(20 * MS)).unwrap();
    let frame = ros.depth(&depth(20 * MS, 2)).unwrap().unwrap();
    let pose = frame.world_from_body.expect("odometry around the stamp");
    assert!((pose.translation_m[0] - 0.4).abs() < 1e-9);
    let [w, _, _, z] = pose.rotation_wxyz;
    assert!((2.0 * z.atan2(w) - 0.4).abs() < 1e-9, "yaw 0.4 rad");
    // Just past the newest sample: at constant velocity; far past it: none.
    let ahead = ros.pose_at(60 * MS).expect("10 ms ahead");
    assert!((ahead.translation().x - 1.2).abs() < 1e-9);
    assert!((ahead.yaw_rad() - 1.2).abs() < 1e-9);
    assert!(ros.pose_at(500 * MS).is_none());
    // Samples 1 s apart are too far apart to interpolate between.
    ros.odometry(&odometry(1050 * MS, 2.0, 0.0)).unwrap();
    assert!(ros.pose_at(550 * MS).is_none());
}

#[test]
fn a_cloud_becomes_a_scan_with_its_pose() {
    let mut ros = input();
    ros.odometry(&odometry(10 * MS, 3.0, 0.0)).unwrap();
    let data: Vec<u8> = [1.0f32, 2.0, 3.0, 7.0, f32::NAN, 0.0, 0.0, 7.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let fields = PointField::xyzi_float32();
    let cloud = |frame_id| PointCloud2 {
        header: header(frame_id, 10 * MS),
        height: 1,
        width: 2,
        fields: fields.clone(),
        is_bigendian: false,
        point_step: 16,
        row_step: 32,
        data: &data,
        is_dense: false,
    };
    let scan = ros.lidar(&cloud("lidar_link").encode()).unwrap();
    assert_eq!(scan.points, vec![[1.0, 2.0, 3.0]]);
    assert_eq!(
        scan.world_from_body.map(|p| p.translation_m),
        Some([3.0, 0.0, 2.0])
    );
    assert!(matches!(
        ros.lidar(&cloud("velodyne").encode()),
        Err(Ros2InputError::Frame { .. })
    ));
}

fn transform<'a>(
    parent: &'a str,
    child: &'a str,
    xyz: [f64; 3],
    q: UnitQuaternion<f64>,
) -> TransformStamped<'a> {
    TransformStamped {
        header: header(parent, 0),
        child_frame_id: child,
        transform: Pose {
            position: Vector3 {
                x: xyz[0],
                y: xyz[1],
                z: xyz[2],
            },
            orientation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        },
    }
}

#[test]
fn mounts_compose_along_the_static_tree() {
    let optical = UnitQuaternion::from_euler_angles(
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
    );
    let tf = TfMessage {
        transforms: vec![
            transform(
                "base_link",
                "camera_link",
                [0.1, 0.0, 0.05],
                UnitQuaternion::identity(),
            ),
            transform(
                "camera_link",
                "camera_color_optical_frame",
                [0.0, 0.015, 0.0],
                optical,
            ),
        ],
    };
    let lidar = TfMessage {
        transforms: vec![transform(
            "base_link",
            "lidar_link",
            [0.0, 0.0, 0.1],
            UnitQuaternion::identity(),
        )],
    };
    let mut tree = StaticTransforms::default();
    assert_eq!(tree.offer(&tf.encode()).unwrap(), 2);
    assert!(tree.resolve("base_link", "lidar_link").is_none());
    tree.offer(&lidar.encode()).unwrap();
    let camera = tree
        .resolve("base_link", "camera_color_optical_frame")
        .unwrap();
    assert!((camera.translation() - V3::new(0.1, 0.015, 0.05)).norm() < 1e-12);
    // The optical z axis looks along body x, as Fly0's forward mount does.
    let expected = crate::camera::forward_camera_mount(V3::new(0.1, 0.015, 0.05)).unwrap();
    assert!(
        (camera.transform_point(V3::new(0.0, 0.0, 5.0))
            - expected.transform_point(V3::new(0.0, 0.0, 5.0)))
        .norm()
            < 1e-9
    );
    assert!((camera.transform_vector(V3::x()) - expected.transform_vector(V3::x())).norm() < 1e-9);
    assert_eq!(
        tree.resolve("base_link", "lidar_link")
            .map(|p| p.translation()),
        Some(V3::new(0.0, 0.0, 0.1))
    );
    // A cycle ends, unresolved.
    let cycle = TfMessage {
        transforms: vec![
            transform("a", "b", [0.0; 3], UnitQuaternion::identity()),
            transform("b", "a", [0.0; 3], UnitQuaternion::identity()),
        ],
    };
    tree.offer(&cycle.encode()).unwrap();
    assert!(tree.resolve("base_link", "a").is_none());
}

#[test]
fn outputs_decode_back_to_what_the_loop_recorded() {
    let out = Ros2Outputs::new("odom");
    let pose = EdgePose::from_position_yaw(V3::new(1.0, 2.0, 3.0), 0.5).unwrap();
    let messages = out.from_record(&Record::Pose {
        stamp: 1_500 * MS,
        world_from_body: pose,
    });
    assert_eq!(messages.len(), 1);
    let (topic, bytes) = &messages[0];
    assert_eq!(*topic, OutputTopic::Pose);
    let decoded = PoseStamped::decode(bytes).unwrap();
    assert_eq!(decoded.header.frame_id, "odom");
    assert_eq!(
        decoded.header.stamp,
        Time {
            sec: 1,
            nanosec: 500_000_000
        }
    );
    assert_eq!(
        decoded.pose.position,
        Vector3 {
            x: 1.0,
            y: 2.0,
            z: 3.0
        }
    );
    let points = vec![V3::new(0.0, 0.0, 1.0), V3::new(1.0, 0.0, 1.5)];
    let messages = out.from_record(&Record::Trajectory { stamp: 0, points });
    let path = Path::decode(&messages[0].1).unwrap();
    assert_eq!(path.poses.len(), 2);
    assert_eq!(
        path.poses[1].pose.position,
        Vector3 {
            x: 1.0,
            y: 0.0,
            z: 1.5
        }
    );
    assert!(out
        .from_record(&Record::Map {
            stamp: 0,
            points: Vec::new()
        })
        .is_empty());
    for topic in OutputTopic::ALL {
        assert!(topic.type_hash().starts_with("RIHS01_") && topic.type_hash().len() == 7 + 64);
    }
}

#[test]
fn a_jpeg_colour_image_pairs_like_a_raw_one_and_bad_jpegs_are_refused() {
    let mut ros = input();
    ros.camera_info(&info(2)).unwrap();
    let rgb: Vec<u8> = vec![200, 30, 30, 200, 30, 30, 30, 200, 30, 30, 200, 30];
    let size = fly0_proto::ImageSize {
        width: 2,
        height: 2,
    };
    let jpeg = crate::pilot::encode_jpeg(&rgb, size, 100).unwrap();
    let compressed = |format, data| {
        CompressedImage {
            header: header("camera_color_optical_frame", 5 * MS),
            format,
            data,
        }
        .encode()
    };
    assert_eq!(
        ros.compressed_colour(&compressed("jpeg", &jpeg)).unwrap(),
        None
    );
    let frame = ros.depth(&depth(5 * MS, 2)).unwrap().expect("paired");
    assert_eq!((frame.width, frame.height), (2, 2));
    for (got, want) in frame.rgb.iter().zip(&rgb) {
        assert!(got.abs_diff(*want) <= 40, "{:?} vs {rgb:?}", frame.rgb);
    }
    // image_transport's format string names the codec after the pixel format.
    let named = compressed("rgb8; jpeg compressed bgr8", &jpeg);
    assert_eq!(ros.compressed_colour(&named).unwrap(), None);
    let cut = compressed("jpeg", &jpeg[..jpeg.len() / 2]);
    assert!(matches!(
        ros.compressed_colour(&cut),
        Err(Ros2InputError::Jpeg(_))
    ));
    let png = compressed("png", &jpeg);
    assert!(matches!(
        ros.compressed_colour(&png),
        Err(Ros2InputError::CompressedFormat(_))
    ));
}

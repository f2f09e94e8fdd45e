use proptest::prelude::*;

use super::cdr::CdrReader;
use super::convert::CloudPoints;
use super::keys::{dds_type_name, Convention};
use super::msgs::*;
use super::Ros2Error;

fn header(frame_id: &str) -> Header<'_> {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 250_000_000,
        },
        frame_id,
    }
}

fn xyz_fields() -> Vec<PointField<'static>> {
    PointField::xyzi_float32()
}

fn cloud_bytes(points: &[[f32; 4]], big_endian: bool) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| {
            p.iter().flat_map(move |v| {
                if big_endian {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                }
            })
        })
        .collect()
}

fn cloud<'a>(data: &'a [u8], width: u32, big_endian: bool) -> PointCloud2<'a> {
    PointCloud2 {
        header: header("lidar"),
        height: 1,
        width,
        fields: xyz_fields(),
        is_bigendian: big_endian,
        point_step: 16,
        row_step: 16 * width,
        data,
        is_dense: false,
    }
}

#[test]
fn every_message_reads_back_what_was_written() {
    let data = cloud_bytes(&[[1.0, 2.0, 3.0, 9.0]], false);
    let c = cloud(&data, 1, false);
    assert_eq!(PointCloud2::decode(&c.encode()), Ok(c));
    let px = [1u8, 2, 3, 4, 5, 6];
    let image = Image {
        header: header("camera"),
        height: 1,
        width: 2,
        encoding: "rgb8",
        is_bigendian: 0,
        step: 6,
        data: &px,
    };
    assert_eq!(Image::decode(&image.encode()), Ok(image));
    let jpeg = CompressedImage {
        header: header("camera"),
        format: "jpeg",
        data: &px,
    };
    assert_eq!(CompressedImage::decode(&jpeg.encode()), Ok(jpeg));
    let info = CameraInfo {
        header: header("camera"),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob",
        d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
        k: [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            500.0, 0.0, 320.0, 0.0, 0.0, 501.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
    };
    assert_eq!(CameraInfo::decode(&info.encode()), Ok(info));
    let pose = Pose {
        position: Vector3 {
            x: 1.0,
            y: -2.0,
            z: 3.5,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.6,
            w: 0.8,
        },
    };
    let odometry = Odometry {
        header: header("odom"),
        child_frame_id: "base_link",
        pose,
        pose_covariance: [0.5; 36],
    };
    assert_eq!(Odometry::decode(&odometry.encode()), Ok(odometry));
    let tf = TfMessage {
        transforms: vec![
            TransformStamped {
                header: header("base_link"),
                child_frame_id: "camera",
                transform: pose,
            },
            TransformStamped {
                header: header("base_link"),
                child_frame_id: "lidar",
                transform: Pose::default(),
            },
        ],
    };
    assert_eq!(TfMessage::decode(&tf.encode()), Ok(tf));
    let stamped = PoseStamped {
        header: header("map"),
        pose,
    };
    assert_eq!(PoseStamped::decode(&stamped.encode()), Ok(stamped));
    let path = Path {
        header: header("map"),
        poses: vec![stamped, stamped],
    };
    assert_eq!(Path::decode(&path.encode()), Ok(path));
    let markers = MarkerArray {
        markers: vec![Marker {
            header: header("map"),
            ns: "fly0",
            id: 3,
            kind: marker_type::LINE_STRIP,
            action: marker_action::ADD,
            pose,
            scale: Vector3 {
                x: 0.1,
                y: 0.1,
                z: 0.1,
            },
            color: ColorRgba {
                r: 1.0,
                g: 0.5,
                b: 0.0,
                a: 1.0,
            },
            lifetime: Time::default(),
            frame_locked: false,
            points: vec![Vector3::default(), pose.position],
            text: "hover",
        }],
    };
    assert_eq!(MarkerArray::decode(&markers.encode()), Ok(markers));
}

#[test]
fn the_payload_starts_with_little_endian_plain_cdr_and_aligns_after_it() {
    let bytes = PoseStamped {
        header: header(""),
        pose: Pose::default(),
    }
    .encode();
    assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
    // stamp (8) + frame_id length 1 + NUL (5) → 13, padded to 16 before the f64s.
    assert_eq!(bytes.len(), 4 + 16 + 7 * 8);
}

#[test]
fn big_endian_cdr_is_read() {
    // A PoseStamped written by hand as CDR_BE: stamp, empty frame id, pose.
    let mut b = vec![0u8, 0, 0, 0];
    b.extend_from_slice(&7i32.to_be_bytes());
    b.extend_from_slice(&5u32.to_be_bytes());
    b.extend_from_slice(&1u32.to_be_bytes());
    b.extend_from_slice(&[0, 0, 0, 0]); // NUL, then padding to 8
    for v in [1.0f64, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        b.extend_from_slice(&v.to_be_bytes());
    }
    let p = PoseStamped::decode(&b).unwrap();
    assert_eq!(p.header.stamp, Time { sec: 7, nanosec: 5 });
    assert_eq!(
        p.pose.position,
        Vector3 {
            x: 1.0,
            y: 2.0,
            z: 3.0
        }
    );
    assert_eq!(p.pose.orientation.w, 1.0);
}

#[test]
fn other_encapsulations_and_bad_strings_are_typed_errors() {
    let mut bytes = PoseStamped::default().encode();
    bytes[1] = 0x07; // XCDR2 little-endian
    assert_eq!(
        PoseStamped::decode(&bytes),
        Err(Ros2Error::Encapsulation(7))
    );
    let mut bytes = PoseStamped {
        header: header("ab"),
        pose: Pose::default(),
    }
    .encode();
    bytes[4 + 8 + 4 + 2] = b'!'; // the NUL of "ab"
    assert!(matches!(
        PoseStamped::decode(&bytes),
        Err(Ros2Error::Invalid {
            field: "header.frame_id",
            ..
        })
    ));
    let mut long = PoseStamped::default().encode();
    long.extend_from_slice(&[0; 8]);
    assert_eq!(PoseStamped::decode(&long), Err(Ros2Error::Trailing(8)));
}

#[test]
fn a_huge_declared_length_fails_before_allocating() {
    let data = cloud_bytes(&[[1.0, 2.0, 3.0, 0.0]], false);
    let mut bytes = cloud(&data, 1, false).encode();
    // The field count sits after stamp (8), "lidar\0" (4 + 6 → 18, aligned 20), height, width.
    let at = 4 + 20 + 8;
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        PointCloud2::decode(&bytes),
        Err(Ros2Error::Truncated { .. })
    ));
}

#[test]
fn clouds_of_other_layouts_give_the_same_points() {
    let points = [
        [1.0, 2.0, 3.0, 0.5],
        [f32::NAN, 0.0, 0.0, 0.0],
        [-4.0, 5.5, -6.25, 1.0],
    ];
    let expect = CloudPoints {
        points: vec![[1.0, 2.0, 3.0], [-4.0, 5.5, -6.25]],
        non_finite: 1,
    };
    for big in [false, true] {
        let data = cloud_bytes(&points, big);
        assert_eq!(
            cloud(&data, 3, big).xyz(),
            Ok(expect.clone()),
            "big-endian {big}"
        );
    }
    // Intensity first, then z y x as f64, padded rows of an organised 1 × 3 cloud.
    let mut data = Vec::new();
    for p in points {
        data.extend_from_slice(&p[3].to_le_bytes());
        for v in [p[2], p[1], p[0]] {
            data.extend_from_slice(&f64::from(v).to_le_bytes());
        }
        data.extend_from_slice(&[0; 4]);
    }
    let fields = vec![
        PointField {
            name: "intensity",
            offset: 0,
            datatype: point_datatype::FLOAT32,
            count: 1,
        },
        PointField {
            name: "z",
            offset: 4,
            datatype: point_datatype::FLOAT64,
            count: 1,
        },
        PointField {
            name: "y",
            offset: 12,
            datatype: point_datatype::FLOAT64,
            count: 1,
        },
        PointField {
            name: "x",
            offset: 20,
            datatype: point_datatype::FLOAT64,
            count: 1,
        },
    ];
    let mut padded = Vec::new();
    for point in data.chunks_exact(32) {
        padded.extend_from_slice(point);
        padded.extend_from_slice(&[0xAA; 8]); // row padding
    }
    let odd = PointCloud2 {
        height: 3,
        width: 1,
        fields,
        point_step: 32,
        row_step: 40,
        data: &padded,
        ..cloud(&[], 1, false)
    };
    assert_eq!(odd.xyz(), Ok(expect));
}

#[test]
fn inconsistent_clouds_are_refused() {
    let data = cloud_bytes(&[[1.0, 2.0, 3.0, 0.0]; 4], false);
    let base = cloud(&data, 4, false);
    let cases = [
        PointCloud2 {
            width: 5,
            ..base.clone()
        },
        PointCloud2 {
            row_step: 8,
            ..base.clone()
        },
        PointCloud2 {
            point_step: 0,
            ..base.clone()
        },
        PointCloud2 {
            point_step: 8,
            row_step: 32,
            ..base.clone()
        },
        PointCloud2 {
            width: u32::MAX,
            height: u32::MAX,
            ..base.clone()
        },
        PointCloud2 {
            fields: xyz_fields()[1..].to_vec(),
            ..base.clone()
        },
        PointCloud2 {
            fields: xyz_fields()
                .into_iter()
                .map(|f| PointField {
                    datatype: point_datatype::UINT16,
                    ..f
                })
                .collect(),
            ..base.clone()
        },
    ];
    for (i, case) in cases.iter().enumerate() {
        assert!(case.xyz().is_err(), "case {i} was accepted");
    }
    assert_eq!(base.xyz().map(|c| c.points.len()), Ok(4));
}

fn image<'a>(encoding: &'a str, width: u32, step: u32, data: &'a [u8]) -> Image<'a> {
    Image {
        header: header("camera"),
        height: 2,
        width,
        encoding,
        is_bigendian: 0,
        step,
        data,
    }
}

#[test]
fn images_become_rgb_and_depth_millimetres() {
    let rgb = [
        10u8, 20, 30, 40, 50, 60, 0, 0, 70, 80, 90, 100, 110, 120, 0, 0,
    ];
    let expect = vec![10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120];
    assert_eq!(image("rgb8", 2, 8, &rgb).rgb(), Ok(expect.clone()));
    let bgr: Vec<u8> = rgb
        .chunks(8)
        .flat_map(|r| [r[2], r[1], r[0], r[5], r[4], r[3], 0, 0])
        .collect();
    assert_eq!(image("bgr8", 2, 8, &bgr).rgb(), Ok(expect));
    assert_eq!(
        image("mono8", 1, 1, &[7, 9]).rgb(),
        Ok(vec![7, 7, 7, 9, 9, 9])
    );
    let mm: Vec<u8> = [1500u16, 0, 65535, 2]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    assert_eq!(
        image("16UC1", 2, 4, &mm).depth_mm(),
        Ok(vec![1500, 0, 65535, 2])
    );
    let be: Vec<u8> = [1500u16, 0, 65535, 2]
        .iter()
        .flat_map(|v| v.to_be_bytes())
        .collect();
    let big = Image {
        is_bigendian: 1,
        ..image("16UC1", 2, 4, &be)
    };
    assert_eq!(big.depth_mm(), Ok(vec![1500, 0, 65535, 2]));
    let m: Vec<u8> = [1.2345f32, f32::NAN, -1.0, 70.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    assert_eq!(image("32FC1", 2, 8, &m).depth_mm(), Ok(vec![1235, 0, 0, 0]));
}

#[test]
fn inconsistent_images_are_refused() {
    let px = [0u8; 12];
    assert_eq!(
        image("yuv422", 2, 6, &px).rgb(),
        Err(Ros2Error::Encoding("yuv422".into()))
    );
    assert!(
        image("rgb8", 2, 5, &px).rgb().is_err(),
        "step below width × 3"
    );
    assert!(
        image("rgb8", 3, 6, &px).rgb().is_err(),
        "step × height ≠ data"
    );
    assert!(image("rgb8", 0, 0, &[]).rgb().is_err(), "empty");
    assert!(Image {
        height: u32::MAX,
        ..image("rgb8", u32::MAX, u32::MAX, &px)
    }
    .rgb()
    .is_err());
    assert!(
        image("rgb8", 2, 6, &px).depth_mm().is_err(),
        "colour as depth"
    );
    assert!(Image {
        is_bigendian: 2,
        ..image("16UC1", 3, 6, &px)
    }
    .depth_mm()
    .is_err());
}

#[test]
fn stamps_convert_both_ways() {
    for nanos in [
        0,
        1,
        999_999_999,
        1_000_000_000,
        1_700_000_000_250_000_000,
        -1,
    ] {
        assert_eq!(Time::from_nanos(nanos).nanos(), nanos);
    }
    let mut bytes = PoseStamped::default().encode();
    bytes[8..12].copy_from_slice(&1_000_000_000u32.to_le_bytes());
    assert!(matches!(
        PoseStamped::decode(&bytes),
        Err(Ros2Error::Invalid {
            field: "stamp.nanosec",
            ..
        })
    ));
}

#[test]
fn keys_follow_the_bridge_and_rmw_zenoh() {
    assert_eq!(
        dds_type_name("sensor_msgs/msg/Image"),
        "sensor_msgs::msg::dds_::Image_"
    );
    let bridge = Convention::Ros2Bridge;
    assert_eq!(
        bridge.subscribe_key("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        "camera/color/image_raw"
    );
    let rmw = Convention::RmwZenoh { domain: 0 };
    assert_eq!(
        rmw.subscribe_key("/livox/lidar", "sensor_msgs/msg/PointCloud2"),
        "0/livox/lidar/sensor_msgs::msg::dds_::PointCloud2_/*"
    );
    assert_eq!(
        rmw.publish_key("/fly0/path", "nav_msgs/msg/Path", "RIHS01_ab"),
        "0/fly0/path/nav_msgs::msg::dds_::Path_/RIHS01_ab"
    );
}

fn decode_any(bytes: &[u8]) {
    // Each decoder either refuses or returns; the conversions too.
    if let Ok(c) = PointCloud2::decode(bytes) {
        let _ = c.xyz();
    }
    if let Ok(i) = Image::decode(bytes) {
        let _ = (i.rgb(), i.depth_mm());
    }
    let _ = CompressedImage::decode(bytes);
    let _ = CameraInfo::decode(bytes);
    let _ = Odometry::decode(bytes);
    let _ = TfMessage::decode(bytes);
    let _ = MarkerArray::decode(bytes);
    let _ = Path::decode(bytes);
}

fn sample_messages() -> Vec<Vec<u8>> {
    let data = cloud_bytes(&[[1.0, 2.0, 3.0, 0.0]; 3], false);
    let px = [5u8; 12];
    vec![
        cloud(&data, 3, false).encode(),
        image("rgb8", 2, 6, &px).encode(),
        image("16UC1", 3, 6, &px).encode(),
        TfMessage {
            transforms: vec![TransformStamped {
                header: header("a"),
                child_frame_id: "b",
                transform: Pose::default(),
            }],
        }
        .encode(),
        Odometry {
            header: header("odom"),
            child_frame_id: "base_link",
            pose: Pose::default(),
            pose_covariance: [0.0; 36],
        }
        .encode(),
    ]
}

/// Whether `bytes` decode as sample `m`'s own type.
fn decodes_as_sample(m: usize, bytes: &[u8]) -> bool {
    match m {
        0 => PointCloud2::decode(bytes).is_ok(),
        1 | 2 => Image::decode(bytes).is_ok(),
        3 => TfMessage::decode(bytes).is_ok(),
        _ => Odometry::decode(bytes).is_ok(),
    }
}

#[test]
fn every_truncation_is_an_error() {
    for (m, bytes) in sample_messages().iter().enumerate() {
        assert!(decodes_as_sample(m, bytes), "message {m} decodes whole");
        // Cut past the end padding a reader tolerates.
        for len in 0..bytes.len().saturating_sub(3) {
            assert!(
                !decodes_as_sample(m, &bytes[..len]),
                "message {m} cut at {len} still decodes"
            );
        }
    }
}

proptest! {
    #[test]
    fn mutated_messages_never_panic(
        which in 0usize..5,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = sample_messages().swap_remove(which);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        decode_any(&bytes);
        let len = cut.index(bytes.len() + 1);
        decode_any(&bytes[..len]);
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let mut with_header = vec![0, 1, 0, 0];
        with_header.extend_from_slice(&bytes);
        decode_any(&with_header);
        decode_any(&bytes);
        let _ = CdrReader::new(&bytes);
    }
}

#[test]
fn a_pose_stamped_is_byte_for_byte_what_rosbags_writes() {
    // `rosbags` 0.11.9 (`get_typestore(Stores.ROS2_JAZZY).serialize_cdr`) on
    // PoseStamped(stamp 1700000000 s 123456789 ns, frame "map", position
    // (1, 2, 3), identity orientation).
    let reference = "0001000000f1536515cd5b07040000006d617000000000000000f03f\
        00000000000000400000000000000840000000000000000000000000000000000000\
        000000000000000000000000f03f";
    let bytes: Vec<u8> = (0..reference.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&reference[i..i + 2], 16).unwrap())
        .collect();
    let ours = PoseStamped {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789,
            },
            frame_id: "map",
        },
        pose: Pose {
            position: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            orientation: Quaternion::default(),
        },
    };
    assert_eq!(ours.encode(), bytes);
}

use super::*;
use crate::camera::forward_camera_mount;
use crate::test_support::intrinsics_896;
use fly0_proto::{ImageSize, Relation};
use std::f64::consts::FRAC_PI_2;

const W: u32 = 896;

/// The depth histogram's resolution near 10 m (a bin is 2^-13 of the depth), with margin.
const DEPTH_BIN_TOLERANCE_M: f64 = 2e-3;

/// Camera looking along body +x: optical z = body x, optical x = body −y,
/// optical y = body −z; mounted 0.1 m ahead of the body origin.
fn body_from_camera() -> Pose {
    forward_camera_mount(Vector3::new(0.1, 0.0, 0.0)).unwrap()
}

fn plane(depth_m: f32) -> DepthFrame {
    DepthFrame::new(W, W, vec![depth_m; (W * W) as usize]).unwrap()
}

fn capture<'a>(depth: &'a DepthFrame, world_from_body: Pose) -> Capture<'a> {
    Capture {
        depth,
        intrinsics: intrinsics_896(),
        framing: GroundingFraming::new(ImageSize {
            width: W,
            height: W,
        })
        .unwrap(),
        body_from_camera: body_from_camera(),
        world_from_body,
        stamp: 0,
    }
}

fn grounding(point: [f64; 2], bbox: [f64; 4], confidence: f64) -> Grounding {
    Grounding::new(
        point,
        bbox,
        Relation::None,
        confidence,
        ImageSize::GROUNDING,
    )
    .unwrap()
}

fn lift_with(depth: &DepthFrame, g: &Grounding) -> Result<Lifted, LiftRejection> {
    let pose = Pose::IDENTITY;
    lift(
        g,
        &capture(depth, pose),
        &LiftConfig::default(),
        &mut RoiScratch::new(),
    )
}

#[test]
fn hand_worked_plane_and_pose_give_the_known_point() {
    // Box centred on (600, 300); a fronto-parallel plane at 10 m.
    // Camera point: ((600−448)/448·10, (300−448)/448·10, 10) = (3.392857, −3.303571, 10).
    // Body: (10 + 0.1, −3.392857, 3.303571). UAV at (5, 2, 3) facing north
    // (yaw 90°): world = (5 + 3.392857, 2 + 10.1, 3 + 3.303571).
    let depth = plane(10.0);
    let pose = Pose::from_position_yaw(Vector3::new(5.0, 2.0, 3.0), FRAC_PI_2).unwrap();
    let g = grounding([600.0, 300.0], [560.0, 260.0, 640.0, 340.0], 0.9);
    let lifted = lift(
        &g,
        &capture(&depth, pose),
        &LiftConfig::default(),
        &mut RoiScratch::new(),
    )
    .unwrap();
    let expected = Vector3::new(5.0 + 152.0 / 44.8, 2.0 + 10.1, 3.0 + 148.0 / 44.8);
    assert!(
        (lifted.object_world - expected).norm() < DEPTH_BIN_TOLERANCE_M,
        "{:?}",
        lifted.object_world
    );
    // Depths are binned to 2^-13 of their value (1.2 mm at 10 m).
    assert!((lifted.stats.median_m - 10.0).abs() < DEPTH_BIN_TOLERANCE_M);
    assert_eq!(lifted.stats.variance_m2, 0.0);
    assert_eq!(lifted.stats.valid_ratio, 1.0);
    assert!((lifted.weight - 0.9).abs() < 1e-12, "w = c when σ² = 0");
}

#[test]
fn the_pose_of_capture_time_is_what_moves_the_point() {
    let depth = plane(8.0);
    let g = grounding([448.0, 448.0], [400.0, 400.0, 496.0, 496.0], 0.9);
    let at_capture = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.0).unwrap();
    let later = Pose::from_position_yaw(Vector3::new(3.0, 0.0, 2.0), 0.5).unwrap();
    let config = LiftConfig::default();
    let a = lift(
        &g,
        &capture(&depth, at_capture),
        &config,
        &mut RoiScratch::new(),
    )
    .unwrap();
    let b = lift(&g, &capture(&depth, later), &config, &mut RoiScratch::new()).unwrap();
    assert!((a.object_world - Vector3::new(8.1, 0.0, 2.0)).norm() < DEPTH_BIN_TOLERANCE_M);
    assert!((a.object_world - b.object_world).norm() > 1.0);
}

#[test]
fn patch_side_follows_the_formula() {
    let c = LiftConfig::default();
    assert_eq!(c.patch_side_px(200.0, 300.0), 71); // 0.35·200 = 70 → 2·35 + 1
    assert_eq!(c.patch_side_px(64.0, 64.0), 23); // 22.4 → 2·11 + 1
    assert_eq!(c.patch_side_px(40.0, 40.0), 21); // 14 → clipped to 21 → 21
    assert_eq!(c.patch_side_px(100.0, 61.0), 21); // 21.35 → 2·10 + 1
    assert_eq!(c.patch_side_px(896.0, 896.0), 97); // clipped to 96 → 97
    assert_eq!(c.patch_side_px(300.0, 8.0), 21);
}

#[test]
fn support_is_the_patch_intersected_with_the_box() {
    // Box 300×300 → patch 97 (clip 96 → 97): Ω = 97×97 around the point.
    let depth = plane(5.0);
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.9);
    let lifted = lift_with(&depth, &g).unwrap();
    assert_eq!(lifted.patch_side_px, 97);
    assert_eq!(lifted.stats.total, 97 * 97);
    // A point near the box's left edge: the patch is cut by the box.
    let g = grounding([305.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.9);
    let lifted = lift_with(&depth, &g).unwrap();
    assert_eq!(lifted.stats.total, (353 - 300) * 97);
}

#[test]
fn depth_range_is_open_at_both_ends() {
    let config = LiftConfig::default();
    let rect = PixelRect {
        x0: 0,
        y0: 0,
        x1: 4,
        y1: 1,
    };
    let frame = DepthFrame::new(4, 1, vec![0.8, 0.81, 34.9, 35.0]).unwrap();
    let stats = roi_statistics(&frame, rect, &config, &mut RoiScratch::new()).unwrap();
    assert_eq!((stats.valid, stats.total), (2, 4));
}

#[test]
fn nan_inf_zero_and_negative_depths_are_missing_not_errors() {
    let config = LiftConfig::default();
    let frame = DepthFrame::new(
        6,
        1,
        vec![f32::NAN, f32::INFINITY, 0.0, -3.0, f32::NEG_INFINITY, 4.0],
    )
    .unwrap();
    let rect = PixelRect {
        x0: 0,
        y0: 0,
        x1: 6,
        y1: 1,
    };
    let stats = roi_statistics(&frame, rect, &config, &mut RoiScratch::new()).unwrap();
    assert_eq!(stats.valid, 1);
    assert!((stats.median_m - 4.0).abs() < DEPTH_BIN_TOLERANCE_M);
    let all_bad = DepthFrame::new(2, 1, vec![f32::NAN, 0.0]).unwrap();
    let rect = PixelRect {
        x0: 0,
        y0: 0,
        x1: 2,
        y1: 1,
    };
    assert!(roi_statistics(&all_bad, rect, &config, &mut RoiScratch::new()).is_none());
}

#[test]
fn variance_is_computed_after_trimming_ten_percent_at_each_end() {
    let config = LiftConfig::default();
    // 20 samples: 2 low outliers, 16 at 5 ± 0.5, 2 high outliers.
    let mut samples = vec![1.0f32, 1.0, 30.0, 30.0];
    samples.extend((0..16).map(|i| if i % 2 == 0 { 4.5 } else { 5.5 }));
    let frame = DepthFrame::new(20, 1, samples).unwrap();
    let rect = PixelRect {
        x0: 0,
        y0: 0,
        x1: 20,
        y1: 1,
    };
    let stats = roi_statistics(&frame, rect, &config, &mut RoiScratch::new()).unwrap();
    assert!(
        (stats.variance_m2 - 0.25).abs() < 1e-5,
        "{}",
        stats.variance_m2
    );
    let near = |x: f64| (stats.median_m - x).abs() < DEPTH_BIN_TOLERANCE_M;
    assert!(near(4.5) || near(5.5), "{}", stats.median_m);
    // Without trimming the outliers would dominate.
    let untrimmed = LiftConfig {
        trim_fraction: 0.0,
        ..config
    };
    let stats = roi_statistics(&frame, rect, &untrimmed, &mut RoiScratch::new()).unwrap();
    assert!(stats.variance_m2 > 30.0);
}

/// A depth frame whose left half is at `near` and right half at `far`.
fn split(near: f32, far: f32) -> DepthFrame {
    let data = (0..W * W)
        .map(|i| if i % W < W / 2 { near } else { far })
        .collect();
    DepthFrame::new(W, W, data).unwrap()
}

#[test]
fn depth_discontinuity_above_tau_var_is_unreliable() {
    // Half 5 m, half 8 m: σ² ≈ 2.25 (±1.5 m) after trimming the ends of each mode.
    let depth = split(5.0, 8.2);
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.9);
    let err = lift_with(&depth, &g).unwrap_err();
    assert!(
        matches!(err, LiftRejection::DepthVariance { .. }),
        "{err:?}"
    );
    assert!(err.requests_regrounding());
    let depth = split(5.0, 7.8);
    assert!(lift_with(&depth, &g).is_ok(), "σ² just under 2.25 passes");
}

#[test]
fn valid_ratio_below_tau_occ_is_unreliable() {
    // Sky (NaN) over the left 66 % of the patch.
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.9);
    let make = |valid_from: u32| {
        let data = (0..W * W)
            .map(|i| if i % W < valid_from { f32::NAN } else { 6.0 })
            .collect();
        DepthFrame::new(W, W, data).unwrap()
    };
    // Patch columns 399..=495 (centres in [399.5, 496.5)); valid from
    // column 463 → 33/97 = 0.340.
    let err = lift_with(&make(463), &g).unwrap_err();
    assert!(
        matches!(err, LiftRejection::InvalidDepthRatio { ratio, .. } if (ratio - 33.0 / 97.0).abs() < 1e-9)
    );
    assert!(err.requests_regrounding());
    // Valid from column 461 → 35/97 = 0.361.
    assert!(lift_with(&make(461), &g).is_ok());
    let err = lift_with(&make(W), &g).unwrap_err();
    assert!(matches!(err, LiftRejection::InvalidDepthRatio { ratio, .. } if ratio == 0.0));
}

#[test]
fn confidence_gates_before_and_after_depth_uncertainty() {
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.34);
    let err = lift_with(&plane(6.0), &g).unwrap_err();
    assert!(matches!(err, LiftRejection::LowConfidence { .. }));
    assert!(!err.requests_regrounding());
    // c = 0.4 with σ² = 1.0: w = 0.4·e^(−1/2.25) = 0.2565 → kept.
    // c = 0.4 with σ² = 1.21: w = 0.4·e^(−1.21/2.25) = 0.2336 → rejected.
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.4);
    let lifted = lift_with(&split(5.0, 7.0), &g).unwrap();
    // The patch straddles the split 49:48 columns, so σ² is 1.0 to 1e-3.
    assert!((lifted.stats.variance_m2 - 1.0).abs() < 1e-3);
    let expected = 0.4 * (-lifted.stats.variance_m2 / 2.25).exp();
    assert!((lifted.weight - expected).abs() < 1e-12);
    assert!(lifted.weight > 0.25);
    let err = lift_with(&split(5.0, 7.2), &g).unwrap_err();
    assert!(matches!(err, LiftRejection::LowWeight { .. }), "{err:?}");
}

#[test]
fn mismatched_captures_are_refused() {
    let small = DepthFrame::new(640, 480, vec![5.0; 640 * 480]).unwrap();
    let g = grounding([448.0, 448.0], [300.0, 300.0, 600.0, 600.0], 0.9);
    assert!(matches!(
        lift_with(&small, &g),
        Err(LiftRejection::CaptureMismatch(_))
    ));
    assert!(DepthFrame::new(4, 4, vec![1.0; 15]).is_err());
    assert!(DepthFrame::new(0, 0, vec![]).is_err());
}

#[test]
fn a_box_in_the_letterbox_padding_is_outside_the_camera() {
    let (w, h) = (1280u32, 720u32);
    let depth = DepthFrame::new(w, h, vec![5.0; (w * h) as usize]).unwrap();
    let k = Intrinsics {
        fx: 640.0,
        fy: 640.0,
        cx: 640.0,
        cy: 360.0,
        width: w,
        height: h,
    };
    let capture = Capture {
        depth: &depth,
        intrinsics: k,
        framing: GroundingFraming::new(k.size()).unwrap(),
        body_from_camera: body_from_camera(),
        world_from_body: Pose::IDENTITY,
        stamp: 0,
    };
    let config = LiftConfig::default();
    // Rows 0..196 of the grounding image are padding.
    let g = grounding([448.0, 100.0], [400.0, 50.0, 500.0, 150.0], 0.9);
    assert_eq!(
        lift(&g, &capture, &config, &mut RoiScratch::new()),
        Err(LiftRejection::OutsideCamera)
    );
    // The same object inside the picture lifts, with the camera-pixel support.
    let g = grounding([448.0, 448.0], [400.0, 400.0, 500.0, 500.0], 0.9);
    let lifted = lift(&g, &capture, &config, &mut RoiScratch::new()).unwrap();
    assert!(
        lifted.stats.total > 21 * 21,
        "1/0.7 camera pixels per grounding pixel"
    );
}

#[test]
fn a_point_far_outside_its_box_has_no_support() {
    let g = grounding([100.0, 100.0], [500.0, 500.0, 600.0, 600.0], 0.9);
    assert_eq!(lift_with(&plane(5.0), &g), Err(LiftRejection::EmptySupport));
}

#[test]
fn inverted_empty_and_overhanging_rects_do_not_panic() {
    let depth = plane(10.0);
    let config = LiftConfig::default();
    let mut scratch = RoiScratch::new();
    let rect = |x0, y0, x1, y1| PixelRect { x0, y0, x1, y1 };
    // Inverted in x (inside the frame), inverted in y, empty: no valid depth.
    for r in [rect(50, 10, 20, 40), rect(10, 40, 20, 10), rect(5, 5, 5, 5)] {
        assert_eq!(
            roi_statistics(&depth, r, &config, &mut scratch),
            None,
            "{r:?}"
        );
    }
    // Half outside the frame: the outside half counts as missing depth.
    let stats = roi_statistics(&depth, rect(W - 10, 0, W + 10, 20), &config, &mut scratch)
        .expect("the inside half is valid");
    assert_eq!((stats.valid, stats.total), (200, 400));
    assert_eq!(stats.valid_ratio, 0.5);
    assert!((stats.median_m - 10.0).abs() < 0.01);
}

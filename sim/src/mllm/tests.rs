//! Tests of the whole model on rendered frames, the coordinate conventions,
//! determinism and the invalid outputs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fly0_cloud::profile::{CoordinateProfile, QwenResize};
use fly0_edge::geometry::Pose;
use fly0_proto::{ImageSize, Relation};
use nalgebra::Vector3;

use super::answer::{invalid_text, json_text, pick, to_convention, Invalid, Raw};
use super::calibrate::{answer_text, request_body, truth_box};
use super::clause::understand;
use super::image::{decode_jpeg, encode_jpeg};
use super::profile::{Convention, Profile};
use super::segment::{segment, Candidate};
use super::SimMllm;
use crate::camera::{render, CameraConfig, RgbdFrame};
use crate::rng::Rng;
use crate::scene::{object_id, Class, Scene, SceneKind, SceneObject};
use crate::trace::Tracer;

fn scene(objects: Vec<SceneObject>) -> Scene {
    Scene {
        name: "mllm-test".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [100.0, 100.0],
        objects,
    }
}

fn object(class: Class, x: f64, y: f64) -> SceneObject {
    SceneObject::new(class, [x, y, 0.0], 0.0, class.default_size())
}

/// Renders from 2 m above the origin looking east (+x), JPEG round trip.
fn frame_and_jpeg(scene: &Scene) -> (RgbdFrame, Vec<u8>) {
    let tracer = Tracer::new(scene);
    let camera = CameraConfig {
        threads: 2,
        ..CameraConfig::default()
    };
    let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.0).unwrap();
    let frame = render(&camera, &tracer.at(0.0), &body, 0);
    let jpeg = encode_jpeg(frame.width, frame.height, &frame.rgb, 85).unwrap();
    (frame, jpeg)
}

fn iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let area = |r: [f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    inter / (area(a) + area(b) - inter)
}

/// The candidate the model picks for `clause`, without error draws.
fn picked(jpeg: &[u8], clause: &str) -> Candidate {
    let candidates = segment(&decode_jpeg(jpeg).unwrap());
    let query = understand(clause, None).unwrap();
    let perfect = Profile {
        wrong_instance_rate: 0.0,
        ..Profile::default_profile()
    };
    pick(&candidates, &query, &perfect, &mut Rng::new(1))
        .expect("a pick")
        .candidate
}

fn assert_boxes(scene: &Scene, jpeg: &[u8], frame: &RgbdFrame, clause: &str, index: usize) {
    let got = picked(jpeg, clause);
    let (truth, _) = truth_box(frame, object_id(index)).expect("target visible");
    let overlap = iou(got.bbox, truth);
    // JPEG chroma bleed widens thin objects by a few pixels: 0.6 still
    // tells the right instance from any other.
    assert!(
        overlap >= 0.6,
        "{clause}: box {:?} vs instance {truth:?} (IoU {overlap:.2}); scene {:?}",
        got.bbox,
        scene.objects[index].class
    );
}

#[test]
fn segmentation_boxes_the_instance_of_unambiguous_clauses() {
    let s = scene(vec![
        object(Class::Car, 14.0, 3.0),
        object(Class::Tree, 18.0, -5.0),
        object(Class::Bench, 9.0, -1.5),
        object(Class::Fountain, 22.0, 4.0),
        object(Class::Pedestrian, 11.0, 1.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    assert_boxes(&s, &jpeg, &frame, "fly to the front of the red car", 0);
    assert_boxes(&s, &jpeg, &frame, "hover above the tree", 1);
    assert_boxes(&s, &jpeg, &frame, "go to the bench", 2);
    assert_boxes(&s, &jpeg, &frame, "approach the person", 4);
}

/// The candidates of `class` the segmenter finds in a JPEG.
fn of_class(jpeg: &[u8], class: Class) -> Vec<Candidate> {
    segment(&decode_jpeg(jpeg).unwrap())
        .into_iter()
        .filter(|c| c.class == class)
        .collect()
}

#[test]
fn lamp_posts_are_found_whole_and_a_trunk_is_not_one() {
    // Camera 2 m up looking east: the posts' heads (5 m) are above the
    // horizon, against the sky, and the trunk is a dark bar too.
    let s = scene(vec![
        object(Class::LampPost, 12.0, 3.0),
        object(Class::LampPost, 16.0, -2.5),
        object(Class::Tree, 18.0, 6.0),
        object(Class::Building, 40.0, 0.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    let posts = of_class(&jpeg, Class::LampPost);
    assert_eq!(posts.len(), 2, "{posts:?}");
    assert_boxes(&s, &jpeg, &frame, "fly to the leftmost lamp post", 0);
    assert_boxes(&s, &jpeg, &frame, "go to the rightmost street lamp", 1);
    // The box reaches the head, not only the pole.
    let (truth, _) = truth_box(&frame, object_id(0)).unwrap();
    let got = picked(&jpeg, "fly to the leftmost lamp post");
    assert!(
        (got.bbox[1] - truth[1]).abs() <= 4.0,
        "{got:?} vs {truth:?}"
    );
}

#[test]
fn a_lamp_post_behind_a_black_car_is_one_and_a_bicycle_end_on_is_none() {
    // A black car parked across the view in front of the post's foot
    // (its dark body and wheels continue the pole's dark bar sideways),
    // and a bicycle ridden straight away from the camera: its wheels in
    // line are a short dark bar under a yellow frame.
    let mut car = SceneObject::new(Class::Car, [10.0, 0.6, 0.0], 90.0, [4.4, 1.75, 1.45]);
    car.color = [25, 25, 28];
    let s = scene(vec![
        object(Class::LampPost, 14.0, 0.0),
        car,
        object(Class::Bicycle, 7.0, -2.5),
        object(Class::Building, 40.0, 0.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    let posts = of_class(&jpeg, Class::LampPost);
    assert_eq!(posts.len(), 1, "{posts:?}");
    assert_boxes(&s, &jpeg, &frame, "fly to the lamp post", 0);
}

#[test]
fn a_statue_in_the_shade_is_one_with_its_plinth() {
    // Seen from the west, the statue's faces are in the shade: its stone
    // has the grey of a far wall in the fog, its plinth the road's grey.
    let s = scene(vec![
        object(Class::Statue, 9.0, 0.0),
        object(Class::Bench, 8.0, 3.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    assert_boxes(&s, &jpeg, &frame, "fly to the statue", 0);
}

#[test]
fn buildings_one_behind_another_are_two_and_a_corner_is_no_seam() {
    // One colour for every building: a low block in front hides the
    // left half of a taller one behind it, so their walls are one
    // component; a third block to the right shows two walls meeting at
    // its corner, which is one building.
    let block =
        |x: f64, y: f64, size: [f64; 3]| SceneObject::new(Class::Building, [x, y, 0.0], 0.0, size);
    let s = scene(vec![
        block(48.0, 9.0, [16.0, 12.0, 14.0]),
        block(30.0, 0.0, [10.0, 10.0, 7.0]),
        block(34.0, -14.0, [14.0, 10.0, 12.0]),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    let buildings = of_class(&jpeg, Class::Building);
    assert_eq!(buildings.len(), 3, "{buildings:?}");
    for index in 0..3 {
        let (truth, _) = truth_box(&frame, object_id(index)).expect("visible");
        assert!(
            buildings.iter().any(|c| iou(c.bbox, truth) >= 0.6),
            "building {index} at {truth:?}: {buildings:?}"
        );
    }
    // East-facing camera: +y (north) is image left.
    assert_boxes(&s, &jpeg, &frame, "fly to the leftmost building", 0);
    assert_boxes(&s, &jpeg, &frame, "fly to the rightmost building", 2);
}

#[test]
fn colour_and_second_referent_pick_the_right_one_of_two() {
    let mut blue = object(Class::Car, 15.0, -4.0);
    blue.color = [30, 60, 200];
    let s = scene(vec![
        object(Class::Car, 15.0, 4.0),
        blue,
        object(Class::Tree, 20.0, 6.0),
        object(Class::Tree, 20.0, -6.0),
        object(Class::Fountain, 20.0, 0.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    // East-facing camera: +y (north) is image left.
    assert_boxes(&s, &jpeg, &frame, "fly to the blue car", 1);
    assert_boxes(&s, &jpeg, &frame, "fly to the red car", 0);
    assert_boxes(&s, &jpeg, &frame, "go to the tree left of the fountain", 2);
    assert_boxes(&s, &jpeg, &frame, "go to the tree right of the fountain", 3);
    assert_boxes(&s, &jpeg, &frame, "go to the rightmost tree", 3);
}

#[test]
fn the_served_answer_grounds_the_target_and_names_the_relation() {
    let s = scene(vec![
        object(Class::Car, 14.0, 0.0),
        object(Class::Tree, 16.0, -6.0),
    ]);
    let (frame, jpeg) = frame_and_jpeg(&s);
    let (truth, _) = truth_box(&frame, object_id(0)).unwrap();
    for name in super::NAMES {
        let profile = Profile {
            invalid_rate: 0.0,
            ..Profile::by_name(name).unwrap()
        };
        let model = SimMllm::new(profile, 3);
        let response = model.respond(&request_body(
            model.model(),
            &jpeg,
            "fly to the front of the car",
        ));
        assert_eq!(response.status, 200, "{name}");
        let text = answer_text(&response.body).unwrap();
        // Parsed the way the cloud does: its coordinate auto-detection.
        let cloud = CoordinateProfile::detect(model.model(), QwenResize::QWEN2_5_VL);
        let g = cloud.parse(&text, ImageSize::GROUNDING).expect(&text);
        assert_eq!(g.relation(), Relation::Front, "{name}");
        let p = g.point();
        assert!(
            p.x > truth[0] - 30.0
                && p.x < truth[2] + 30.0
                && p.y > truth[1] - 30.0
                && p.y < truth[3] + 30.0,
            "{name}: {text} vs {truth:?}"
        );
        let b = g.bbox();
        assert!(iou([b.x1, b.y1, b.x2, b.y2], truth) > 0.5, "{name}: {text}");
        assert!(g.confidence() > 0.5, "{name}: {text}");
        assert!(response.latency_nanos > 0);
    }
}

#[test]
fn an_absent_class_gets_a_low_confidence_answer() {
    let s = scene(vec![object(Class::Car, 14.0, 0.0)]);
    let (_, jpeg) = frame_and_jpeg(&s);
    let model = SimMllm::new(Profile::default_profile(), 0);
    let response = model.respond(&request_body(model.model(), &jpeg, "fly to the statue"));
    let text = answer_text(&response.body).unwrap();
    let g = fly0_proto::parse_grounding(&text, ImageSize::GROUNDING).expect(&text);
    assert!(g.confidence() <= 0.25, "{text}");
}

#[test]
fn each_coordinate_convention_by_hand() {
    let raw = Raw {
        point: [448.0, 224.0],
        bbox: [100.0, 200.0, 300.0, 400.0],
        relation: Relation::Near,
        confidence: 0.8,
    };
    let size = (896.0, 896.0);
    assert_eq!(
        to_convention(&raw, Convention::Pixels, size),
        ([448.0, 224.0], [100.0, 200.0, 300.0, 400.0])
    );
    // 896 is a multiple of 28: Qwen2.5-VL sees it unresized.
    assert_eq!(
        to_convention(&raw, Convention::QwenPixels, size),
        ([448.0, 224.0], [100.0, 200.0, 300.0, 400.0])
    );
    // 640×480 → Qwen resizes to 644×476.
    let (p, _) = to_convention(&raw, Convention::QwenPixels, (640.0, 480.0));
    assert_eq!(
        p,
        [
            (448.0f64 * 644.0 / 640.0).round(),
            (224.0f64 * 476.0 / 480.0).round()
        ]
    );
    assert_eq!(
        to_convention(&raw, Convention::Norm1000, size),
        ([500.0, 250.0], [112.0, 223.0, 335.0, 446.0])
    );
    assert_eq!(
        to_convention(&raw, Convention::Norm1000Yx, size),
        ([250.0, 500.0], [223.0, 112.0, 446.0, 335.0])
    );
    // The cloud maps each back to within rounding.
    for (convention, model) in [
        (Convention::Norm1000, "openbmb/MiniCPM-V-3B"),
        (Convention::Norm1000Yx, "gemini-3-pro-preview"),
        (Convention::QwenPixels, "Qwen/Qwen2.5-VL-32B-Instruct"),
    ] {
        let text = json_text(&raw, convention, size);
        let cloud = CoordinateProfile::detect(model, QwenResize::QWEN2_5_VL);
        let g = cloud.parse(&text, ImageSize::GROUNDING).expect(&text);
        assert!(
            (g.point().x - 448.0).abs() <= 1.0 && (g.point().y - 224.0).abs() <= 1.0,
            "{text}"
        );
        assert!((g.bbox().x2 - 300.0).abs() <= 1.0, "{text}");
    }
}

#[test]
fn same_body_same_bytes_other_seed_other_draws() {
    let s = scene(vec![object(Class::Car, 14.0, 0.0)]);
    let (_, jpeg) = frame_and_jpeg(&s);
    let body = request_body("Qwen/Qwen2.5-VL-32B-Instruct", &jpeg, "fly to the car");
    let a = SimMllm::new(Profile::default_profile(), 7);
    let b = SimMllm::new(Profile::default_profile(), 7);
    let first = a.respond(&body);
    // Another request in between changes nothing: no hidden state.
    let _ = a.respond(&request_body(a.model(), &jpeg, "hover above the car"));
    assert_eq!(first, a.respond(&body));
    assert_eq!(first, b.respond(&body));
    let differs = (0..8u64).any(|seed| {
        let other = SimMllm::new(Profile::default_profile(), 100 + seed).respond(&body);
        other.body != first.body && other.latency_nanos != first.latency_nanos
    });
    assert!(differs);
}

#[test]
fn every_invalid_kind_is_rejected_by_the_contract_parser() {
    let raw = Raw {
        point: [448.0, 300.0],
        bbox: [400.0, 250.0, 500.0, 380.0],
        relation: Relation::Front,
        confidence: 0.82,
    };
    let kinds = Invalid::ALL;
    for (convention, model) in [
        (Convention::QwenPixels, "Qwen/Qwen2.5-VL-32B-Instruct"),
        (Convention::Norm1000, "openbmb/MiniCPM-V-3B"),
        (Convention::Norm1000Yx, "gemini-3-pro-preview"),
        (Convention::Pixels, "gpt-5"),
    ] {
        let cloud = CoordinateProfile::detect(model, QwenResize::QWEN2_5_VL);
        let valid = json_text(&raw, convention, (896.0, 896.0));
        assert!(cloud.parse(&valid, ImageSize::GROUNDING).is_ok(), "{valid}");
        for (i, kind) in kinds.into_iter().enumerate() {
            for draw in 0..5u64 {
                let text = invalid_text(
                    kind,
                    &raw,
                    convention,
                    (896.0, 896.0),
                    &mut Rng::new(draw * 31 + i as u64),
                );
                assert!(
                    cloud.parse(&text, ImageSize::GROUNDING).is_err(),
                    "{model} {kind:?} accepted: {text}"
                );
            }
        }
    }
}

#[test]
fn the_repair_retry_fixes_what_it_can_see() {
    let model = SimMllm::new(
        Profile {
            invalid_rate: 0.0,
            ..Profile::default_profile()
        },
        0,
    );
    let cloud = CoordinateProfile::detect(model.model(), QwenResize::QWEN2_5_VL);
    let raw = Raw {
        point: [448.0, 300.0],
        bbox: [400.0, 250.0, 500.0, 380.0],
        relation: Relation::Front,
        confidence: 0.82,
    };
    for kind in [
        Invalid::WrongType,
        Invalid::UnknownRelation,
        Invalid::ConfidencePercent,
        Invalid::SwappedBox,
        Invalid::OutOfImage,
    ] {
        let bad = invalid_text(
            kind,
            &raw,
            Convention::QwenPixels,
            (896.0, 896.0),
            &mut Rng::new(1),
        );
        let error = cloud.parse(&bad, ImageSize::GROUNDING).unwrap_err();
        let prompt = fly0_proto::prompt::repair_prompt(&bad, &error);
        let body = serde_json::to_vec(&serde_json::json!({
            "model": model.model(),
            "messages": [{"role": "user", "content": [{"type": "text", "text": prompt}]}],
            "temperature": 0, "max_tokens": 128, "stream": false,
            "response_format": fly0_proto::schema::json_schema_response_format(),
        }))
        .unwrap();
        let response = model.respond(&body);
        assert_eq!(response.status, 200);
        let text = answer_text(&response.body).unwrap();
        let g = cloud
            .parse(&text, ImageSize::GROUNDING)
            .unwrap_or_else(|e| panic!("{kind:?}: {text}: {e}"));
        assert!((g.point().x - 448.0).abs() < 1.0, "{kind:?}: {text}");
    }
}

#[test]
fn malformed_requests_get_openai_error_bodies() {
    let model = SimMllm::new(Profile::default_profile(), 0);
    let name = model.model().to_owned();
    let cases: Vec<(Vec<u8>, u16, &str)> = vec![
        (b"{not json".to_vec(), 400, "Invalid JSON"),
        (br#"[1,2]"#.to_vec(), 400, "JSON object"),
        (br#"{"messages":[]}"#.to_vec(), 400, "model"),
        (
            serde_json::to_vec(&serde_json::json!({"model": "llama-3", "messages": [{"role": "user", "content": "hi"}]})).unwrap(),
            404,
            "The model `llama-3` does not exist.",
        ),
        (
            serde_json::to_vec(&serde_json::json!({"model": name, "messages": [{"role": "user", "content": "where is the car"}]})).unwrap(),
            400,
            "needs an image",
        ),
        (
            serde_json::to_vec(&serde_json::json!({"model": name, "messages": [{"role": "user", "content": [
                {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,@@@"}},
                {"type": "text", "text": "car"}]}]})).unwrap(),
            400,
            "base64",
        ),
        (
            serde_json::to_vec(&serde_json::json!({"model": name, "messages": [{"role": "user", "content": [
                {"type": "image_url", "image_url": {"url": "data:image/png;base64,iVBORw0KGgo="}},
                {"type": "text", "text": "car"}]}]})).unwrap(),
            400,
            "not a JPEG",
        ),
        (
            serde_json::to_vec(&serde_json::json!({"model": name, "messages": [{"role": "user", "content": [
                {"type": "image_url", "image_url": {"url": "https://example.invalid/a.jpg"}},
                {"type": "text", "text": "car"}]}]})).unwrap(),
            400,
            "data: URLs",
        ),
        (
            serde_json::to_vec(&serde_json::json!({"model": name, "temperature": 7, "messages": [{"role": "user", "content": "x"}]})).unwrap(),
            400,
            "temperature",
        ),
        (vec![b' '; super::openai::MAX_BODY_BYTES + 1], 413, "exceeds"),
    ];
    for (body, status, needle) in cases {
        let r = model.respond(&body);
        assert_eq!(r.status, status, "{needle}");
        let v: serde_json::Value = serde_json::from_slice(&r.body).unwrap();
        let message = v["error"]["message"].as_str().unwrap();
        assert!(message.contains(needle), "{message}");
        assert_eq!(v["error"]["code"], status);
        assert!(v["error"]["type"].is_string());
        assert_eq!(r.latency_nanos, 0);
    }
    // A corrupt JPEG after a valid header is refused, never a panic.
    let mut corrupt = encode_jpeg(16, 16, &[90u8; 16 * 16 * 3], 80).unwrap();
    corrupt.truncate(40);
    let body = request_body(&name, &corrupt, "fly to the car");
    assert_eq!(model.respond(&body).status, 400);
}

#[test]
fn max_tokens_cuts_the_answer_with_finish_reason_length() {
    let s = scene(vec![object(Class::Car, 14.0, 0.0)]);
    let (_, jpeg) = frame_and_jpeg(&s);
    let model = SimMllm::new(Profile::default_profile(), 0);
    let mut body: serde_json::Value =
        serde_json::from_slice(&request_body(model.model(), &jpeg, "fly to the car")).unwrap();
    body["max_tokens"] = 10.into();
    let r = model.respond(&serde_json::to_vec(&body).unwrap());
    let v: serde_json::Value = serde_json::from_slice(&r.body).unwrap();
    assert_eq!(v["choices"][0]["finish_reason"], "length");
    assert_eq!(v["usage"]["completion_tokens"], 10);
    assert!(v["usage"]["prompt_tokens"].as_u64().unwrap() > 1024);
    let text = v["choices"][0]["message"]["content"].as_str().unwrap();
    assert!(fly0_proto::parse_grounding(text, ImageSize::GROUNDING).is_err());
}

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;
use std::sync::OnceLock;

use fly0_edge::clause::Instruction;
use fly0_proto::Relation;
use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;

use super::generate::{generate, type_schedule, GenerateOptions, GenerateStats};
use super::phrasing::{self, ClauseWords, LandmarkSide, ViewDirection};
use super::reach::{path_length, Reach, PATH_CLEARANCE_M};
use super::truth::{Truth, TruthError};
use super::*;
use crate::rng::Rng;
use crate::scene::{Class, Scene, SceneKind, SceneObject};

/// One generated set shared by the tests that only read it.
fn hundred() -> &'static (Vec<Episode>, GenerateStats) {
    static SET: OnceLock<(Vec<Episode>, GenerateStats)> = OnceLock::new();
    SET.get_or_init(|| generate(&GenerateOptions::new(100, 7)).expect("generate"))
}

fn scene_of(e: &Episode) -> Scene {
    e.scene.load(Path::new(".")).expect("scene")
}

#[test]
fn every_instruction_parses_into_the_ground_truth_clauses() {
    let (episodes, stats) = hundred();
    assert_eq!(episodes.len(), 100);
    for e in episodes {
        let parsed = Instruction::parse(&e.instruction).expect("parse");
        assert_eq!(parsed.len(), e.clauses.len(), "{}: {}", e.id, e.instruction);
        for (c, truth) in parsed.clauses().iter().zip(&e.clauses) {
            let target = c.target().expect("a goto clause");
            assert_eq!(
                target.relation, truth.relation,
                "{}: {}",
                e.id, e.instruction
            );
            assert_eq!(c.text, truth.text);
            assert_eq!(target.between.is_some(), truth.second_referent.is_some());
        }
    }
    // The generator checks the same and would drop a disagreeing draw: none
    // may have been dropped, or templates outside the parser went unseen.
    assert_eq!(stats.rejected.get("parser_disagrees"), None, "{stats:?}");
}

#[test]
fn every_endpoint_is_free_and_reachable_and_the_reference_is_consistent() {
    let (episodes, _) = hundred();
    let takeoff = fly0_edge::mission::MissionConfig::default().takeoff_altitude_m;
    for e in episodes.iter().step_by(3) {
        e.validate().expect("valid");
        let scene = scene_of(e);
        e.validate_against(&scene).expect("indices");
        let truth = Truth::new(&scene);
        let mut reach = Reach::new(truth.world(), scene.extent_m, truth.band());
        let start = Vector3::from(e.start.position_m);
        let mut from = start + Vector3::z() * takeoff;
        let mut length = takeoff;
        let mut straight = takeoff;
        for c in &e.clauses {
            let p = Vector3::from(c.endpoint_m);
            assert!(truth.is_free(p), "{}: endpoint {p} not free", e.id);
            let clearance = truth.world().clearance(p, VEHICLE_RADIUS_M, 0.0).obstacle_m;
            assert!(clearance >= ENDPOINT_MARGIN_M, "{}: {clearance}", e.id);
            let path = reach.shortest_path(from, p).expect("reachable");
            for w in path.windows(2) {
                assert!(reach.segment_free(w[0], w[1]), "{}: path blocked", e.id);
            }
            length += path_length(&path);
            straight += (p - from).norm();
            from = p;
        }
        assert!((length - e.reference_path_m).abs() < 0.02, "{}", e.id);
        assert!(e.reference_path_m >= straight - 0.02, "{}", e.id);
        let goal = Vector3::from(e.goal_m().expect("goal"));
        assert!(Vector2::new(goal.x - start.x, goal.y - start.y).norm() >= 10.0);
        assert!(e.time_budget_s >= 30.0 + e.reference_path_m);
    }
}

#[test]
fn coverage_follows_the_papers_tables() {
    let (episodes, _) = hundred();
    let schedule = type_schedule(100);
    for t in InstructionType::ALL {
        let n = episodes.iter().filter(|e| e.instruction_type == t).count();
        assert_eq!(n as u32, t.paper_share_percent(), "{t:?}");
        assert_eq!(schedule.iter().filter(|s| **s == t).count(), n);
    }
    let relations: BTreeSet<Relation> = episodes.iter().flat_map(|e| e.relations.clone()).collect();
    for r in [
        Relation::Front,
        Relation::Behind,
        Relation::Left,
        Relation::Right,
        Relation::Above,
        Relation::Below,
        Relation::Near,
        Relation::Around,
        Relation::Inside,
        Relation::Between,
        Relation::None,
    ] {
        assert!(relations.contains(&r), "no {r} episode");
    }
    let ambiguous: Vec<&Episode> = episodes
        .iter()
        .filter(|e| e.instruction_type == InstructionType::AmbiguousRepeated)
        .collect();
    assert!(ambiguous.iter().any(|e| e.clauses[0].landmark.is_some()));
    for v in [Visibility::OccludedEnRoute, Visibility::OutsideViewAtStart] {
        assert!(episodes.iter().any(|e| e.visibility == v), "{v:?}");
    }
    let multi = episodes.iter().filter(|e| e.clauses.len() > 1).count();
    assert_eq!(multi, 12);
    let kinds: BTreeSet<String> = episodes
        .iter()
        .map(|e| format!("{:?}", e.scene.kind))
        .collect();
    assert_eq!(kinds.len(), 3, "{kinds:?}");
    // Paraphrases, not one template per type.
    let openings: BTreeSet<String> = episodes
        .iter()
        .filter(|e| e.instruction_type == InstructionType::ObjectOnly)
        .map(|e| {
            let words: Vec<&str> = e.instruction.split_whitespace().take(2).collect();
            words.join(" ").to_lowercase()
        })
        .collect();
    assert!(openings.len() >= 4, "{openings:?}");
}

#[test]
fn ambiguous_targets_have_a_visible_twin_and_a_unique_description() {
    let (episodes, _) = hundred();
    for e in episodes
        .iter()
        .filter(|e| e.instruction_type == InstructionType::AmbiguousRepeated)
    {
        let scene = scene_of(e);
        let c = &e.clauses[0];
        let target = &scene.objects[c.referent];
        let twins: Vec<&SceneObject> = scene
            .objects
            .iter()
            .enumerate()
            .filter(|(i, o)| *i != c.referent && o.class == target.class)
            .map(|(_, o)| o)
            .collect();
        assert!(!twins.is_empty(), "{}", e.id);
        match c.landmark {
            Some(l) => {
                let lo = &scene.objects[l];
                let d = |o: &SceneObject| {
                    Vector2::new(
                        o.position_m[0] - lo.position_m[0],
                        o.position_m[1] - lo.position_m[1],
                    )
                    .norm()
                };
                let nearest_twin = twins.iter().map(|o| d(o)).fold(f64::INFINITY, f64::min);
                assert!(nearest_twin >= d(target) + 1.9, "{}", e.id);
            }
            None => {
                // Told apart by colour: no other car has its colour word.
                assert_eq!(target.class, Class::Car, "{}", e.id);
                let mine = phrasing::colour_index(target.color);
                assert!(twins
                    .iter()
                    .all(|o| phrasing::colour_index(o.color) != mine));
            }
        }
    }
}

#[test]
fn the_readme_example_is_what_the_generator_writes() {
    let (episodes, _) = hundred();
    let e = &episodes[4];
    assert_eq!(e.id, "ep-7-0004");
    assert_eq!(
        e.instruction,
        "Go to the centre of the lawn. Then fly over the monument."
    );
    assert_eq!(e.reference_path_m, 38.86);
}

#[test]
fn same_seed_same_file_other_seed_other_file() {
    let a = generate(&GenerateOptions::new(12, 3)).unwrap().0;
    let b = generate(&GenerateOptions::new(12, 3)).unwrap().0;
    let c = generate(&GenerateOptions::new(12, 4)).unwrap().0;
    assert_eq!(to_jsonl(&a).unwrap(), to_jsonl(&b).unwrap());
    assert_ne!(to_jsonl(&a).unwrap(), to_jsonl(&c).unwrap());
}

#[test]
fn a_written_and_re_read_file_is_identical() {
    let (episodes, _) = hundred();
    let text = to_jsonl(episodes).unwrap();
    let back = parse_jsonl(&text).unwrap();
    assert_eq!(&back, episodes);
    assert_eq!(to_jsonl(&back).unwrap(), text);
    let dir = std::env::temp_dir().join(format!("fly0-episodes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("episodes.jsonl");
    save(episodes, &path).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
    assert_eq!(&load(&path).unwrap(), episodes);
    std::fs::remove_dir_all(&dir).ok();
}

/// An episode as another tool would write it: a scene file next to the
/// episode file, optional fields left out, keys in another order.
const EXTERNAL: &str = r#"{"id":"hand-1","format":1,"scene":{"file":"yard.toml"},
"start":{"yaw_deg":0.0,"position_m":[0.0,0.0,0.0]},"instruction":"Fly to the front of the statue, then hover above the bench",
"instruction_type":"multi_step","visibility":"visible",
"clauses":[{"text":"fly to the front of the statue","relation":"front","referent":0,"endpoint_m":[17.4,0.0,1.5]},
{"text":"hover above the bench","relation":"above","referent":1,"endpoint_m":[12.0,8.0,2.4]}],
"relations":["front","above"],"success_radius_m":5.0,"time_budget_s":120.0,"reference_path_m":30.0}"#;

const YARD: &str = r#"format = "fly0-scene/1"
name = "yard"
extent_m = [60.0, 40.0]

[[objects]]
class = "statue"
position_m = [20.0, 0.0]

[[objects]]
class = "bench"
position_m = [12.0, 8.0]
"#;

#[test]
fn an_externally_written_file_loads_unchanged() {
    let dir = std::env::temp_dir().join(format!("fly0-external-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("yard.toml"), YARD).unwrap();
    let line = EXTERNAL.replace('\n', "");
    std::fs::write(dir.join("mine.jsonl"), format!("{line}\n\n")).unwrap();
    let episodes = load(&dir.join("mine.jsonl")).unwrap();
    assert_eq!(episodes.len(), 1);
    let e = &episodes[0];
    assert_eq!(e.scene.source(), Ok(SceneSource::File("yard.toml".into())));
    let scene = e.scene.load(&dir).unwrap();
    e.validate_against(&scene).unwrap();
    assert_eq!(e.relations, [Relation::Front, Relation::Above]);
    assert_eq!(e.goal_m(), Some([12.0, 8.0, 2.4]));
    // Written back, it reads the same.
    assert_eq!(
        &parse_jsonl(&to_jsonl(&episodes).unwrap()).unwrap(),
        &episodes
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn line_error(text: &str) -> (usize, String, String) {
    match parse_jsonl(text) {
        Err(EpisodeError::Line {
            line,
            field,
            message,
        }) => (line, field, message),
        other => panic!("expected a line error, got {other:?}"),
    }
}

#[test]
fn errors_name_the_line_and_the_field() {
    let good = EXTERNAL.replace('\n', "");
    let two = |second: &str| format!("{good}\n{}\n", second.replace("hand-1", "hand-2"));

    let (line, field, message) = line_error(&two(
        &good.replace("\"visibility\"", "\"colour\":1,\"visibility\"")
    ));
    assert_eq!(line, 2);
    assert!(
        message.contains("unknown field `colour`"),
        "{field}: {message}"
    );

    let (line, field, _) = line_error(&two(
        &good.replace("\"referent\":1", "\"referent\":\"bench\"")
    ));
    assert_eq!((line, field.as_str()), (2, "near \"referent\""));

    let (_, field, message) = line_error(&two(&good.replace("\"format\":1", "\"format\":2")));
    assert_eq!(field, "format");
    assert!(message.contains("version 2"));

    let (_, field, _) = line_error(&two(&good.replace("[\"front\",\"above\"]", "[\"front\"]")));
    assert_eq!(field, "relations");

    let (_, field, _) = line_error(&two(
        &good.replace("{\"file\":\"yard.toml\"}", "{\"kind\":\"park\"}")
    ));
    assert_eq!(field, "scene.seed");

    let (_, field, _) = line_error(&two(&good.replace("[12.0,8.0,2.4]", "[12.0,8.0,1e999]")));
    assert!(field.contains("endpoint_m"), "{field}");

    let (_, field, _) = line_error(&two(
        &good.replace("\"relation\":\"above\"", "\"relation\":\"on top\"")
    ));
    assert_eq!(field, "near \"relation\"");

    let (_, field, _) = line_error(&two(
        &good.replace("\"success_radius_m\":5.0", "\"success_radius_m\":-1")
    ));
    assert_eq!(field, "success_radius_m");

    let (line, field, _) = line_error(&format!("{good}\n{good}\n"));
    assert_eq!((line, field.as_str()), (2, "id"));

    let (line, _, _) = line_error("{not json");
    assert_eq!(line, 1);

    let mut e = parse_jsonl(&good).unwrap().remove(0);
    e.clauses[1].referent = 9;
    let scene = crate::scene::file::parse(YARD, crate::scene::file::SceneFormat::Toml).unwrap();
    let err = e.validate_against(&scene).unwrap_err().to_string();
    assert!(err.contains("clauses[1].referent"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Arbitrary text never panics the reader and always fails with a line.
    #[test]
    fn garbage_lines_are_typed_errors(text in "\\PC{0,200}") {
        match parse_jsonl(&text) {
            Ok(v) => prop_assert!(v.is_empty() || !v[0].id.is_empty()),
            Err(EpisodeError::Line { line, .. }) => prop_assert!(line >= 1),
            Err(other) => prop_assert!(false, "{other:?}"),
        }
    }

    /// Whatever the phrasing module draws stays inside the edge's parser:
    /// the same number of clauses, the same relations, the same heads.
    #[test]
    fn phrasing_stays_inside_the_parser(seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let n = 1 + rng.below(3);
        let mut wanted = Vec::new();
        let mut texts = Vec::new();
        let mut previous_head: Option<String> = None;
        for _ in 0..n {
            let relation = *rng.pick(&Relation::ALL).unwrap();
            let class = *rng.pick(&[Class::Tree, Class::Car, Class::Bench, Class::LampPost,
                Class::Bin, Class::Statue, Class::Sign, Class::Bicycle, Class::Pedestrian,
                Class::Bush, Class::Building, Class::Gate, Class::Fountain, Class::Pole]).unwrap();
            let mut o = SceneObject::new(class, [0.0; 3], 0.0, class.default_size());
            o.color = phrasing::COLOURS[rng.below(7)].0;
            let colour = rng.chance(0.5);
            let np = phrasing::noun_phrase(&mut rng, &o, colour);
            let pronoun = previous_head.is_some() && relation != Relation::Between && rng.chance(0.3);
            let second_np = (relation == Relation::Between).then(|| {
                let s = SceneObject::new(Class::Fountain, [0.0; 3], 0.0, [1.0; 3]);
                phrasing::noun_phrase(&mut rng, &s, false)
            });
            let landmark = (relation != Relation::Between && !pronoun && rng.chance(0.4)).then(|| {
                let side = *rng.pick(&[LandmarkSide::Left, LandmarkSide::Right, LandmarkSide::Behind,
                    LandmarkSide::InFront, LandmarkSide::Next]).unwrap();
                let l = SceneObject::new(Class::Statue, [0.0; 3], 0.0, [1.0; 3]);
                (side, phrasing::noun_phrase(&mut rng, &l, false))
            });
            let direction = (relation == Relation::None && landmark.is_none() && !pronoun && rng.chance(0.5))
                .then(|| *rng.pick(&[ViewDirection::Left, ViewDirection::Right, ViewDirection::Ahead]).unwrap());
            let head = if pronoun { previous_head.clone().unwrap() } else { np.trim_start_matches("the ").to_owned() };
            let words = ClauseWords {
                relation,
                np: if pronoun { "it".into() } else { np },
                second_np: second_np.clone(),
                direction,
                landmark,
                region: relation == Relation::Inside && rng.chance(0.5),
            };
            texts.push(phrasing::clause(&mut rng, &words));
            wanted.push((relation, head.clone(), second_np.map(|s| s.trim_start_matches("the ").to_owned())));
            previous_head = Some(head);
        }
        let instruction = phrasing::instruction(&mut rng, &texts);
        let parsed = Instruction::parse(&instruction).unwrap();
        prop_assert_eq!(parsed.len(), wanted.len(), "{}", instruction);
        for (c, (relation, head, second)) in parsed.clauses().iter().zip(&wanted) {
            let t = c.target().unwrap();
            prop_assert_eq!(t.relation, *relation, "{}", instruction);
            prop_assert_eq!(&t.head, head, "{}", instruction);
            if let Some(s) = second {
                prop_assert_eq!(t.between.clone(), Some([head.clone(), s.clone()]), "{}", instruction);
            }
        }
    }
}

fn scene(objects: Vec<SceneObject>) -> Scene {
    Scene {
        name: "t".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [60.0, 60.0],
        objects,
    }
}

fn close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) -> bool {
    (a - b).norm() <= tol
}

#[test]
fn relation_endpoints_follow_the_offset_table() {
    // A 2 × 2 × 1 m bin-like box (a bench-sized statue) 10 m east, viewed
    // from the origin looking east.
    let s = scene(vec![
        SceneObject::new(Class::Statue, [10.0, 0.0, 0.0], 0.0, [2.0, 2.0, 3.0]),
        SceneObject::new(Class::Bench, [10.0, 10.0, 0.0], 0.0, [1.8, 0.6, 0.9]),
        SceneObject::new(Class::Gate, [-15.0, 0.0, 0.0], 90.0, [0.6, 6.0, 4.0]),
        SceneObject::new(Class::Grass, [0.0, -20.0, 0.0], 0.0, [10.0, 10.0, 0.03]),
    ]);
    let truth = Truth::new(&s);
    let view = Vector3::new(0.0, 0.0, 2.5);
    let end = |r: Relation, i: usize, second: Option<usize>, yaw: f64| {
        truth.endpoint(&s, r, i, second, view, yaw)
    };
    // Statue centre (10, 0, 1.5); its west face at x = 9.
    let front = end(Relation::Front, 0, None, 0.0).unwrap();
    assert!(close(front, Vector3::new(7.0, 0.0, 1.5), 0.13), "{front}");
    let near = end(Relation::Near, 0, None, 0.0).unwrap();
    assert!(close(near, Vector3::new(7.5, 0.0, 1.5), 0.13), "{near}");
    let behind = end(Relation::Behind, 0, None, 0.0).unwrap();
    assert!(
        close(behind, Vector3::new(13.0, 0.0, 1.5), 0.13),
        "{behind}"
    );
    // Facing east, left is north.
    let left = end(Relation::Left, 0, None, 0.0).unwrap();
    assert!(close(left, Vector3::new(10.0, 3.0, 1.5), 0.13), "{left}");
    let right = end(Relation::Right, 0, None, 0.0).unwrap();
    assert!(close(right, Vector3::new(10.0, -3.0, 1.5), 0.13), "{right}");
    // Facing north from the same place, "left" is west of it.
    let left_north = end(Relation::Left, 0, None, std::f64::consts::FRAC_PI_2).unwrap();
    assert!(
        close(left_north, Vector3::new(7.0, 0.0, 1.5), 0.13),
        "{left_north}"
    );
    let above = end(Relation::Above, 0, None, 0.0).unwrap();
    assert!(close(above, Vector3::new(10.0, 0.0, 4.5), 0.13), "{above}");
    // The ring of `around` starts on the visible side, 2.5 m out.
    let around = end(Relation::Around, 0, None, 0.0).unwrap();
    assert!(close(around, Vector3::new(6.5, 0.0, 1.5), 0.13), "{around}");
    // Between the statue (10, 0) and the bench (10, 10): (10, 5).
    let between = end(Relation::Between, 0, Some(1), 0.0).unwrap();
    assert!(
        close(between, Vector3::new(10.0, 5.0, 1.25), 0.13),
        "{between}"
    );
    // Object only: the visible side, pushed out to the endpoint clearance.
    let plain = end(Relation::None, 0, None, 0.0).unwrap();
    assert!(plain.x <= 8.75 && plain.x > 7.5, "{plain}");
    // Through the gate: the middle of its opening; below: under the beam.
    let inside = end(Relation::Inside, 2, None, 0.0).unwrap();
    assert!(
        close(inside, Vector3::new(-15.0, 0.0, 1.76), 0.13),
        "{inside}"
    );
    let below = end(Relation::Below, 2, None, 0.0).unwrap();
    assert!(
        close(below, Vector3::new(-15.0, 0.0, 2.52), 0.13),
        "{below}"
    );
    // A lawn's middle, at the band floor.
    let lawn = end(Relation::Inside, 3, None, 0.0).unwrap();
    assert!(close(lawn, Vector3::new(0.0, -20.0, 1.0), 0.13), "{lawn}");
    for p in [
        front, near, behind, left, right, above, around, between, plain, inside, below, lawn,
    ] {
        assert!(truth.is_free(p));
    }
    // What does not apply is a typed error.
    assert!(matches!(
        end(Relation::Below, 1, None, 0.0),
        Err(TruthError::NotApplicable { .. })
    ));
    assert!(matches!(
        end(Relation::Inside, 0, None, 0.0),
        Err(TruthError::NotApplicable { .. })
    ));
    assert!(matches!(
        end(Relation::Front, 3, None, 0.0),
        Err(TruthError::NotApplicable { .. })
    ));
    assert!(matches!(
        end(Relation::Between, 0, None, 0.0),
        Err(TruthError::Rule(_))
    ));
    assert_eq!(
        end(Relation::Front, 9, None, 0.0),
        Err(TruthError::NoSuchObject(9))
    );
}

#[test]
fn reference_path_goes_round_a_wall_and_not_through_a_closed_yard() {
    // A wall 20 m wide and 12 m high (above the band) between start and goal.
    let wall = SceneObject::new(Class::Building, [0.0, 0.0, 0.0], 0.0, [1.0, 20.0, 12.0]);
    let s = scene(vec![wall]);
    let truth = Truth::new(&s);
    let mut reach = Reach::new(truth.world(), s.extent_m, truth.band());
    let a = Vector3::new(-5.0, 0.0, 2.5);
    let b = Vector3::new(5.0, 0.0, 2.5);
    let path = reach.shortest_path(a, b).expect("around the wall");
    // Round the end at y = ±10 keeping 0.8 m from the corners: about
    // 2·√(3.93² + 10.57²) + 2.13 ≈ 24.7 m; the grid leaves a few percent.
    let len = path_length(&path);
    assert!((24.2..25.6).contains(&len), "{len} {path:?}");
    for w in path.windows(2) {
        assert!(reach.segment_free(w[0], w[1]));
        for k in 0..=100 {
            let p = w[0] + (w[1] - w[0]) * (f64::from(k) / 100.0);
            // Within half the sphere tracer's 5 cm step.
            assert!(truth.world().distance_to_obstacle(p, 0.0) >= PATH_CLEARANCE_M - 0.025);
        }
    }
    // A straight line is returned as is.
    let open = reach
        .shortest_path(a, Vector3::new(-5.0, 20.0, 3.0))
        .unwrap();
    assert_eq!(open.len(), 2);
    // A yard closed on four sides by walls above the band.
    let walls = vec![
        SceneObject::new(Class::Building, [0.0, 6.0, 0.0], 0.0, [13.0, 1.0, 12.0]),
        SceneObject::new(Class::Building, [0.0, -6.0, 0.0], 0.0, [13.0, 1.0, 12.0]),
        SceneObject::new(Class::Building, [6.0, 0.0, 0.0], 0.0, [1.0, 13.0, 12.0]),
        SceneObject::new(Class::Building, [-6.0, 0.0, 0.0], 0.0, [1.0, 13.0, 12.0]),
    ];
    let s = scene(walls);
    let truth = Truth::new(&s);
    let mut reach = Reach::new(truth.world(), s.extent_m, truth.band());
    assert!(truth.is_free(Vector3::new(0.0, 0.0, 3.0)));
    assert_eq!(
        reach.shortest_path(Vector3::new(20.0, 0.0, 3.0), Vector3::new(0.0, 0.0, 3.0)),
        None
    );
}

#[test]
fn key_before_names_the_field_of_a_position() {
    assert_eq!(
        super::key_before(r#"{"a":1,"bc":"x:","d":[1,2"#, 24),
        Some("d".into())
    );
    assert_eq!(super::key_before("{", 1), None);
    assert_eq!(super::key_before("{\"é\":", 3), None);
}

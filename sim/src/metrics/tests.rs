#![allow(clippy::unwrap_used, clippy::expect_used)]

use fly0_edge::geometry::Componentwise;
use fly0_proto::Relation;
use nalgebra::Vector3;
use proptest::prelude::*;

use super::episode::{jerk_rms, percentile};
use super::summary::COMPOSITIONAL;
use super::*;
use crate::episode::{
    ClauseTruth, Episode, InstructionType, SceneRef, StartPose, Visibility, FORMAT,
};
use crate::scene::SceneKind;

const S: i64 = 1_000_000_000;

fn clause(relation: Relation, endpoint: [f64; 3]) -> ClauseTruth {
    ClauseTruth {
        text: "fly to the statue".into(),
        relation,
        referent: 0,
        second_referent: None,
        landmark: None,
        endpoint_m: endpoint,
        viewpoint_m: None,
        frame_yaw_deg: None,
    }
}

/// One clause ending at (20, 0, 2.5); reference: 2.5 m climb + 20 m.
fn episode() -> Episode {
    Episode {
        format: FORMAT,
        id: "e1".into(),
        scene: SceneRef::generated(SceneKind::Park, 1),
        start: StartPose {
            position_m: [0.0; 3],
            yaw_deg: 0.0,
        },
        instruction: "fly to the front of the statue".into(),
        instruction_type: InstructionType::ObjectRelation,
        visibility: Visibility::Visible,
        clauses: vec![clause(Relation::Front, [20.0, 0.0, 2.5])],
        relations: vec![Relation::Front],
        success_radius_m: 5.0,
        time_budget_s: 100.0,
        reference_path_m: 22.5,
    }
}

/// Samples every 0.1 s along straight legs between `corners`, each leg at
/// `speed` m/s, with a constant clearance.
fn fly(corners: &[[f64; 3]], speed: f64, clearance: f64) -> FlightRecord {
    let mut samples = Vec::new();
    let mut t = 0i64;
    let step = S / 10;
    samples.push(TruthSample {
        t_nanos: 0,
        position_m: corners[0],
        clearance_m: clearance,
    });
    for w in corners.windows(2) {
        let (a, b) = (Vector3::from(w[0]), Vector3::from(w[1]));
        let n = ((b - a).norm() / speed * 10.0).round().max(1.0) as usize;
        for k in 1..=n {
            t += step;
            samples.push(TruthSample {
                t_nanos: t,
                position_m: (a + (b - a) * (k as f64 / n as f64)).to_array(),
                clearance_m: clearance,
            });
        }
    }
    FlightRecord {
        episode_id: "e1".into(),
        seed: 1,
        end_t_nanos: t,
        samples,
        collided: false,
        safety_abort: false,
        timed_out: false,
        anchors: Vec::new(),
        goal_age_s: Vec::new(),
        fallback_events: 0,
        semantic_queries: 0,
        queries_given_up: 0,
        replies_discarded: 0,
        queries_lost: None,
        replies_lost: None,
        replans: 0,
        hover_s: None,
        return_home_count: None,
    }
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn a_straight_flight_is_a_perfect_score() {
    let mut r = fly(&[[0.0; 3], [0.0, 0.0, 2.5], [20.0, 0.0, 2.5]], 2.5, 2.0);
    r.replans = 25;
    r.fallback_events = 1;
    r.semantic_queries = 7;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(m.success && m.success_2m);
    assert!(near(m.navigation_error_m, 0.0));
    assert!(near(m.path_length_m, 22.5), "{}", m.path_length_m);
    assert!(near(m.spl, 1.0));
    assert!(near(m.path_ratio.unwrap(), 1.0));
    assert_eq!(m.min_clearance_m, Some(2.0));
    assert!(!m.near_miss && !m.collision && !m.safety_abort && !m.timed_out);
    // 1 s climb + 8 s leg = 9 s: 25 replans in 9 s = 166.7 per minute.
    assert!(near(m.duration_s, 9.0), "{}", m.duration_s);
    assert!(near(m.replans_per_min.unwrap(), 25.0 / 9.0 * 60.0));
    assert_eq!((m.fallback_events, m.semantic_queries), (1, 7));
    assert_eq!(m.clauses_reached, 1);
    assert!(!m.false_lock && m.goal_age_p95_s.is_none());
    assert!(!m.compositional);
}

#[test]
fn a_detour_lowers_spl_and_a_2m_miss_fails_only_sr_2m() {
    // Climb, out to (10, 5), back in to (18, 0): ends 2 m short.
    let r = fly(
        &[
            [0.0; 3],
            [0.0, 0.0, 2.5],
            [10.0, 5.0, 2.5],
            [18.0, 0.0, 2.5],
        ],
        2.0,
        1.0,
    );
    let m = evaluate(&episode(), &r).unwrap();
    let flown = 2.5 + 125f64.sqrt() + 89f64.sqrt();
    assert!(near(m.path_length_m, flown), "{}", m.path_length_m);
    assert!(near(m.navigation_error_m, 2.0));
    assert!(m.success, "2 m < 5 m");
    assert!(!m.success_2m, "SR@2m needs strictly less than 2 m");
    assert!(near(m.spl, 22.5 / flown));
    assert!(near(m.path_ratio.unwrap(), flown / 22.5));
    // Ending 6 m away fails.
    let r = fly(&[[0.0; 3], [0.0, 0.0, 2.5], [14.0, 0.0, 2.5]], 2.0, 1.0);
    let m = evaluate(&episode(), &r).unwrap();
    assert!(!m.success && near(m.spl, 0.0) && near(m.navigation_error_m, 6.0));
}

#[test]
fn collisions_aborts_near_misses_and_timeouts() {
    let path = [[0.0; 3], [0.0, 0.0, 2.5], [20.0, 0.0, 2.5]];
    // The simulator's flag.
    let mut r = fly(&path, 2.0, 2.0);
    r.collided = true;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(m.collision && !m.success && !m.success_2m && near(m.spl, 0.0));
    // Touching an obstacle (clearance 0) is a collision without the flag.
    let mut r = fly(&path, 2.0, 2.0);
    r.samples[30].clearance_m = 0.0;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(m.collision && !m.success && m.near_miss && m.safety_abort);
    assert_eq!(m.min_clearance_m, Some(0.0));
    // 0.25 m: a clearance violation (pilot intervention), not a collision.
    let mut r = fly(&path, 2.0, 2.0);
    r.samples[30].clearance_m = 0.25;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(!m.collision && m.safety_abort && m.near_miss && !m.success);
    // 0.4 m: a near miss only; still a success.
    let mut r = fly(&path, 2.0, 2.0);
    r.samples[30].clearance_m = 0.4;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(m.near_miss && !m.safety_abort && m.success);
    // The abort flag.
    let mut r = fly(&path, 2.0, 2.0);
    r.safety_abort = true;
    assert!(!evaluate(&episode(), &r).unwrap().success);
    // Over the budget, by flag or by time.
    let mut r = fly(&path, 2.0, 2.0);
    r.timed_out = true;
    assert!(evaluate(&episode(), &r).unwrap().timed_out);
    let mut r = fly(&path, 2.0, 2.0);
    r.end_t_nanos = 101 * S;
    let m = evaluate(&episode(), &r).unwrap();
    assert!(m.timed_out && !m.success);
    // Nothing near: no minimum clearance, no near miss.
    let m = evaluate(&episode(), &fly(&path, 2.0, 1e6)).unwrap();
    assert_eq!(m.min_clearance_m, None);
    assert!(!m.near_miss);
}

fn anchor(t_s: f64, clause: usize, p: Option<[f64; 3]>) -> AnchorSample {
    AnchorSample {
        t_nanos: (t_s * 1e9).round() as i64,
        clause,
        anchor_m: p,
    }
}

#[test]
fn false_lock_needs_a_wrong_anchor_for_more_than_three_seconds() {
    let base = fly(&[[0.0; 3], [0.0, 0.0, 2.5], [20.0, 0.0, 2.5]], 0.5, 2.0);
    assert!(base.end_t_nanos >= 40 * S);
    let wrong = Some([20.0, 10.0, 2.5]); // 10 m off
    let moved = Some([26.0, 0.0, 2.5]); // 6 m off: still wrong
    let right = Some([21.0, 0.0, 2.5]); // 1 m off
    let score = |anchors: Vec<AnchorSample>| {
        let mut r = base.clone();
        r.anchors = anchors;
        evaluate(&episode(), &r).unwrap()
    };
    // 2.9 s wrong: no false lock.
    let m = score(vec![
        anchor(0.0, 0, None),
        anchor(1.0, 0, wrong),
        anchor(3.9, 0, right),
    ]);
    assert!(!m.false_lock && (m.longest_wrong_anchor_s - 2.9).abs() < 1e-9);
    // Exactly 3 s: not *more* than 3 s.
    let m = score(vec![anchor(1.0, 0, wrong), anchor(4.0, 0, right)]);
    assert!(!m.false_lock);
    // 3.2 s, the anchor moving but staying wrong: one event.
    let m = score(vec![
        anchor(5.0, 0, wrong),
        anchor(8.1, 0, moved),
        anchor(8.2, 0, right),
    ]);
    assert!(m.false_lock && m.false_lock_events == 1);
    assert!((m.longest_wrong_anchor_s - 3.2).abs() < 1e-9);
    // Losing the anchor ends the run: 2 s + 2 s is no lock.
    let m = score(vec![
        anchor(5.0, 0, wrong),
        anchor(7.0, 0, None),
        anchor(7.5, 0, wrong),
        anchor(9.5, 0, right),
    ]);
    assert!(!m.false_lock);
    // A wrong anchor held to the end counts up to the end.
    let end_s = base.end_t_nanos as f64 * 1e-9;
    let m = score(vec![anchor(end_s - 3.5, 0, wrong)]);
    assert!(m.false_lock && (m.longest_wrong_anchor_s - 3.5).abs() < 1e-9);
    // Two separate locks are two events.
    let m = score(vec![
        anchor(1.0, 0, wrong),
        anchor(5.0, 0, right),
        anchor(6.0, 0, moved),
        anchor(10.0, 0, right),
    ]);
    assert_eq!(m.false_lock_events, 2);
}

#[test]
fn false_lock_is_judged_against_the_active_clause() {
    let mut e = episode();
    e.instruction_type = InstructionType::MultiStep;
    e.clauses = vec![
        clause(Relation::None, [10.0, 0.0, 2.5]),
        clause(Relation::Above, [20.0, 0.0, 2.5]),
    ];
    e.relations = vec![Relation::None, Relation::Above];
    let mut r = fly(&[[0.0; 3], [0.0, 0.0, 2.5], [20.0, 0.0, 2.5]], 0.5, 2.0);
    // The second clause's anchor is right for clause 1, wrong for clause 0.
    r.anchors = vec![
        anchor(0.0, 0, Some([10.0, 0.0, 2.5])),
        anchor(5.0, 1, Some([20.0, 0.0, 2.5])),
    ];
    let m = evaluate(&e, &r).unwrap();
    assert!(!m.false_lock);
    r.anchors = vec![anchor(0.0, 0, Some([20.0, 0.0, 2.5]))];
    assert!(evaluate(&e, &r).unwrap().false_lock);
    // A wrong run does not carry over a clause change.
    r.anchors = vec![
        anchor(0.0, 0, Some([30.0, 0.0, 2.5])),
        anchor(2.0, 1, Some([30.0, 0.0, 2.5])),
        anchor(4.0, 1, Some([20.0, 0.0, 2.5])),
    ];
    assert!(!evaluate(&e, &r).unwrap().false_lock);
    // Success is the final endpoint's (the paper's x_goal); clauses reached
    // is a diagnostic.
    let m = evaluate(&e, &r).unwrap();
    assert!(m.success && m.clauses_reached == 2);
    let direct = fly(&[[20.0, 10.0, 2.5], [20.0, 0.0, 2.5]], 1.0, 2.0);
    let m = evaluate(&e, &direct).unwrap();
    assert!(m.success && m.clauses_reached == 0);
    assert!(!m.compositional);
    r.anchors = vec![anchor(0.0, 2, None)];
    assert!(matches!(
        evaluate(&e, &r),
        Err(MetricsError::NoSuchClause { clause: 2, .. })
    ));
}

#[test]
fn jerk_is_exact_for_cubic_motion_and_zero_for_constant_velocity() {
    // x = 0.5 t³: jerk 3 m/s³ everywhere, at uneven sample times.
    let times = [0.0, 0.1, 0.25, 0.3, 0.55, 0.6, 0.9];
    let cubic: Vec<Vector3<f64>> = times
        .iter()
        .map(|t| Vector3::new(0.5 * t * t * t, 0.0, 0.0))
        .collect();
    assert!((jerk_rms(&times, &cubic).unwrap() - 3.0).abs() < 1e-6);
    let line: Vec<Vector3<f64>> = times
        .iter()
        .map(|t| Vector3::new(2.0 * t, 1.0, 0.0))
        .collect();
    assert!(jerk_rms(&times, &line).unwrap().abs() < 1e-9);
    assert_eq!(jerk_rms(&times[..3], &line[..3]), None);
    // A velocity step of 1 m/s at 10 Hz: jerk samples ±100, 0 → hand RMS.
    let t: Vec<f64> = (0..6).map(|i| i as f64 * 0.1).collect();
    let x = [0.0, 0.0, 0.0, 0.1, 0.2, 0.3];
    let p: Vec<Vector3<f64>> = x.iter().map(|x| Vector3::new(*x, 0.0, 0.0)).collect();
    // Third differences: [0,0,0.1,0.1,0.1] → Δ³ = [0.1, -0.1, 0] → /0.001.
    let want = ((100.0f64.powi(2) + 100.0f64.powi(2)) / 3.0).sqrt();
    assert!((jerk_rms(&t, &p).unwrap() - want).abs() < 1e-6);
}

#[test]
fn p95_goal_age_is_the_nearest_rank() {
    let ages: Vec<f64> = (1..=100).map(|i| f64::from(i) / 10.0).collect();
    assert_eq!(percentile(&ages, 95.0), Some(9.5));
    assert_eq!(percentile(&[3.0], 95.0), Some(3.0));
    assert_eq!(percentile(&[4.0, 1.0, 2.0, 3.0], 95.0), Some(4.0));
    assert_eq!(percentile(&[], 95.0), None);
    let mut r = fly(&[[0.0; 3], [0.0, 0.0, 2.5], [20.0, 0.0, 2.5]], 2.0, 2.0);
    r.goal_age_s = ages;
    assert_eq!(evaluate(&episode(), &r).unwrap().goal_age_p95_s, Some(9.5));
}

#[test]
fn bad_records_are_typed_errors() {
    let good = fly(&[[0.0; 3], [0.0, 0.0, 2.5]], 1.0, 2.0);
    let e = episode();
    let mut r = good.clone();
    r.samples.clear();
    assert_eq!(evaluate(&e, &r), Err(MetricsError::NoSamples));
    let mut r = good.clone();
    r.samples[2].t_nanos = r.samples[1].t_nanos;
    assert_eq!(evaluate(&e, &r), Err(MetricsError::TimeNotIncreasing(2)));
    let mut r = good.clone();
    r.samples[1].position_m[0] = f64::NAN;
    assert!(matches!(evaluate(&e, &r), Err(MetricsError::NonFinite(_))));
    let mut r = good.clone();
    r.end_t_nanos = 0;
    assert_eq!(evaluate(&e, &r), Err(MetricsError::EndBeforeLastSample));
    let mut r = good.clone();
    r.episode_id = "other".into();
    assert!(matches!(
        evaluate(&e, &r),
        Err(MetricsError::WrongEpisode { .. })
    ));
    let mut r = good.clone();
    r.anchors = vec![anchor(2.0, 0, None), anchor(1.0, 0, None)];
    assert_eq!(evaluate(&e, &r), Err(MetricsError::AnchorTimeDecreasing(1)));
    let mut r = good;
    r.goal_age_s = vec![f64::INFINITY];
    assert!(matches!(evaluate(&e, &r), Err(MetricsError::NonFinite(_))));
}

fn metrics(
    id: &str,
    seed: u64,
    ty: InstructionType,
    relations: &[Relation],
    success: bool,
) -> EpisodeMetrics {
    EpisodeMetrics {
        episode_id: id.into(),
        seed,
        instruction_type: ty,
        relations: relations.to_vec(),
        compositional: relations.iter().filter(|r| **r != Relation::None).count() >= 2,
        success,
        success_2m: false,
        navigation_error_m: if success { 1.0 } else { 9.0 },
        collision: false,
        safety_abort: false,
        timed_out: false,
        spl: if success { 0.8 } else { 0.0 },
        path_length_m: 30.0,
        reference_path_m: 24.0,
        path_ratio: Some(1.25),
        min_clearance_m: Some(1.0),
        near_miss: false,
        jerk_rms_m_s3: None,
        duration_s: 30.0,
        replans_per_min: Some(60.0),
        false_lock: false,
        false_lock_events: 0,
        longest_wrong_anchor_s: 0.0,
        goal_age_p95_s: Some(1.5),
        fallback_events: 0,
        semantic_queries: 15,
        queries_given_up: 0,
        replies_discarded: 0,
        queries_lost: None,
        replies_lost: None,
        hover_s: None,
        return_home_count: None,
        clauses_reached: 1,
    }
}

#[test]
fn mode_time_adds_each_stay_and_counts_the_entries() {
    use fly0_edge::mission::Mode;
    const S: i64 = 1_000_000_000;
    let changes = [
        (0, Mode::TakingOff),
        (2 * S, Mode::Hovering),
        (5 * S, Mode::Tracking),
        (9 * S, Mode::Hovering),
        (12 * S, Mode::ReturningHome),
    ];
    assert_eq!(super::mode_time(&changes, 20 * S, Mode::Hovering), (6.0, 2));
    assert_eq!(
        super::mode_time(&changes, 20 * S, Mode::ReturningHome),
        (8.0, 1)
    );
    assert_eq!(super::mode_time(&changes, 20 * S, Mode::Landing), (0.0, 0));
    // A flight that ends inside a stay counts it up to the end only.
    assert_eq!(super::mode_time(&changes, 10 * S, Mode::Hovering), (4.0, 2));
}

#[test]
fn summary_is_mean_and_std_over_seeds() {
    use InstructionType as T;
    use Relation as R;
    let all = vec![
        // Seed 1: A succeeds, B fails → SR 50 %; seed 2: both → 100 %.
        metrics("A", 1, T::ObjectOnly, &[R::None], true),
        metrics("B", 1, T::MultiStep, &[R::Front, R::Left], false),
        metrics("A", 2, T::ObjectOnly, &[R::None], true),
        metrics("B", 2, T::MultiStep, &[R::Front, R::Left], true),
    ];
    let s = summarize(&all);
    let sr = s.overall.metrics["sr"];
    assert!((sr.mean - 75.0).abs() < 1e-9);
    assert!((sr.std - 1250f64.sqrt()).abs() < 1e-9, "{}", sr.std);
    assert_eq!(
        (s.overall.episodes, s.overall.runs, s.overall.seeds),
        (2, 4, 2)
    );
    // NE: seed 1 mean 5, seed 2 mean 1 → 3 ± √8.
    let ne = s.overall.metrics["ne_m"];
    assert!((ne.mean - 3.0).abs() < 1e-9 && (ne.std - 8f64.sqrt()).abs() < 1e-9);
    // No jerk anywhere: the column is absent, shown as "–".
    assert!(!s.overall.metrics.contains_key("jerk_rms_m_s3"));
    let names: Vec<&str> = s.by_type.iter().map(|g| g.group.as_str()).collect();
    assert_eq!(names, ["object_only", "multi_step"]);
    assert_eq!(s.by_type[0].metrics["sr"].std, 0.0);
    let rel: Vec<&str> = s.by_relation.iter().map(|g| g.group.as_str()).collect();
    assert_eq!(rel, ["front_behind", "left_right", "none", COMPOSITIONAL]);
    let md = to_markdown(&s);
    assert!(md.contains("| all | 2 | 4 | 2 | 75.0 ± 35.4 |"), "{md}");
    assert!(
        md.contains("| multi_step | 1 | 2 | 2 | 50.0 ± 70.7 |"),
        "{md}"
    );
    assert!(md.contains("### Per relation"));
    assert!(md.contains(" – |"));
    // Per-episode JSONL round trip.
    let text = to_jsonl(&all).unwrap();
    assert_eq!(parse_jsonl(&text).unwrap(), all);
    assert!(matches!(
        parse_jsonl("{}"),
        Err(MetricsError::Line { line: 1, .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]
    /// Any record either fails with a typed error or gives metrics that obey
    /// their definitions.
    #[test]
    fn evaluate_never_panics_and_respects_bounds(
        steps in proptest::collection::vec((1i64..2_000_000_000, -50.0f64..50.0, -50.0f64..50.0, 0.0f64..10.0, -1.0f64..5.0), 0..40),
        collided in any::<bool>(),
        end_extra in -1_000_000_000i64..5_000_000_000,
    ) {
        let mut t = 0;
        let samples: Vec<TruthSample> = steps
            .iter()
            .map(|(dt, x, y, z, c)| {
                t += dt;
                TruthSample { t_nanos: t, position_m: [*x, *y, *z], clearance_m: *c }
            })
            .collect();
        let record = FlightRecord {
            episode_id: "e1".into(),
            seed: 0,
            end_t_nanos: t + end_extra,
            samples,
            collided,
            safety_abort: false,
            timed_out: false,
            anchors: vec![anchor(0.0, 0, Some([1.0, 2.0, 3.0]))],
            goal_age_s: vec![0.5],
            fallback_events: 0,
            semantic_queries: 0,
            queries_given_up: 0,
            replies_discarded: 0,
            queries_lost: None,
            replies_lost: None,
            replans: 3,
            hover_s: None,
            return_home_count: None,
        };
        if let Ok(m) = evaluate(&episode(), &record) {
            prop_assert!((0.0..=1.0).contains(&m.spl));
            prop_assert!(!m.success || m.navigation_error_m < 5.0);
            prop_assert!(!m.success_2m || m.success);
            prop_assert!(!(m.success && (m.collision || m.safety_abort || m.timed_out)));
            prop_assert!(m.path_length_m >= 0.0 && m.duration_s >= 0.0);
            prop_assert!(!collided || !m.success);
        }
    }
}

/// A perfect flight along each generated episode's reference path: the
/// climb, then the shortest path through every endpoint, at 2 m/s sampled at
/// 50 Hz with the true clearance. It must score success, SPL 1 and no near
/// miss: ground truth, reference path and metrics agree with each other.
#[test]
fn flying_the_reference_path_scores_a_perfect_episode() {
    use crate::episode::generate::{generate, GenerateOptions};
    use crate::episode::reach::Reach;
    use crate::episode::truth::Truth;
    let (episodes, _) = generate(&GenerateOptions::new(20, 5)).unwrap();
    let takeoff = fly0_edge::mission::MissionConfig::default().takeoff_altitude_m;
    for e in &episodes {
        let scene = e.scene.load(std::path::Path::new(".")).unwrap();
        let truth = Truth::new(&scene);
        let mut reach = Reach::new(truth.world(), scene.extent_m, truth.band());
        let start = Vector3::from(e.start.position_m);
        let mut path = vec![start, start + Vector3::z() * takeoff];
        for c in &e.clauses {
            let from = *path.last().unwrap();
            let leg = reach
                .shortest_path(from, Vector3::from(c.endpoint_m))
                .unwrap();
            path.extend_from_slice(&leg[1..]);
        }
        let total: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let step_m = 2.0 / 50.0;
        let n = (total / step_m).ceil() as usize;
        let samples: Vec<TruthSample> = (0..=n)
            .map(|k| {
                let s = (k as f64 * step_m).min(total);
                let mut left = s;
                let mut p = *path.last().unwrap();
                for w in path.windows(2) {
                    let len = (w[1] - w[0]).norm();
                    if left <= len && len > 0.0 {
                        p = w[0] + (w[1] - w[0]) * (left / len);
                        break;
                    }
                    left -= len;
                }
                TruthSample {
                    t_nanos: k as i64 * S / 50,
                    position_m: p.to_array(),
                    clearance_m: truth.world().clearance(p, 0.25, 0.0).obstacle_m.min(1e6),
                }
            })
            .collect();
        let record = FlightRecord {
            episode_id: e.id.clone(),
            seed: 0,
            end_t_nanos: samples.last().unwrap().t_nanos,
            samples,
            collided: false,
            safety_abort: false,
            timed_out: false,
            anchors: Vec::new(),
            goal_age_s: Vec::new(),
            fallback_events: 0,
            semantic_queries: 0,
            queries_given_up: 0,
            replies_discarded: 0,
            queries_lost: None,
            replies_lost: None,
            replans: 0,
            hover_s: None,
            return_home_count: None,
        };
        let m = evaluate(e, &record).unwrap();
        assert!(m.success && m.success_2m, "{}: {m:?}", e.id);
        assert!(
            !m.near_miss && !m.collision && !m.safety_abort,
            "{}: {m:?}",
            e.id
        );
        assert!(m.spl > 0.999, "{}: spl {}", e.id, m.spl);
        assert!((m.path_ratio.unwrap() - 1.0).abs() < 0.01, "{}", e.id);
        assert_eq!(m.clauses_reached, e.clauses.len());
    }
}

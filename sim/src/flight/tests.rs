use super::*;
use crate::mllm::{Profile, SimMllm};
use crate::scene::{Class, SceneKind, SceneObject};
use fly0_edge::mission::Mode;
use fly0_edge::time::secs;

/// A yard: a red car 14 m north of the start, a tree off to the side.
fn yard() -> Scene {
    let mut car = SceneObject::new(Class::Car, [0.0, 14.0, 0.0], 0.0, [4.4, 1.9, 1.5]);
    car.color = [200, 30, 35];
    Scene {
        name: "yard".into(),
        kind: SceneKind::Custom,
        seed: None,
        extent_m: [80.0, 80.0],
        objects: vec![
            car,
            SceneObject::new(Class::Tree, [9.0, 6.0, 0.0], 0.0, [3.0, 3.0, 6.0]),
        ],
    }
}

fn spec(instruction: &str, seed: u64) -> FlightSpec {
    FlightSpec {
        scene: yard(),
        start_position_m: Vector3::zeros(),
        start_yaw_rad: std::f64::consts::FRAC_PI_2,
        instruction: instruction.into(),
        time_budget_s: 60.0,
        seed,
    }
}

fn fly(instruction: &str, seed: u64) -> FlightLog {
    let mllm = SimMllm::new(Profile::default_profile(), seed);
    Flight::new(spec(instruction, seed), FlightConfig::default(), mllm)
        .unwrap()
        .run(|_| {})
}

/// The whole loop: take-off, grounding through the cloud pipeline and the
/// simulated model, lifting, planning and PX4 offboard flight to the front
/// of the car (2 m towards the viewer from its side facing the start).
#[test]
fn the_system_flies_to_the_front_of_the_car() {
    let log = fly("fly to the front of the red car", 3);
    assert_eq!(
        log.end,
        Some(EndReason::Mission(Mode::MissionComplete)),
        "{:?}",
        log.transitions
    );
    let last = log.samples.last().unwrap().position_m;
    let end = Vector3::from(last);
    // The car's near side is at y = 14 − 0.95; "front" stands 2 m off it.
    let expected = Vector3::new(0.0, 14.0 - 0.95 - 2.0, end.z);
    assert!(
        (end - expected).xy().norm() < 2.5,
        "ended at {end}, expected near {expected}"
    );
    assert!(log.min_clearance_m > 0.25, "{}", log.min_clearance_m);
    assert!(log.counters.queries >= 1 && log.counters.replies >= 1);
    assert!(
        log.outcomes.keys().any(|k| k == "accepted"),
        "{:?}",
        log.outcomes
    );
}

/// Same seed, same flight: every sample and every anchor decision.
#[test]
fn a_seed_replays_bit_for_bit() {
    let a = fly("fly to the front of the red car", 5);
    let b = fly("fly to the front of the red car", 5);
    assert_eq!(a.decisions, b.decisions);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.end, b.end);
}

/// The lock-step flight feeds the edge's loop what the service would
/// receive: its tape, decoded from wire bytes into a fresh loop, gives the
/// same MAVLink bytes, queries and reply decisions at every step.
#[test]
fn the_flight_loop_replays_its_tape_from_wire_bytes() {
    let seed = 3;
    let mllm = SimMllm::new(Profile::default_profile(), seed);
    let spec = FlightSpec {
        time_budget_s: 12.0,
        ..spec("fly to the front of the red car", seed)
    };
    let flight = Flight::new(spec, FlightConfig::default(), mllm)
        .unwrap()
        .with_tape();
    let config = flight.flight_loop().config().clone();
    let (log, tape) = flight.run_taped(|_| {});
    let tape = tape.unwrap();
    assert!(log.counters.replies >= 1, "{:?}", log.counters);
    let taped: Vec<&TapeOutput> = tape.steps.iter().map(|s| &s.output).collect();
    let queries: usize = taped.iter().map(|o| o.queries.len()).sum();
    let decisions: usize = taped.iter().map(|o| o.decisions.len()).sum();
    assert!(
        queries >= 1 && decisions >= 1,
        "{queries} queries, {decisions} decisions"
    );
    let mut fresh = FlightLoop::new(config, Default::default()).unwrap();
    let replayed = tape.replay(&mut fresh).unwrap();
    assert_eq!(replayed.len(), taped.len());
    for (step, (again, first)) in tape.steps.iter().zip(replayed.iter().zip(taped)) {
        assert_eq!(again, first, "diverged at {} ns", step.at);
    }
}

fn shipped_scenario(name: &str) -> Arc<Timeline> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../chaos/scenarios")
        .join(format!("{name}.toml"));
    let scenario = fly0_chaos::Scenario::load(&path).unwrap();
    Arc::new(Timeline::new(scenario, fly0_chaos::Protocol::Tcp).unwrap())
}

fn fly_over(instruction: &str, seed: u64, network: Arc<Timeline>) -> FlightLog {
    let mllm = SimMllm::new(Profile::default_profile(), seed);
    let config = FlightConfig {
        network: Some(network),
        ..FlightConfig::default()
    };
    Flight::new(spec(instruction, seed), config, mllm)
        .unwrap()
        .run(|_| {})
}

/// The network path adds nothing of its own: a scenario with no toxic
/// flies the clean link's flight sample for sample.
#[test]
fn a_scenario_without_faults_flies_exactly_as_the_clean_link() {
    let clean = fly("fly to the front of the red car", 3);
    let normal = fly_over(
        "fly to the front of the red car",
        3,
        shipped_scenario("normal"),
    );
    assert_eq!(clean.samples, normal.samples);
    assert_eq!(clean.decisions, normal.decisions);
    assert_eq!(clean.end, normal.end);
    assert_eq!(clean.network, None);
    let path = normal.network.unwrap();
    assert_eq!(u64::from(path.queries_sent), normal.counters.queries);
    assert_eq!(
        (path.queries_lost, path.replies_lost, path.queries_held),
        (0, 0, 0)
    );
}

/// A 30 s blackhole from 2 s: queries are held, nothing reaches the edge
/// while it lasts, the edge hovers and its failsafe starts after the
/// service has been silent for T_fail, without a collision.
#[test]
fn an_outage_past_t_fail_starts_the_failsafe_and_nothing_arrives_during_it() {
    const SECOND: Nanos = 1_000_000_000;
    let scenario = fly0_chaos::Scenario::parse(
        "name = \"outage-2s-30s\"\n\
         [[steps]]\nduration_ms = 2000\n\
         [[steps]]\nduration_ms = 30000\n\
         [[steps.toxics]]\nname = \"up\"\ntype = \"blackhole\"\nstream = \"upstream\"\n\
         [[steps.toxics]]\nname = \"down\"\ntype = \"blackhole\"\nstream = \"downstream\"\n",
    )
    .unwrap();
    let timeline = Arc::new(Timeline::new(scenario, fly0_chaos::Protocol::Tcp).unwrap());
    let log = fly_over("fly to the front of the red car", 3, timeline);
    let failsafe = log
        .transitions
        .iter()
        .find(|t| {
            matches!(
                t.reason,
                fly0_edge::mission::TransitionReason::ServiceLost { .. }
            )
        })
        .unwrap_or_else(|| panic!("no failsafe: {:?}", log.transitions));
    assert!(
        (2 * SECOND..32 * SECOND).contains(&failsafe.at),
        "failsafe at {} ns",
        failsafe.at
    );
    assert!(
        log.decisions
            .iter()
            .all(|d| !(2 * SECOND + secs(0.1)..32 * SECOND).contains(&d.t_nanos)),
        "a reply arrived through the blackhole: {:?}",
        log.decisions
    );
    assert_ne!(log.end, Some(EndReason::Collision));
    let path = log.network.unwrap();
    assert!(path.queries_held >= 1, "{path:?}");
    assert_eq!(path.queries_lost, 0, "a blackhole holds, it does not lose");
}

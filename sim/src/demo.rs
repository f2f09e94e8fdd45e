//! The demo flight: the default scene and instruction, flown by the whole
//! system with live progress, then its metrics and a top-down picture.
//!
//! The scene (`sim/scenes/demo.toml`, built in) is a small car park: a red
//! car between a blue and a white one 16 m ahead of the take-off point, a
//! row of bushes beyond, trees, lamp posts, a bench and a bin. The default
//! instruction has two clauses and two relations: "fly to the front of the
//! red car, then hover above the bushes".

use fly0_edge::geometry::Componentwise;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

use crate::episode::truth::Truth;
use crate::episode::{ClauseTruth, Episode, InstructionType, SceneRef, StartPose, Visibility};
use crate::flight::{Flight, FlightConfig, FlightError, FlightLog, FlightSpec};
use crate::metrics::EpisodeMetrics;
use crate::mllm::{Profile, SimMllm};
use crate::plot::{PlotError, TopDown};
use crate::scene::file::{parse, SceneFormat};
use crate::scene::Scene;
use fly0_proto::Relation;

/// The built-in demo scene.
pub const DEMO_SCENE: &str = include_str!("../scenes/demo.toml");
/// The default instruction.
pub const DEMO_INSTRUCTION: &str = "fly to the front of the red car, then hover above the bushes";
/// Index of the red car in the demo scene.
const RED_CAR: usize = 2;
/// Index of the middle bush.
const MIDDLE_BUSH: usize = 6;

/// Why the demo could not run.
#[derive(Debug, Error)]
pub enum DemoError {
    /// The built-in scene does not load (a build defect).
    #[error("demo scene: {0}")]
    Scene(String),
    /// Ground truth could not be computed.
    #[error("demo ground truth: {0}")]
    Truth(String),
    /// The flight could not start.
    #[error(transparent)]
    Flight(#[from] FlightError),
    /// Writing an output failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The picture could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// The demo scene.
pub fn demo_scene() -> Result<Scene, DemoError> {
    parse(DEMO_SCENE, SceneFormat::Toml).map_err(|e| DemoError::Scene(e.to_string()))
}

/// The demo as an episode, with ground truth by the paper's rule.
pub fn demo_episode(scene: &Scene) -> Result<Episode, DemoError> {
    let truth = Truth::new(scene);
    let start = Vector3::zeros();
    let north = std::f64::consts::FRAC_PI_2;
    let car = truth
        .endpoint(scene, Relation::Front, RED_CAR, None, start, north)
        .map_err(|e| DemoError::Truth(e.to_string()))?;
    let yaw_at_car = (scene.objects[MIDDLE_BUSH].position_m[1] - car.y)
        .atan2(scene.objects[MIDDLE_BUSH].position_m[0] - car.x);
    let bush = truth
        .endpoint(scene, Relation::Above, MIDDLE_BUSH, None, car, yaw_at_car)
        .map_err(|e| DemoError::Truth(e.to_string()))?;
    let clause =
        |text: &str, relation, referent, endpoint: Vector3<f64>, from: Vector3<f64>| ClauseTruth {
            text: text.into(),
            relation,
            referent,
            second_referent: None,
            landmark: None,
            endpoint_m: endpoint.to_array(),
            viewpoint_m: Some(from.to_array()),
            frame_yaw_deg: None,
        };
    let reference = start.metric_distance(&car) + car.metric_distance(&bush);
    Ok(Episode {
        format: crate::episode::FORMAT,
        id: "demo".into(),
        scene: SceneRef::file("demo.toml"),
        start: StartPose {
            position_m: start.to_array(),
            yaw_deg: 90.0,
        },
        instruction: DEMO_INSTRUCTION.into(),
        instruction_type: InstructionType::MultiStep,
        visibility: Visibility::Visible,
        clauses: vec![
            clause(
                "fly to the front of the red car",
                Relation::Front,
                RED_CAR,
                car,
                start,
            ),
            clause(
                "hover above the bushes",
                Relation::Above,
                MIDDLE_BUSH,
                bush,
                car,
            ),
        ],
        relations: vec![Relation::Front, Relation::Above],
        success_radius_m: crate::episode::SUCCESS_RADIUS_M,
        time_budget_s: 120.0,
        reference_path_m: reference,
    })
}

/// What the demo produced.
#[derive(Debug)]
pub struct DemoResult {
    /// The flight.
    pub log: FlightLog,
    /// Its metrics from ground truth.
    pub metrics: EpisodeMetrics,
    /// The top-down picture.
    pub picture: PathBuf,
    /// The flight log as JSON.
    pub log_file: PathBuf,
}

/// Flies the demo in lock-step and writes its outputs into `out`.
pub fn run_demo(
    instruction: &str,
    profile: Profile,
    seed: u64,
    out: &Path,
    mut progress: impl FnMut(&Flight),
) -> Result<DemoResult, DemoError> {
    let scene = demo_scene()?;
    let mut episode = demo_episode(&scene)?;
    episode.instruction = instruction.to_owned();
    std::fs::create_dir_all(out).map_err(|source| DemoError::Io {
        path: out.to_owned(),
        source,
    })?;
    let spec = FlightSpec {
        scene: scene.clone(),
        start_position_m: Vector3::from(episode.start.position_m),
        start_yaw_rad: episode.start.yaw_deg.to_radians(),
        instruction: episode.instruction.clone(),
        time_budget_s: episode.time_budget_s,
        seed,
    };
    let flight = Flight::new(spec, FlightConfig::default(), SimMllm::new(profile, seed))?;
    let log = flight.run(&mut progress);
    let record = crate::runner::record_of(&episode, 0, &log);
    let metrics =
        crate::metrics::evaluate(&episode, &record).map_err(|e| DemoError::Truth(e.to_string()))?;
    let picture = out.join("topdown.png");
    TopDown::of_flight(&scene, &episode, &record).write_png(&picture)?;
    let log_file = out.join("flight.json");
    let json = serde_json::to_vec_pretty(&log)
        .map_err(|e| std::io::Error::other(e.to_string()))
        .map_err(|source| DemoError::Io {
            path: log_file.clone(),
            source,
        })?;
    std::fs::write(&log_file, json).map_err(|source| DemoError::Io {
        path: log_file.clone(),
        source,
    })?;
    Ok(DemoResult {
        log,
        metrics,
        picture,
        log_file,
    })
}

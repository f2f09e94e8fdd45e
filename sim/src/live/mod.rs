//! Live flights (`fly0-sim demo --live`, `fly0-sim run --live`): an
//! episode flown by the real system as separate processes, in wall-clock
//! time.
//!
//! ```text
//!   fly0-sim world ──zenoh sensors──▶ fly0-edge ◀──zenoh grounding──▶ fly0-cloud ──HTTP──▶ fly0-sim mllm
//!        ▲  └──────── MAVLink/UDP ────────┘ │
//!        │ truth log (JSONL)                └─ status (zenoh, 10 Hz) ──▶ this process
//! ```
//!
//! This process writes the scene and the configurations into the output
//! folder, picks loopback ports, starts the four children (the vehicle at
//! the episode's start), follows the edge's status until a terminal mode or
//! the timeout, stops the children (edge first, so that it hands the
//! vehicle to PX4's hold and closes its MCAP file) and scores the flight
//! from the world's truth log against the episode ([`LiveFlight`]: the demo
//! episode, or one from an episode file).

pub mod procs;
pub mod secure;
pub mod truth;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use fly0_edge::flight_loop::status::ServiceStatus;
use fly0_edge::mission::Mode;
use fly0_proto::keys::{self, KeyId};
use nalgebra::Vector3;
use thiserror::Error;
use zenoh::Wait as _;

use crate::demo::{demo_episode, demo_scene, DemoError};
use crate::episode::Episode;
use crate::metrics::{AnchorSample, EpisodeMetrics, FlightRecord, TruthSample};
use crate::plot::{PlotError, TopDown};
use procs::{Proc, ProcError, ProcSample};

/// The edge configuration the demo starts from: the example file, set up
/// for the simulator (sensor mounts); the demo's flags override its
/// endpoints.
const EDGE_CONFIG: &str = include_str!("../../../deploy/edge.example.toml");
/// The UAV id of the demo.
const UAV: &str = "uav-1";
/// Longest wait for a child to become ready.
const READY_TIMEOUT: Duration = Duration::from_secs(30);
/// Grace after SIGTERM before SIGKILL. The edge may wait up to its
/// `loop.exit_timeout_s` (3 s) for PX4's acknowledgement first.
const STOP_GRACE: Duration = Duration::from_secs(8);

/// Why the live demo failed.
#[derive(Debug, Error)]
pub enum LiveError {
    /// A binary the demo starts is not built.
    #[error("{0} not found; build it first: cargo build --release -p fly0-edge -p fly0-cloud (or without --release for a debug fly0-sim)")]
    MissingBinary(PathBuf),
    /// A child process failed.
    #[error(transparent)]
    Proc(#[from] ProcError),
    /// The demo scene or its ground truth.
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// Zenoh in this process.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Writing or reading a file.
    #[error("{path}: {detail}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// The truth log.
    #[error(transparent)]
    Truth(#[from] truth::TruthError),
    /// Scoring.
    #[error("metrics: {0}")]
    Metrics(String),
    /// The picture.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Ctrl-C or SIGTERM (the children were stopped).
    #[error("interrupted; children stopped")]
    Interrupted,
}

/// An episode and its scene.
#[derive(Debug, Clone)]
pub struct LiveFlight {
    /// What to fly, from where, and its ground truth.
    pub episode: Episode,
    /// The world.
    pub scene: crate::scene::Scene,
}

impl LiveFlight {
    /// The demo scene, scored as [`episode_for`] says.
    pub fn demo(instruction: &str) -> Result<Self, LiveError> {
        Ok(LiveFlight {
            episode: episode_for(instruction)?,
            scene: demo_scene()?,
        })
    }

    /// An episode of a file; relative scene paths are found in `base_dir`.
    pub fn of_episode(episode: Episode, base_dir: &Path) -> Result<Self, LiveError> {
        let scene = episode.scene.load(base_dir).map_err(|e| LiveError::File {
            path: base_dir.to_owned(),
            detail: format!("episode {}: {e}", episode.id),
        })?;
        Ok(LiveFlight { episode, scene })
    }
}

/// What to fly and where the parts are.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The episode.
    pub flight: LiveFlight,
    /// Simulated model profile name.
    pub profile: String,
    /// Output folder: scene, configurations, logs, truth log, MCAP, picture.
    pub out: PathBuf,
    /// Give up after this long (wall clock, from the edge's start).
    pub timeout: Duration,
    /// The `fly0-sim` executable (world and model server).
    pub sim_exe: PathBuf,
    /// The folder holding `fly0-edge` and `fly0-cloud`.
    pub bin_dir: PathBuf,
    /// Use the six ports from this one on instead of free ones.
    pub base_port: Option<u16>,
    /// Fly a ROS 2 drone: the world publishes ROS 2 messages
    /// (`world --ros2`), the edge reads only those
    /// (`sensors.source = "ros2-bridge"`) and publishes its ROS 2 outputs,
    /// which are captured under `out/ros2/`.
    pub ros2: bool,
    /// Fly over the fleet's secure link: a TLS-only `zenohd` with access
    /// control between the edge, the cloud and this process ([`secure`]).
    pub secure: Option<secure::SecureOptions>,
}

/// A status line's worth of progress.
#[derive(Debug, Clone)]
pub struct Progress {
    /// Seconds since the edge started.
    pub elapsed_s: f64,
    /// The newest edge status, if one arrived.
    pub status: Option<ServiceStatus>,
}

impl Progress {
    /// Mode name, or what the edge is waiting for.
    pub fn mode(&self) -> String {
        match self.status.as_ref() {
            None => "no status yet".into(),
            Some(s) => s
                .pilot
                .as_ref()
                .map_or_else(|| format!("link {}", s.link), |p| format!("{:?}", p.mode)),
        }
    }

    /// Distance from the vehicle (as PX4 reports it) to the anchor, both in
    /// the edge's frame.
    pub fn anchor_distance_m(&self) -> Option<f64> {
        let s = self.status.as_ref()?;
        let anchor = Vector3::from(s.pilot.as_ref()?.anchor_m?);
        let at = Vector3::from(s.vehicle.as_ref()?.position_m);
        Some(anchor.metric_distance(&at))
    }
}

/// The edge's CPU and memory over the flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeUsage {
    /// CPU time over wall time between the first and last sample, in % of
    /// one core.
    pub cpu_percent: f64,
    /// Mean resident set (MB).
    pub rss_mean_mb: f64,
    /// Largest sampled resident set (MB).
    pub rss_peak_mb: f64,
    /// Seconds sampled.
    pub sampled_s: f64,
}

/// What the live demo produced.
#[derive(Debug)]
pub struct LiveResult {
    /// Ground-truth metrics.
    pub metrics: EpisodeMetrics,
    /// The mode the edge ended in (`None`: no status arrived).
    pub final_mode: Option<Mode>,
    /// The edge's flight recorder file.
    pub mcap: PathBuf,
    /// The top-down picture.
    pub picture: PathBuf,
    /// The world's truth log.
    pub truth_log: PathBuf,
    /// Wall time from the edge's start to the end of the flight (s).
    pub flight_wall_s: f64,
    /// Wall time of the whole demo, start-up and shutdown included (s).
    pub total_wall_s: f64,
    /// The edge's CPU and memory.
    pub edge_usage: Option<EdgeUsage>,
    /// Status publications received.
    pub statuses: usize,
    /// The edge's reply-arrival → decision latency, from its last status.
    pub reply_to_decision: Option<fly0_edge::flight_loop::status::LatencySummary>,
    /// With `ros2`: per output key, the messages received and the file
    /// holding the last one (CDR bytes as they came off zenoh).
    pub ros2_outputs: Vec<Ros2Capture>,
}

/// One ROS 2 output of the edge, as captured during a live flight.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Capture {
    /// The zenoh key (the bridge's topic name).
    pub key: String,
    /// Its ROS 2 type.
    pub type_name: String,
    /// Messages received.
    pub count: u64,
    /// The last one, written as received.
    pub last: Option<PathBuf>,
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> LiveError {
    LiveError::File {
        path: path.to_owned(),
        detail: e.to_string(),
    }
}

fn wall_now_nanos() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Finds `fly0-edge` and `fly0-cloud` in `dir`.
pub fn locate_binaries(dir: &Path) -> Result<(PathBuf, PathBuf), LiveError> {
    let find = |name: &str| {
        let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
        if path.is_file() {
            Ok(path)
        } else {
            Err(LiveError::MissingBinary(path))
        }
    };
    Ok((find("fly0-edge")?, find("fly0-cloud")?))
}

/// The demo episode as ground truth for `instruction`: the default
/// instruction's first clause alone is scored against the red car, anything
/// else against the whole default episode (its last goal, the bushes).
pub fn episode_for(instruction: &str) -> Result<Episode, LiveError> {
    let scene = demo_scene()?;
    let mut episode = demo_episode(&scene)?;
    let first = episode.clauses.first().map(|c| c.text.clone());
    if first.as_deref() == Some(instruction.trim()) {
        episode.clauses.truncate(1);
        episode.relations.truncate(1);
        episode.instruction_type = crate::episode::InstructionType::ObjectRelation;
        episode.reference_path_m = episode.goal_m().map_or(0.0, |g| {
            Vector3::from(g).metric_distance(&Vector3::from(episode.start.position_m))
        });
    }
    episode.instruction = instruction.to_owned();
    Ok(episode)
}

struct Ports {
    world_zenoh: u16,
    world_mavlink: u16,
    edge_mavlink: u16,
    edge_zenoh: u16,
    cloud_zenoh: u16,
    mllm: u16,
    router: u16,
}

impl Ports {
    fn pick(base: Option<u16>) -> Result<Ports, ProcError> {
        let mut taken: Vec<u16> = Vec::new();
        let mut next = |i: u16| -> Result<u16, ProcError> {
            let port = match base {
                Some(b) => {
                    let p = b.checked_add(i).ok_or(ProcError::PortTaken {
                        port: b,
                        detail: "the seven ports pass 65535".into(),
                    })?;
                    procs::check_port(p)?;
                    p
                }
                None => loop {
                    // The kernel may hand out a port twice once the probe
                    // socket is closed: skip repeats.
                    let p = procs::free_port()?;
                    if !taken.contains(&p) {
                        break p;
                    }
                },
            };
            taken.push(port);
            Ok(port)
        };
        Ok(Ports {
            world_zenoh: next(0)?,
            world_mavlink: next(1)?,
            edge_mavlink: next(2)?,
            edge_zenoh: next(3)?,
            cloud_zenoh: next(4)?,
            mllm: next(5)?,
            router: next(6)?,
        })
    }
}

fn tcp(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The four children (five with the router); dropped (killed) in reverse
/// order on any error.
struct Children {
    router: Option<Proc>,
    world: Proc,
    mllm: Proc,
    cloud: Proc,
    edge: Option<Proc>,
}

impl Children {
    fn check(&mut self) -> Result<(), ProcError> {
        if let Some(router) = self.router.as_mut() {
            router.check_running()?;
        }
        self.world.check_running()?;
        self.mllm.check_running()?;
        self.cloud.check_running()?;
        if let Some(edge) = self.edge.as_mut() {
            edge.check_running()?;
        }
        Ok(())
    }

    /// Edge first (it stops streaming setpoints, hands PX4 the hold and
    /// closes the recorder while the world still answers), then the rest.
    fn stop(&mut self) {
        if let Some(edge) = self.edge.as_mut() {
            let (status, killed) = edge.stop(STOP_GRACE);
            tracing::info!("fly0-edge stopped: {status:?} (killed: {killed})");
        }
        for p in [&mut self.cloud, &mut self.mllm, &mut self.world] {
            p.stop(STOP_GRACE);
        }
        if let Some(router) = self.router.as_mut() {
            router.stop(STOP_GRACE);
        }
    }
}

fn write(path: &Path, text: &str) -> Result<(), LiveError> {
    std::fs::write(path, text).map_err(|e| file_err(path, e))
}

fn cloud_config(
    ports: &Ports,
    model: &str,
    secure: Option<&secure::SecureFiles>,
) -> Result<String, LiveError> {
    let zenoh = match secure {
        Some(files) => files.cloud_zenoh_table()?,
        None => format!(
            "[zenoh]\nmode = \"peer\"\nconnect = []\nlisten = [\"{}\"]\nmulticast_scouting = false\n",
            tcp(ports.cloud_zenoh)
        ),
    };
    Ok(format!(
        "# Generated by fly0-sim demo --live: the simulated model, zenoh on loopback.\n\
         replica = \"{}\"\n\n[mllm]\nurl = \"http://127.0.0.1:{}/v1\"\nmodel = \"{model}\"\n\n\
         {zenoh}\n# No ops endpoint: one port fewer to find.\n[ops]\nlisten = \"\"\n",
        secure::REPLICA,
        ports.mllm,
    ))
}

/// Starts the router (secure flights), the world, the model and the cloud,
/// and waits until each is up.
fn start_backends(
    options: &LiveOptions,
    ports: &Ports,
    cloud_exe: &Path,
    model: &str,
    secure: Option<&secure::SecureFiles>,
) -> Result<Children, LiveError> {
    let out = &options.out;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| file_err(&logs, e))?;
    let router = match (secure, &options.secure) {
        (Some(files), Some(how)) => {
            let args = ["-c".to_owned(), files.router_config.display().to_string()];
            let mut router = Proc::spawn(
                "zenohd",
                &how.zenohd,
                &args,
                // Access-control refusals are logged at trace level.
                &[(
                    "RUST_LOG",
                    "warn,zenoh::net::routing::interceptor::access_control=trace".to_owned(),
                )],
                &logs.join("zenohd.log"),
            )?;
            router.wait_for_tcp(ports.router, READY_TIMEOUT)?;
            Some(router)
        }
        _ => None,
    };
    let scene_file = out.join("scene.json");
    crate::scene::file::save(&options.flight.scene, &scene_file)
        .map_err(|e| file_err(&scene_file, e))?;
    let start = &options.flight.episode.start;
    let cloud_file = out.join("cloud.toml");
    write(&cloud_file, &cloud_config(ports, model, secure)?)?;
    let log_env = || vec![("RUST_LOG", "info,zenoh=warn".to_owned())];
    let s = |v: &str| v.to_owned();
    let mut world = Proc::spawn(
        "fly0-sim world",
        &options.sim_exe,
        &[
            s("world"),
            s("--scene"),
            scene_file.display().to_string(),
            s("--uav"),
            s(UAV),
            // One argument each: a negative coordinate must not read as a flag.
            format!(
                "--start={}",
                start.position_m.map(|c| c.to_string()).join(",")
            ),
            format!("--start-yaw-deg={}", start.yaw_deg),
            s("--zenoh-listen"),
            tcp(ports.world_zenoh),
            s("--camera-hz"),
            s("2"),
            s("--listen"),
            format!("127.0.0.1:{}", ports.world_mavlink),
            s("--remote"),
            format!("127.0.0.1:{}", ports.edge_mavlink),
            s("--truth-log"),
            out.join("truth.jsonl").display().to_string(),
        ]
        .into_iter()
        .chain(options.ros2.then(|| s("--ros2")))
        .collect::<Vec<_>>(),
        &log_env(),
        &logs.join("world.log"),
    )?;
    let mut mllm = Proc::spawn(
        "fly0-sim mllm",
        &options.sim_exe,
        &[
            s("mllm"),
            s("--listen"),
            format!("127.0.0.1:{}", ports.mllm),
            s("--profile"),
            options.profile.clone(),
        ],
        &log_env(),
        &logs.join("mllm.log"),
    )?;
    let mut cloud = Proc::spawn(
        "fly0-cloud serve",
        cloud_exe,
        &[s("serve"), s("--config"), cloud_file.display().to_string()],
        &log_env(),
        &logs.join("cloud.log"),
    )?;
    // The world logs this once its zenoh session listens.
    world.wait_for_log("publishing sensors on zenoh", READY_TIMEOUT)?;
    mllm.wait_for_log("listening on http://", READY_TIMEOUT)?;
    match secure {
        Some(_) => cloud.wait_for_log("serving", READY_TIMEOUT).map(drop)?,
        None => cloud.wait_for_tcp(ports.cloud_zenoh, READY_TIMEOUT)?,
    }
    Ok(Children {
        router,
        world,
        mllm,
        cloud,
        edge: None,
    })
}

/// Runs the live demo. `stop` (Ctrl-C) ends it early; `progress` is called
/// about once a second.
pub fn run_live(
    options: &LiveOptions,
    stop: &AtomicBool,
    mut progress: impl FnMut(&Progress),
) -> Result<LiveResult, LiveError> {
    let started = Instant::now();
    let (edge_exe, cloud_exe) = locate_binaries(&options.bin_dir)?;
    let profile =
        crate::mllm::Profile::by_name(&options.profile).ok_or_else(|| LiveError::File {
            path: PathBuf::from(&options.profile),
            detail: format!("unknown profile; one of {}", crate::mllm::NAMES.join(", ")),
        })?;
    let episode = &options.flight.episode;
    std::fs::create_dir_all(&options.out).map_err(|e| file_err(&options.out, e))?;
    if options.ros2 && options.secure.is_some() {
        return Err(LiveError::Zenoh(
            "--ros2 and --secure are not combined: a drone's ROS 2 outputs stay on board".into(),
        ));
    }
    let ports = Ports::pick(options.base_port)?;
    let secure = match &options.secure {
        Some(_) => Some(secure::SecureFiles::create(&options.out, ports.router)?),
        None => None,
    };
    let mut children = start_backends(options, &ports, &cloud_exe, profile.model, secure.as_ref())?;

    // Subscribe before the edge starts so that no status is missed; on the
    // secure link as the operator, through the router.
    let uav = KeyId::new(UAV).map_err(|e| LiveError::Zenoh(e.to_string()))?;
    let zenoh = match &secure {
        Some(files) => files.client(secure::OPERATOR),
        None => fly0_proto::ZenohSettings::peer_connecting_to(tcp(ports.edge_zenoh)),
    };
    let session = zenoh::open(
        zenoh
            .to_zenoh()
            .map_err(|e| LiveError::Zenoh(e.to_string()))?,
    )
    .wait()
    .map_err(|e| LiveError::Zenoh(e.to_string()))?;
    let subscriber = session
        .declare_subscriber(keys::status(&uav))
        .wait()
        .map_err(|e| LiveError::Zenoh(e.to_string()))?;

    let edge_config = options.out.join("edge.toml");
    let mut edge_text = edge_config_text(options.ros2);
    if let Some(files) = &secure {
        edge_text.push_str(&files.edge_tables()?);
    }
    write(&edge_config, &edge_text)?;
    // The cloud: on the router (TLS), or its own listener.
    let cloud_endpoint = secure
        .as_ref()
        .map_or_else(|| tcp(ports.cloud_zenoh), |files| files.endpoint.clone());
    let ros2_subscribers = if options.ros2 {
        ros2_output_subscribers(&session)?
    } else {
        Vec::new()
    };
    let mcap = options.out.join("flight.mcap");
    let s = |v: &str| v.to_owned();
    let edge_start_wall = wall_now_nanos();
    let edge_started = Instant::now();
    children.edge = Some(Proc::spawn(
        "fly0-edge run",
        &edge_exe,
        &[
            s("run"),
            s("--config"),
            edge_config.display().to_string(),
            s("--uav"),
            s(UAV),
            s("--instruction"),
            episode.instruction.clone(),
            s("--zenoh-connect"),
            tcp(ports.world_zenoh),
            s("--zenoh-connect"),
            cloud_endpoint,
            s("--zenoh-listen"),
            tcp(ports.edge_zenoh),
            s("--mavlink"),
            format!("udpin:127.0.0.1:{}", ports.edge_mavlink),
            s("--record"),
            mcap.display().to_string(),
        ],
        &[("RUST_LOG", "info,zenoh=warn".to_owned())],
        &options.out.join("logs").join("edge.log"),
    )?);
    let edge_pid = children.edge.as_ref().map(Proc::id);

    let mut statuses: Vec<(i64, ServiceStatus)> = Vec::new();
    let mut usage: Vec<ProcSample> = Vec::new();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    let mut final_mode = None;
    let mut timed_out = false;
    let outcome: Result<(), LiveError> = loop {
        if stop.load(Ordering::SeqCst) {
            break Err(LiveError::Interrupted);
        }
        if let Err(e) = children.check() {
            break Err(e.into());
        }
        if edge_started.elapsed() > options.timeout {
            timed_out = true;
            break Ok(());
        }
        if let Ok(Some(sample)) = subscriber.recv_timeout(Duration::from_millis(100)) {
            let bytes = sample.payload().to_bytes();
            match serde_json::from_slice::<ServiceStatus>(&bytes) {
                Ok(status) => statuses.push((wall_now_nanos(), status)),
                Err(e) => tracing::warn!("unreadable edge status: {e}"),
            }
        }
        let mode = statuses
            .last()
            .and_then(|(_, s)| s.pilot.as_ref())
            .map(|p| p.mode);
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(s) = edge_pid.and_then(procs::sample) {
                usage.push(s);
            }
            progress(&Progress {
                elapsed_s: edge_started.elapsed().as_secs_f64(),
                status: statuses.last().map(|(_, s)| s.clone()),
            });
        }
        if let Some(m @ (Mode::MissionComplete | Mode::Landed | Mode::Aborted)) = mode {
            final_mode = Some(m);
            break Ok(());
        }
    };
    let end_wall = wall_now_nanos();
    let flight_wall_s = edge_started.elapsed().as_secs_f64();
    if final_mode.is_none() {
        final_mode = statuses
            .last()
            .and_then(|(_, s)| s.pilot.as_ref())
            .map(|p| p.mode);
    }
    children.stop();
    drop(subscriber);
    let ros2_outputs = save_ros2_outputs(ros2_subscribers, &options.out.join("ros2"))?;
    // Closing zenoh is best effort: the flight is over either way.
    let _ = session.close().wait();
    outcome?;

    let truth_path = options.out.join("truth.jsonl");
    let truth = truth::read(&truth_path)?;
    let record = flight_record(
        episode,
        &truth,
        &statuses,
        edge_start_wall,
        end_wall,
        timed_out,
        final_mode,
    )?;
    let metrics = crate::metrics::evaluate(episode, &record)
        .map_err(|e| LiveError::Metrics(e.to_string()))?;
    let picture = options.out.join("topdown.png");
    // Anchors are in the edge's VIO frame, drawn as given (drift is
    // centimetres over a demo flight).
    TopDown::of_flight(&options.flight.scene, episode, &record).write_png(&picture)?;
    Ok(LiveResult {
        metrics,
        final_mode,
        mcap,
        picture,
        truth_log: truth_path,
        flight_wall_s,
        total_wall_s: started.elapsed().as_secs_f64(),
        edge_usage: edge_usage(&usage),
        reply_to_decision: statuses.iter().rev().find_map(|(_, s)| s.reply_to_decision),
        statuses: statuses.len(),
        ros2_outputs,
    })
}

/// The example edge configuration, reading ROS 2 sensors when `ros2`.
fn edge_config_text(ros2: bool) -> String {
    if ros2 {
        let with = EDGE_CONFIG.replacen("\nsource = \"fly0\"\n", "\nsource = \"ros2-bridge\"\n", 1);
        debug_assert_ne!(with, EDGE_CONFIG, "the example config names sensors.source");
        with
    } else {
        EDGE_CONFIG.to_owned()
    }
}

/// The messages of one output seen so far: how many, and the last.
type Seen = std::sync::Arc<std::sync::Mutex<(u64, Option<Vec<u8>>)>>;

type Ros2Subscriber = (String, &'static str, Seen, zenoh::pubsub::Subscriber<()>);

/// Subscribers to the edge's ROS 2 outputs (its default `[ros2]` topics).
fn ros2_output_subscribers(session: &zenoh::Session) -> Result<Vec<Ros2Subscriber>, LiveError> {
    use fly0_edge::ros2::outputs::OutputTopic;
    let section = fly0_edge::service::config::Ros2Section::default();
    OutputTopic::ALL
        .iter()
        .map(|&topic| {
            let key = section.output_key(topic, fly0_proto::ros2::keys::Convention::Ros2Bridge);
            let seen = Seen::default();
            let into = seen.clone();
            let subscriber = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let mut seen = into.lock().unwrap_or_else(|p| p.into_inner());
                    seen.0 += 1;
                    seen.1 = Some(sample.payload().to_bytes().into_owned());
                })
                .wait()
                .map_err(|e| LiveError::Zenoh(e.to_string()))?;
            Ok((key, topic.type_name(), seen, subscriber))
        })
        .collect()
}

/// Ends the subscribers: counts, and writes the last message of each.
fn save_ros2_outputs(
    subscribers: Vec<Ros2Subscriber>,
    dir: &Path,
) -> Result<Vec<Ros2Capture>, LiveError> {
    let mut captures = Vec::new();
    for (key, type_name, seen, subscriber) in subscribers {
        drop(subscriber);
        let (count, last) = std::mem::take(&mut *seen.lock().unwrap_or_else(|p| p.into_inner()));
        let last = match last {
            Some(bytes) => {
                std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
                let path = dir.join(format!("{}.cdr", key.replace('/', "_")));
                std::fs::write(&path, bytes).map_err(|e| file_err(&path, e))?;
                Some(path)
            }
            None => None,
        };
        captures.push(Ros2Capture {
            key,
            type_name: type_name.to_owned(),
            count,
            last,
        });
    }
    Ok(captures)
}

fn edge_usage(samples: &[ProcSample]) -> Option<EdgeUsage> {
    let (first, last) = (samples.first()?, samples.last()?);
    let wall = last.at.duration_since(first.at).as_secs_f64();
    if wall <= 0.0 {
        return None;
    }
    let mb = |b: u64| b as f64 / 1e6;
    Some(EdgeUsage {
        cpu_percent: 100.0 * (last.cpu_s - first.cpu_s) / wall,
        rss_mean_mb: samples.iter().map(|s| mb(s.rss_bytes)).sum::<f64>() / samples.len() as f64,
        rss_peak_mb: samples.iter().map(|s| mb(s.rss_bytes)).fold(0.0, f64::max),
        sampled_s: wall,
    })
}

/// The flight as the metrics see it: the truth samples from the edge's
/// start to the end of the flight, and the anchors of the status stream put
/// on the world's time axis by wall clock.
fn flight_record(
    episode: &Episode,
    truth: &truth::TruthLog,
    statuses: &[(i64, ServiceStatus)],
    start_wall: i64,
    end_wall: i64,
    timed_out: bool,
    final_mode: Option<Mode>,
) -> Result<FlightRecord, LiveError> {
    let samples: Vec<TruthSample> = truth
        .samples
        .iter()
        .filter(|s| s.wall_unix_nanos >= start_wall && s.wall_unix_nanos <= end_wall)
        .map(|s| TruthSample {
            t_nanos: s.t_nanos,
            position_m: s.position_m,
            clearance_m: s.clearance_m,
        })
        .collect();
    if samples.is_empty() {
        return Err(LiveError::Metrics(
            "the truth log has no sample within the flight".into(),
        ));
    }
    // Anchors are in the edge's VIO frame, used as given: the world's VIO
    // drift over a two-minute demo is far below the 5 m false-lock
    // distance, so false locks are still meaningful, if not exact.
    let mut anchors: Vec<AnchorSample> = Vec::new();
    let mut goal_age_s = Vec::new();
    let mut fallback_events = 0;
    let mut mode_changes: Vec<(i64, Mode)> = Vec::new();
    let mut previous: Option<Mode> = None;
    for (wall, status) in statuses {
        let Some(pilot) = status.pilot.as_ref() else {
            continue;
        };
        // Entering hold from tracking, or hover from either, is the
        // semantic side failing (the first hover after take-off is not).
        if matches!(
            (previous, pilot.mode),
            (Some(Mode::Tracking), Mode::Holding)
                | (Some(Mode::Tracking | Mode::Holding), Mode::Hovering)
                | (
                    Some(Mode::Tracking | Mode::Holding | Mode::Hovering),
                    Mode::ReturningHome
                )
        ) {
            fallback_events += 1;
        }
        if previous != Some(pilot.mode) {
            if let Some(t) = truth.virtual_at(*wall) {
                mode_changes.push((t, pilot.mode));
            }
        }
        previous = Some(pilot.mode);
        if let Some(age) = pilot.anchor_age_s.filter(|a| a.is_finite()) {
            goal_age_s.push(age);
        }
        let Some(t) = truth.virtual_at(*wall) else {
            continue;
        };
        if pilot.clause_index < episode.clauses.len()
            && anchors.last().is_none_or(|a: &AnchorSample| t >= a.t_nanos)
        {
            anchors.push(AnchorSample {
                t_nanos: t,
                clause: pilot.clause_index,
                anchor_m: pilot.anchor_m,
            });
        }
    }
    let last_t = samples.last().map_or(0, |s| s.t_nanos);
    let end_t_nanos = truth.virtual_at(end_wall).unwrap_or(last_t).max(last_t);
    let collided = truth.summary.is_some_and(|s| s.collision_steps > 0);
    let last_counters = statuses
        .last()
        .and_then(|(_, s)| s.pilot.as_ref())
        .map(|p| &p.counters);
    Ok(FlightRecord {
        episode_id: episode.id.clone(),
        seed: 0,
        samples,
        collided,
        safety_abort: final_mode == Some(Mode::Aborted),
        timed_out,
        anchors,
        goal_age_s,
        fallback_events,
        semantic_queries: last_counters.map_or(0, |c| c.queries as u32),
        queries_given_up: last_counters.map_or(0, |c| c.deadline_misses as u32),
        replies_discarded: last_counters.map_or(0, |c| c.replies_discarded as u32),
        // The path is the real network: not observed here.
        queries_lost: None,
        replies_lost: None,
        // Not on the status stream.
        replans: 0,
        hover_s: Some(crate::metrics::mode_time(&mode_changes, end_t_nanos, Mode::Hovering).0),
        return_home_count: Some(
            crate::metrics::mode_time(&mode_changes, end_t_nanos, Mode::ReturningHome).1,
        ),
        end_t_nanos,
    })
}

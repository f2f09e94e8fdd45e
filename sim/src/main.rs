//! `fly0-sim`: generate, render and fly simulated scenes.
//!
//! ```text
//! fly0-sim generate --kind campus --seed 7 --out campus-7.toml
//! fly0-sim render --scene campus-7.toml --out frames/ --z 3 --yaw-deg 90
//! fly0-sim world --scene campus-7.toml            # MAVLink on 127.0.0.1:14580 → :14540
//! fly0-sim episodes --count 100 --seed 7 --out episodes.jsonl
//! fly0-sim mllm --listen 127.0.0.1:8000 --profile qwen2.5-vl-32b
//! fly0-sim calibrate --profile qwen2.5-vl-32b --frames 200
//! fly0-sim run --episodes episodes.jsonl --seeds 3 --out results/
//! fly0-sim demo
//! fly0-sim demo --live                              # the same, as separate processes in real time
//! fly0-sim world --scene campus-7.toml --uav uav-1 --zenoh-listen tcp/127.0.0.1:7448   # + sensors on zenoh
//! ```

mod commands;

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use fly0_edge::geometry::Pose;
use fly0_proto::keys::KeyId;
use fly0_proto::ZenohSettings;
use fly0_sim::autopilot::udp::UdpLink;
use fly0_sim::camera::{render, write_depth_png, write_instance_png, write_rgb_png, CameraConfig};
use fly0_sim::live::truth::{Both, TruthWriter};
use fly0_sim::publish::SensorPublisher;
use fly0_sim::publish_ros2::Ros2SensorPublisher;
use fly0_sim::realtime::{run_with_sink, RealtimeOptions, SensorSink};
use fly0_sim::scene::file::{load, save};
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::{Scene, SceneKind};
use fly0_sim::trace::Tracer;
use fly0_sim::world::{World, WorldConfig};
use nalgebra::Vector3;

#[derive(Parser)]
#[command(
    name = "fly0-sim",
    about = "Fly0 simulated world: scenes, sensors and a PX4-like vehicle",
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Kind {
    Campus,
    Park,
    Street,
}

impl From<Kind> for SceneKind {
    fn from(k: Kind) -> Self {
        match k {
            Kind::Campus => SceneKind::Campus,
            Kind::Park => SceneKind::Park,
            Kind::Street => SceneKind::Street,
        }
    }
}

#[derive(clap::Args)]
struct SceneArgs {
    /// Scene file (.toml or .json).
    #[arg(long, conflicts_with = "kind")]
    scene: Option<PathBuf>,
    /// Generate a scene of this kind instead.
    #[arg(long)]
    kind: Option<Kind>,
    /// Generator seed (with --kind).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl SceneArgs {
    fn load(&self) -> Result<Scene> {
        match (&self.scene, self.kind) {
            (Some(path), _) => load(path).with_context(|| format!("loading {}", path.display())),
            (None, Some(kind)) => Ok(generate(kind.into(), self.seed)?),
            (None, None) => bail!("give --scene FILE or --kind KIND"),
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate a procedural scene and save it.
    Generate {
        /// campus, park or street.
        #[arg(long)]
        kind: Kind,
        /// Generator seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file (.toml or .json).
        #[arg(long)]
        out: PathBuf,
    },
    /// Render one RGB-D frame to PNG (rgb.png, depth.png in mm, instance.png).
    #[command(allow_negative_numbers = true)]
    Render {
        #[command(flatten)]
        scene: SceneArgs,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Body position east (m).
        #[arg(long, default_value_t = 0.0)]
        x: f64,
        /// Body position north (m).
        #[arg(long, default_value_t = 0.0)]
        y: f64,
        /// Body height (m).
        #[arg(long, default_value_t = 3.0)]
        z: f64,
        /// Heading, degrees counter-clockwise from east.
        #[arg(long, default_value_t = 90.0)]
        yaw_deg: f64,
        /// Scene time (s), for moving objects.
        #[arg(long, default_value_t = 0.0)]
        time_s: f64,
        /// Render threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Run a scene in real time with the vehicle speaking MAVLink on UDP.
    World {
        #[command(flatten)]
        scene: SceneArgs,
        /// Local MAVLink address (PX4 SITL binds 14580).
        #[arg(long, default_value = "127.0.0.1:14580")]
        listen: SocketAddr,
        /// Where to send until someone speaks (fly0-edge listens on 14540).
        #[arg(long, default_value = "127.0.0.1:14540")]
        remote: SocketAddr,
        /// Virtual seconds per wall second.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Write camera frames (PNG) here.
        #[arg(long)]
        frames_dir: Option<PathBuf>,
        /// Camera rate (Hz); 0 turns the camera off.
        #[arg(long, default_value_t = 0.5)]
        camera_hz: f64,
        /// Noise seed.
        #[arg(long, default_value_t = 0)]
        noise_seed: u64,
        /// UAV id of the sensor keys (fly0/uav/{uav}/sensor/…).
        #[arg(long, default_value = "uav-1")]
        uav: String,
        /// Publish the sensors on zenoh, connecting to this endpoint
        /// (repeatable), e.g. tcp/127.0.0.1:7447.
        #[arg(long)]
        zenoh_connect: Vec<String>,
        /// Publish the sensors on zenoh, listening on this endpoint
        /// (repeatable).
        #[arg(long)]
        zenoh_listen: Vec<String>,
        /// Write the true state here (JSONL, every 20 ms; format in
        /// sim/src/live/truth.rs). Ground truth for scoring; nothing of it
        /// goes on zenoh or MAVLink.
        #[arg(long)]
        truth_log: Option<PathBuf>,
        /// Publish the sensors as ROS 2 messages (CDR) under the
        /// zenoh-bridge-ros2dds convention, on the edge's default `[ros2]`
        /// topics, instead of Fly0's own encoding.
        #[arg(long)]
        ros2: bool,
        /// Where the vehicle starts: X,Y,Z (m, world ENU; Z 0 is on the ground).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true,
              default_values_t = [0.0, 0.0, 0.0])]
        start: Vec<f64>,
        /// Its heading at the start, degrees counter-clockwise from east.
        #[arg(long, default_value_t = 90.0, allow_negative_numbers = true)]
        start_yaw_deg: f64,
    },
    /// The network-degradation table (Markdown) of `run --network` folders:
    /// SR, CR and fallback rates with Wilson 95 % intervals, SR against the
    /// baseline on the same episodes and seeds (exact McNemar), goal age,
    /// hover time, returns home, lost and discarded messages, the paper's
    /// values beside its six conditions.
    NetworkTable {
        /// Run folders (`fly0-sim run --out DIR`), as NAME=DIR, or DIR
        /// (named by the folder, a leading `r-` dropped).
        #[arg(required = true)]
        runs: Vec<String>,
        /// The condition the others are compared with.
        #[arg(long, default_value = "normal")]
        baseline: String,
        /// Write the table here instead of printing it.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Generate benchmark episodes (JSONL, format in sim/README.md).
    Episodes {
        /// Number of episodes.
        #[arg(long, default_value_t = 100)]
        count: usize,
        /// Master seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file (.jsonl).
        #[arg(long)]
        out: PathBuf,
        /// Scene kinds to use in turn.
        #[arg(long, value_delimiter = ',', default_values = ["park", "campus", "street"])]
        kinds: Vec<Kind>,
        /// Episodes per generated scene.
        #[arg(long, default_value_t = fly0_sim::episode::generate::DEFAULT_EPISODES_PER_SCENE)]
        per_scene: usize,
    },
    /// Serve the simulated MLLM (OpenAI chat completions, vLLM-like).
    Mllm {
        /// Address to listen on (port 0: any free port; the bound address
        /// is printed on stdout).
        #[arg(long, default_value = "127.0.0.1:8000")]
        listen: SocketAddr,
        /// Model profile (see --list-profiles).
        #[arg(long, default_value = "qwen2.5-vl-32b")]
        profile: String,
        /// Seed of the model's draws.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Factor on the sampled latency (0: answer at once).
        #[arg(long, default_value_t = 1.0)]
        latency_scale: f64,
        /// Fault switch, repeatable: KIND[:every=N|p=P,retry-after=S,delay-ms=M]
        /// with KIND 500, 429, hang, drip, reset or content-type.
        #[arg(long)]
        fault: Vec<fly0_sim::mllm::faults::Fault>,
        /// Print the profiles and exit.
        #[arg(long)]
        list_profiles: bool,
    },
    /// Measure a profile's grounding accuracy, invalid rate and latency
    /// over generated frames, next to the paper's targets.
    Calibrate {
        /// Model profile.
        #[arg(long, default_value = "qwen2.5-vl-32b")]
        profile: String,
        /// Frames to score.
        #[arg(long, default_value_t = 200)]
        frames: usize,
        /// Seed of scenes, views, clauses and the model.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Render threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Fly episodes in lock-step, in parallel, and score them.
    Run {
        /// Episode file (JSONL, format in sim/README.md).
        #[arg(long)]
        episodes: PathBuf,
        /// Seeds per episode.
        #[arg(long, default_value_t = 1)]
        seeds: u32,
        /// Model profile.
        #[arg(long, default_value = "qwen2.5-vl-32b")]
        profile: String,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Output folder (metrics.jsonl, summary.md).
        #[arg(long)]
        out: PathBuf,
        /// Fly in real time instead: the world, the simulated model,
        /// fly0-cloud and fly0-edge as separate processes, one episode
        /// after another (seeds and threads do not apply).
        #[arg(long)]
        live: bool,
        /// With --live: fly only the first N episodes.
        #[arg(long)]
        limit: Option<usize>,
        /// Lock-step: the pose camera and LiDAR messages carry
        /// (`associated`: none, the edge uses its newest estimate;
        /// `header`: the VIO pose at capture, as the live world sends).
        #[arg(long, value_enum, default_value = "associated")]
        sensor_pose: SensorPoseArg,
        /// Lock-step: a network scenario (a `fly0-chaos` timeline file, TOML
        /// or JSON, e.g. chaos/scenarios/outage-10s.toml) played on every
        /// flight's edge–cloud link from its start, in virtual time.
        #[arg(long)]
        network: Option<PathBuf>,
        /// Lock-step: the edge core's constants from this TOML file (the
        /// `[core.*]` tables of the edge config without the `core.` prefix,
        /// e.g. `[mission]` `wait_min_altitude_m = 0.0`) instead of the
        /// defaults — a variant flown on the same episodes and seeds.
        #[arg(long)]
        core_config: Option<PathBuf>,
    },
    /// The demo flight: the default scene and a two-clause instruction.
    Demo {
        /// Another instruction for the demo scene.
        #[arg(long)]
        instruction: Option<String>,
        /// Model profile.
        #[arg(long, default_value = "qwen2.5-vl-32b")]
        profile: String,
        /// Seed of noise and model.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (flight log, top-down picture).
        #[arg(long, default_value = "fly0-demo")]
        out: PathBuf,
        /// Fly it in real time with separate processes (world, model,
        /// fly0-cloud, fly0-edge) over zenoh and MAVLink.
        #[arg(long)]
        live: bool,
        /// With --live: give up after this many wall-clock seconds.
        #[arg(long, default_value_t = 150.0, requires = "live")]
        timeout_s: f64,
        /// With --live: use the seven ports from this one on (default: free ones).
        #[arg(long, requires = "live")]
        base_port: Option<u16>,
        /// With --live: fly a ROS 2 drone — the world publishes ROS 2
        /// messages, the edge reads only those and publishes its ROS 2
        /// outputs (captured under OUT/ros2/).
        #[arg(long, requires = "live")]
        ros2: bool,
        /// With --live: fly over the fleet's secure link — a zenohd with a
        /// TLS listener only, mutual TLS and access control (certificates
        /// and router file under OUT/pki/).
        #[arg(long, requires = "live", conflicts_with = "ros2")]
        secure: bool,
        /// With --secure: the zenohd executable (default: FLY0_ZENOHD, then
        /// ~/.cache/fly0-tools/bin/zenohd, then zenohd on the PATH).
        #[arg(long, requires = "secure")]
        zenohd: Option<PathBuf>,
    },
}

fn profile_named(name: &str) -> Result<fly0_sim::mllm::Profile> {
    fly0_sim::mllm::Profile::by_name(name).with_context(|| {
        format!(
            "unknown profile {name:?}; one of {}",
            fly0_sim::mllm::NAMES.join(", ")
        )
    })
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    match Cli::parse().command {
        Cmd::Generate { kind, seed, out } => {
            let scene = generate(kind.into(), seed)?;
            save(&scene, &out)?;
            println!("{}: {} objects", out.display(), scene.objects.len());
        }
        Cmd::Render {
            scene,
            out,
            x,
            y,
            z,
            yaw_deg,
            time_s,
            threads,
        } => {
            let scene = scene.load()?;
            let tracer = Tracer::new(&scene);
            let threads = threads
                .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
                .unwrap_or(1);
            let config = CameraConfig {
                threads,
                ..CameraConfig::default()
            };
            let body = Pose::from_position_yaw(Vector3::new(x, y, z), yaw_deg.to_radians())?;
            let started = std::time::Instant::now();
            let frame = render(
                &config,
                &tracer.at(time_s),
                &body,
                fly0_edge::time::secs(time_s),
            );
            let took = started.elapsed();
            std::fs::create_dir_all(&out)?;
            write_rgb_png(&out.join("rgb.png"), frame.width, frame.height, &frame.rgb)?;
            write_depth_png(
                &out.join("depth.png"),
                frame.width,
                frame.height,
                &frame.depth_m,
            )?;
            write_instance_png(
                &out.join("instance.png"),
                frame.width,
                frame.height,
                &frame.instance,
            )?;
            let lidar = fly0_sim::lidar::LidarConfig::default();
            let started = std::time::Instant::now();
            let scan = fly0_sim::lidar::scan(&lidar, &tracer.at(time_s), &body, 0, 0);
            let scan_took = started.elapsed();
            println!(
                "LiDAR scan: {} of {} beams returned in {:.1} ms (1 thread)",
                scan.points_in_lidar.len(),
                lidar.points_per_scan,
                scan_took.as_secs_f64() * 1e3
            );
            println!(
                "{}x{} frame in {:.1} ms ({threads} threads), {:.1}% valid depth → {}",
                frame.width,
                frame.height,
                took.as_secs_f64() * 1e3,
                100.0 * frame.valid_depth_fraction(),
                out.display()
            );
        }
        Cmd::World {
            scene,
            listen,
            remote,
            speed,
            duration_s,
            frames_dir,
            camera_hz,
            noise_seed,
            uav,
            zenoh_connect,
            zenoh_listen,
            truth_log,
            ros2,
            start,
            start_yaw_deg,
        } => {
            let scene = scene.load()?;
            let name = scene.name.clone();
            let start_position_m = match start[..] {
                [x, y, z] if [x, y, z].iter().all(|c| c.is_finite()) => Vector3::new(x, y, z),
                _ => anyhow::bail!("--start needs three finite numbers X,Y,Z, not {start:?}"),
            };
            if !start_yaw_deg.is_finite() {
                anyhow::bail!("--start-yaw-deg must be finite, not {start_yaw_deg}");
            }
            let mut config = WorldConfig {
                camera_rate_hz: camera_hz,
                seed: noise_seed,
                start_position_m,
                start_yaw_rad: start_yaw_deg.to_radians(),
                ..WorldConfig::default()
            };
            // A frame is rendered inside the loop: use every core so the
            // physics steps it delays catch up quickly.
            config.camera.threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let mut world = World::new(scene, config);
            let mut link =
                UdpLink::bind(listen, Some(remote)).with_context(|| format!("binding {listen}"))?;
            tracing::info!("scene {name}: MAVLink on {listen}, sending to {remote}");
            // Without an endpoint the command behaves as before: no zenoh.
            let (mut publisher, mut ros2_publisher) =
                if zenoh_connect.is_empty() && zenoh_listen.is_empty() {
                    (None, None)
                } else {
                    let uav = KeyId::new(uav.clone()).with_context(|| format!("--uav {uav}"))?;
                    let zenoh = ZenohSettings {
                        connect: zenoh_connect,
                        listen: zenoh_listen,
                        ..ZenohSettings::default()
                    };
                    if ros2 {
                        let p = Ros2SensorPublisher::open(&zenoh)
                            .context("starting the ROS 2 sensor publisher")?;
                        (None, Some(p))
                    } else {
                        let p = SensorPublisher::open(&zenoh, &uav)
                            .context("starting the sensor publisher")?;
                        (Some(p), None)
                    }
                };
            let mut truth = truth_log
                .as_deref()
                .map(TruthWriter::create)
                .transpose()
                .context("creating the truth log")?;
            // SIGTERM ends the run cleanly so that the truth log gets its
            // final summary (the live demo stops the world so).
            let stop =
                fly0_sim::live::procs::stop_on_signal().context("installing signal handlers")?;
            let report = run_with_sink(
                &mut world,
                &mut link,
                &RealtimeOptions {
                    speed,
                    duration_s,
                    frames_dir,
                    stop: Some(stop),
                },
                Some(&mut Both(
                    match (publisher.as_mut(), ros2_publisher.as_mut()) {
                        (Some(p), _) => Some(p as &mut dyn SensorSink),
                        (None, Some(p)) => Some(p as &mut dyn SensorSink),
                        (None, None) => None,
                    },
                    truth.as_mut().map(|t| t as &mut dyn SensorSink),
                )),
            )?;
            if let Some(truth) = truth {
                truth.finish(&world)?;
            }
            if let Some(publisher) = publisher {
                let c = publisher.counters();
                println!(
                    "published {} frames, {} scans, {} VIO poses ({} failed)",
                    c.camera, c.lidar, c.vio, c.failed
                );
                publisher.close();
            }
            if let Some(publisher) = ros2_publisher {
                let c = publisher.counters();
                println!(
                    "published {} frames, {} scans, {} odometry poses as ROS 2 messages ({} failed)",
                    c.camera, c.lidar, c.vio, c.failed
                );
                publisher.close();
            }
            let m = world.metrics();
            println!(
                "{} steps ({} late), {} scans, {} frames; min clearance {:.2} m, {} collision steps",
                report.steps, report.late_steps, report.scans, report.frames, m.min_clearance_m, m.collision_steps
            );
        }
        Cmd::NetworkTable {
            runs,
            baseline,
            out,
        } => {
            let mut conditions = Vec::new();
            for run in &runs {
                let (name, dir) = match run.split_once('=') {
                    Some((name, dir)) => (name.to_owned(), PathBuf::from(dir)),
                    None => {
                        let dir = PathBuf::from(run);
                        let folder = dir
                            .file_name()
                            .map_or_else(|| run.clone(), |f| f.to_string_lossy().into_owned());
                        (folder.strip_prefix("r-").unwrap_or(&folder).to_owned(), dir)
                    }
                };
                let file = dir.join("metrics.jsonl");
                let text = std::fs::read_to_string(&file)
                    .with_context(|| format!("reading {}", file.display()))?;
                let flights = fly0_sim::metrics::parse_jsonl(&text)
                    .with_context(|| format!("parsing {}", file.display()))?;
                conditions.push(fly0_sim::network_table::Condition { name, flights });
            }
            if !conditions.iter().any(|c| c.name == baseline) {
                anyhow::bail!("--baseline {baseline:?} is not among the runs");
            }
            let table = fly0_sim::network_table::render(&conditions, &baseline);
            match out {
                Some(path) => std::fs::write(&path, table)
                    .with_context(|| format!("writing {}", path.display()))?,
                None => print!("{table}"),
            }
        }
        Cmd::Episodes {
            count,
            seed,
            out,
            kinds,
            per_scene,
        } => {
            use fly0_sim::episode::generate::{generate as generate_episodes, GenerateOptions};
            let options = GenerateOptions {
                kinds: kinds.into_iter().map(SceneKind::from).collect(),
                episodes_per_scene: per_scene,
                ..GenerateOptions::new(count, seed)
            };
            let started = std::time::Instant::now();
            let (episodes, stats) = generate_episodes(&options)?;
            let took = started.elapsed();
            fly0_sim::episode::save(&episodes, &out)
                .with_context(|| format!("writing {}", out.display()))?;
            let mut by_type = std::collections::BTreeMap::new();
            for e in &episodes {
                *by_type.entry(e.instruction_type.name()).or_insert(0usize) += 1;
            }
            println!(
                "{}: {} episodes in {} scenes, {:.2} s ({} draws; dropped {:?}); types {:?}",
                out.display(),
                episodes.len(),
                stats.scenes,
                took.as_secs_f64(),
                stats.attempts,
                stats.rejected,
                by_type
            );
        }
        Cmd::Mllm {
            listen,
            profile,
            seed,
            latency_scale,
            fault,
            list_profiles,
        } => {
            if list_profiles {
                for p in fly0_sim::mllm::Profile::all() {
                    println!("{:<20} {}", p.name, p.model);
                }
                return Ok(());
            }
            let profile = profile_named(&profile)?;
            let model = fly0_sim::mllm::SimMllm::new(profile, seed);
            let options = fly0_sim::mllm::http::ServeOptions {
                latency_scale,
                faults: fault,
                fault_seed: seed,
            };
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()?;
            runtime.block_on(async move {
                let listener = tokio::net::TcpListener::bind(listen)
                    .await
                    .with_context(|| format!("binding {listen}"))?;
                let addr = listener.local_addr()?;
                // Tests read this line to learn the port.
                println!("listening on http://{addr}/v1 model {}", profile.model);
                use std::io::Write as _;
                std::io::stdout().flush()?;
                fly0_sim::mllm::http::serve(listener, model, options).await?;
                Ok::<(), anyhow::Error>(())
            })?;
        }
        Cmd::Calibrate {
            profile,
            frames,
            seed,
            threads,
        } => {
            let profile = profile_named(&profile)?;
            let threads = threads
                .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
                .unwrap_or(1);
            let options = fly0_sim::mllm::calibrate::CalibrateOptions {
                frames,
                seed,
                threads,
                ..Default::default()
            };
            let report = fly0_sim::mllm::calibrate::calibrate(profile, options)?;
            println!("{report}");
        }
        Cmd::Run {
            episodes,
            seeds,
            profile,
            threads,
            out,
            live,
            limit,
            sensor_pose,
            network,
            core_config,
        } => {
            if live && (network.is_some() || core_config.is_some()) {
                anyhow::bail!(
                    "--network and --core-config are lock-step only (a live run reads the edge's own config)"
                );
            }
            if live && network.is_some() {
                anyhow::bail!(
                    "--network is lock-step only; a live run puts fly0-chaos on the real link"
                );
            }
            if live {
                commands::run_episodes_live(&episodes, &profile, limit, &out)?;
            } else {
                let profile = profile_named(&profile)?;
                commands::run_episodes(
                    &episodes,
                    seeds,
                    profile,
                    threads,
                    &commands::FlightChoices {
                        sensor_pose: sensor_pose.into(),
                        network: network.as_deref(),
                        core_config: core_config.as_deref(),
                    },
                    &out,
                )?;
            }
        }
        Cmd::Demo {
            instruction,
            profile,
            seed,
            out,
            live,
            timeout_s,
            base_port,
            ros2,
            secure,
            zenohd,
        } => {
            if live {
                let secure = secure.then(|| fly0_sim::live::secure::SecureOptions {
                    zenohd: zenohd
                        .unwrap_or_else(fly0_sim::live::secure::SecureOptions::find_zenohd),
                });
                let link = commands::LiveLink { ros2, secure };
                commands::demo_live(instruction, &profile, &out, timeout_s, base_port, link)?;
            } else {
                commands::demo(instruction, profile_named(&profile)?, seed, &out)?;
            }
        }
    }
    Ok(())
}

/// `--sensor-pose`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SensorPoseArg {
    Associated,
    Header,
}

impl From<SensorPoseArg> for fly0_sim::flight::SensorPose {
    fn from(arg: SensorPoseArg) -> Self {
        match arg {
            SensorPoseArg::Associated => fly0_sim::flight::SensorPose::Associated,
            SensorPoseArg::Header => fly0_sim::flight::SensorPose::Header,
        }
    }
}

//! `fly0-edge`: the drone-side service.
//!
//! ```text
//! fly0-edge [run] --config deploy/edge.example.toml --uav uav-1 \
//!     --mavlink udpin:0.0.0.0:14540 --zenoh-connect tcp/127.0.0.1:7447 \
//!     [--instruction "fly to the front of the red car"] [--record flight.mcap] [--on-exit hover|land]
//! ```
//!
//! ```text
//! fly0-edge replay flight.mcap [--verbose]
//! ```
//!
//! re-runs the interface core on the inputs a flight recorded and checks
//! every anchor decision against the recording: exit 0 when all match, 4
//! when one differs, 2 when the file holds no replayable flight.
//!
//! ```text
//! fly0-edge ros2-probe --config edge.toml --zenoh-connect tcp/127.0.0.1:7447 [--count 20] [--data]
//! ```
//!
//! reads the configured ROS 2 sensor topics through the service's own
//! subscribers and decoders (mounts from `/tf_static` first, as `run`
//! does) and prints each input as a JSON line, then the refusal counters:
//! check a drone's topic mapping, frames and encodings before flying it.
//!
//! Exit codes of `run`:
//!
//! | code | meaning |
//! |---|---|
//! | 0 | stopped by SIGINT/SIGTERM; the exit action was accepted by PX4 or not needed |
//! | 1 | could not start (zenoh session, PX4 link, recorder file) |
//! | 2 | bad command line, configuration file or launch instruction |
//! | 3 | stopped, but PX4 did not confirm the exit action (hover or land) in time |

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use fly0_edge::service::{self, ExitAction, Input, OnExit, Overrides, ServiceConfig, Settings};

const EXIT_START: u8 = 1;
const EXIT_USAGE: u8 = 2;
const EXIT_NOT_CONFIRMED: u8 = 3;
const EXIT_REPLAY_DIFFERS: u8 = 4;

#[derive(Parser)]
#[command(
    name = "fly0-edge",
    about = "Fly0 edge service: language-guided flight over zenoh and MAVLink",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the service (the default).
    Run(RunArgs),
    /// Re-run the interface core on a recorded flight and check every
    /// anchor decision against the recording.
    Replay(ReplayArgs),
    /// Read the ROS 2 sensor topics as `run` would and print what they
    /// decode to (one JSON line per input), without flying.
    Ros2Probe(ProbeArgs),
}

#[derive(Args)]
struct ProbeArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Stop after this many inputs (camera frames, scans, odometry poses).
    #[arg(long, default_value_t = 20)]
    count: usize,
    /// Stop after this long in any case (s).
    #[arg(long, default_value_t = 30.0)]
    timeout_s: f64,
    /// Print the pixels, depths and points too, not only their summary.
    #[arg(long)]
    data: bool,
}

#[derive(Args)]
struct ReplayArgs {
    /// The flight's MCAP file (`--record` of `run`).
    file: PathBuf,
    /// Print every update, not only those that differ.
    #[arg(long)]
    verbose: bool,
}

#[derive(Args, Clone)]
struct RunArgs {
    /// TOML configuration (deploy/edge.example.toml documents every key).
    #[arg(long)]
    config: Option<PathBuf>,
    /// UAV id used in the zenoh keys (fly0/uav/{uav}/…).
    #[arg(long)]
    uav: Option<String>,
    /// An instruction to fly at launch (more can be sent on the mission key).
    #[arg(long)]
    instruction: Option<String>,
    /// PX4 connection: udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long)]
    mavlink: Option<String>,
    /// zenoh mode: peer or client.
    #[arg(long)]
    zenoh_mode: Option<fly0_proto::ZenohMode>,
    /// zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    zenoh_connect: Vec<String>,
    /// zenoh endpoint to listen on (repeatable).
    #[arg(long)]
    zenoh_listen: Vec<String>,
    /// Record the flight to this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// What to do with the vehicle on SIGINT/SIGTERM.
    #[arg(long, value_enum)]
    on_exit: Option<OnExit>,
}

impl RunArgs {
    fn settings(&self) -> Result<Settings> {
        let mut config = match &self.config {
            Some(path) => ServiceConfig::load(path)?,
            None => ServiceConfig::default(),
        };
        config.apply(&Overrides {
            uav: self.uav.clone(),
            mavlink: self.mavlink.clone(),
            zenoh_mode: self.zenoh_mode,
            zenoh_connect: self.zenoh_connect.clone(),
            zenoh_listen: self.zenoh_listen.clone(),
            record: self.record.clone(),
            on_exit: self.on_exit,
        });
        Ok(config.into_settings()?)
    }
}

/// Sends `Shutdown` into the loop on the first SIGINT or SIGTERM. Runs on
/// its own thread with a small tokio runtime: the signal handling is the
/// only async part of the service.
fn watch_signals(inbox: service::Inbox) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the signal runtime")?;
    #[cfg(unix)]
    let mut term = {
        let _guard = runtime.enter();
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("installing the SIGTERM handler")?
    };
    std::thread::Builder::new()
        .name("fly0-signals".into())
        .spawn(move || {
            runtime.block_on(async {
                #[cfg(unix)]
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT"),
                    _ = term.recv() => tracing::info!("SIGTERM"),
                }
                #[cfg(not(unix))]
                if tokio::signal::ctrl_c().await.is_ok() {
                    tracing::info!("Ctrl-C");
                }
            });
            inbox.send(Input::Shutdown);
        })
        .context("starting the signal thread")?;
    Ok(())
}

fn run(args: &RunArgs) -> Result<u8> {
    let settings = match args.settings() {
        Ok(settings) => settings,
        Err(error) => {
            eprintln!("fly0-edge: {error:#}");
            return Ok(EXIT_USAGE);
        }
    };
    let (mut service, inbox) = match service::open(&settings) {
        Ok(opened) => opened,
        Err(error) => {
            eprintln!("fly0-edge: {error:#}");
            return Ok(EXIT_START);
        }
    };
    // Installed before the launch mission, so that a signal from now on
    // always goes through the exit action.
    watch_signals(inbox)?;
    if let Some(instruction) = &args.instruction {
        if let Err(refusal) = service.start_mission(instruction) {
            eprintln!("fly0-edge: --instruction: {refusal}");
            return Ok(EXIT_USAGE);
        }
    }
    Ok(match service.run() {
        ExitAction::NotNeeded | ExitAction::Accepted(_) => 0,
        ExitAction::NotConfirmed(..) => EXIT_NOT_CONFIRMED,
    })
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal, not in log files.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let args = match &cli.command {
        Some(Cmd::Run(args)) => args,
        Some(Cmd::Replay(args)) => return ExitCode::from(replay(args)),
        Some(Cmd::Ros2Probe(args)) => {
            return match ros2_probe(args) {
                Ok(code) => ExitCode::from(code),
                Err(error) => {
                    eprintln!("fly0-edge ros2-probe: {error:#}");
                    ExitCode::from(EXIT_START)
                }
            }
        }
        None => &cli.run,
    };
    match run(args) {
        Ok(code) => ExitCode::from(code),
        Err(error) => {
            eprintln!("fly0-edge: {error:#}");
            ExitCode::from(EXIT_START)
        }
    }
}

fn ros2_probe(args: &ProbeArgs) -> Result<u8> {
    use fly0_edge::flight_loop::{LoopCounters, LoopInput};
    use fly0_edge::service::config::MountSource;
    use fly0_edge::service::ros2_io;
    use fly0_edge::service::zenoh_io::ZenohIo;
    use serde_json::json;

    let settings = match args.run.settings() {
        Ok(settings) => settings,
        Err(error) => {
            eprintln!("fly0-edge ros2-probe: {error:#}");
            return Ok(EXIT_USAGE);
        }
    };
    let c = &settings.config;
    let Some(convention) = c.ros2.convention(c.sensors.source) else {
        eprintln!("fly0-edge ros2-probe: sensors.source is \"fly0\"; set \"ros2-bridge\" or \"rmw-zenoh\"");
        return Ok(EXIT_USAGE);
    };
    let session = ZenohIo::session(c.zenoh.to_zenoh()?)?;
    let pose = |p: &fly0_edge::geometry::Pose| json!({ "translation": p.translation().as_slice(), "rotation_xyzw": p.rotation_xyzw() });
    if c.ros2.mounts == MountSource::TfStatic {
        let m = ros2_io::wait_for_mounts(&session, &c.ros2, convention)?;
        println!(
            "{}",
            json!({ "mounts": { "camera": pose(&m.body_from_camera), "lidar": pose(&m.body_from_lidar) } })
        );
    }
    if c.ros2.publish_outputs {
        use fly0_edge::ros2::outputs::OutputTopic;
        let outputs: Vec<_> = OutputTopic::ALL
            .iter()
            .map(|&t| json!({ "type": t.type_name(), "key": c.ros2.output_key(t, convention) }))
            .collect();
        println!("{}", json!({ "outputs": outputs }));
    }
    let counters = std::sync::Arc::new(LoopCounters::default());
    let (tx, rx) = std::sync::mpsc::channel();
    let inbox = service::Inbox::new(tx, usize::MAX, counters.clone());
    let _subscribers = ros2_io::declare_inputs(&session, &c.ros2, convention, &inbox, &counters)?;
    let header = |p: &Option<fly0_proto::sensors::BodyPose>| {
        p.map(|p| json!({ "translation": p.translation_m, "rotation_wxyz": p.rotation_wxyz }))
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(args.timeout_s);
    let mut seen = 0;
    while seen < args.count {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let Ok(Input::Loop(input, _)) = rx.recv_timeout(left) else {
            break;
        };
        seen += 1;
        let line = match input {
            LoopInput::Camera(m) => {
                let mut v = json!({ "camera": {
                    "stamp_nanos": m.stamp_nanos, "width": m.width, "height": m.height,
                    "k": [m.k.fx, m.k.fy, m.k.cx, m.k.cy], "world_from_body": header(&m.world_from_body),
                    "rgb_sum": m.rgb.iter().map(|&v| u64::from(v)).sum::<u64>(),
                    "depth_mm_sum": m.depth_mm.iter().map(|&v| u64::from(v)).sum::<u64>(),
                }});
                if args.data {
                    v["camera"]["rgb"] = json!(m.rgb);
                    v["camera"]["depth_mm"] = json!(m.depth_mm);
                }
                v
            }
            LoopInput::Lidar(m) => {
                let mut v = json!({ "lidar": {
                    "stamp_nanos": m.stamp_nanos, "count": m.points.len(),
                    "world_from_body": header(&m.world_from_body),
                }});
                if args.data {
                    v["lidar"]["points"] = json!(m.points);
                }
                v
            }
            LoopInput::Vio(m) => json!({ "odometry": {
                "stamp_nanos": m.stamp_nanos, "world_from_body": header(&Some(m.world_from_body)),
            }}),
            _ => continue,
        };
        println!("{line}");
    }
    let k = counters.snapshot();
    println!(
        "{}",
        json!({ "counters": {
            "camera_received": k.camera_received, "camera_malformed": k.camera_malformed,
            "lidar_received": k.lidar_received, "lidar_malformed": k.lidar_malformed,
            "odometry_received": k.vio_received, "odometry_malformed": k.vio_malformed,
            "images_unpaired": k.ros2_images_unpaired,
        }})
    );
    drop(_subscribers);
    let _ = zenoh::Wait::wait(session.close());
    Ok(0)
}

fn replay(args: &ReplayArgs) -> u8 {
    use fly0_edge::replay::{read_mcap, replay_all, CoreRecord};
    let name = args.file.display();
    let bytes = match std::fs::read(&args.file) {
        Ok(bytes) => bytes,
        Err(error) => {
            eprintln!("fly0-edge replay: reading {name}: {error}");
            return EXIT_USAGE;
        }
    };
    let (records, cut) = match read_mcap(&bytes) {
        Ok(read) => read,
        Err(error) => {
            eprintln!("fly0-edge replay: {name}: {error}");
            return EXIT_USAGE;
        }
    };
    if let Some(cut) = &cut {
        eprintln!("fly0-edge replay: {name} ends early ({cut}); replaying what precedes the cut");
    }
    let missions = records
        .iter()
        .filter(|r| matches!(r, CoreRecord::Start(_)))
        .count();
    if missions == 0 {
        eprintln!(
            "fly0-edge replay: {name} records no interface core (recorded by an older fly0-edge?)"
        );
        return EXIT_USAGE;
    }
    let checks = match replay_all(&records) {
        Ok(checks) => checks,
        Err(error) => {
            eprintln!("fly0-edge replay: {name}: {error}");
            return EXIT_USAGE;
        }
    };
    let mut differ = 0;
    for check in &checks {
        let same = check.matches();
        differ += usize::from(!same);
        if args.verbose || !same {
            println!(
                "mission {} request {}: {} {}",
                check.mission_id,
                check.request_id,
                check.recorded.kind,
                if same { "matches" } else { "DIFFERS" }
            );
        }
        if !same {
            println!("  recorded: {:?}", check.recorded);
            println!("  replayed: {:?}", check.replayed);
            if check.unrecorded_questions > 0 {
                println!(
                    "  the replay asked the map {} questions the flight did not",
                    check.unrecorded_questions
                );
            }
        }
    }
    println!(
        "{name}: {missions} missions, {} updates: {} of {} anchor decisions match",
        checks.len(),
        checks.len() - differ,
        checks.len()
    );
    if differ == 0 {
        0
    } else {
        EXIT_REPLAY_DIFFERS
    }
}

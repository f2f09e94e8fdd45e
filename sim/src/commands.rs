//! `fly0-sim run` and `fly0-sim demo`: the lock-step runner and the demo
//! flight, with their progress output.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use fly0_edge::time::to_secs;
use fly0_sim::demo::{run_demo, DEMO_INSTRUCTION};
use fly0_sim::flight::{Flight, FlightConfig, SensorPose};
use fly0_sim::metrics::EpisodeMetrics;
use fly0_sim::mllm::Profile;
use fly0_sim::runner::{run_all, write_outputs, RunOptions};

/// What every lock-step flight of a run flies with, beyond the defaults.
#[derive(Debug, Clone, Copy)]
pub struct FlightChoices<'a> {
    /// `--sensor-pose`.
    pub sensor_pose: SensorPose,
    /// `--network`: a scenario file.
    pub network: Option<&'a Path>,
    /// `--core-config`: the edge core's constants.
    pub core_config: Option<&'a Path>,
}

/// `fly0-sim run`.
pub fn run_episodes(
    episodes_file: &Path,
    seeds: u32,
    profile: Profile,
    threads: Option<usize>,
    choices: &FlightChoices<'_>,
    out: &Path,
) -> Result<()> {
    let FlightChoices {
        sensor_pose,
        network,
        core_config,
    } = *choices;
    let episodes = fly0_sim::episode::load(episodes_file)
        .with_context(|| format!("reading {}", episodes_file.display()))?;
    let network = network
        .map(|path| -> Result<_> {
            let scenario = fly0_chaos::Scenario::load(path)?;
            let timeline =
                fly0_chaos::timeline::Timeline::new(scenario, fly0_chaos::Protocol::Tcp)?;
            Ok(std::sync::Arc::new(timeline))
        })
        .transpose()?;
    let threads = threads
        .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()))
        .unwrap_or(1);
    let mut flight = FlightConfig {
        sensor_pose,
        network: network.clone(),
        ..single_threaded_flight()
    };
    if let Some(path) = core_config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        flight.pilot.core = fly0_edge::config::CoreConfig::from_toml(&text)
            .with_context(|| format!("--core-config {}", path.display()))?;
    }
    let options = RunOptions {
        seeds,
        profile,
        threads,
        flight,
        base_dir: episodes_file
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    let started = Instant::now();
    let total = episodes.len() * seeds as usize;
    eprintln!(
        "{} episodes × {seeds} seeds on {threads} threads, profile {}, network {}",
        episodes.len(),
        options.profile.name,
        network
            .as_ref()
            .map_or("clean", |t| t.scenario.name.as_str())
    );
    let runs = run_all(&episodes, &options, |done, total, run| {
        progress_bar(done, total, &run.metrics);
    })?;
    eprintln!();
    let (metrics, summary) = write_outputs(&runs, out)?;
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    let successes = runs.iter().filter(|r| r.metrics.success).count();
    println!(
        "{total} runs in {:.1} min ({:.1} episodes/min): success {successes}/{total}",
        minutes,
        total as f64 / minutes.max(1e-9)
    );
    println!("{}\n{}", metrics.display(), summary.display());
    print!("{}", std::fs::read_to_string(&summary).unwrap_or_default());
    Ok(())
}

/// Flights on worker threads render with one thread each: the runner
/// already spreads flights over the cores.
fn single_threaded_flight() -> FlightConfig {
    let mut flight = FlightConfig::default();
    flight.world.camera.threads = 1;
    flight
}

fn progress_bar(done: usize, total: usize, last: &EpisodeMetrics) {
    const WIDTH: usize = 30;
    let filled = WIDTH * done / total.max(1);
    eprint!(
        "\r[{}{}] {done}/{total}  last: {} {}   ",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        last.episode_id,
        if last.success { "success" } else { "fail" }
    );
    let _ = std::io::stderr().flush();
}

/// This executable and the folder holding it (and fly0-edge, fly0-cloud).
fn executables() -> Result<(PathBuf, PathBuf)> {
    let sim_exe = std::env::current_exe().context("locating the fly0-sim executable")?;
    let bin_dir = sim_exe
        .parent()
        .map(Path::to_path_buf)
        .context("the fly0-sim executable has no folder")?;
    Ok((sim_exe, bin_dir))
}

/// `fly0-sim run --live`: each episode by the real processes in wall-clock
/// time, one after another, each in its own folder under `out`.
pub fn run_episodes_live(
    episodes_file: &Path,
    profile: &str,
    limit: Option<usize>,
    out: &Path,
) -> Result<()> {
    use fly0_sim::live::{run_live, LiveFlight, LiveOptions};
    let mut episodes = fly0_sim::episode::load(episodes_file)
        .with_context(|| format!("reading {}", episodes_file.display()))?;
    episodes.truncate(limit.unwrap_or(usize::MAX));
    let base_dir = episodes_file
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let (sim_exe, bin_dir) = executables()?;
    let stop = fly0_sim::live::procs::stop_on_signal().context("installing the Ctrl-C handler")?;
    let started = Instant::now();
    let total = episodes.len();
    eprintln!("{total} episodes live, one at a time, profile {profile}");
    let mut metrics = Vec::with_capacity(total);
    for (i, episode) in episodes.into_iter().enumerate() {
        let id = episode.id.clone();
        // The budget, plus start-up and the slack a wall-clock flight needs.
        let timeout = std::time::Duration::from_secs_f64(episode.time_budget_s + 30.0);
        let options = LiveOptions {
            flight: LiveFlight::of_episode(episode, &base_dir)?,
            profile: profile.to_owned(),
            out: out.join(&id),
            timeout,
            sim_exe: sim_exe.clone(),
            bin_dir: bin_dir.clone(),
            base_port: None,
            ros2: false,
            secure: None,
        };
        let result = run_live(&options, &stop, |_| {})
            .with_context(|| format!("episode {id} (logs in {})", options.out.display()))?;
        progress_bar(i + 1, total, &result.metrics);
        metrics.push(result.metrics);
    }
    eprintln!();
    let (m, summary) = fly0_sim::runner::write_metrics(&metrics, out)?;
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    let successes = metrics.iter().filter(|r| r.success).count();
    println!(
        "{total} live runs in {:.1} min ({:.2} episodes/min): success {successes}/{total}",
        minutes,
        total as f64 / minutes.max(1e-9)
    );
    println!("{}\n{}", m.display(), summary.display());
    print!("{}", std::fs::read_to_string(&summary).unwrap_or_default());
    Ok(())
}

/// `fly0-sim demo`.
pub fn demo(instruction: Option<String>, profile: Profile, seed: u64, out: &Path) -> Result<()> {
    let instruction = instruction.unwrap_or_else(|| DEMO_INSTRUCTION.to_owned());
    println!("Fly0 demo — lock-step, one process: world, vehicle (PX4-like over MAVLink bytes),");
    println!(
        "edge pilot, cloud grounding pipeline, simulated {}",
        profile.model
    );
    println!("instruction: \"{instruction}\"\n");
    let started = Instant::now();
    let mut next_line = 0.0;
    let result = run_demo(&instruction, profile, seed, out, |flight: &Flight| {
        let t = to_secs(flight.world().now());
        if t >= next_line {
            next_line = t + 1.0;
            print_progress(flight, t);
        }
    })?;
    let m = &result.metrics;
    println!(
        "\nend: {:?} after {:.1} s virtual ({:.1} s wall)",
        result.log.end,
        result.log.duration_s,
        started.elapsed().as_secs_f64()
    );
    print_metrics(m);
    println!(
        "semantic queries {}  outcomes {:?}  fallback events {}",
        m.semantic_queries, result.log.outcomes, m.fallback_events
    );
    println!("flight log  {}", result.log_file.display());
    println!("top-down    {}", result.picture.display());
    Ok(())
}

/// The headline metrics of one flight.
fn print_metrics(m: &EpisodeMetrics) {
    println!(
        "success {}  SR@2m {}  navigation error {:.2} m  collision {}  SPL {:.2}  min clearance {}  path {:.1} m",
        m.success,
        m.success_2m,
        m.navigation_error_m,
        m.collision,
        m.spl,
        m.min_clearance_m
            .map_or_else(|| "–".to_owned(), |c| format!("{c:.2} m")),
        m.path_length_m,
    );
}

fn print_progress(flight: &Flight, t: f64) {
    let status = flight.pilot().status(flight.world().now());
    // The anchor is in the edge's (VIO) frame: measure from where the edge
    // believes it is.
    let position = flight
        .world()
        .vio()
        .estimate_point(flight.world().vehicle().position);
    let anchor = status.anchor_m.map_or_else(
        || "no anchor".to_owned(),
        |a| {
            let d = nalgebra::Vector3::from(a).metric_distance(&position);
            format!("anchor {d:5.1} m away")
        },
    );
    println!(
        "t={t:5.1}s  {:<15} clause {}/{}  {:<18} {}",
        format!("{:?}", status.mode),
        (status.clause_index + 1).min(status.clause_count),
        status.clause_count,
        anchor,
        status.clause.unwrap_or_default()
    );
}

/// `fly0-sim demo --live`.
/// How the live demo's drone is wired: ROS 2 sensors, or the secure link.
#[derive(Debug, Clone, Default)]
pub struct LiveLink {
    /// `--ros2`.
    pub ros2: bool,
    /// `--secure`.
    pub secure: Option<fly0_sim::live::secure::SecureOptions>,
}

pub fn demo_live(
    instruction: Option<String>,
    profile: &str,
    out: &Path,
    timeout_s: f64,
    base_port: Option<u16>,
    link: LiveLink,
) -> Result<()> {
    use fly0_sim::live::{run_live, LiveFlight, LiveOptions, Progress};
    let (sim_exe, bin_dir) = executables()?;
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        anyhow::bail!("--timeout-s must be a positive number of seconds, not {timeout_s}");
    }
    let instruction = instruction.unwrap_or_else(|| DEMO_INSTRUCTION.to_owned());
    let options = LiveOptions {
        flight: LiveFlight::demo(&instruction)?,
        profile: profile.to_owned(),
        out: out.to_owned(),
        timeout: std::time::Duration::from_secs_f64(timeout_s),
        sim_exe,
        bin_dir,
        base_port,
        ros2: link.ros2,
        secure: link.secure,
    };
    println!("Fly0 demo — live: fly0-sim world, fly0-sim mllm ({profile}), fly0-cloud, fly0-edge");
    if options.secure.is_some() {
        println!("as separate processes; zenoh through zenohd over mutual TLS with access control");
        println!(
            "(certificates and router file in {}/pki), MAVLink over UDP, wall clock",
            out.display()
        );
    } else {
        println!("as separate processes, zenoh on loopback, MAVLink over UDP, wall clock");
    }
    println!("instruction: \"{}\"", options.flight.episode.instruction);
    // Ctrl-C sets the flag; the demo then stops its children before exiting.
    let stop = fly0_sim::live::procs::stop_on_signal().context("installing the Ctrl-C handler")?;
    let result = run_live(&options, &stop, |p: &Progress| {
        let clause = p
            .status
            .as_ref()
            .and_then(|s| s.pilot.as_ref())
            .map_or_else(
                || "–".to_owned(),
                |pilot| {
                    format!(
                        "{}/{} {}",
                        (pilot.clause_index + 1).min(pilot.clause_count),
                        pilot.clause_count,
                        pilot.clause.clone().unwrap_or_default()
                    )
                },
            );
        let anchor = p.anchor_distance_m().map_or_else(
            || "no anchor".to_owned(),
            |d| format!("anchor {d:5.1} m away"),
        );
        println!(
            "t={:5.1}s  {:<15} {:<18} clause {clause}",
            p.elapsed_s,
            p.mode(),
            anchor
        );
    })?;
    let m = &result.metrics;
    println!(
        "ended {:?} after {:.1} s of flight ({:.1} s in all, {} status messages)",
        result.final_mode, result.flight_wall_s, result.total_wall_s, result.statuses
    );
    for capture in &result.ros2_outputs {
        println!(
            "ROS 2 output {} ({}): {} messages",
            capture.key, capture.type_name, capture.count
        );
    }
    print_metrics(m);
    println!(
        "semantic queries {}  fallback events {}  false lock {} (anchors in the edge's VIO frame)",
        m.semantic_queries, m.fallback_events, m.false_lock
    );
    if let Some(u) = result.edge_usage {
        println!(
            "fly0-edge: {:.1} % of one core, RSS {:.0} MB mean / {:.0} MB peak (over {:.0} s)",
            u.cpu_percent, u.rss_mean_mb, u.rss_peak_mb, u.sampled_s
        );
    }
    if let Some(l) = result.reply_to_decision {
        println!(
            "fly0-edge: reply arrival → anchor decision P50 {:.3} ms, P95 {:.3} ms, max {:.3} ms ({} replies)",
            l.p50_ms, l.p95_ms, l.max_ms, l.count
        );
    }
    println!("flight log  {}", result.mcap.display());
    print_replay(&result.mcap);
    println!("truth log   {}", result.truth_log.display());
    println!("top-down    {}", result.picture.display());
    Ok(())
}

/// Replays the edge's recording and says whether every anchor decision came
/// out the same (what `fly0-edge replay` checks).
fn print_replay(mcap: &std::path::Path) {
    use fly0_edge::replay::{read_mcap, replay_all};
    let checked = std::fs::read(mcap)
        .map_err(|e| e.to_string())
        .and_then(|bytes| read_mcap(&bytes).map_err(|e| e.to_string()))
        .and_then(|(records, _)| replay_all(&records).map_err(|e| e.to_string()));
    match checked {
        Ok(checks) => println!(
            "            replay: {} of {} anchor decisions reproduced (fly0-edge replay {})",
            checks.iter().filter(|c| c.matches()).count(),
            checks.len(),
            mcap.display()
        ),
        Err(error) => println!("            replay: not possible: {error}"),
    }
}

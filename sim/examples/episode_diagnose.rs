//! Flies chosen episodes of a file in lock-step, as `fly0-sim run` does, and
//! prints what happened in each: why it ended, the mission's transitions with
//! their reasons, the edge's decision on every reply, and where the anchor
//! was against the clause's true endpoint. Not a test: a tool for finding out
//! why episodes fail.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example episode_diagnose -- EPISODES.jsonl [ID ...]
//! ```
//!
//! With no ids, every episode is flown and only the one-line verdicts and
//! the count of each end reason are printed. `SEED=2` flies the chosen ids
//! with the seed `fly0-sim run` gives seed index 2 (default 0).
//! `NETWORK=chaos/scenarios/outage-10s.toml` flies them over that network
//! scenario, as `fly0-sim run --network` does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fly0_edge::time::to_secs;
use fly0_sim::collision::CollisionWorld;
use fly0_sim::episode::Episode;
use fly0_sim::flight::{FlightConfig, FlightLog, LogSample};
use fly0_sim::metrics::EpisodeMetrics;
use fly0_sim::mllm::Profile;
use fly0_sim::runner::{fly_episode, run_all, run_seed, RunOptions};
use fly0_sim::scene::{Scene, SceneObject};
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(file) = args.first() else {
        return Err("usage: episode_diagnose EPISODES.jsonl [ID ...]".into());
    };
    let file = Path::new(file);
    let episodes = fly0_sim::episode::load(file)?;
    let ids = &args[1..];
    let mut flight = FlightConfig::default();
    flight.world.camera.threads = 1;
    if let Ok(path) = std::env::var("NETWORK") {
        let scenario = fly0_chaos::Scenario::load(Path::new(&path))?;
        let timeline = fly0_chaos::timeline::Timeline::new(scenario, fly0_chaos::Protocol::Tcp)?;
        flight.network = Some(std::sync::Arc::new(timeline));
    }
    let options = RunOptions {
        seeds: 1,
        profile: Profile::default_profile(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        flight,
        base_dir: file
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    // Each episode keeps the seed its index gives it in `fly0-sim run`.
    let flown: Vec<(usize, FlightLog, EpisodeMetrics)> = if ids.is_empty() {
        run_all(&episodes, &options, |_, _, _| {})?
            .into_iter()
            .map(|r| (r.episode, r.log, r.metrics))
            .collect()
    } else {
        let seed_index: u32 = std::env::var("SEED").map_or(Ok(0), |s| s.parse())?;
        let mut flown = Vec::new();
        for (index, episode) in episodes.iter().enumerate() {
            if ids.contains(&episode.id) {
                let (log, metrics) =
                    fly_episode(episode, run_seed(index, seed_index), seed_index, &options)?;
                flown.push((index, log, metrics));
            }
        }
        flown
    };
    let mut ends: BTreeMap<String, u32> = BTreeMap::new();
    for (index, log, metrics) in &flown {
        let episode = &episodes[*index];
        let end = verdict(log, metrics);
        *ends.entry(end.clone()).or_default() += 1;
        println!(
            "{} {:?} {end}: NE {:.1} m, {:.1} s, {} queries, last anchor off by {}, last transition {}, outcomes {:?}",
            episode.id,
            episode.instruction_type,
            metrics.navigation_error_m,
            log.duration_s,
            metrics.semantic_queries,
            last_anchor_error(episode, log).map_or("-".to_owned(), |e| format!("{e:.1} m")),
            log.transitions
                .last()
                .map_or("-".to_owned(), |t| format!("{:?}", t.reason)),
            log.outcomes
        );
        if !ids.is_empty() {
            details(episode, log);
            nearest_objects(episode, log, &options.base_dir)?;
        }
    }
    println!("ends: {ends:?}");
    Ok(())
}

/// How far the last anchor held was from its clause's true endpoint.
fn last_anchor_error(episode: &Episode, log: &FlightLog) -> Option<f64> {
    let sample = log.samples.iter().rev().find(|s| s.anchor_m.is_some())?;
    let truth = episode.clauses.get(sample.clause)?.endpoint_m;
    let anchor = sample.anchor_m?;
    Some(
        (0..3)
            .map(|i| (anchor[i] - truth[i]).powi(2))
            .sum::<f64>()
            .sqrt(),
    )
}

/// One word for how the flight ended.
fn verdict(log: &FlightLog, metrics: &EpisodeMetrics) -> String {
    if metrics.success {
        return "success".to_owned();
    }
    match log.end {
        Some(end) => format!("{end:?}"),
        None => "unfinished".to_owned(),
    }
}

fn details(episode: &Episode, log: &FlightLog) {
    println!("  instruction: {}", episode.instruction);
    for (i, clause) in episode.clauses.iter().enumerate() {
        println!(
            "  clause {i}: {:?} {:?} referent {} endpoint {:?}",
            clause.text, clause.relation, clause.referent, clause.endpoint_m
        );
    }
    for t in &log.transitions {
        println!(
            "  {:7.2} s  {:?} -> {:?} (clause {}): {:?}",
            to_secs(t.at),
            t.from,
            t.to,
            t.clause_index,
            t.reason
        );
    }
    for d in &log.decisions {
        let anchor = d
            .anchor_m
            .map(|a| format!("[{:.1}, {:.1}, {:.1}]", a[0], a[1], a[2]))
            .unwrap_or_default();
        println!("  {:7.2} s  reply: {} {anchor}", to_secs(d.t_nanos), d.kind);
    }
    if let Some(tight) = tightest(log) {
        let p = tight.position_m;
        println!(
            "  least clearance {:.2} m at {:.2} s, [{:.1}, {:.1}, {:.1}], mode {:?}",
            tight.clearance_m,
            to_secs(tight.t_nanos),
            p[0],
            p[1],
            p[2],
            tight.mode
        );
    }
    if let Some(last) = log.samples.last() {
        let p = last.position_m;
        println!(
            "  end at [{:.1}, {:.1}, {:.1}], mode {:?}, clause {}, anchor (true frame) {:?}",
            p[0], p[1], p[2], last.mode, last.clause, last.anchor_m
        );
    }
}

/// The sample of least true clearance.
fn tightest(log: &FlightLog) -> Option<&LogSample> {
    log.samples
        .iter()
        .min_by(|a, b| a.clearance_m.total_cmp(&b.clearance_m))
}

/// The three objects nearest the vehicle at its least clearance, so that a
/// collision names what was hit (and whether it was moving).
fn nearest_objects(
    episode: &Episode,
    log: &FlightLog,
    base_dir: &Path,
) -> Result<(), Box<dyn std::error::Error>> {
    let Some(tight) = tightest(log) else {
        return Ok(());
    };
    let scene = episode.scene.load(base_dir)?;
    // Each object alone in an otherwise empty copy of the scene.
    let empty = Scene {
        objects: Vec::new(),
        ..scene.clone()
    };
    let at = Vector3::from(tight.position_m);
    let t_s = to_secs(tight.t_nanos);
    let mut near: Vec<(f64, usize)> = scene
        .objects
        .iter()
        .enumerate()
        .filter(|(_, o)| !o.class.is_ground_cover())
        .map(|(i, o)| {
            let alone = Scene {
                objects: vec![o.clone()],
                ..empty.clone()
            };
            (CollisionWorld::new(&alone).distance_to_obstacle(at, t_s), i)
        })
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(&(_, i)) = near.first() {
        approach(log, &scene.objects[i], t_s);
    }
    for &(d, i) in near.iter().take(3) {
        let o = &scene.objects[i];
        let (pose, _) = o.pose_at(t_s);
        println!(
            "  near object {i} {} {:.2} m from the body centre, at [{:.1}, {:.1}, {:.1}], size {:?}{}",
            o.class.name(),
            d,
            pose.x,
            pose.y,
            pose.z,
            o.size_m,
            if o.is_dynamic() { ", moving" } else { "" }
        );
    }
    Ok(())
}

/// The last three seconds before `until_s`: the vehicle against `object`.
fn approach(log: &FlightLog, object: &SceneObject, until_s: f64) {
    let mut last_printed = f64::NEG_INFINITY;
    for s in &log.samples {
        let t = to_secs(s.t_nanos);
        if t < until_s - 3.0 || t > until_s || t - last_printed < 0.2 {
            continue;
        }
        last_printed = t;
        let (o, _) = object.pose_at(t);
        let p = s.position_m;
        println!(
            "  {t:6.2} s vehicle [{:.2}, {:.2}, {:.2}] {:?}, object [{:.2}, {:.2}], horizontal gap {:.2} m, clearance {:.2} m",
            p[0],
            p[1],
            p[2],
            s.mode,
            o.x,
            o.y,
            (p[0] - o.x).hypot(p[1] - o.y),
            s.clearance_m
        );
    }
}

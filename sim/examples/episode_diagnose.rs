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
//! the count of each end reason are printed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fly0_edge::time::to_secs;
use fly0_sim::episode::Episode;
use fly0_sim::flight::{FlightConfig, FlightLog};
use fly0_sim::metrics::EpisodeMetrics;
use fly0_sim::mllm::Profile;
use fly0_sim::runner::{fly_episode, run_seed, RunOptions};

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
    let options = RunOptions {
        seeds: 1,
        profile: Profile::default_profile(),
        threads: 1,
        flight,
        base_dir: file
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    let mut ends: BTreeMap<String, u32> = BTreeMap::new();
    for (index, episode) in episodes.iter().enumerate() {
        if !ids.is_empty() && !ids.contains(&episode.id) {
            continue;
        }
        let (log, metrics) = fly_episode(episode, run_seed(index, 0), 0, &options)?;
        let end = verdict(&log, &metrics);
        *ends.entry(end.clone()).or_default() += 1;
        println!(
            "{} {:?} {end}: NE {:.1} m, {:.1} s, {} queries, outcomes {:?}",
            episode.id,
            episode.instruction_type,
            metrics.navigation_error_m,
            log.duration_s,
            metrics.semantic_queries,
            log.outcomes
        );
        if !ids.is_empty() {
            details(episode, &log);
        }
    }
    println!("ends: {ends:?}");
    Ok(())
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
    if let Some(last) = log.samples.last() {
        let p = last.position_m;
        println!(
            "  end at [{:.1}, {:.1}, {:.1}], mode {:?}, clause {}, anchor (true frame) {:?}",
            p[0], p[1], p[2], last.mode, last.clause, last.anchor_m
        );
    }
}

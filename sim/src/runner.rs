//! The lock-step episode runner (`fly0-sim run`): every episode × seed
//! flown as a [`Flight`] in virtual time, in parallel over the cores, and
//! scored from ground truth.
//!
//! Determinism: a run's seed is a function of the episode's index and the
//! seed number only, every flight is deterministic for its seed, and the
//! results are sorted back into (episode, seed) order whatever thread
//! finished first — so the same file and seeds give identical metrics.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use nalgebra::Vector3;
use thiserror::Error;

use crate::episode::Episode;
use crate::flight::{EndReason, Flight, FlightConfig, FlightError, FlightLog, FlightSpec};
use crate::metrics::{evaluate, AnchorSample, EpisodeMetrics, FlightRecord, TruthSample};
use crate::mllm::{Profile, SimMllm};
use crate::rng::hash3;
use fly0_edge::mission::{Mode, TransitionReason};

/// Why a run could not be done.
#[derive(Debug, Error)]
pub enum RunError {
    /// An episode's scene could not be loaded.
    #[error("episode {id}: {message}")]
    Scene {
        /// The episode.
        id: String,
        /// What went wrong.
        message: String,
    },
    /// A flight could not start.
    #[error("episode {id}: {source}")]
    Flight {
        /// The episode.
        id: String,
        /// The cause.
        source: FlightError,
    },
    /// The flight could not be scored.
    #[error("episode {id}: {message}")]
    Metrics {
        /// The episode.
        id: String,
        /// What went wrong.
        message: String,
    },
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Seeds per episode.
    pub seeds: u32,
    /// The simulated model's profile.
    pub profile: Profile,
    /// Worker threads.
    pub threads: usize,
    /// The system around each flight.
    pub flight: FlightConfig,
    /// Where relative scene files are found (the episode file's folder).
    pub base_dir: PathBuf,
}

/// One flown episode.
#[derive(Debug, Clone)]
pub struct EpisodeRun {
    /// Index of the episode in the file.
    pub episode: usize,
    /// Seed number (0-based).
    pub seed_index: u32,
    /// The scored metrics.
    pub metrics: EpisodeMetrics,
    /// The flight.
    pub log: FlightLog,
}

/// Salt of the run seeds.
const RUN_SEED_SALT: u64 = 0xF10E_5EED;

/// The noise and model seed of one run.
pub fn run_seed(episode: usize, seed_index: u32) -> u64 {
    hash3(RUN_SEED_SALT, episode as u64, u64::from(seed_index), 0)
}

/// Flies one episode with noise and model seed `seed`; the metrics carry
/// `seed_index` so that the summary aggregates per seed across episodes.
pub fn fly_episode(
    episode: &Episode,
    seed: u64,
    seed_index: u32,
    options: &RunOptions,
) -> Result<(FlightLog, EpisodeMetrics), RunError> {
    let scene = episode
        .scene
        .load(&options.base_dir)
        .map_err(|e| RunError::Scene {
            id: episode.id.clone(),
            message: e.to_string(),
        })?;
    let spec = FlightSpec {
        scene,
        start_position_m: Vector3::from(episode.start.position_m),
        start_yaw_rad: episode.start.yaw_deg.to_radians(),
        instruction: episode.instruction.clone(),
        time_budget_s: episode.time_budget_s,
        seed,
    };
    let mllm = SimMllm::new(options.profile, seed);
    let flight =
        Flight::new(spec, options.flight.clone(), mllm).map_err(|source| RunError::Flight {
            id: episode.id.clone(),
            source,
        })?;
    let log = flight.run(|_| {});
    let record = record_of(episode, u64::from(seed_index), &log);
    let metrics = evaluate(episode, &record).map_err(|e| RunError::Metrics {
        id: episode.id.clone(),
        message: e.to_string(),
    })?;
    Ok((log, metrics))
}

/// Runs every episode × seed on `options.threads` workers; `progress` is
/// called on the caller's thread after each run with (done, total).
pub fn run_all(
    episodes: &[Episode],
    options: &RunOptions,
    mut progress: impl FnMut(usize, usize, &EpisodeRun),
) -> Result<Vec<EpisodeRun>, RunError> {
    let jobs: Vec<(usize, u32)> = (0..episodes.len())
        .flat_map(|e| (0..options.seeds).map(move |s| (e, s)))
        .collect();
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel();
    let mut runs = Vec::with_capacity(jobs.len());
    let mut first_error = None;
    std::thread::scope(|scope| {
        for _ in 0..options.threads.max(1) {
            let tx = tx.clone();
            let (jobs, next) = (&jobs, &next);
            scope.spawn(move || {
                while let Some(&(e, s)) = jobs.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let result = fly_episode(&episodes[e], run_seed(e, s), s, options).map(
                        |(log, metrics)| EpisodeRun {
                            episode: e,
                            seed_index: s,
                            metrics,
                            log,
                        },
                    );
                    if tx.send(result).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for result in rx {
            match result {
                Ok(run) => {
                    runs.push(run);
                    if let Some(run) = runs.last() {
                        progress(runs.len(), jobs.len(), run);
                    }
                }
                Err(error) => {
                    tracing::error!(%error, "run failed");
                    first_error.get_or_insert(error);
                }
            }
        }
    });
    if let Some(error) = first_error {
        return Err(error);
    }
    runs.sort_by_key(|r| (r.episode, r.seed_index));
    Ok(runs)
}

/// Writes `metrics.jsonl` and `summary.md` into `dir`.
pub fn write_outputs(runs: &[EpisodeRun], dir: &Path) -> std::io::Result<(PathBuf, PathBuf)> {
    let metrics: Vec<EpisodeMetrics> = runs.iter().map(|r| r.metrics.clone()).collect();
    write_metrics(&metrics, dir)
}

/// `metrics.jsonl` and `summary.md` in `dir` (created), for any runner.
pub fn write_metrics(
    metrics: &[EpisodeMetrics],
    dir: &Path,
) -> std::io::Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir)?;
    let jsonl =
        crate::metrics::to_jsonl(metrics).map_err(|e| std::io::Error::other(e.to_string()))?;
    let summary = crate::metrics::to_markdown(&crate::metrics::summarize(metrics));
    let (m, s) = (dir.join("metrics.jsonl"), dir.join("summary.md"));
    std::fs::write(&m, jsonl)?;
    std::fs::write(&s, summary)?;
    Ok((m, s))
}

/// Ground truth of a flight log in the metrics' input format.
pub fn record_of(episode: &Episode, seed: u64, log: &FlightLog) -> FlightRecord {
    let samples = log
        .samples
        .iter()
        .map(|s| TruthSample {
            t_nanos: s.t_nanos,
            position_m: s.position_m,
            clearance_m: if s.clearance_m.is_finite() {
                s.clearance_m
            } else {
                1e6
            },
        })
        .collect();
    // Once the last clause is done the index runs past the clauses: no
    // clause is active and no anchor is tracked.
    let anchors = log
        .samples
        .iter()
        .filter(|s| s.clause < episode.clauses.len())
        .map(|s| AnchorSample {
            t_nanos: s.t_nanos,
            clause: s.clause,
            anchor_m: s.anchor_m,
        })
        .collect();
    let end_t_nanos = log.samples.last().map_or(0, |s| s.t_nanos);
    let changes: Vec<(i64, Mode)> = log.transitions.iter().map(|t| (t.at, t.to)).collect();
    let (hover_s, _) = crate::metrics::mode_time(&changes, end_t_nanos, Mode::Hovering);
    let (_, return_home_count) =
        crate::metrics::mode_time(&changes, end_t_nanos, Mode::ReturningHome);
    FlightRecord {
        episode_id: episode.id.clone(),
        seed,
        samples,
        collided: log.end == Some(EndReason::Collision),
        safety_abort: log.end == Some(EndReason::Mission(Mode::Aborted)),
        timed_out: log.end == Some(EndReason::TimeBudget),
        anchors,
        goal_age_s: log.samples.iter().filter_map(|s| s.anchor_age_s).collect(),
        fallback_events: log
            .transitions
            .iter()
            .filter(|t| is_fallback(&t.reason))
            .count() as u32,
        semantic_queries: log.counters.queries as u32,
        queries_given_up: log.counters.deadline_misses as u32,
        replies_discarded: log.counters.replies_discarded as u32,
        queries_lost: log.network.map(|n| n.queries_lost),
        replies_lost: log.network.map(|n| n.replies_lost),
        replans: log.replans as u32,
        hover_s: Some(hover_s),
        return_home_count: Some(return_home_count),
        end_t_nanos,
    }
}

/// A transition into hold, hover or the failsafe because the semantic side
/// failed — not the first hover after take-off, which has no anchor yet.
fn is_fallback(reason: &TransitionReason) -> bool {
    matches!(
        reason,
        TransitionReason::UpdateMissed { .. }
            | TransitionReason::AnchorStale { age_s: Some(_) }
            | TransitionReason::ServiceLost { .. }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{demo_episode, demo_scene};

    /// The demo episode with its scene written beside it, as an episode
    /// file would reference it.
    fn demo_file(dir: &Path) -> Episode {
        let scene = demo_scene().unwrap();
        crate::scene::file::save(&scene, &dir.join("demo.toml")).unwrap();
        demo_episode(&scene).unwrap()
    }

    #[test]
    fn the_same_episodes_and_seeds_give_the_same_metrics_on_any_thread_count() {
        let dir = std::env::temp_dir().join(format!("fly0-runner-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut second = demo_file(&dir);
        let first = second.clone();
        second.id = "demo-front-only".into();
        second.instruction = "fly to the front of the red car".into();
        second.clauses.truncate(1);
        second.relations.truncate(1);
        let episodes = vec![first, second];
        let options = |threads| RunOptions {
            seeds: 2,
            profile: Profile::default_profile(),
            threads,
            flight: FlightConfig::default(),
            base_dir: dir.clone(),
        };
        let a = run_all(&episodes, &options(2), |_, _, _| {}).unwrap();
        let b = run_all(&episodes, &options(1), |_, _, _| {}).unwrap();
        let key = |runs: &[EpisodeRun]| {
            runs.iter()
                .map(|r| {
                    (
                        r.episode,
                        r.seed_index,
                        serde_json::to_string(&r.metrics).unwrap(),
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(key(&a), key(&b));
        assert_eq!(a.len(), 4);
        assert_ne!(a[0].metrics.seed, a[1].metrics.seed, "seeds differ per run");
        let (m, s) = write_outputs(&a, &dir).unwrap();
        let back = crate::metrics::parse_jsonl(&std::fs::read_to_string(m).unwrap()).unwrap();
        assert_eq!(back.len(), 4);
        assert!(std::fs::read_to_string(s).unwrap().contains("| all |"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_missing_scene_is_an_error_naming_the_episode() {
        let dir = std::env::temp_dir().join("fly0-runner-missing");
        let scene = demo_scene().unwrap();
        let episode = demo_episode(&scene).unwrap();
        let options = RunOptions {
            seeds: 1,
            profile: Profile::default_profile(),
            threads: 1,
            flight: FlightConfig::default(),
            base_dir: dir,
        };
        let error = run_all(&[episode], &options, |_, _, _| {}).unwrap_err();
        assert!(
            matches!(&error, RunError::Scene { id, .. } if id == "demo"),
            "{error}"
        );
    }
}

//! What a lock-step flight records: ground truth beside what the edge
//! believed and did, enough for every episode metric and for checking that
//! two runs of the same seed decided the same.

use fly0_edge::geometry::Componentwise;
use std::collections::BTreeMap;

use fly0_edge::mission::{Mode, Transition};
use fly0_edge::pilot::{Pilot, PilotCounters, ReplyHandling, Tick};
use fly0_edge::time::{to_secs, Nanos};

use super::network::NetworkCounters;
use super::FlightSpec;
use crate::world::World;

/// Why a flight stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// The mission reached a terminal mode (complete, landed, aborted).
    Mission(Mode),
    /// The vehicle body touched an obstacle.
    Collision,
    /// The episode's time budget ran out.
    TimeBudget,
}

/// One sample of the flight (ground truth and the edge's view).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogSample {
    /// Virtual time (ns).
    pub t_nanos: Nanos,
    /// True position (ENU, m).
    pub position_m: [f64; 3],
    /// True body clearance to the nearest obstacle (m).
    pub clearance_m: f64,
    /// Mission mode.
    pub mode: Mode,
    /// Active clause index.
    pub clause: usize,
    /// The active anchor, brought back into the true world frame.
    pub anchor_m: Option<[f64; 3]>,
    /// Its age (s).
    pub anchor_age_s: Option<f64>,
}

/// A semantic update as the edge decided it (for determinism checks and
/// the outcome breakdown).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Decision {
    /// When the reply arrived (ns).
    pub t_nanos: Nanos,
    /// `accepted`, `fused`, a rejection reason, or `discarded`.
    pub kind: String,
    /// The anchor after it (edge frame, m).
    pub anchor_m: Option<[f64; 3]>,
}

/// The record of one flight.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FlightLog {
    /// The instruction flown.
    pub instruction: String,
    /// Samples at the configured period.
    pub samples: Vec<LogSample>,
    /// Mission transitions with their reasons.
    pub transitions: Vec<Transition>,
    /// Semantic updates in order.
    pub decisions: Vec<Decision>,
    /// Cloud-side time of each query (modelled model latency, s).
    pub cloud_latency_s: Vec<f64>,
    /// How often each outcome kind occurred.
    pub outcomes: BTreeMap<String, u32>,
    /// Why the flight stopped.
    pub end: Option<EndReason>,
    /// Virtual time at the end (s).
    pub duration_s: f64,
    /// Smallest true clearance while airborne (m).
    pub min_clearance_m: f64,
    /// True path length (m).
    pub path_length_m: f64,
    /// Planner replans.
    pub replans: u64,
    /// The edge's counters at the end.
    pub counters: PilotCounters,
    /// The network path's counters, with a network scenario.
    pub network: Option<NetworkCounters>,
}

impl FlightLog {
    pub(super) fn new(spec: &FlightSpec) -> Self {
        FlightLog {
            instruction: spec.instruction.clone(),
            samples: Vec::new(),
            transitions: Vec::new(),
            decisions: Vec::new(),
            cloud_latency_s: Vec::new(),
            outcomes: BTreeMap::new(),
            end: None,
            duration_s: 0.0,
            min_clearance_m: f64::INFINITY,
            path_length_m: 0.0,
            replans: 0,
            counters: PilotCounters::default(),
            network: None,
        }
    }

    pub(super) fn on_tick(&mut self, _now: Nanos, tick: &Tick, _pilot: &Pilot) {
        if let Some(transition) = tick.mission.and_then(|m| m.transition) {
            self.transitions.push(transition);
        }
    }

    pub(super) fn on_query(&mut self, _now: Nanos, cloud_nanos: Nanos) {
        self.cloud_latency_s.push(to_secs(cloud_nanos));
    }

    pub(super) fn on_reply(&mut self, now: Nanos, handling: ReplyHandling) {
        let (kind, anchor_m) = match &handling {
            ReplyHandling::Applied(report) => (
                report.outcome.kind().to_owned(),
                report.anchor.map(|a| a.position.to_array()),
            ),
            ReplyHandling::Discarded(_) => ("discarded".to_owned(), None),
        };
        *self.outcomes.entry(kind.clone()).or_default() += 1;
        self.decisions.push(Decision {
            t_nanos: now,
            kind,
            anchor_m,
        });
    }

    pub(super) fn sample(&mut self, world: &World, pilot: &Pilot, anchor_m: Option<[f64; 3]>) {
        let now = world.now();
        let status = pilot.status(now);
        self.samples.push(LogSample {
            t_nanos: now,
            position_m: world.vehicle().position.to_array(),
            clearance_m: world.clearance().obstacle_m,
            mode: status.mode,
            clause: status.clause_index,
            anchor_m,
            anchor_age_s: status.anchor_age_s,
        });
    }

    pub(super) fn finish(&mut self, reason: EndReason, world: &World, pilot: &Pilot) {
        let metrics = world.metrics();
        self.end = Some(reason);
        self.duration_s = to_secs(world.now());
        self.min_clearance_m = metrics.min_clearance_m;
        self.path_length_m = metrics.path_length_m;
        self.replans = pilot.planner().counters().replans;
        self.counters = pilot.counters();
    }
}

//! What the edge publishes on `fly0/uav/{uav}/status` (JSON, ≥ 5 Hz)
//! and the counters behind it.
//!
//! ```json
//! {"uav": "uav-1", "stamp_nanos": 81234567, "mission_id": 1,
//!  "pilot": {"mode": "Tracking", "clause": "fly to the front of the red car",
//!            "anchor_m": [4.1, 9.8, 2.5], "anchor_age_s": 0.8,
//!            "last_outcome": "fused", "last_detail": "fused", …},
//!  "vehicle": {"position_m": [..], "velocity_m_s": [..], "yaw_rad": 1.57,
//!              "armed": true, "mode": "Offboard"},
//!  "link": "up", "counters": {"camera_malformed": 0, …}}
//! ```
//!
//! `pilot` is the pilot's own [`PilotStatus`] (null before the first
//! mission); `vehicle` is null before PX4's first complete telemetry.

use crate::geometry::Componentwise;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::pilot::PilotStatus;
use crate::px4::{LinkStatus, VehicleState};
use crate::time::Nanos;

macro_rules! counters {
    ($($(#[$doc:meta])* $name:ident,)*) => {
        /// Counters shared by the flight loop and the shell that feeds it (decode failures, backlog drops).
        #[derive(Debug, Default)]
        pub struct LoopCounters {
            $($(#[$doc])* pub $name: AtomicU64,)*
        }

        /// A copy of [`LoopCounters`] at one instant.
        #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
        pub struct CounterSnapshot {
            $($(#[$doc])* pub $name: u64,)*
        }

        impl LoopCounters {
            /// Reads every counter.
            pub fn snapshot(&self) -> CounterSnapshot {
                CounterSnapshot { $($name: self.$name.load(Ordering::Relaxed),)* }
            }
        }
    };
}

counters! {
    /// Camera messages decoded.
    camera_received,
    /// Camera messages that did not decode.
    camera_malformed,
    /// LiDAR messages decoded.
    lidar_received,
    /// LiDAR messages that did not decode.
    lidar_malformed,
    /// VIO pose messages decoded.
    vio_received,
    /// VIO pose messages that did not decode.
    vio_malformed,
    /// Sensor messages dropped because the loop had too many waiting.
    sensor_backlog_dropped,
    /// Decoded camera frames or scans refused: no pose, bad size.
    sensor_refused,
    /// ROS 2 colour or depth images overtaken before their partner came
    /// (they never became a frame).
    ros2_images_unpaired,
    /// ROS 2 output messages zenoh refused to publish.
    ros2_output_failed,
    /// Grounding queries handed to zenoh.
    queries_sent,
    /// Grounding queries zenoh refused to send.
    query_send_failed,
    /// Grounding replies decoded and handed to the pilot.
    replies_received,
    /// Grounding replies whose payload did not decode.
    reply_malformed,
    /// Error replies (zenoh's `Timeout` included).
    reply_errors,
    /// Missions started.
    missions_started,
    /// Mission requests refused.
    missions_refused,
    /// systemd notifications (`READY=1`, `WATCHDOG=1`) that could not be sent.
    systemd_notify_failed,
    /// Liveliness tokens of replicas not in `[cloud] replicas`, ignored.
    replica_tokens_refused,
    /// Replies that came back on another key than the one asked (a
    /// queryable answering for a wider key), discarded.
    replies_refused,
    /// Status publications that failed.
    status_failed,
    /// MAVLink frames the transport had nobody to send to yet (`udpin`
    /// before PX4's first datagram).
    mavlink_no_peer,
    /// MAVLink frames the transport failed to send.
    mavlink_send_failed,
    /// Transport receive failures (ICMP port unreachable, a serial device
    /// unplugged).
    mavlink_recv_failed,
    /// Loop periods missed because a tick ran late.
    tick_overruns,
    /// Records the recorder could not write (after its first failure it is
    /// closed).
    recorder_failed,
}

/// Adds one; returns the count before (0: the first occurrence, worth a
/// warning; later ones go to debug so a flood of bad input cannot flood the
/// log).
pub fn bump(counter: &AtomicU64) -> u64 {
    counter.fetch_add(1, Ordering::Relaxed)
}

/// The last [`LatencyWindow::CAPACITY`] durations of one step, for the
/// status: how long a reply waits from its arrival until the pilot has
/// decided on it.
#[derive(Debug, Clone, Default)]
pub struct LatencyWindow {
    nanos: std::collections::VecDeque<Nanos>,
    count: u64,
}

impl LatencyWindow {
    /// Samples kept.
    pub const CAPACITY: usize = 512;

    /// Adds one duration (negative ones, from a clock step, count as 0).
    pub fn push(&mut self, nanos: Nanos) {
        if self.nanos.len() == Self::CAPACITY {
            self.nanos.pop_front();
        }
        self.nanos.push_back(nanos.max(0));
        self.count += 1;
    }

    /// Count, median, P95 and maximum over the window; `None` while empty.
    pub fn summary(&self) -> Option<LatencySummary> {
        let mut sorted: Vec<Nanos> = self.nanos.iter().copied().collect();
        sorted.sort_unstable();
        let at = |q: f64| {
            let i = ((sorted.len() - 1) as f64 * q).round() as usize;
            sorted[i] as f64 / 1e6
        };
        let max = *sorted.last()?;
        Some(LatencySummary {
            count: self.count,
            p50_ms: at(0.5),
            p95_ms: at(0.95),
            max_ms: max as f64 / 1e6,
        })
    }
}

/// A [`LatencyWindow`] in milliseconds (nearest-rank quantiles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Samples since the start (the quantiles cover the last 512).
    pub count: u64,
    /// Median.
    pub p50_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

/// The vehicle as PX4 reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleSummary {
    /// World ENU (m).
    pub position_m: [f64; 3],
    /// World ENU (m/s).
    pub velocity_m_s: [f64; 3],
    /// ENU yaw (rad).
    pub yaw_rad: f64,
    /// Motors armed.
    pub armed: bool,
    /// PX4 flight mode.
    pub mode: String,
}

impl From<&VehicleState> for VehicleSummary {
    fn from(v: &VehicleState) -> Self {
        VehicleSummary {
            position_m: v.position_enu.to_array(),
            velocity_m_s: v.velocity_enu.to_array(),
            yaw_rad: v.world_from_body.yaw_rad(),
            armed: v.armed,
            mode: format!("{:?}", v.mode),
        }
    }
}

/// One status publication.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServiceStatus {
    /// The UAV id.
    pub uav: String,
    /// Edge clock (ns).
    pub stamp_nanos: Nanos,
    /// The mission being flown (or last flown).
    pub mission_id: Option<u64>,
    /// The pilot's status.
    pub pilot: Option<PilotStatus>,
    /// PX4's telemetry.
    pub vehicle: Option<VehicleSummary>,
    /// `waiting`, `up` or `lost`.
    pub link: String,
    /// Service counters.
    pub counters: CounterSnapshot,
    /// From a reply's arrival in zenoh's callback to the pilot's decision
    /// on it (anchor updated, or the update rejected): the wait in the
    /// loop's inbox plus lifting, projection and anchor memory.
    pub reply_to_decision: Option<LatencySummary>,
    /// The last mission request this edge refused, and why.
    #[serde(default)]
    pub last_mission_refusal: Option<RefusalStatus>,
}

/// A refused mission request, as the status reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RefusalStatus {
    /// Edge clock (ns) of the refusal.
    pub stamp_nanos: Nanos,
    /// The stable token (`busy`, `too_long`, `instruction`, …), as in the
    /// error reply.
    pub error: String,
    /// The sentence.
    pub detail: String,
}

/// The wire word of a link status.
pub fn link_word(status: LinkStatus) -> &'static str {
    match status {
        LinkStatus::Waiting => "waiting",
        LinkStatus::Up => "up",
        LinkStatus::Lost => "lost",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_snapshot_and_bump_report_the_first_occurrence() {
        let c = LoopCounters::default();
        assert_eq!(bump(&c.camera_malformed), 0);
        assert_eq!(bump(&c.camera_malformed), 1);
        bump(&c.tick_overruns);
        let s = c.snapshot();
        assert_eq!(s.camera_malformed, 2);
        assert_eq!(s.tick_overruns, 1);
        assert_eq!(s.lidar_malformed, 0);
    }

    #[test]
    fn the_latency_window_keeps_the_last_samples_and_ranks_them() {
        let mut w = LatencyWindow::default();
        assert_eq!(w.summary(), None);
        for ms in 1..=100 {
            w.push(ms * 1_000_000);
        }
        let s = w.summary().unwrap();
        assert_eq!(
            (s.count, s.p50_ms, s.p95_ms, s.max_ms),
            (100, 51.0, 95.0, 100.0)
        );
        for _ in 0..LatencyWindow::CAPACITY {
            w.push(-5);
        }
        let s = w.summary().unwrap();
        assert_eq!(s.count, 100 + LatencyWindow::CAPACITY as u64);
        assert_eq!(
            (s.p95_ms, s.max_ms),
            (0.0, 0.0),
            "old samples left, negatives clamp"
        );
    }

    #[test]
    fn status_serialises_with_null_parts() {
        let status = ServiceStatus {
            uav: "uav-1".into(),
            stamp_nanos: 5,
            mission_id: None,
            pilot: None,
            vehicle: None,
            link: link_word(LinkStatus::Waiting).into(),
            counters: CounterSnapshot::default(),
            reply_to_decision: None,
            last_mission_refusal: None,
        };
        let v = serde_json::to_value(&status).unwrap();
        assert_eq!(v["pilot"], serde_json::Value::Null);
        assert_eq!(v["link"], "waiting");
        assert_eq!(v["counters"]["camera_malformed"], 0);
        let back: ServiceStatus = serde_json::from_value(v).unwrap();
        assert_eq!(back, status);
    }
}

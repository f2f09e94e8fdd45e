//! The pilot's configuration: the interface core's (paper constants), the
//! planner's, the sensor mounts and the query timing.

use crate::camera::forward_camera_mount;
use crate::config::CoreConfig;
use crate::geometry::Pose;
use crate::planner::PlannerConfig;
use fly0_proto::config_error::{at_least, in_range, positive_finite, Interval};
use fly0_proto::ConfigError;
use nalgebra::Vector3;

/// Everything the flight loop is parameterised by.
#[derive(Debug, Clone, PartialEq)]
pub struct PilotConfig {
    /// Lifting, goals, anchor memory, map, schedule and mission.
    pub core: CoreConfig,
    /// The receding-horizon planner.
    pub planner: PlannerConfig,
    /// Camera-to-body extrinsic `T_IC`.
    pub body_from_camera: Pose,
    /// LiDAR-to-body extrinsic.
    pub body_from_lidar: Pose,
    /// Time the cloud may spend on one query, from its receipt (ms). Not in
    /// the paper: 1.8 s fits one query per 2 s nominal period.
    pub query_budget_ms: u32,
    /// How much longer than the budget the edge waits for the reply, for
    /// the link both ways (ms). Past it the query counts as missed.
    pub link_allowance_ms: u32,
    /// The newest frame older than this is not sent (s): grounding a stale
    /// view would lift it with a pose the UAV has long left.
    pub max_capture_age_s: f64,
    /// JPEG quality of the grounding image (1–100).
    pub jpeg_quality: u8,
}

impl Default for PilotConfig {
    fn default() -> Self {
        PilotConfig {
            core: CoreConfig::default(),
            planner: PlannerConfig::default(),
            // The rotation is a fixed proper rotation, so the mount always builds.
            body_from_camera: forward_camera_mount(Vector3::new(0.1, 0.0, 0.05))
                .unwrap_or(Pose::IDENTITY),
            body_from_lidar: Pose::IDENTITY,
            query_budget_ms: 1800,
            link_allowance_ms: 300,
            max_capture_age_s: 0.5,
            jpeg_quality: 90,
        }
    }
}

impl PilotConfig {
    /// Checks the pilot's own fields, named as in the service's `[pilot]`
    /// section (the parts check themselves when built).
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least("pilot.query_budget_ms", self.query_budget_ms, 1)?;
        positive_finite("pilot.max_capture_age_s", self.max_capture_age_s)?;
        in_range(
            "pilot.jpeg_quality",
            f64::from(self.jpeg_quality),
            Interval::closed(1.0, 100.0),
        )
    }
}

//! The pilot's configuration: the interface core's (paper constants), the
//! planner's, the sensor mounts and the query timing.

use crate::camera::forward_camera_mount;
use crate::config::{CoreConfig, CoreConfigError};
use crate::geometry::Pose;
use crate::planner::{PlannerConfig, PlannerConfigError};
use nalgebra::Vector3;
use thiserror::Error;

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

/// A pilot configuration that cannot work.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PilotConfigError {
    /// The interface-core part.
    #[error(transparent)]
    Core(#[from] CoreConfigError),
    /// The planner part.
    #[error(transparent)]
    Planner(#[from] PlannerConfigError),
    /// A pilot field out of range.
    #[error("pilot.{field} = {value} is invalid: {rule}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        rule: &'static str,
    },
}

impl PilotConfig {
    /// Checks the pilot's own fields (the parts check themselves when built).
    pub fn validate(&self) -> Result<(), PilotConfigError> {
        let invalid = |field, value: f64, rule| PilotConfigError::Invalid { field, value, rule };
        if self.query_budget_ms == 0 {
            return Err(invalid("query_budget_ms", 0.0, "must be > 0"));
        }
        if !(self.max_capture_age_s.is_finite() && self.max_capture_age_s > 0.0) {
            return Err(invalid(
                "max_capture_age_s",
                self.max_capture_age_s,
                "must be finite and > 0",
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(invalid(
                "jpeg_quality",
                f64::from(self.jpeg_quality),
                "must be within 1..=100",
            ));
        }
        Ok(())
    }
}

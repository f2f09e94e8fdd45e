//! The one typed configuration of the edge core. Every default is the
//! paper's value (appendix tables *Fixed constants* and *Relation offsets*,
//! and the *Communication Fallback and Safety Policy*); a TOML file overrides
//! any subset, and unknown keys are an error so a typo cannot silently fall
//! back to a default.
//!
//! ```toml
//! [lift]
//! min_valid_ratio = 0.35
//!
//! [mission]
//! failsafe = "land"
//! ```

use thiserror::Error;

use crate::anchor::AnchorConfig;
use crate::goal::GoalConfig;
use crate::lift::LiftConfig;
use crate::mission::{MissionConfig, MissionConfigError};
use crate::occupancy::{ConfigError as OccupancyConfigError, OccupancyConfig};
use crate::schedule::{ScheduleConfig, ScheduleConfigError};

/// Every constant of the edge core.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoreConfig {
    /// ROI depth lifting and its gates.
    pub lift: LiftConfig,
    /// Relation offsets, altitude band and free-space projection.
    pub goal: GoalConfig,
    /// Anchor memory: fusion, jump check, repeated objects.
    pub anchor: AnchorConfig,
    /// The LiDAR ring-buffer occupancy map.
    pub occupancy: OccupancyConfig,
    /// Semantic update rates.
    pub schedule: ScheduleConfig,
    /// Mission state machine, fallback timeline and clause advance.
    pub mission: MissionConfig,
}

/// Why a configuration is unusable.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreConfigError {
    /// The TOML does not parse or names an unknown key.
    #[error("config file: {0}")]
    Toml(String),
    /// A value outside its meaningful range.
    #[error("config value {field} = {value} is invalid: {rule}")]
    Invalid {
        /// Dotted field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// The occupancy section is invalid.
    #[error("occupancy: {0}")]
    Occupancy(#[from] OccupancyConfigError),
    /// The schedule section is invalid.
    #[error("schedule: {0}")]
    Schedule(#[from] ScheduleConfigError),
    /// The mission section is invalid.
    #[error("mission: {0}")]
    Mission(#[from] MissionConfigError),
}

impl CoreConfig {
    /// Parses a TOML document over the defaults and validates the result.
    pub fn from_toml(text: &str) -> Result<Self, CoreConfigError> {
        let config: CoreConfig =
            toml::from_str(text).map_err(|e| CoreConfigError::Toml(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), CoreConfigError> {
        let lift = &self.lift;
        let goal = &self.goal;
        let anchor = &self.anchor;
        positive("lift.patch_fraction", lift.patch_fraction)?;
        positive("lift.patch_min_px", lift.patch_min_px)?;
        ordered("lift.patch_max_px", lift.patch_min_px, lift.patch_max_px)?;
        positive("lift.depth_min_m", lift.depth_min_m)?;
        ordered("lift.depth_max_m", lift.depth_min_m, lift.depth_max_m)?;
        unit("lift.min_valid_ratio", lift.min_valid_ratio)?;
        positive("lift.max_depth_variance_m2", lift.max_depth_variance_m2)?;
        if !(0.0..0.5).contains(&lift.trim_fraction) {
            return Err(invalid(
                "lift.trim_fraction",
                lift.trim_fraction,
                "must be in [0, 0.5)",
            ));
        }
        positive("lift.tau_sigma_m", lift.tau_sigma_m)?;
        unit("lift.min_confidence", lift.min_confidence)?;
        unit("lift.min_weight", lift.min_weight)?;
        for (field, value) in [
            ("goal.front_m", goal.front_m),
            ("goal.behind_m", goal.behind_m),
            ("goal.side_m", goal.side_m),
            ("goal.above_m", goal.above_m),
            ("goal.below_m", goal.below_m),
            ("goal.near_m", goal.near_m),
            ("goal.around_radius_m", goal.around_radius_m),
            ("goal.lattice_m", goal.lattice_m),
            ("goal.max_search_radius_m", goal.max_search_radius_m),
        ] {
            positive(field, value)?;
        }
        if goal.max_search_radius_m / goal.lattice_m > 64.0 {
            return Err(invalid(
                "goal.lattice_m",
                goal.lattice_m,
                "the search radius may span at most 64 lattice steps",
            ));
        }
        if goal.around_candidates == 0 {
            return Err(invalid("goal.around_candidates", 0.0, "must be at least 1"));
        }
        ordered(
            "goal.max_altitude_m",
            goal.min_altitude_m,
            goal.max_altitude_m,
        )?;
        non_negative("goal.smoothness_weight", goal.smoothness_weight)?;
        unit("anchor.alpha_min", anchor.alpha_min)?;
        unit("anchor.alpha_max", anchor.alpha_max)?;
        ordered("anchor.alpha_max", anchor.alpha_min, anchor.alpha_max)?;
        positive("anchor.jump_m", anchor.jump_m)?;
        positive("anchor.agree_m", anchor.agree_m)?;
        unit("anchor.boundary_confidence", anchor.boundary_confidence)?;
        non_negative("anchor.boundary_margin", anchor.boundary_margin)?;
        positive("anchor.repeated_window_s", anchor.repeated_window_s)?;
        positive("anchor.repeated_separation_m", anchor.repeated_separation_m)?;
        unit("anchor.repeated_iou", anchor.repeated_iou)?;
        unit(
            "anchor.repeated_min_confidence",
            anchor.repeated_min_confidence,
        )?;
        non_negative("anchor.viewpoint_baseline_m", anchor.viewpoint_baseline_m)?;
        positive("anchor.tentative_ttl_s", anchor.tentative_ttl_s)?;
        self.occupancy.validate()?;
        self.schedule.validate()?;
        self.mission.validate()?;
        Ok(())
    }
}

fn invalid(field: &'static str, value: f64, rule: &'static str) -> CoreConfigError {
    CoreConfigError::Invalid { field, value, rule }
}

fn positive(field: &'static str, value: f64) -> Result<(), CoreConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be positive and finite"))
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), CoreConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "must be non-negative and finite"))
    }
}

fn unit(field: &'static str, value: f64) -> Result<(), CoreConfigError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(invalid(field, value, "must be in [0, 1]"))
    }
}

fn ordered(field: &'static str, low: f64, high: f64) -> Result<(), CoreConfigError> {
    if high.is_finite() && high > low {
        Ok(())
    } else {
        Err(invalid(
            field,
            high,
            "must be finite and above its lower bound",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_the_papers() {
        let config = CoreConfig::default();
        config.validate().unwrap();
        assert_eq!(config.lift.min_valid_ratio, 0.35);
        assert_eq!(config.lift.max_depth_variance_m2, 2.25);
        assert_eq!(config.goal.lattice_m, 0.25);
        assert_eq!(config.anchor.jump_m, 3.0);
        assert_eq!(config.mission.hold_s, 4.0);
        assert_eq!(config.mission.fail_s, 10.0);
    }

    #[test]
    fn a_file_overrides_a_subset() {
        let config =
            CoreConfig::from_toml("[lift]\nmin_valid_ratio = 0.5\n[goal]\nfront_m = 3.0\n")
                .unwrap();
        assert_eq!(config.lift.min_valid_ratio, 0.5);
        assert_eq!(config.goal.front_m, 3.0);
        assert_eq!(
            config.goal.behind_m, 2.0,
            "untouched fields keep the paper's value"
        );
    }

    #[test]
    fn typos_and_bad_values_are_errors_naming_the_field() {
        let err = CoreConfig::from_toml("[lift]\nmin_valid_raito = 0.5\n").unwrap_err();
        assert!(
            matches!(err, CoreConfigError::Toml(ref m) if m.contains("min_valid_raito")),
            "{err}"
        );
        let err = CoreConfig::from_toml("[goal]\nlattice_m = 0.0\n").unwrap_err();
        assert!(err.to_string().contains("goal.lattice_m"), "{err}");
        let err = CoreConfig::from_toml("[anchor]\nalpha_min = 0.9\n").unwrap_err();
        assert!(err.to_string().contains("anchor.alpha_max"), "{err}");
        let err = CoreConfig::from_toml("[goal]\nmin_altitude_m = 9.0\n").unwrap_err();
        assert!(err.to_string().contains("goal.max_altitude_m"), "{err}");
        assert!(CoreConfig::from_toml("[lift]\ntrim_fraction = 0.5\n").is_err());
        assert!(CoreConfig::from_toml("[occupancy]\nvoxel_size_m = -1.0\n").is_err());
    }
}

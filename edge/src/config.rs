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

use fly0_proto::config_error::{
    above_field, at_least, check, in_range, non_negative_finite, positive_finite, Interval, Rule,
};
use fly0_proto::ConfigError;

use crate::anchor::AnchorConfig;
use crate::goal::GoalConfig;
use crate::lift::LiftConfig;
use crate::mission::MissionConfig;
use crate::occupancy::OccupancyConfig;
use crate::schedule::ScheduleConfig;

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

/// `[0, 1]`: ratios, confidences, blend weights.
const UNIT: Interval = Interval::closed(0.0, 1.0);

impl CoreConfig {
    /// Parses a TOML document over the defaults and validates the result.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: CoreConfig =
            toml::from_str(text).map_err(|e| ConfigError::parse("config file", e))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every section; fields are named from the top of this config
    /// (`lift.min_valid_ratio`, `occupancy.voxel_size_m`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let lift = &self.lift;
        let goal = &self.goal;
        let anchor = &self.anchor;
        positive_finite("lift.patch_fraction", lift.patch_fraction)?;
        positive_finite("lift.patch_min_px", lift.patch_min_px)?;
        above_field(
            "lift.patch_max_px",
            lift.patch_max_px,
            "lift.patch_min_px",
            lift.patch_min_px,
        )?;
        positive_finite("lift.depth_min_m", lift.depth_min_m)?;
        above_field(
            "lift.depth_max_m",
            lift.depth_max_m,
            "lift.depth_min_m",
            lift.depth_min_m,
        )?;
        in_range("lift.min_valid_ratio", lift.min_valid_ratio, UNIT)?;
        positive_finite("lift.max_depth_variance_m2", lift.max_depth_variance_m2)?;
        // Trimming half from each end would leave no sample.
        in_range(
            "lift.trim_fraction",
            lift.trim_fraction,
            Interval::closed_open(0.0, 0.5),
        )?;
        positive_finite("lift.tau_sigma_m", lift.tau_sigma_m)?;
        in_range("lift.min_confidence", lift.min_confidence, UNIT)?;
        in_range("lift.min_weight", lift.min_weight, UNIT)?;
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
            positive_finite(field, value)?;
        }
        // The free-space search visits every lattice point within the
        // radius: more than 64 steps across is too slow for one update.
        check(
            goal.max_search_radius_m / goal.lattice_m <= 64.0,
            "goal.lattice_m",
            goal.lattice_m,
            || Rule::Other("the search radius may span at most 64 lattice steps".into()),
        )?;
        at_least("goal.around_candidates", goal.around_candidates, 1)?;
        above_field(
            "goal.max_altitude_m",
            goal.max_altitude_m,
            "goal.min_altitude_m",
            goal.min_altitude_m,
        )?;
        non_negative_finite("goal.smoothness_weight", goal.smoothness_weight)?;
        in_range("anchor.alpha_min", anchor.alpha_min, UNIT)?;
        in_range("anchor.alpha_max", anchor.alpha_max, UNIT)?;
        above_field(
            "anchor.alpha_max",
            anchor.alpha_max,
            "anchor.alpha_min",
            anchor.alpha_min,
        )?;
        positive_finite("anchor.jump_m", anchor.jump_m)?;
        positive_finite("anchor.agree_m", anchor.agree_m)?;
        in_range(
            "anchor.boundary_confidence",
            anchor.boundary_confidence,
            UNIT,
        )?;
        non_negative_finite("anchor.boundary_margin", anchor.boundary_margin)?;
        positive_finite("anchor.repeated_window_s", anchor.repeated_window_s)?;
        positive_finite("anchor.repeated_separation_m", anchor.repeated_separation_m)?;
        in_range("anchor.repeated_iou", anchor.repeated_iou, UNIT)?;
        in_range(
            "anchor.repeated_min_confidence",
            anchor.repeated_min_confidence,
            UNIT,
        )?;
        non_negative_finite("anchor.viewpoint_baseline_m", anchor.viewpoint_baseline_m)?;
        positive_finite("anchor.tentative_ttl_s", anchor.tentative_ttl_s)?;
        self.occupancy
            .validate()
            .map_err(|e| e.within("occupancy"))?;
        self.schedule.validate().map_err(|e| e.within("schedule"))?;
        self.mission.validate().map_err(|e| e.within("mission"))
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
            matches!(err, ConfigError::Parse { ref message, .. } if message.contains("min_valid_raito")),
            "{err}"
        );
        let field = |text: &str| {
            let err = CoreConfig::from_toml(text).unwrap_err();
            (err.field().map(str::to_owned), err.rule().cloned())
        };
        let is = |field: &str, rule: Rule| (Some(field.to_owned()), Some(rule));
        assert_eq!(
            field("[goal]\nlattice_m = 0.0\n"),
            is("goal.lattice_m", Rule::PositiveFinite)
        );
        assert_eq!(
            field("[anchor]\nalpha_min = 0.9\n"),
            is(
                "anchor.alpha_max",
                Rule::Above("anchor.alpha_min (0.9)".into())
            )
        );
        assert_eq!(
            field("[goal]\nmin_altitude_m = 9.0\n").0.as_deref(),
            Some("goal.max_altitude_m")
        );
        assert_eq!(
            field("[lift]\ntrim_fraction = 0.5\n"),
            is(
                "lift.trim_fraction",
                Rule::InRange(Interval::closed_open(0.0, 0.5))
            )
        );
        assert_eq!(
            field("[occupancy]\nvoxel_size_m = -1.0\n"),
            is("occupancy.voxel_size_m", Rule::PositiveFinite)
        );
        assert_eq!(
            field("[mission]\nfail_s = 1.0\n").0.as_deref(),
            Some("mission.fail_s")
        );
        let err = CoreConfig::from_toml("[lift]\nmin_valid_ratio = 1.5\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "lift.min_valid_ratio = 1.5: must be in [0, 1]"
        );
    }
}

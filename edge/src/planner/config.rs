//! Planner constants: the paper's cost weights and limits, plus the documented
//! choices the paper leaves open.

use fly0_proto::config_error::{
    at_least, finite, in_range, non_negative_finite, positive_finite, Interval,
};
use fly0_proto::ConfigError;

/// Where the yaw setpoint points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawMode {
    /// Along the horizontal direction of motion (held while slower than
    /// [`PlannerConfig::yaw_min_speed_m_s`]). Default.
    AlongMotion,
    /// At the goal of the request (held within 0.5 m of it horizontally), so
    /// that the front camera keeps the target area in view.
    AtGoal,
}

/// Planner constants. `Default` holds the paper's values (section
/// *LiDAR-based Safe Trajectory Optimization*): λ_s = 1, λ_c = 10, λ_d = 1,
/// d_safe = 0.5 m, v_max = 4 m/s, a_max = 3 m/s², 50 Hz receding horizon;
/// every other field documents its choice.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// λ_s, weight of the smoothness term J_s (paper: 1.0).
    pub lambda_smoothness: f64,
    /// λ_c, weight of the collision term J_c (paper: 10.0).
    pub lambda_collision: f64,
    /// λ_d, weight of the feasibility term J_d (paper: 1.0).
    pub lambda_feasibility: f64,
    /// d_safe, clearance margin of J_c, metres (paper: 0.5). Measured from the
    /// *inflated* obstacle set (nearest occupied voxel centre minus the map's
    /// inflation radius), as Ego-Planner measures it from its inflated grid.
    pub safe_distance_m: f64,
    /// v_max, m/s (paper: 4.0).
    pub max_velocity_m_s: f64,
    /// a_max, m/s² (paper: 3.0).
    pub max_acceleration_m_s2: f64,
    /// Knot span Δt of the uniform cubic B-spline at planning time, seconds.
    /// Not in the paper; 0.15 s puts control points ≈ 0.5 m apart at cruise
    /// speed (Ego-Planner: 0.4 m), ~30 control points per 7.5 m horizon.
    pub knot_span_s: f64,
    /// Length of the receding horizon along the guide path, metres
    /// (Ego-Planner's `planning_horizon`, 7.5 m).
    pub horizon_m: f64,
    /// Planning cycle, seconds (paper: 50 Hz → 0.02). The planner is stepped at
    /// this period; horizon refreshes and retries are counted in it.
    pub cycle_s: f64,
    /// Initial-guess cruise speed as a fraction of v_max (0.9): leaves the
    /// soft limit a margin so that re-allocation is the exception.
    pub nominal_speed_fraction: f64,
    /// Initial-guess acceleration as a fraction of a_max (0.8).
    pub nominal_acceleration_fraction: f64,
    /// Accepted overshoot of v_max and a_max after optimisation before the
    /// knot span is stretched (0.02 = 2 %).
    pub limit_tolerance: f64,
    /// Most time re-allocations (knot-span stretches) per replan (3).
    pub max_reallocations: u32,
    /// L-BFGS history length (8).
    pub lbfgs_memory: usize,
    /// L-BFGS iteration cap per solve (40): bounds the replan time without a
    /// clock, so that results stay deterministic.
    pub max_iterations: u32,
    /// L-BFGS stops when `‖∇J‖∞` falls below this (1e-4).
    pub gradient_tolerance: f64,
    /// L-BFGS also stops when J fell by less than this × max(1, J) over the
    /// last 3 iterations (1e-5): the objective is O(0.01–1), so this stops
    /// well below a millimetre of control-point motion.
    pub cost_tolerance: f64,
    /// Replan when the active trajectory's local target is not the goal and it
    /// is older than this, seconds (0.2): keeps the horizon receding when the
    /// map does not update.
    pub horizon_refresh_s: f64,
    /// After a failed replan, retry at this period, seconds (0.1).
    pub retry_period_s: f64,
    /// Replan from the measured state when it is farther than this from the
    /// reference, metres (1.0).
    pub max_tracking_error_m: f64,
    /// A new request goal closer than this to the active one is the same goal,
    /// metres (0.1).
    pub goal_tolerance_m: f64,
    /// Radius searched for a navigable point when the goal lies in an obstacle
    /// or its inflation, metres (1.5).
    pub goal_search_radius_m: f64,
    /// The map's last scan may be at most this old at planning time, seconds
    /// (0.5 s = 5 missed scans at 10 Hz); older → safe stop.
    pub max_map_age_s: f64,
    /// Guide paths keep this much clearance beyond the inflation where they
    /// can (nearest occupied voxel centre ≥ inflation + this), metres (0.3):
    /// the initial guess then starts clear of obstacles and the optimiser only
    /// smooths it. A* falls back to the plain inflation when no path keeps it.
    pub guide_clearance_m: f64,
    /// A* expansion cap (40 000 voxels): beyond it the guide search fails.
    pub max_astar_expansions: usize,
    /// A* search box margin around start and goal, metres (4.0).
    pub astar_margin_m: f64,
    /// Yaw setpoint mode (along motion).
    pub yaw_mode: YawMode,
    /// Yaw-rate limit, rad/s (0.785 = 45 °/s, PX4's MPC_YAWRAUTO_MAX default).
    pub max_yaw_rate_rad_s: f64,
    /// Below this horizontal speed the along-motion yaw is held, m/s (0.3).
    pub yaw_min_speed_m_s: f64,
    /// Take-off and landing vertical speed, m/s (0.7).
    pub vertical_speed_m_s: f64,
    /// Landing descends to this height, metres, world z (0.0, the ground of
    /// the world frame); the vehicle's land detector ends it.
    pub land_height_m: f64,
    /// Return-to-home flies at least this high above home, metres (2.5).
    pub return_home_min_height_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            lambda_smoothness: 1.0,
            lambda_collision: 10.0,
            lambda_feasibility: 1.0,
            safe_distance_m: 0.5,
            max_velocity_m_s: 4.0,
            max_acceleration_m_s2: 3.0,
            knot_span_s: 0.15,
            horizon_m: 7.5,
            cycle_s: 0.02,
            nominal_speed_fraction: 0.9,
            nominal_acceleration_fraction: 0.8,
            limit_tolerance: 0.02,
            max_reallocations: 3,
            lbfgs_memory: 8,
            max_iterations: 40,
            gradient_tolerance: 1e-4,
            cost_tolerance: 1e-5,
            horizon_refresh_s: 0.2,
            retry_period_s: 0.1,
            max_tracking_error_m: 1.0,
            goal_tolerance_m: 0.1,
            goal_search_radius_m: 1.5,
            max_map_age_s: 0.5,
            guide_clearance_m: 0.3,
            max_astar_expansions: 40_000,
            astar_margin_m: 4.0,
            yaw_mode: YawMode::AlongMotion,
            max_yaw_rate_rad_s: std::f64::consts::FRAC_PI_4,
            yaw_min_speed_m_s: 0.3,
            vertical_speed_m_s: 0.7,
            land_height_m: 0.0,
            return_home_min_height_m: 2.5,
        }
    }
}

impl PlannerConfig {
    /// Checks every field (named within the `[planner]` section).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("lambda_smoothness", self.lambda_smoothness),
            ("lambda_collision", self.lambda_collision),
            ("lambda_feasibility", self.lambda_feasibility),
            ("safe_distance_m", self.safe_distance_m),
            ("max_velocity_m_s", self.max_velocity_m_s),
            ("max_acceleration_m_s2", self.max_acceleration_m_s2),
            ("knot_span_s", self.knot_span_s),
            ("horizon_m", self.horizon_m),
            ("cycle_s", self.cycle_s),
            ("gradient_tolerance", self.gradient_tolerance),
            ("cost_tolerance", self.cost_tolerance),
            ("horizon_refresh_s", self.horizon_refresh_s),
            ("retry_period_s", self.retry_period_s),
            ("max_tracking_error_m", self.max_tracking_error_m),
            ("goal_tolerance_m", self.goal_tolerance_m),
            ("max_map_age_s", self.max_map_age_s),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s),
            ("vertical_speed_m_s", self.vertical_speed_m_s),
        ] {
            positive_finite(field, value)?;
        }
        for (field, value) in [
            ("limit_tolerance", self.limit_tolerance),
            ("goal_search_radius_m", self.goal_search_radius_m),
            ("astar_margin_m", self.astar_margin_m),
            ("guide_clearance_m", self.guide_clearance_m),
            ("yaw_min_speed_m_s", self.yaw_min_speed_m_s),
            ("return_home_min_height_m", self.return_home_min_height_m),
        ] {
            non_negative_finite(field, value)?;
        }
        for (field, value) in [
            ("nominal_speed_fraction", self.nominal_speed_fraction),
            (
                "nominal_acceleration_fraction",
                self.nominal_acceleration_fraction,
            ),
        ] {
            in_range(field, value, Interval::open_closed(0.0, 1.0))?;
        }
        at_least("lbfgs_memory", self.lbfgs_memory, 1)?;
        at_least("max_iterations", self.max_iterations, 1)?;
        at_least("max_astar_expansions", self.max_astar_expansions, 1)?;
        finite("land_height_m", self.land_height_m)?;
        Ok(())
    }
}

//! Relation-aware navigable goal generation (paper, *Relation-aware Navigable
//! Goal Generation*, appendix table *Relation offsets*): the raw relation
//! target `g_obj + Δ(r, ψ, R)` in a frame frozen at grounding time.

use fly0_proto::Relation;
use nalgebra::Vector3;
use thiserror::Error;

/// Relation offsets, the altitude band and the free-space projection
/// constants (paper appendix tables *Fixed constants* and *Relation offsets*).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalConfig {
    /// `front`: +2.0 e_vis, m.
    pub front_m: f64,
    /// `behind`: −2.0 e_vis, m.
    pub behind_m: f64,
    /// `left` / `right`: ±2.0 e_l, m.
    pub side_m: f64,
    /// `above`: +1.5 e_z, m.
    pub above_m: f64,
    /// `below`: −1.0 e_z, m.
    pub below_m: f64,
    /// `near`: +1.5 e_vis, m.
    pub near_m: f64,
    /// `around`: ring radius, m.
    pub around_radius_m: f64,
    /// `around`: number of ring candidates.
    pub around_candidates: usize,
    /// Accepted altitude band, lower bound (world z), m.
    pub min_altitude_m: f64,
    /// Accepted altitude band, upper bound (world z), m.
    pub max_altitude_m: f64,
    /// Π_F lattice spacing, m.
    pub lattice_m: f64,
    /// Π_F maximum search radius, m.
    pub max_search_radius_m: f64,
    /// Π_F smoothness weight: metres of distance-to-raw-target one metre of
    /// anchor motion costs. Small (0.1), so it only breaks near-ties between
    /// free cells in favour of the current anchor and never drags the goal
    /// away from where the relation puts it.
    pub smoothness_weight: f64,
}

impl Default for GoalConfig {
    fn default() -> Self {
        GoalConfig {
            front_m: 2.0,
            behind_m: 2.0,
            side_m: 2.0,
            above_m: 1.5,
            below_m: 1.0,
            near_m: 1.5,
            around_radius_m: 2.5,
            around_candidates: 8,
            min_altitude_m: 0.8,
            max_altitude_m: 8.0,
            lattice_m: 0.25,
            max_search_radius_m: 6.0,
            smoothness_weight: 0.1,
        }
    }
}

impl GoalConfig {
    /// Whether a point's altitude is inside the accepted band.
    pub fn in_band(&self, p: Vector3<f64>) -> bool {
        (self.min_altitude_m..=self.max_altitude_m).contains(&p.z)
    }

    fn clamp_to_band(&self, p: Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            p.x,
            p.y,
            p.z.clamp(self.min_altitude_m, self.max_altitude_m),
        )
    }
}

/// The relation frame, frozen at grounding time so that later heading
/// changes cannot drift the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelationFrame {
    /// e_f: the UAV heading axis at grounding time.
    pub forward: Vector3<f64>,
    /// e_l: the UAV-left axis at grounding time.
    pub left: Vector3<f64>,
    /// e_vis: horizontal unit vector from the object to the UAV.
    pub visible: Vector3<f64>,
}

impl RelationFrame {
    /// The frame for a UAV at `uav_world` with heading `yaw_rad` looking at an
    /// object at `object_world`. When the UAV is straight above the object,
    /// e_vis is taken as −e_f (the side the UAV came from).
    pub fn freeze(uav_world: Vector3<f64>, yaw_rad: f64, object_world: Vector3<f64>) -> Self {
        let forward = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
        let left = Vector3::new(-yaw_rad.sin(), yaw_rad.cos(), 0.0);
        let to_uav = Vector3::new(
            uav_world.x - object_world.x,
            uav_world.y - object_world.y,
            0.0,
        );
        let visible = to_uav.try_normalize(0.0).unwrap_or(-forward);
        RelationFrame {
            forward,
            left,
            visible,
        }
    }
}

/// What the relation asks for before free-space projection.
#[derive(Debug, Clone, PartialEq)]
pub enum RawTarget {
    /// One point.
    Point(Vector3<f64>),
    /// `around`: ring candidates, ordered from the incoming direction (e_vis)
    /// outwards, alternating sides.
    Ring(Vec<Vector3<f64>>),
}

/// Why a relation cannot produce a target.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GoalRejection {
    /// `below` would put the goal under the minimum flight altitude.
    #[error("below the object is {z_m:.2} m, under the minimum altitude {min_m} m")]
    BelowMinimumAltitude {
        /// The raw target's altitude.
        z_m: f64,
        /// The band's lower bound.
        min_m: f64,
    },
    /// `between` needs two lifted referents.
    #[error("between needs a second lifted referent")]
    MissingSecondReferent,
    /// Π_F found no free lattice point within the search radius.
    #[error("no free goal within {radius_m} m of the raw target")]
    NoFreeGoal {
        /// The search radius.
        radius_m: f64,
    },
}

/// Where a relation's offset starts. `left` and `right` start at the side of
/// the grounded region, `half_width_m` out along ±e_l: a 2 m standoff to the
/// side of a 10 m building is beside the building, not in front of its face
/// (the paper's offsets are from g_obj, which for an object wider than the
/// standoff leaves the target in front of it). Every other relation starts
/// at g_obj.
pub fn relation_origin(
    relation: Relation,
    object: Vector3<f64>,
    half_width_m: f64,
    frame: &RelationFrame,
) -> Vector3<f64> {
    let reach = if half_width_m.is_finite() {
        half_width_m.max(0.0)
    } else {
        0.0
    };
    match relation {
        Relation::Left => object + reach * frame.left,
        Relation::Right => object - reach * frame.left,
        _ => object,
    }
}

/// The raw relation target `g_obj + Δ(r, ψ, R)`, clamped to the altitude band.
pub fn raw_target(
    relation: Relation,
    object: Vector3<f64>,
    second: Option<Vector3<f64>>,
    frame: &RelationFrame,
    config: &GoalConfig,
) -> Result<RawTarget, GoalRejection> {
    let up = Vector3::z();
    let point = match relation {
        Relation::None | Relation::Inside => object,
        Relation::Front => object + config.front_m * frame.visible,
        Relation::Behind => object - config.behind_m * frame.visible,
        Relation::Left => object + config.side_m * frame.left,
        Relation::Right => object - config.side_m * frame.left,
        Relation::Above => object + config.above_m * up,
        Relation::Near => object + config.near_m * frame.visible,
        Relation::Below => {
            let below = object - config.below_m * up;
            if below.z < config.min_altitude_m {
                return Err(GoalRejection::BelowMinimumAltitude {
                    z_m: below.z,
                    min_m: config.min_altitude_m,
                });
            }
            below
        }
        Relation::Between => {
            let other = second.ok_or(GoalRejection::MissingSecondReferent)?;
            0.5 * (object + other)
        }
        Relation::Around => return Ok(RawTarget::Ring(ring(object, frame, config))),
    };
    Ok(RawTarget::Point(config.clamp_to_band(point)))
}

/// Ring candidates around the object at its (band-clamped) height, the first
/// on the visible side, then alternating ±1, ±2, … steps around the ring.
fn ring(object: Vector3<f64>, frame: &RelationFrame, config: &GoalConfig) -> Vec<Vector3<f64>> {
    let n = config.around_candidates.max(1);
    let start = frame.visible.y.atan2(frame.visible.x);
    let step = std::f64::consts::TAU / n as f64;
    let centre = config.clamp_to_band(object);
    (0..n)
        .map(|i| {
            // 0, +1, −1, +2, −2, …
            let k = if i % 2 == 1 {
                (i as f64 + 1.0) / 2.0
            } else {
                -(i as f64) / 2.0
            };
            let angle = start + k * step;
            centre + config.around_radius_m * Vector3::new(angle.cos(), angle.sin(), 0.0)
        })
        .collect()
}

#[cfg(test)]
mod tests;

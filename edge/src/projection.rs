//! Free-space projection Π_F: the navigable lattice point nearest to a raw
//! relation target, with a small pull towards the current anchor.
//!
//! The local map is a 30 m window around the UAV, and an object the camera
//! sees 25 m away lies beyond it: no point near it can be known free. Such a
//! target is not rejected, or the UAV would hover forever in sight of it. When
//! no navigable point is found and the map holds no evidence at the raw target
//! itself, the raw target becomes the goal, marked [`Projected::Unobserved`].
//! The planner flies towards it and comes to rest at the last known-free
//! point on the way; an update made from closer projects the target again.
//! A target the map has seen, with no free point near it, is still rejected.

use nalgebra::Vector3;

use crate::goal::{GoalConfig, GoalRejection, RawTarget};
use crate::occupancy::{OccupancyMap, VoxelState};

/// What the projection asks of the map: known free and outside inflated
/// obstacles. Unknown space is never navigable.
pub trait FreeSpace {
    /// Whether `p_world` may be a goal.
    fn is_navigable(&self, p_world: Vector3<f64>) -> bool;
    /// Whether the map holds evidence about `p_world`: inside the window and
    /// passed or hit by a ray.
    fn is_observed(&self, p_world: Vector3<f64>) -> bool;
}

impl FreeSpace for OccupancyMap {
    fn is_navigable(&self, p_world: Vector3<f64>) -> bool {
        OccupancyMap::is_navigable(self, p_world)
    }

    fn is_observed(&self, p_world: Vector3<f64>) -> bool {
        self.state(p_world) != VoxelState::Unknown
    }
}

/// Where Π_F put the goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projected {
    /// A navigable lattice point: g_nav.
    Free(Vector3<f64>),
    /// The raw target, where the map has no evidence yet and no navigable
    /// point is near it: flown towards, never into (module docs).
    Unobserved(Vector3<f64>),
}

impl Projected {
    /// The goal point.
    pub fn position(self) -> Vector3<f64> {
        match self {
            Projected::Free(p) | Projected::Unobserved(p) => p,
        }
    }
}

/// Π_F with its lattice precomputed: every offset of the 0.25 m lattice
/// within the search radius, sorted by length, so a search visits candidates
/// in order of distance to the raw target and stops as soon as no farther one
/// can win.
#[derive(Debug, Clone)]
pub struct Projector {
    offsets: Vec<(Vector3<f64>, f64)>,
    config: GoalConfig,
}

impl Projector {
    /// Builds the lattice (≈ 58 000 offsets for 0.25 m and 6 m; once, at start).
    pub fn new(config: &GoalConfig) -> Self {
        let steps = (config.max_search_radius_m / config.lattice_m).floor() as i32;
        let mut offsets = Vec::new();
        for i in -steps..=steps {
            for j in -steps..=steps {
                for k in -steps..=steps {
                    let offset =
                        config.lattice_m * Vector3::new(f64::from(i), f64::from(j), f64::from(k));
                    let length = offset.norm();
                    if length <= config.max_search_radius_m + 1e-9 {
                        offsets.push((offset, length));
                    }
                }
            }
        }
        // Ties broken by coordinates so the order, and so every result, is deterministic.
        offsets.sort_by(|a, b| {
            a.1.total_cmp(&b.1)
                .then(a.0.z.total_cmp(&b.0.z))
                .then(a.0.y.total_cmp(&b.0.y))
                .then(a.0.x.total_cmp(&b.0.x))
        });
        Projector {
            offsets,
            config: config.clone(),
        }
    }

    /// The lattice point minimising `|p − raw| + λ·|p − anchor|` among points
    /// in the altitude band that the map calls navigable.
    pub fn project(
        &self,
        raw: Vector3<f64>,
        anchor: Option<Vector3<f64>>,
        map: &impl FreeSpace,
    ) -> Option<Vector3<f64>> {
        let lambda = self.config.smoothness_weight;
        let anchor_distance = anchor.map_or(0.0, |a| (raw - a).norm());
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for &(offset, r) in &self.offsets {
            if let Some((_, best_cost)) = best {
                // |p − anchor| ≥ D − r, so no point at this radius or beyond
                // can cost less than r + λ·max(D − r, 0).
                if r + lambda * (anchor_distance - r).max(0.0) > best_cost {
                    break;
                }
            }
            let p = raw + offset;
            if !self.config.in_band(p) || !map.is_navigable(p) {
                continue;
            }
            let cost = r + anchor.map_or(0.0, |a| lambda * (p - a).norm());
            if best.is_none_or(|(_, c)| cost < c) {
                best = Some((p, cost));
            }
        }
        best.map(|(p, _)| p)
    }

    /// Resolves a raw target to a goal. For a ring (`around`), the free
    /// candidate with the least cost wins, where cost is the arc from the
    /// incoming direction plus λ·(anchor motion); when no candidate is free
    /// itself, the incoming-side candidate is projected. A target with no
    /// navigable point near it is [`Projected::Unobserved`] when the map
    /// has not seen it, else rejected.
    pub fn resolve(
        &self,
        raw: &RawTarget,
        anchor: Option<Vector3<f64>>,
        map: &impl FreeSpace,
    ) -> Result<Projected, GoalRejection> {
        let target = match raw {
            RawTarget::Point(p) => *p,
            RawTarget::Ring(candidates) => {
                if let Some(c) = self.free_on_ring(candidates, anchor, map) {
                    return Ok(Projected::Free(c));
                }
                *candidates.first().ok_or(GoalRejection::NoFreeGoal {
                    radius_m: self.config.max_search_radius_m,
                })?
            }
        };
        if let Some(p) = self.project(target, anchor, map) {
            Ok(Projected::Free(p))
        } else if !map.is_observed(target) {
            Ok(Projected::Unobserved(target))
        } else {
            Err(GoalRejection::NoFreeGoal {
                radius_m: self.config.max_search_radius_m,
            })
        }
    }

    /// The least-cost ring candidate that is navigable itself.
    fn free_on_ring(
        &self,
        candidates: &[Vector3<f64>],
        anchor: Option<Vector3<f64>>,
        map: &impl FreeSpace,
    ) -> Option<Vector3<f64>> {
        let step =
            std::f64::consts::TAU * self.config.around_radius_m / candidates.len().max(1) as f64;
        let lambda = self.config.smoothness_weight;
        candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| self.config.in_band(**c) && map.is_navigable(**c))
            .map(|(i, c)| {
                // Candidate i sits ⌈i/2⌉ steps from the incoming direction.
                let arc = step * i.div_ceil(2) as f64;
                let cost = arc + anchor.map_or(0.0, |a| lambda * (*c - a).norm());
                (*c, cost)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(c, _)| c)
    }

    /// Number of lattice offsets searched at most.
    pub fn lattice_len(&self) -> usize {
        self.offsets.len()
    }
}

#[cfg(test)]
mod tests;

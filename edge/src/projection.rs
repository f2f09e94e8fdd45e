//! Free-space projection Π_F: the navigable lattice point nearest to a raw
//! relation target, with a small pull towards the current anchor.

use glam::DVec3;

use crate::goal::{GoalConfig, GoalRejection, RawTarget};
use crate::occupancy::OccupancyMap;

/// What the projection asks of the map: known free and outside inflated
/// obstacles. Unknown space is never navigable.
pub trait FreeSpace {
    /// Whether `p_world` may be a goal.
    fn is_navigable(&self, p_world: DVec3) -> bool;
}

impl FreeSpace for OccupancyMap {
    fn is_navigable(&self, p_world: DVec3) -> bool {
        OccupancyMap::is_navigable(self, p_world)
    }
}

/// Π_F with its lattice precomputed: every offset of the 0.25 m lattice
/// within the search radius, sorted by length, so a search visits candidates
/// in order of distance to the raw target and stops as soon as no farther one
/// can win.
#[derive(Debug, Clone)]
pub struct Projector {
    offsets: Vec<(DVec3, f64)>,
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
                        config.lattice_m * DVec3::new(f64::from(i), f64::from(j), f64::from(k));
                    let length = offset.length();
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
        raw: DVec3,
        anchor: Option<DVec3>,
        map: &impl FreeSpace,
    ) -> Option<DVec3> {
        let lambda = self.config.smoothness_weight;
        let anchor_distance = anchor.map_or(0.0, |a| (raw - a).length());
        let mut best: Option<(DVec3, f64)> = None;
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
            let cost = r + anchor.map_or(0.0, |a| lambda * (p - a).length());
            if best.is_none_or(|(_, c)| cost < c) {
                best = Some((p, cost));
            }
        }
        best.map(|(p, _)| p)
    }

    /// Resolves a raw target to a navigable goal. For a ring (`around`), the
    /// free candidate with the least cost wins, where cost is the arc from the
    /// incoming direction plus λ·(anchor motion); when no candidate is free
    /// itself, the incoming-side candidate is projected.
    pub fn resolve(
        &self,
        raw: &RawTarget,
        anchor: Option<DVec3>,
        map: &impl FreeSpace,
    ) -> Result<DVec3, GoalRejection> {
        let no_goal = GoalRejection::NoFreeGoal {
            radius_m: self.config.max_search_radius_m,
        };
        match raw {
            RawTarget::Point(p) => self.project(*p, anchor, map).ok_or(no_goal),
            RawTarget::Ring(candidates) => {
                let step = std::f64::consts::TAU * self.config.around_radius_m
                    / candidates.len().max(1) as f64;
                let lambda = self.config.smoothness_weight;
                let free = candidates
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| self.config.in_band(**c) && map.is_navigable(**c))
                    .map(|(i, c)| {
                        // Candidate i sits ⌈i/2⌉ steps from the incoming direction.
                        let arc = step * i.div_ceil(2) as f64;
                        let cost = arc + anchor.map_or(0.0, |a| lambda * (*c - a).length());
                        (*c, cost)
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((c, _)) = free {
                    return Ok(c);
                }
                let first = candidates.first().ok_or(no_goal.clone())?;
                self.project(*first, anchor, map).ok_or(no_goal)
            }
        }
    }

    /// Number of lattice offsets searched at most.
    pub fn lattice_len(&self) -> usize {
        self.offsets.len()
    }
}

#[cfg(test)]
mod tests;

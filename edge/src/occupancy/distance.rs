//! Nearest-obstacle search by a precomputed, distance-sorted offset table.
//!
//! For a query point `p` in voxel `v`, the distance from `p` to the centre of
//! voxel `v + d` is at least `s * sqrt(sum_i max(|d_i| - 1/2, 0)^2)` whatever
//! `p`'s position inside its voxel. The table lists every offset whose bound
//! is within the configured search radius, sorted by that bound; a query walks
//! it in order and stops as soon as the bound reaches the best distance found
//! so far (or the caller's cap). Near an obstacle this touches a handful of
//! voxels; in open space it touches every voxel of a ball of radius `max_m`
//! (≈ 150 voxels for 0.5 m, ≈ 700 for 1 m at 0.2 m voxels), all of them in
//! a few cache lines around `p`.

use crate::geometry::Componentwise;
use nalgebra::Vector3;

use super::inflation::centre_to_box_sq;

/// One offset of the search table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Offset {
    pub(crate) d: Vector3<i32>,
    /// Lower bound on the squared distance, voxel units².
    pub(crate) bound_sq: f64,
}

/// Offsets sorted by their distance lower bound.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct OffsetTable {
    offsets: Vec<Offset>,
    radius_vox: f64,
}

impl OffsetTable {
    /// All offsets whose lower bound is at most `radius_vox` voxels.
    pub(crate) fn new(radius_vox: f64) -> Self {
        let r2 = radius_vox * radius_vox;
        let extent = (radius_vox + 0.5).floor().max(0.0) as i32;
        let mut offsets = Vec::new();
        for z in -extent..=extent {
            for y in -extent..=extent {
                for x in -extent..=extent {
                    let d = Vector3::<i32>::new(x, y, z);
                    let bound_sq = centre_to_box_sq(d);
                    if bound_sq <= r2 {
                        offsets.push(Offset { d, bound_sq });
                    }
                }
            }
        }
        // Ties broken by coordinates so that the order (and therefore which of
        // two equidistant obstacles is reported) is deterministic.
        offsets.sort_by(|a, b| {
            a.bound_sq
                .total_cmp(&b.bound_sq)
                .then_with(|| a.d.to_array().cmp(&b.d.to_array()))
        });
        OffsetTable {
            offsets,
            radius_vox,
        }
    }

    /// The search radius, voxel units.
    pub(crate) fn radius_vox(&self) -> f64 {
        self.radius_vox
    }

    pub(crate) fn offsets(&self) -> &[Offset] {
        &self.offsets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_and_complete() {
        let t = OffsetTable::new(3.0);
        assert_eq!(t.offsets()[0].d, Vector3::<i32>::zeros());
        assert!(t
            .offsets()
            .windows(2)
            .all(|w| w[0].bound_sq <= w[1].bound_sq));
        assert!(t
            .offsets()
            .iter()
            .any(|o| o.d == Vector3::<i32>::new(3, 0, 0)));
        assert!(!t
            .offsets()
            .iter()
            .any(|o| o.d == Vector3::<i32>::new(4, 0, 0)));
    }
}

//! The distance term's source: exact Euclidean distance from a point to the
//! nearest occupied voxel centre of the [`OccupancyMap`], within a cap, with
//! its gradient.
//!
//! The map's own [`OccupancyMap::nearest_obstacle`] answers the same question
//! but walks a ball of offsets every call (≈ 6 µs in open space at the
//! 0.95 m cap the cost needs, measured in release on the development
//! machine), too slow for ~30 control points × ~40 cost evaluations per
//! replan. This field instead gathers the occupied voxel centres of the map
//! lazily, in bins of 4 × 4 × 4 voxels (0.8 m) that are scanned once on first
//! use, and answers a query by scanning the points of the few bins within the
//! cap — exact, and far cheaper in open space where bins are empty. The bins
//! are dropped whenever the map's last scan stamp or its window changes, so a
//! caller that forgets to report a map update cannot make it stale.
//!
//! Semantics match the map's: unknown voxels and space outside the window are
//! not obstacles (the planner plans through unseen space and replans as the
//! map fills in, as Ego-Planner does).

use crate::geometry::{Componentwise, FloatComponentwise};
use nalgebra::Vector3;

use crate::occupancy::{OccupancyMap, VoxelState};
use crate::time::Nanos;

/// Bin edge, voxels.
const BIN_VOX: i32 = 4;

/// Lazily binned occupied voxel centres of one map state.
#[derive(Debug, Clone, Default)]
pub struct ClearanceField {
    /// `(last scan stamp, window min voxel, voxel size bits)` the bins belong to.
    key: Option<(Option<Nanos>, Vector3<i32>, u64)>,
    window_min: Vector3<i32>,
    window_max: Vector3<i32>,
    bins_dims: Vector3<i32>,
    voxel_m: f64,
    /// Per bin: `u32::MAX` = not scanned yet, else start index into `points`.
    bin_start: Vec<u32>,
    bin_len: Vec<u32>,
    points: Vec<Vector3<f64>>,
    bins_scanned: usize,
}

impl ClearanceField {
    /// Drops the bins if `map` is not the map state they were built from.
    pub fn sync(&mut self, map: &OccupancyMap) {
        let (wmin, wmax) = map.window_voxels();
        let key = (map.last_stamp(), wmin, map.voxel_size_m().to_bits());
        if self.key == Some(key) {
            return;
        }
        self.key = Some(key);
        self.window_min = wmin;
        self.window_max = wmax;
        self.voxel_m = map.voxel_size_m();
        let dims = wmax - wmin;
        self.bins_dims = (dims + Vector3::<i32>::repeat(BIN_VOX - 1)) / BIN_VOX;
        let n = (self.bins_dims.x.max(0) as usize)
            * (self.bins_dims.y.max(0) as usize)
            * (self.bins_dims.z.max(0) as usize);
        self.bin_start.clear();
        self.bin_start.resize(n, u32::MAX);
        self.bin_len.clear();
        self.bin_len.resize(n, 0);
        self.points.clear();
        self.bins_scanned = 0;
    }

    /// The nearest occupied voxel centre to `p` closer than `cap_m`, and its
    /// distance. Call [`ClearanceField::sync`] with the same map first.
    pub fn nearest(
        &mut self,
        map: &OccupancyMap,
        p: Vector3<f64>,
        cap_m: f64,
    ) -> Option<(Vector3<f64>, f64)> {
        if !p.is_finite() || cap_m.is_nan() || cap_m <= 0.0 || self.bin_start.is_empty() {
            return None;
        }
        let bin_m = f64::from(BIN_VOX) * self.voxel_m;
        let origin = self.window_min.map(f64::from) * self.voxel_m;
        let lo = ((p.add_scalar(-cap_m) - origin) / bin_m).floor();
        let hi = ((p.add_scalar(cap_m) - origin) / bin_m).floor();
        let dims = self.bins_dims.map(f64::from).add_scalar(-1.0);
        if hi.any_lt(&Vector3::zeros()) || lo.any_gt(&dims) {
            return None;
        }
        let lo = lo.sup(&Vector3::zeros()).map(|c| c as i32);
        let hi = hi.inf(&dims).map(|c| c as i32);
        let mut best_sq = cap_m * cap_m;
        let mut best = None;
        for bz in lo.z..=hi.z {
            for by in lo.y..=hi.y {
                for bx in lo.x..=hi.x {
                    let b = Vector3::<i32>::new(bx, by, bz);
                    // Skip bins that cannot hold anything closer.
                    let bmin = origin + b.map(f64::from) * bin_m;
                    let gap = (bmin - p)
                        .sup(&(p - bmin.add_scalar(bin_m)))
                        .sup(&Vector3::zeros());
                    if gap.norm_squared() >= best_sq {
                        continue;
                    }
                    let (start, len) = self.bin(map, b);
                    for &c in &self.points[start..start + len] {
                        let d_sq = (p - c).norm_squared();
                        if d_sq < best_sq {
                            best_sq = d_sq;
                            best = Some(c);
                        }
                    }
                }
            }
        }
        best.map(|c| (c, best_sq.sqrt()))
    }

    /// Clearance to the inflated obstacle set: `min(dist, cap) − inflation`,
    /// with its gradient (zero when nothing is within `cap_m`, or when `p`
    /// sits on a voxel centre where the direction is undefined).
    pub fn clearance(
        &mut self,
        map: &OccupancyMap,
        p: Vector3<f64>,
        inflation_m: f64,
        cap_m: f64,
    ) -> (f64, Vector3<f64>) {
        match self.nearest(map, p, cap_m) {
            Some((c, d)) if d > 1e-9 => (d - inflation_m, (p - c) / d),
            Some((_, d)) => (d - inflation_m, Vector3::zeros()),
            None => (cap_m - inflation_m, Vector3::zeros()),
        }
    }

    /// Bins scanned since the map state changed (for statistics).
    pub fn bins_scanned(&self) -> usize {
        self.bins_scanned
    }

    fn bin(&mut self, map: &OccupancyMap, b: Vector3<i32>) -> (usize, usize) {
        let d = self.bins_dims;
        let idx = (b.x + d.x * (b.y + d.y * b.z)) as usize;
        let Some(&start) = self.bin_start.get(idx) else {
            return (0, 0);
        };
        if start != u32::MAX {
            let len = self.bin_len.get(idx).copied().unwrap_or(0);
            return (start as usize, len as usize);
        }
        let first = self.points.len();
        let vmin = self.window_min + b * BIN_VOX;
        let vmax = vmin.add_scalar(BIN_VOX).inf(&self.window_max);
        for z in vmin.z..vmax.z {
            for y in vmin.y..vmax.y {
                for x in vmin.x..vmax.x {
                    let v = Vector3::<i32>::new(x, y, z);
                    if map.voxel_state(v) == VoxelState::Occupied {
                        self.points.push(map.voxel_center(v));
                    }
                }
            }
        }
        let len = self.points.len() - first;
        self.bin_start[idx] = first as u32;
        self.bin_len[idx] = len as u32;
        self.bins_scanned += 1;
        (first, len)
    }
}

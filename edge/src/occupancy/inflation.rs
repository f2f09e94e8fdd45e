//! Obstacle inflation as an incrementally maintained counter grid.
//!
//! # Geometry
//!
//! A voxel `v` is *inflated* when some occupied voxel's **centre** lies within
//! the inflation radius `r` of **any point of `v`'s box**. For a query point
//! `p` (which lies in its voxel's box) this gives the guarantee the planner and
//! goal projection need, with no rounding against safety:
//!
//! * `|p - c| <= r` for an occupied centre `c` ⇒ `p` is inflated, always;
//! * `p` is never inflated by `c` when `|p - c| > r + voxel diagonal`
//!   (0.45 m + 0.346 m at the paper's 0.2 m voxels). Along an axis the
//!   boundary is exact to the voxel: at 0.2 m / 0.45 m a voxel two steps from
//!   `c` (centre 0.4 m away) is inflated, three steps (0.6 m) is not.
//!
//! This is the smallest voxel set that keeps the first guarantee (a voxel is
//! in it exactly when one of its points is within `r` of `c`), so it is the
//! tightest conservative quantisation; the price is up to one voxel of extra
//! clearance along an axis, one voxel diagonal in the worst direction.
//!
//! In voxel units the test for an offset `d` between the two voxels is
//! `sum_i max(|d_i| - 1/2, 0)^2 <= (r / s)^2`: the squared distance from the
//! occupied centre to the nearest point of the other box. At the paper's
//! values this is the 5×5×5 cube without its 8 corners, 117 voxels.
//!
//! # Maintenance
//!
//! `counts[slot]` holds the number of in-window occupied voxels whose kernel
//! covers the voxel in `slot`. It changes only when a voxel changes between
//! occupied and not occupied (scan update, scroll-out, scroll-in), by ±1 over
//! the kernel, so `is_inflated_occupied` is a single load and compare.

use nalgebra::Vector3;

use super::ring::{RingAddress, VoxelBox};

/// Slack on the squared-distance comparison so that an offset lying exactly
/// on the radius is inside (conservative against float round-off).
const BOUNDARY_SLACK: f64 = 1e-9;

/// Counters kept past the last slot (always zero), so that a kernel row
/// can be updated as one [`ROW_LANES`]-wide block (see [`Kernel::apply`]).
pub(crate) const COUNTS_PADDING: usize = ROW_LANES;

/// Width of the block a kernel row is updated in: kernels up to 3 voxels of
/// extent (rows of up to 7) fit; larger ones take the general path.
const ROW_LANES: usize = 8;

/// One row of the kernel: offsets `(dx, dy, dz)` with `|dx| <= dx_max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct KernelRow {
    pub(crate) dy: i32,
    pub(crate) dz: i32,
    pub(crate) dx_max: i32,
    /// Lane `i` of a block starting at offset `-extent` is in the row: all
    /// ones, else zero (the mask `delta` is added under).
    lanes: [u16; ROW_LANES],
}

/// The set of voxel offsets covered by the inflation of one occupied voxel.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Kernel {
    rows: Vec<KernelRow>,
    extent: i32,
    len: usize,
    radius_vox: f64,
}

/// Squared gap along one axis between a voxel centre and a box `d` voxels away.
fn axis_gap_sq(d: i32) -> f64 {
    let gap = (f64::from(d.abs()) - 0.5).max(0.0);
    gap * gap
}

/// Squared distance (voxel units²) from a voxel centre to the box of the voxel
/// at offset `d`. Also the lower bound used by the distance search.
pub(crate) fn centre_to_box_sq(d: Vector3<i32>) -> f64 {
    axis_gap_sq(d.x) + axis_gap_sq(d.y) + axis_gap_sq(d.z)
}

impl Kernel {
    /// The kernel for a radius given in voxel units (`radius_m / voxel_m`).
    pub(crate) fn new(radius_vox: f64) -> Self {
        let r2 = radius_vox * radius_vox + BOUNDARY_SLACK;
        // |d| - 1/2 <= r  ⇔  |d| <= r + 1/2.
        let extent = (radius_vox + 0.5 + BOUNDARY_SLACK).floor().max(0.0) as i32;
        let mut rows = Vec::new();
        let mut len = 0;
        for dz in -extent..=extent {
            for dy in -extent..=extent {
                let rest = r2 - axis_gap_sq(dy) - axis_gap_sq(dz);
                if rest < 0.0 {
                    continue;
                }
                let dx_max = ((rest.sqrt() + 0.5).floor() as i32).min(extent);
                let lanes = std::array::from_fn(|i| {
                    let dx = i as i32 - extent;
                    if dx.abs() <= dx_max {
                        u16::MAX
                    } else {
                        0
                    }
                });
                rows.push(KernelRow {
                    dy,
                    dz,
                    dx_max,
                    lanes,
                });
                len += (2 * dx_max + 1) as usize;
            }
        }
        Kernel {
            rows,
            extent,
            len,
            radius_vox,
        }
    }

    /// Largest `|d_i|` of any offset in the kernel.
    pub(crate) fn extent(&self) -> i32 {
        self.extent
    }

    /// Number of offsets (voxels covered by one occupied voxel).
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Whether offset `d` is in the kernel (reference definition, for tests).
    #[cfg(test)]
    pub(crate) fn contains(&self, d: Vector3<i32>) -> bool {
        centre_to_box_sq(d) <= self.radius_vox * self.radius_vox + BOUNDARY_SLACK
    }

    /// Adds `delta` (wrapping) to the counter of every voxel covered by the
    /// kernel centred on window-local voxel `centre`, restricted to the
    /// window-local box `region`. `counts` holds [`COUNTS_PADDING`] zeros
    /// past the last slot.
    ///
    /// Usually the kernel's box lies inside `region` and does not wrap in
    /// the ring along x: then each row is updated as one block of
    /// [`ROW_LANES`] counters from `-extent` (the lanes outside the row add
    /// zero), which the compiler does in one vector add. Otherwise row by
    /// row, voxel by voxel.
    pub(crate) fn apply(
        &self,
        counts: &mut [u16],
        ring: &RingAddress,
        centre: Vector3<i32>,
        region: &VoxelBox,
        delta: u16,
    ) {
        let x_table = ring.x_table();
        let e = self.extent;
        let inside = |c: i32, min: i32, max: i32| c - e >= min.max(0) && c + e < max;
        let ring_x = x_table.get(centre.x as usize).copied();
        if let Some(rx) = ring_x.filter(|&rx| {
            2 * e < ROW_LANES as i32
                && inside(centre.x, region.min.x, region.max.x)
                && inside(centre.y, region.min.y, region.max.y)
                && inside(centre.z, region.min.z, region.max.z)
                && rx >= e as usize
                && rx + (e as usize) < x_table.len()
        }) {
            // The whole kernel box is in the region: the slot share of each
            // of its y rows and z planes, looked up once.
            let share = |table: &[usize], c: i32| -> [usize; ROW_LANES] {
                std::array::from_fn(|i| {
                    let l = c - e + i as i32;
                    if i as i32 <= 2 * e {
                        table.get(l as usize).copied().unwrap_or(0)
                    } else {
                        0
                    }
                })
            };
            let y_share = share(ring.y_table(), centre.y);
            let z_share = share(ring.z_table(), centre.z);
            let x_start = rx - e as usize;
            for row in &self.rows {
                let (iy, iz) = ((row.dy + e) as usize, (row.dz + e) as usize);
                let (Some(y), Some(z)) = (y_share.get(iy), z_share.get(iz)) else {
                    continue;
                };
                let start = y + z + x_start;
                let Some(block) = counts.get_mut(start..start + ROW_LANES) else {
                    continue;
                };
                for (c, &lane) in block.iter_mut().zip(&row.lanes) {
                    *c = c.wrapping_add(delta & lane);
                }
            }
            return;
        }
        for row in &self.rows {
            let ly = centre.y + row.dy;
            let lz = centre.z + row.dz;
            if ly < region.min.y || ly >= region.max.y || lz < region.min.z || lz >= region.max.z {
                continue;
            }
            let Some(base) = ring.yz_base(ly, lz) else {
                continue;
            };
            let x0 = (centre.x - row.dx_max).max(region.min.x).max(0);
            let x1 = (centre.x + row.dx_max + 1).min(region.max.x);
            if x0 >= x1 {
                continue;
            }
            let Some(xs) = x_table.get(x0 as usize..x1 as usize) else {
                continue;
            };
            for &x in xs {
                if let Some(c) = counts.get_mut(base + x) {
                    *c = c.wrapping_add(delta);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_kernel_is_cube_without_corners() {
        let k = Kernel::new(0.45 / 0.2);
        assert_eq!(k.extent(), 2);
        assert_eq!(k.len(), 117);
        assert!(
            k.contains(Vector3::<i32>::new(2, 0, 0)),
            "centre 0.4 m away"
        );
        assert!(
            !k.contains(Vector3::<i32>::new(3, 0, 0)),
            "centre 0.6 m away"
        );
        assert!(k.contains(Vector3::<i32>::new(2, 2, 1)));
        assert!(!k.contains(Vector3::<i32>::new(2, 2, 2)));
        let mut counted = 0;
        for z in -3..=3 {
            for y in -3..=3 {
                for x in -3..=3 {
                    counted += usize::from(k.contains(Vector3::<i32>::new(x, y, z)));
                }
            }
        }
        assert_eq!(counted, k.len(), "rows agree with the reference test");
    }

    #[test]
    fn zero_radius_covers_only_the_voxel_itself() {
        let k = Kernel::new(0.0);
        assert_eq!(k.len(), 1);
        assert_eq!(k.extent(), 0);
    }
}

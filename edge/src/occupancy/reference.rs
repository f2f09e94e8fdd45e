//! The scan insertion as it stood before the batched tracer (commit
//! aaf3215), kept as the oracle of the equivalence tests: each ray traced on
//! its own as soon as it is classified (first, interior and last slab in one
//! call of the 64-bit scalar slab loop), then one update per marked voxel,
//! voxel by voxel in window order, with the inflation applied at each
//! transition. The shipped insertion must give exactly the same reports,
//! log-odds, occupancy and inflation counters on every scan.
//!
//! What it shares with the shipped code was not changed by the batching:
//! the point classification, the clipping, and the slab arithmetic
//! (`Minor`, `slab`, `interior_slabs`). What it freezes is everything the
//! batching replaced: the per-ray order of work, the dispatch on the major
//! axis, and the update pass. Do not speed this file up; a change of
//! behaviour belongs in the shipped code and must show up here as a failing
//! equivalence test first.

use nalgebra::Vector3;

use super::raycast::{cell, interior_slabs, slab, Interior, Minor, FIX_BITS, HIT_MARK};
use super::ring::VoxelBox;
use super::{classify_points, OccupancyMap, ScanReport, UNKNOWN};
use crate::geometry::{Componentwise, Pose};
use crate::time::Nanos;

/// The slab traversal of [`RayTracer::cast`] with major axis `M` and minor
/// axes `P`, `Q` fixed at compile time. Returns the local index of the end
/// voxel.
///
/// The hot loop keeps only what each slab needs: the two fixed-point minor
/// coordinates, the slab base index and the entry voxel. A slab's exit voxel
/// is `base + cell_p * stride_p + cell_q * stride_q`; the next entry is the
/// exit moved one major step; both minors changed exactly when the exit is
/// `stride_p + stride_q` away from the entry (the strides are distinct and
/// non-zero because every window axis has at least two voxels).
#[inline(always)]
fn cast_along<const M: usize, const P: usize, const Q: usize>(
    marks: &mut [u8],
    dims: [i32; 3],
    a: [f32; 3],
    b: [f32; 3],
) -> isize {
    let mask = marks.len().wrapping_sub(1);
    let strides = [
        1isize,
        dims[0] as isize,
        dims[0] as isize * dims[1] as isize,
    ];
    let m0 = cell(a[M], dims[M]);
    let m1 = cell(b[M], dims[M]);
    let dir = if m1 >= m0 { 1 } else { -1 };
    let major_len = (f64::from(b[M]) - f64::from(a[M])).abs();
    let inv_major_len = if major_len > 0.0 {
        1.0 / major_len
    } else {
        0.0
    };
    let first = if dir > 0 {
        f64::from(m0 + 1) - f64::from(a[M])
    } else {
        f64::from(a[M]) - f64::from(m0)
    };
    let p = Minor::new(a[P], b[P], dims[P], strides[P], inv_major_len, first);
    let q = Minor::new(a[Q], b[Q], dims[Q], strides[Q], inv_major_len, first);
    let step_m = dir as isize * strides[M];
    let mut base = m0 as isize * strides[M] + p.offset + q.offset;
    let cell_index = |u: i64, minor: &Minor| (u >> FIX_BITS) as isize * minor.stride;
    let entry = base + cell_index(p.start, &p) + cell_index(q.start, &q);
    let n = (m1 - m0).unsigned_abs();
    if n == 0 {
        return slab(marks, mask, &p, &q, entry, p.start, q.start, p.end, q.end);
    }
    // First slab: entered at the segment's start.
    let (pu, qu) = (p.next, q.next);
    let mut entry = slab(marks, mask, &p, &q, entry, p.start, q.start, pu, qu) + step_m;
    base += step_m;
    let (mut pu, mut qu) = (pu, qu);
    if n > 1 {
        (entry, pu, qu) = interior_slabs(
            marks,
            Interior {
                entry,
                base,
                base_end: base + (n as isize - 1) * step_m,
                step_m,
                pu,
                qu,
                step_p: p.step,
                step_q: q.step,
                stride_p: p.stride,
                stride_q: q.stride,
            },
        );
    }
    // Last slab: left at the segment's end.
    slab(marks, mask, &p, &q, entry, pu, qu, p.end, q.end)
}

/// `RayTracer::cast` as it was: the end voxel's index of segment `a → b`.
fn cast(marks: &mut [u8], dims: [i32; 3], a: Vector3<f32>, b: Vector3<f32>) -> isize {
    let ad = (b - a).abs();
    let (a, b) = (a.to_array(), b.to_array());
    if ad.x >= ad.y && ad.x >= ad.z {
        cast_along::<0, 1, 2>(marks, dims, a, b)
    } else if ad.y >= ad.z {
        cast_along::<1, 0, 2>(marks, dims, a, b)
    } else {
        cast_along::<2, 0, 1>(marks, dims, a, b)
    }
}

/// Inserts a scan the way the map did before the batched tracer: every ray
/// traced on its own, the endpoints stamped, then one update per marked
/// voxel, voxel by voxel in window order. Same contract as
/// [`OccupancyMap::insert_scan`] for monotonic stamps (the tests use no
/// other).
pub(super) fn insert_scan(
    map: &mut OccupancyMap,
    points: &[Vector3<f32>],
    world_from_lidar: &Pose,
    stamp: Nanos,
) -> ScanReport {
    map.last_stamp = Some(stamp);
    let mut report = ScanReport {
        points: points.len(),
        ..ScanReport::default()
    };
    let dims = map.dims;
    let n = (dims.x * dims.y * dims.z) as usize;
    let mut marks = vec![0u8; n.next_power_of_two()];
    let mut hits = Vec::new();
    let frame = map.scan_frame(world_from_lidar);
    let dims_a = dims.to_array();
    classify_points(points, &frame, &mut report, |a, b, hit_end| {
        let end_voxel = cast(&mut marks, dims_a, a, b);
        if hit_end {
            hits.push(end_voxel);
        }
    });
    for h in hits {
        if let Some(m) = marks.get_mut(h as usize) {
            *m |= HIT_MARK;
        }
    }
    let model = map.model;
    let full = VoxelBox::new(Vector3::<i32>::zeros(), dims);
    let mut i = 0usize;
    full.for_each(|l| {
        let m = marks[i];
        i += 1;
        if m == 0 {
            return;
        }
        let Some(slot) = map.ring.slot(l) else { return };
        let stored = &mut map.log_odds[slot];
        let old = i16::from(*stored);
        let base = if *stored == UNKNOWN { 0 } else { old };
        let new = if m & HIT_MARK != 0 {
            (base + model.hit).min(model.max)
        } else {
            (base + model.miss).max(model.min)
        };
        *stored = new as i8;
        report.voxels_updated += 1;
        let (was, is) = (old > model.threshold, new > model.threshold);
        if was != is {
            if is {
                map.kernel.apply(&mut map.inflation, &map.ring, l, &full, 1);
                map.occupied += 1;
                report.became_occupied += 1;
            } else {
                map.kernel
                    .apply(&mut map.inflation, &map.ring, l, &full, u16::MAX);
                map.occupied = map.occupied.saturating_sub(1);
                report.became_free += 1;
            }
        }
    });
    report
}

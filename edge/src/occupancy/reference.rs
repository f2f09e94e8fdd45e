//! The scan insertion as it stood before the batched tracer (2026-12-25,
//! commit aaf3215), kept as the oracle of the equivalence tests: one ray at a
//! time through the slab traversal, then one update per marked voxel, voxel
//! by voxel. The shipped insertion must give exactly the same log-odds,
//! occupancy and inflation counters on every scan.
//!
//! Frozen on purpose: do not "fix" or speed up this file; a change of
//! behaviour belongs in `raycast.rs` and must show up as a failing
//! equivalence test first.

use nalgebra::Vector3;

use super::raycast::{FREE_MARK, HIT_MARK};
use super::ring::VoxelBox;
use super::{OccupancyMap, ScanFrame, ScanReport, UNKNOWN};
use crate::geometry::{Componentwise, FloatComponentwise, Pose};
use crate::time::Nanos;

/// Fractional bits of the fixed-point minor coordinates (1/2^24 voxel).
const FIX_BITS: u32 = 24;
const FIX_ONE: f64 = (1u64 << FIX_BITS) as f64;

/// Floor of a window-local coordinate, clamped to `[0, dim)`. Coordinates are
/// `>= 0` up to round-off, so truncation is floor; `max` also maps NaN to 0.
#[inline(always)]
fn cell(v: f32, dim: i32) -> i32 {
    (v.max(0.0) as i32).min(dim - 1)
}

/// A minor axis of one ray, mirrored so that its coordinate `u` increases.
#[derive(Clone, Copy)]
struct Minor {
    /// Fixed-point `u` where the ray enters the segment.
    start: i64,
    /// Fixed-point `u` at the first major boundary.
    next: i64,
    /// Fixed-point increase of `u` per major slab (`0 ..= 2^24`).
    step: i64,
    /// Fixed-point `u` at the segment's end.
    end: i64,
    /// Index of mirrored cell 0 and index stride per mirrored cell.
    offset: isize,
    stride: isize,
}

impl Minor {
    /// `first` is the major-axis distance from `a` to the first boundary,
    /// `inv_major_len` the inverse of the segment's major extent (0 when the
    /// segment has none).
    ///
    /// `next` and `step` are rounded *down* by one fixed-point unit, so every
    /// interior boundary value stays at or below the exact one and therefore
    /// inside the window and below `end` without a per-slab clamp; the lag
    /// is at most two units per slab (< 1e-4 voxel over the longest ray).
    #[inline(always)]
    fn new(a: f32, b: f32, dim: i32, stride: isize, inv_major_len: f64, first: f64) -> Self {
        let neg = b < a;
        let dim_f = f64::from(dim);
        let mirror = |v: f32| {
            if neg {
                dim_f - f64::from(v)
            } else {
                f64::from(v)
            }
        };
        let max = (i64::from(dim) << FIX_BITS) - 1;
        let fixed = |v: f64| ((v * FIX_ONE) as i64).clamp(0, max);
        let (ua, ub) = (mirror(a), mirror(b));
        let slope = ((ub - ua) * inv_major_len).clamp(0.0, 1.0);
        let start = fixed(ua);
        let end = fixed(ub).max(start);
        Minor {
            start,
            next: (fixed(ua + first * slope) - 1).clamp(start, end),
            step: ((slope * FIX_ONE) as i64 - 1).max(0),
            end,
            offset: if neg { (dim as isize - 1) * stride } else { 0 },
            stride: if neg { -stride } else { stride },
        }
    }
}

/// Marks voxel `i` free. `marks.len()` is a power of two and `i` is always a
/// window index, so the mask only serves to drop the bounds check.
#[inline(always)]
fn store(marks: &mut [u8], mask: usize, i: isize) {
    marks[i as usize & mask] = FREE_MARK;
}

/// One slab entered at mirrored minor coordinates `(pu_in, qu_in)` (entry
/// voxel `entry`) and left at `(pu, qu)`; marks its voxels and returns the
/// exit voxel. The general form, used for the first and the last slab.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn slab(
    marks: &mut [u8],
    mask: usize,
    p: &Minor,
    q: &Minor,
    entry: isize,
    pu_in: i64,
    qu_in: i64,
    pu: i64,
    qu: i64,
) -> isize {
    let (cp_in, cq_in, cp, cq) = (
        pu_in >> FIX_BITS,
        qu_in >> FIX_BITS,
        pu >> FIX_BITS,
        qu >> FIX_BITS,
    );
    let exit = entry + (cp - cp_in) as isize * p.stride + (cq - cq_in) as isize * q.stride;
    store(marks, mask, entry);
    store(marks, mask, exit);
    if (cp != cp_in) & (cq != cq_in) {
        store(marks, mask, middle(p, q, entry, pu_in, qu_in, cp, cq));
    }
    exit
}

/// The middle voxel of a slab in which both minors cross a boundary: on the
/// side of the boundary crossed first. Distances to the boundaries divided by
/// the slopes, cross-multiplied (< 2^49).
#[inline(always)]
fn middle(p: &Minor, q: &Minor, entry: isize, pu_in: i64, qu_in: i64, cp: i64, cq: i64) -> isize {
    let p_first = ((cp << FIX_BITS) - pu_in) * q.step < ((cq << FIX_BITS) - qu_in) * p.step;
    entry + if p_first { p.stride } else { q.stride }
}

/// State of the interior slabs of one ray (all but the first and the last),
/// where both ends of every slab lie on major-axis boundaries.
struct Interior {
    entry: isize,
    base: isize,
    base_end: isize,
    step_m: isize,
    pu: i64,
    qu: i64,
    step_p: i64,
    step_q: i64,
    stride_p: isize,
    stride_q: isize,
}

/// [`middle`] for the hot loop, out of line: it is needed in few slabs, and
/// inlined its temporaries would crowd the loop's registers.
#[cold]
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn middle_of(
    pu_in: i64,
    qu_in: i64,
    cp: i64,
    cq: i64,
    step_p: i64,
    step_q: i64,
    entry: isize,
    stride_p: isize,
    stride_q: isize,
) -> isize {
    let p_first = ((cp << FIX_BITS) - pu_in) * step_q < ((cq << FIX_BITS) - qu_in) * step_p;
    entry + if p_first { stride_p } else { stride_q }
}

/// The hot loop: a small function of its own so that its dozen live values
/// stay in registers. Per slab: two fixed-point adds, two shifts and
/// multiplies for the exit voxel, two stores, one rarely taken branch for the
/// middle voxel. Returns the last entry voxel and minor coordinates.
#[inline(never)]
fn interior_slabs(marks: &mut [u8], s: Interior) -> (isize, i64, i64) {
    let mask = marks.len().wrapping_sub(1);
    let Interior {
        mut entry,
        mut base,
        base_end,
        step_m,
        mut pu,
        mut qu,
        step_p,
        step_q,
        stride_p,
        stride_q,
    } = s;
    while base != base_end {
        let (pu_in, qu_in) = (pu, qu);
        pu += step_p;
        qu += step_q;
        let (cp, cq) = (pu >> FIX_BITS, qu >> FIX_BITS);
        let exit = base + cp as isize * stride_p + cq as isize * stride_q;
        store(marks, mask, entry);
        store(marks, mask, exit);
        // Cells advance by 0 or 1, and consecutive integers differ in bit 0:
        // both minors changed exactly when both XORs have bit 0 set.
        if ((cp ^ (pu_in >> FIX_BITS)) & (cq ^ (qu_in >> FIX_BITS)) & 1) != 0 {
            let m = middle_of(
                pu_in, qu_in, cp, cq, step_p, step_q, entry, stride_p, stride_q,
            );
            store(marks, mask, m);
        }
        entry = exit + step_m;
        base += step_m;
    }
    (entry, pu, qu)
}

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

/// Clips the segment `a → b` to the box `[0, dims]` (Liang–Barsky). Returns
/// the parameter interval `(t0, t1)` inside the box, or `None` when the
/// segment misses it.
fn clip_segment(a: Vector3<f32>, b: Vector3<f32>, dims: Vector3<f32>) -> Option<(f32, f32)> {
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    let d = b - a;
    let mut t0 = 0.0f32;
    let mut t1 = 1.0f32;
    for i in 0..3 {
        if d[i] == 0.0 {
            if a[i] < 0.0 || a[i] > dims[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[i];
        let mut ta = (0.0 - a[i]) * inv;
        let mut tb = (dims[i] - a[i]) * inv;
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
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
    let ScanFrame {
        rot,
        origin,
        dims: dims_f,
        max_range_m,
        min_range_m,
    } = map.scan_frame(world_from_lidar);
    let inside = |p: Vector3<f32>| p.all_ge(&Vector3::<f32>::zeros()) && p.all_lt(&dims_f);
    let origin_inside = inside(origin);
    let max_range_sq = (max_range_m * max_range_m) as f32;
    let min_range_sq = (min_range_m * min_range_m) as f32;
    let dims_a = dims.to_array();
    for &p in points {
        if !p.is_finite() {
            report.skipped_non_finite += 1;
            continue;
        }
        let range_sq = p.norm_squared();
        if range_sq < min_range_sq {
            report.too_close += 1;
            continue;
        }
        let (end, in_range) = if range_sq > max_range_sq {
            let pd = p.map(f64::from);
            let scaled = (pd * (max_range_m / pd.norm())).map(|c| c as f32);
            (rot * scaled + origin, false)
        } else {
            (rot * p + origin, true)
        };
        let end_inside = in_range && inside(end);
        if end_inside {
            report.inserted += 1;
        } else if in_range {
            report.out_of_window += 1;
        } else {
            report.beyond_max_range += 1;
        }
        if origin_inside && end_inside {
            hits.push(cast(&mut marks, dims_a, origin, end));
        } else if let Some((t0, t1)) = clip_segment(origin, end, dims_f) {
            let d = end - origin;
            let a = if t0 > 0.0 { origin + d * t0 } else { origin };
            let b = if end_inside { end } else { origin + d * t1 };
            let end_voxel = cast(&mut marks, dims_a, a, b);
            if end_inside {
                hits.push(end_voxel);
            }
        }
    }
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

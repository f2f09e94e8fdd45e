//! Ray traversal of one scan into per-scan scratch marks.
//!
//! All coordinates here are *window-local voxel units*: `x = p / voxel - window.min`,
//! so the window is the box `[0, dims)` and voxel `i` spans `[i, i + 1)`.
//! Working in local units keeps precision independent of how far the UAV is
//! from the world origin.
//!
//! A scan is cast in two passes. The traversal only stores `FREE_MARK` into a
//! per-scan scratch byte (one scratch per tracing thread, merged afterwards) for every voxel a ray passes through (a plain store:
//! no read, no branch on map state) and remembers endpoint voxels in a list;
//! the endpoints are then stamped `HIT_MARK`, so a hit wins over every miss of
//! the same scan (as in OctoMap's `insertPointCloud`) and rays grazing a thin
//! obstacle in the same sweep cannot erase it. The update pass then applies
//! exactly one log-odds update per marked voxel, however many rays crossed it.
//!
//! Scratch layout: window-local, x fastest (`lx + dims.x * (ly + dims.y * lz)`),
//! so the traversal never wraps; the update pass maps local to ring slots.
//!
//! A scan's segments are queued and traced together ([`RayTracer::flush`]):
//! the marks are a set, so the order is free. Segments are grouped by major
//! axis (so that the axes are compile-time constants), counting-sorted by
//! slab count and taken [`LANES`] at a time: each ray's first slab is
//! marked on its own, then all lanes step through the interior slabs they
//! share in lock-step ([`lockstep_slabs`]: 32-bit lanes, no branch, the
//! same arithmetic in every lane, which the compiler turns into vector
//! instructions), and each ray finishes its remaining interior slabs and
//! its last slab on its own. Per ray the voxels are exactly those of the
//! one-ray-at-a-time traversal (`RayTracer::cast`, kept for tests).

use crate::geometry::{Componentwise, FloatComponentwise};
use nalgebra::Vector3;

use super::isa;

/// Scratch mark: a ray passed through the voxel in this scan.
pub(crate) const FREE_MARK: u8 = 1;
/// Scratch mark: a ray ended in the voxel in this scan.
pub(crate) const HIT_MARK: u8 = 2;

/// Clips the segment `a → b` to the box `[0, dims]` (Liang–Barsky). Returns
/// the parameter interval `(t0, t1)` inside the box, or `None` when the
/// segment misses it.
pub(crate) fn clip_segment(
    a: Vector3<f32>,
    b: Vector3<f32>,
    dims: Vector3<f32>,
) -> Option<(f32, f32)> {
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

/// A segment waiting in a tracer's queue: window-local voxel units, both
/// ends in `[0, dims]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Segment {
    a: [f32; 3],
    b: [f32; 3],
    /// Record `b`'s voxel as an endpoint.
    hit_end: bool,
}

/// Per-scan scratch of one tracer (see the module docs): the marks, all zero
/// between scans, and the queue of segments not traced yet, empty between
/// scans.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ScanMarks {
    pub(crate) dims: [i32; 3],
    /// One byte per window voxel, local layout (padded to a power of two).
    pub(crate) marks: Vec<u8>,
    /// Queued segments by major axis (x, y, z).
    queue: [Vec<Segment>; 3],
    /// Scratch of the counting sort by slab count: the order of one axis'
    /// queue, and the count of each slab count.
    order: Vec<u32>,
    counts: Vec<u32>,
}

impl ScanMarks {
    pub(crate) fn new(dims: [i32; 3]) -> Self {
        let n = dims[0] as usize * dims[1] as usize * dims[2] as usize;
        ScanMarks {
            dims,
            // A power of two, so that the traversal's stores index with a
            // mask and need no bounds check; only the first `n` are used.
            marks: vec![0; n.next_power_of_two()],
            queue: Default::default(),
            order: Vec::new(),
            counts: Vec::new(),
        }
    }

    #[cfg(test)]
    pub(crate) fn is_clear(&self) -> bool {
        self.marks.iter().all(|&m| m == 0) && self.queue.iter().all(Vec::is_empty)
    }

    pub(crate) fn clear(&mut self) {
        self.marks.fill(0);
        for q in &mut self.queue {
            q.clear();
        }
    }

    /// Stamps the endpoints recorded by a tracer; called once per scan after
    /// all rays, so that hits override the free marks.
    pub(crate) fn stamp_hits(&mut self, hits: &mut Vec<u32>) {
        for &h in hits.iter() {
            if let Some(m) = self.marks.get_mut(h as usize) {
                *m |= HIT_MARK;
            }
        }
        hits.clear();
    }
}

/// Traces segments into a [`ScanMarks`], collecting the endpoints.
pub(crate) struct RayTracer<'a> {
    pub(crate) marks: &'a mut ScanMarks,
    /// Local indices of the endpoint voxels traced so far (may repeat).
    pub(crate) hits: &'a mut Vec<u32>,
}

impl RayTracer<'_> {
    /// Traces one segment at once, as [`RayTracer::queue`] and
    /// [`RayTracer::flush`] do (tests).
    #[cfg(test)]
    pub(crate) fn cast(&mut self, a: Vector3<f32>, b: Vector3<f32>, hit_end: bool) {
        self.queue(a, b, hit_end);
        self.flush();
    }

    /// Queues the segment `a → b`: the next [`RayTracer::flush`] marks every
    /// voxel it passes through free, and records `b`'s voxel as an endpoint
    /// when `hit_end`. Both ends must already lie in `[0, dims]` (see
    /// [`clip_segment`]).
    ///
    /// The voxels are those of the Amanatides–Woo traversal, organised by
    /// slabs of the *major* axis (the one with the largest extent): the minor
    /// axes change by at most one cell per slab, so a slab holds its entry
    /// voxel, its exit voxel and, in the rare slab where both minor axes
    /// change, one middle voxel on the side of the minor boundary the ray
    /// crosses first. Minor coordinates are mirrored so that they increase
    /// along the ray and carried in 40.24 fixed point: one integer add per
    /// slab, a cell is a shift, the middle-voxel test is an exact integer
    /// comparison. The major axis runs over exactly `|v1 - v0| + 1` slabs and
    /// the minors are clamped to their end values, so the traversal never
    /// leaves the box spanned by the end voxels, whatever the round-off.
    #[inline]
    pub(crate) fn queue(&mut self, a: Vector3<f32>, b: Vector3<f32>, hit_end: bool) {
        let ad = (b - a).abs();
        // The same major axis as a per-ray dispatch would pick (ties go to x, then y).
        let axis = if ad.x >= ad.y && ad.x >= ad.z {
            0
        } else if ad.y >= ad.z {
            1
        } else {
            2
        };
        if let Some(q) = self.marks.queue.get_mut(axis) {
            q.push(Segment {
                a: a.to_array(),
                b: b.to_array(),
                hit_end,
            });
        }
    }

    /// Traces every queued segment and empties the queue. The marks are a
    /// set, so the order does not change the result: the segments of each
    /// major axis are traced in order of slab count, [`LANES`] at a time in
    /// lock-step (see [`lockstep_slabs`]).
    pub(crate) fn flush(&mut self) {
        isa::dispatch(Flush(self));
    }

    #[inline(always)]
    fn flush_axis<const M: usize, const P: usize, const Q: usize>(&mut self) {
        let ScanMarks {
            dims,
            marks,
            queue,
            order,
            counts,
        } = &mut *self.marks;
        let dims = *dims;
        let Some(segments) = queue.get_mut(M) else {
            return;
        };
        if segments.is_empty() {
            return;
        }
        // Counting sort by slab count, so that lanes traced together end together.
        let slabs = |s: &Segment| (cell(s.b[M], dims[M]) - cell(s.a[M], dims[M])).unsigned_abs();
        counts.clear();
        counts.resize(dims[M].max(1) as usize + 1, 0);
        for s in segments.iter() {
            if let Some(c) = counts.get_mut(slabs(s) as usize) {
                *c += 1;
            }
        }
        let mut start = 0u32;
        for c in counts.iter_mut() {
            let n = *c;
            *c = start;
            start += n;
        }
        order.clear();
        order.resize(segments.len(), 0);
        for (i, s) in segments.iter().enumerate() {
            if let Some(c) = counts.get_mut(slabs(s) as usize) {
                if let Some(o) = order.get_mut(*c as usize) {
                    *o = i as u32;
                }
                *c += 1;
            }
        }
        let marks = &mut marks[..];
        let mut groups = order.chunks_exact(LANES);
        for group in groups.by_ref() {
            let mut walks = [Walk::default(); LANES];
            for (w, &i) in walks.iter_mut().zip(group) {
                if let Some(s) = segments.get(i as usize) {
                    *w = begin::<M, P, Q>(marks, dims, s.a, s.b);
                }
            }
            let shared = walks.iter().map(|w| w.interior).min().unwrap_or(0);
            if shared > 0 {
                let mut lanes = Lanes::from_walks(&walks);
                lockstep_slabs(marks, &mut lanes, shared);
                lanes.advance(&mut walks, shared);
            }
            for (w, &i) in walks.iter().zip(group) {
                let end = finish(marks, w);
                if segments.get(i as usize).is_some_and(|s| s.hit_end) {
                    self.hits.push(end as u32);
                }
            }
        }
        for &i in groups.remainder() {
            if let Some(s) = segments.get(i as usize) {
                let walk = begin::<M, P, Q>(marks, dims, s.a, s.b);
                let end = finish(marks, &walk);
                if s.hit_end {
                    self.hits.push(end as u32);
                }
            }
        }
        segments.clear();
    }
}

/// Fractional bits of the fixed-point minor coordinates (1/2^24 voxel).
pub(super) const FIX_BITS: u32 = 24;
const FIX_ONE: f64 = (1u64 << FIX_BITS) as f64;

/// Floor of a window-local coordinate, clamped to `[0, dim)`. Coordinates are
/// `>= 0` up to round-off, so truncation is floor; `max` also maps NaN to 0.
#[inline(always)]
pub(super) fn cell(v: f32, dim: i32) -> i32 {
    (v.max(0.0) as i32).min(dim - 1)
}

/// A minor axis of one ray, mirrored so that its coordinate `u` increases.
#[derive(Clone, Copy, Default)]
pub(super) struct Minor {
    /// Fixed-point `u` where the ray enters the segment.
    pub(super) start: i64,
    /// Fixed-point `u` at the first major boundary.
    pub(super) next: i64,
    /// Fixed-point increase of `u` per major slab (`0 ..= 2^24`).
    pub(super) step: i64,
    /// Fixed-point `u` at the segment's end.
    pub(super) end: i64,
    /// Index of mirrored cell 0 and index stride per mirrored cell.
    pub(super) offset: isize,
    pub(super) stride: isize,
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
    pub(super) fn new(
        a: f32,
        b: f32,
        dim: i32,
        stride: isize,
        inv_major_len: f64,
        first: f64,
    ) -> Self {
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
pub(super) fn slab(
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
pub(super) struct Interior {
    pub(super) entry: isize,
    pub(super) base: isize,
    pub(super) base_end: isize,
    pub(super) step_m: isize,
    pub(super) pu: i64,
    pub(super) qu: i64,
    pub(super) step_p: i64,
    pub(super) step_q: i64,
    pub(super) stride_p: isize,
    pub(super) stride_q: isize,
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
pub(super) fn interior_slabs(marks: &mut [u8], s: Interior) -> (isize, i64, i64) {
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

/// [`RayTracer::flush`] as a kernel of the instruction-set dispatch.
struct Flush<'t, 'a>(&'t mut RayTracer<'a>);

impl isa::Kernel for Flush<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn run(self) {
        self.0.flush_axis::<0, 1, 2>();
        self.0.flush_axis::<1, 0, 2>();
        self.0.flush_axis::<2, 0, 1>();
    }
}

/// Where a ray's traversal stands between two slabs.
#[derive(Clone, Copy, Default)]
struct Walk {
    /// Entry voxel of the next slab.
    entry: isize,
    /// Index of the next slab's major coordinate with mirrored minor cell 0.
    base: isize,
    /// Index step from one slab to the next.
    step_m: isize,
    /// Fixed-point minor coordinates where the next slab is entered.
    pu: i64,
    qu: i64,
    p: Minor,
    q: Minor,
    /// Interior slabs left before the last one.
    interior: usize,
}

/// Starts the slab traversal of [`RayTracer::cast`] with major axis `M` and
/// minor axes `P`, `Q` fixed at compile time: marks the first slab (unless
/// it is also the last) and returns where the walk stands.
///
/// A slab's exit voxel is `base + cell_p * stride_p + cell_q * stride_q`;
/// the next entry is the exit moved one major step; both minors changed
/// exactly when the exit is `stride_p + stride_q` away from the entry (the
/// strides are distinct and non-zero because every window axis has at least
/// two voxels).
#[inline(always)]
fn begin<const M: usize, const P: usize, const Q: usize>(
    marks: &mut [u8],
    dims: [i32; 3],
    a: [f32; 3],
    b: [f32; 3],
) -> Walk {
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
    let base = m0 as isize * strides[M] + p.offset + q.offset;
    let cell_index = |u: i64, minor: &Minor| (u >> FIX_BITS) as isize * minor.stride;
    let entry = base + cell_index(p.start, &p) + cell_index(q.start, &q);
    let n = (m1 - m0).unsigned_abs() as usize;
    let walk = Walk {
        entry,
        base,
        step_m,
        pu: p.start,
        qu: q.start,
        p,
        q,
        interior: 0,
    };
    if n == 0 {
        // One slab, first and last: `finish` marks it.
        return walk;
    }
    // First slab: entered at the segment's start.
    let (pu, qu) = (p.next, q.next);
    let exit = slab(marks, mask, &p, &q, entry, p.start, q.start, pu, qu);
    Walk {
        entry: exit + step_m,
        base: base + step_m,
        pu,
        qu,
        interior: n - 1,
        ..walk
    }
}

/// Marks the interior slabs a walk has left and its last slab; returns the
/// local index of the end voxel.
#[inline(always)]
fn finish(marks: &mut [u8], w: &Walk) -> isize {
    let mask = marks.len().wrapping_sub(1);
    let (mut entry, mut pu, mut qu) = (w.entry, w.pu, w.qu);
    if w.interior > 0 {
        (entry, pu, qu) = interior_slabs(
            marks,
            Interior {
                entry,
                base: w.base,
                base_end: w.base + w.interior as isize * w.step_m,
                step_m: w.step_m,
                pu,
                qu,
                step_p: w.p.step,
                step_q: w.q.step,
                stride_p: w.p.stride,
                stride_q: w.q.stride,
            },
        );
    }
    // Last slab: left at the segment's end.
    slab(marks, mask, &w.p, &w.q, entry, pu, qu, w.p.end, w.q.end)
}

/// Rays traced together by [`lockstep_slabs`].
pub(crate) const LANES: usize = 8;

/// The fractional part of a fixed-point coordinate.
const FRAC_MASK: u32 = (1 << FIX_BITS) - 1;

/// The interior slabs of [`LANES`] rays, one slab of every ray per step,
/// in 32-bit lanes: the minor coordinates keep only their fractional part
/// (a carry out of it is a cell change), voxel indices wrap modulo 2^32
/// (they are window indices, < 2^26, at every store) and negative strides
/// are two's complement. Per slab and ray: the same voxels as
/// [`interior_slabs`], computed without a branch (the middle voxel is
/// stored always, as the entry voxel again when only one minor changed), so
/// that the per-lane arithmetic is the same for all lanes and vectorises.
#[derive(Clone, Copy)]
struct Lanes {
    entry: [u32; LANES],
    frac_p: [u32; LANES],
    frac_q: [u32; LANES],
    step_p: [u32; LANES],
    step_q: [u32; LANES],
    stride_p: [u32; LANES],
    stride_q: [u32; LANES],
    step_m: [u32; LANES],
}

impl Lanes {
    fn from_walks(walks: &[Walk; LANES]) -> Self {
        let lane =
            |f: &dyn Fn(&Walk) -> u32| -> [u32; LANES] { std::array::from_fn(|l| f(&walks[l])) };
        Lanes {
            entry: lane(&|w| w.entry as u32),
            frac_p: lane(&|w| (w.pu as u32) & FRAC_MASK),
            frac_q: lane(&|w| (w.qu as u32) & FRAC_MASK),
            step_p: lane(&|w| w.p.step as u32),
            step_q: lane(&|w| w.q.step as u32),
            stride_p: lane(&|w| w.p.stride as u32),
            stride_q: lane(&|w| w.q.stride as u32),
            step_m: lane(&|w| w.step_m as u32),
        }
    }

    /// Moves each walk past the `slabs` interior slabs the lanes traced.
    fn advance(&self, walks: &mut [Walk; LANES], slabs: usize) {
        for (l, w) in walks.iter_mut().enumerate() {
            let k = slabs as i64;
            w.entry = self.entry[l] as isize;
            w.pu += k * w.p.step;
            w.qu += k * w.q.step;
            w.base += slabs as isize * w.step_m;
            w.interior -= slabs;
        }
    }
}

#[inline(always)]
fn lockstep_slabs(marks: &mut [u8], lanes: &mut Lanes, slabs: usize) {
    // `marks` is not empty, so `v & mask` is always in bounds.
    let Some(mask) = marks.len().checked_sub(1) else {
        return;
    };
    const ONE: u32 = 1 << FIX_BITS;
    for _ in 0..slabs {
        let mut voxels = [[0u32; LANES]; 3];
        // One index into a dozen parallel lane arrays: the form the
        // vectoriser turns into one vector operation per array.
        #[allow(clippy::needless_range_loop)]
        for l in 0..LANES {
            let (fp_in, fq_in) = (lanes.frac_p[l], lanes.frac_q[l]);
            let fp = fp_in + lanes.step_p[l];
            let fq = fq_in + lanes.step_q[l];
            let (cp, cq) = (fp >> FIX_BITS, fq >> FIX_BITS);
            lanes.frac_p[l] = fp & FRAC_MASK;
            lanes.frac_q[l] = fq & FRAC_MASK;
            let entry = lanes.entry[l];
            let exit = entry
                .wrapping_add(lanes.stride_p[l] & cp.wrapping_neg())
                .wrapping_add(lanes.stride_q[l] & cq.wrapping_neg());
            // `middle`: distances to the two boundaries over the slopes,
            // cross-multiplied (< 2^48).
            let p_first = u64::from(ONE - fp_in) * u64::from(lanes.step_q[l])
                < u64::from(ONE - fq_in) * u64::from(lanes.step_p[l]);
            let side = if p_first {
                lanes.stride_p[l]
            } else {
                lanes.stride_q[l]
            };
            let middle = entry.wrapping_add(side & (cp & cq).wrapping_neg());
            voxels[0][l] = entry;
            voxels[1][l] = exit;
            voxels[2][l] = middle;
            lanes.entry[l] = exit.wrapping_add(lanes.step_m[l]);
        }
        for l in 0..LANES {
            marks[voxels[0][l] as usize & mask] = FREE_MARK;
            marks[voxels[1][l] as usize & mask] = FREE_MARK;
            marks[voxels[2][l] as usize & mask] = FREE_MARK;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Traces into a small grid and returns the marked local voxels with
    /// their marks.
    fn trace(a: Vector3<f32>, b: Vector3<f32>, dims: Vector3<i32>) -> Vec<(Vector3<i32>, u8)> {
        let mut marks = ScanMarks::new(dims.to_array());
        let mut hits = Vec::new();
        RayTracer {
            marks: &mut marks,
            hits: &mut hits,
        }
        .cast(a, b, true);
        marks.stamp_hits(&mut hits);
        let mut out = Vec::new();
        for (i, &m) in marks.marks.iter().enumerate() {
            if m != 0 {
                let i = i as i32;
                out.push((
                    Vector3::<i32>::new(i % dims.x, (i / dims.x) % dims.y, i / (dims.x * dims.y)),
                    m,
                ));
            }
        }
        out
    }

    /// Whether the segment a→b passes through the (slightly grown) unit box at `v`.
    fn segment_touches_voxel(a: Vector3<f32>, b: Vector3<f32>, v: Vector3<i32>) -> bool {
        let lo = v.map(|c| c as f32) - Vector3::<f32>::repeat(1e-4);
        let hi = v.map(|c| c as f32) + Vector3::<f32>::repeat(1.0 + 1e-4);
        clip_segment(a - lo, b - lo, hi - lo).is_some()
    }

    #[test]
    fn traversal_is_connected_and_exact() {
        let dims = Vector3::<i32>::new(16, 12, 9);
        let cases = [
            (
                Vector3::<f32>::new(0.5, 0.5, 0.5),
                Vector3::<f32>::new(15.2, 11.7, 8.9),
            ),
            (
                Vector3::<f32>::new(14.9, 1.1, 7.3),
                Vector3::<f32>::new(0.2, 10.6, 0.4),
            ),
            (
                Vector3::<f32>::new(3.3, 6.0, 4.5),
                Vector3::<f32>::new(3.3, 6.0, 4.5),
            ),
            (
                Vector3::<f32>::new(8.0, 2.5, 1.5),
                Vector3::<f32>::new(8.0, 9.5, 1.5),
            ),
        ];
        for (a, b) in cases {
            let marked = trace(a, b, dims);
            let end = b.floor().map(|c| c as i32);
            let n_expected = (end - a.floor().map(|c| c as i32)).abs().sum() as usize + 1;
            assert_eq!(marked.len(), n_expected, "one voxel per step");
            for (v, m) in &marked {
                assert!(segment_touches_voxel(a, b, *v), "{v} is off the segment");
                let want = if *v == end {
                    HIT_MARK | FREE_MARK
                } else {
                    FREE_MARK
                };
                assert_eq!(*m, want, "voxel {v}");
            }
        }
    }

    #[test]
    fn clip_rejects_misses_and_clips_crossings() {
        let dims = Vector3::<f32>::new(10.0, 10.0, 4.0);
        assert!(clip_segment(
            Vector3::<f32>::new(-5.0, 1.0, 1.0),
            Vector3::<f32>::new(-1.0, 2.0, 1.0),
            dims
        )
        .is_none());
        let (t0, t1) = clip_segment(
            Vector3::<f32>::new(-5.0, 5.0, 2.0),
            Vector3::<f32>::new(15.0, 5.0, 2.0),
            dims,
        )
        .unwrap_or_default();
        assert!((t0 - 0.25).abs() < 1e-6 && (t1 - 0.75).abs() < 1e-6);
        let nan = Vector3::<f32>::new(f32::NAN, 1.0, 1.0);
        assert!(clip_segment(nan, Vector3::<f32>::repeat(1.0), dims).is_none());
    }
}

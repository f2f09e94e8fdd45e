//! The front end: a collision-free guide path from the UAV to the goal
//! (straight line when it is free, otherwise a bounded A* over the map's
//! voxels, shortened by line-of-sight), polyline arithmetic, segment checks
//! and the search for a navigable point near a goal that is not.
//!
//! "Collision-free" is the map's inflated test everywhere in the planner: a
//! point is blocked when [`OccupancyMap::is_inflated_occupied`]. Unknown space
//! is not blocked (Ego-Planner's optimistic convention; the map fills in at
//! 10 Hz and every update triggers a replan). A path that *starts* blocked —
//! the UAV sits in the inflation of a new obstacle, or on the ground before
//! take-off — may leave the blocked region it starts in, but not re-enter
//! blocked space afterwards (the *escape* rule).

use crate::geometry::{Componentwise, FloatComponentwise};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::Vector3;

use super::field::ClearanceField;
use crate::occupancy::OccupancyMap;

/// The blocked test of guide paths: the map's inflation, optionally widened
/// by a clearance margin (nearest occupied voxel centre closer than
/// `inflation + margin`) so that guide paths keep away from obstacles.
pub(crate) struct Checker<'a> {
    pub(crate) map: &'a OccupancyMap,
    widened: Option<(&'a mut ClearanceField, f64)>,
}

impl<'a> Checker<'a> {
    /// The plain inflated test.
    pub(crate) fn plain(map: &'a OccupancyMap) -> Self {
        Checker { map, widened: None }
    }

    /// The inflated test widened by `margin_m` (the field must be synced).
    pub(crate) fn widened(
        map: &'a OccupancyMap,
        field: &'a mut ClearanceField,
        margin_m: f64,
    ) -> Self {
        let cap = map.config().inflation_radius_m + margin_m;
        Checker {
            map,
            widened: (margin_m > 0.0).then_some((field, cap)),
        }
    }

    /// Whether `p` is blocked.
    pub(crate) fn inflated(&mut self, p: Vector3<f64>) -> bool {
        if self.map.is_inflated_occupied(p) {
            return true;
        }
        match &mut self.widened {
            Some((field, cap)) => field.nearest(self.map, p, *cap).is_some(),
            None => false,
        }
    }
}

/// A polyline with cumulative arc length.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Polyline {
    points: Vec<Vector3<f64>>,
    cumulative: Vec<f64>,
}

impl Polyline {
    /// A polyline through `points`, dropping consecutive near-duplicates.
    pub(crate) fn new(points: impl IntoIterator<Item = Vector3<f64>>) -> Self {
        let mut out = Polyline::default();
        for p in points {
            match out.points.last() {
                Some(&last) => {
                    let d = (p - last).norm();
                    if d > 1e-6 {
                        let total = out.length() + d;
                        out.points.push(p);
                        out.cumulative.push(total);
                    }
                }
                None => {
                    out.points.push(p);
                    out.cumulative.push(0.0);
                }
            }
        }
        out
    }

    pub(crate) fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    pub(crate) fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    pub(crate) fn last(&self) -> Option<Vector3<f64>> {
        self.points.last().copied()
    }

    /// Point at arc length `s` (clamped).
    pub(crate) fn point_at(&self, s: f64) -> Vector3<f64> {
        let Some(&first) = self.points.first() else {
            return Vector3::zeros();
        };
        if s.is_nan() || s <= 0.0 {
            return first;
        }
        let i = self.cumulative.partition_point(|&c| c < s);
        if i >= self.points.len() {
            return self.points[self.points.len() - 1];
        }
        if i == 0 {
            return first;
        }
        let (a, b) = (self.points[i - 1], self.points[i]);
        let (ca, cb) = (self.cumulative[i - 1], self.cumulative[i]);
        a + (b - a) * ((s - ca) / (cb - ca))
    }

    /// Unit tangent at arc length `s` (zero for a single point).
    pub(crate) fn tangent_at(&self, s: f64) -> Vector3<f64> {
        let n = self.points.len();
        if n < 2 {
            return Vector3::zeros();
        }
        let i = self.cumulative.partition_point(|&c| c <= s).clamp(1, n - 1);
        (self.points[i] - self.points[i - 1])
            .try_normalize(0.0)
            .unwrap_or_default()
    }

    /// The part from arc length `from` to `to`.
    pub(crate) fn sub(&self, from: f64, to: f64) -> Polyline {
        let (from, to) = (from.max(0.0), to.min(self.length()));
        let mut pts = vec![self.point_at(from)];
        for (p, &c) in self.points.iter().zip(&self.cumulative) {
            if c > from && c < to {
                pts.push(*p);
            }
        }
        pts.push(self.point_at(to));
        Polyline::new(pts)
    }

    /// Arc length of the point of the polyline nearest to `p`, and the distance.
    pub(crate) fn project(&self, p: Vector3<f64>) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        if self.points.len() == 1 {
            return (0.0, (p - self.points[0]).norm());
        }
        for i in 1..self.points.len() {
            let (a, b) = (self.points[i - 1], self.points[i]);
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            let d = (p - (a + ab * t)).norm();
            if d < best.1 {
                best = (self.cumulative[i - 1] + t * ab.norm(), d);
            }
        }
        best
    }
}

/// Two rounds of Chaikin corner cutting, each cut at most `max_cut_m` from a
/// corner: the initial guess then turns gradually instead of demanding an
/// acceleration spike at each A* corner. Endpoints are kept.
pub(crate) fn cut_corners(line: &Polyline, max_cut_m: f64) -> Polyline {
    let mut pts = line.points().to_vec();
    for _ in 0..2 {
        if pts.len() < 3 {
            break;
        }
        let mut out = vec![pts[0]];
        for i in 1..pts.len() - 1 {
            let (a, b, c) = (pts[i - 1], pts[i], pts[i + 1]);
            let back = (a - b).norm();
            let fwd = (c - b).norm();
            let cut_in = (0.25 * back).min(max_cut_m);
            let cut_out = (0.25 * fwd).min(max_cut_m);
            out.push(b + (a - b).try_normalize(0.0).unwrap_or_default() * cut_in);
            out.push(b + (c - b).try_normalize(0.0).unwrap_or_default() * cut_out);
        }
        out.push(pts[pts.len() - 1]);
        pts = out;
    }
    Polyline::new(pts)
}

/// Points along the segment `a → b`, one inside each voxel of the grid of
/// size `voxel_m` it passes through, in order, each with its fraction of the
/// way: `a`, the midpoint of every piece between two crossings of voxel
/// faces, and `b`. The inflated set is a union of voxels, so a check at a
/// fixed step can step over a voxel whose corner the segment clips; this
/// one cannot.
pub(crate) fn voxel_walk(
    a: Vector3<f64>,
    b: Vector3<f64>,
    voxel_m: f64,
) -> Vec<(f64, Vector3<f64>)> {
    let d = b - a;
    let mut cuts = vec![0.0, 1.0];
    for axis in 0..3 {
        let (from, span) = (a[axis] / voxel_m, d[axis] / voxel_m);
        if span.abs() < 1e-12 {
            continue;
        }
        let (lo, hi) = (from.min(from + span), from.max(from + span));
        let mut plane = lo.floor() + 1.0;
        while plane < hi {
            cuts.push((plane - from) / span);
            plane += 1.0;
        }
    }
    cuts.sort_by(f64::total_cmp);
    let mut out = vec![(0.0, a)];
    for w in cuts.windows(2) {
        if w[1] > w[0] {
            let t = 0.5 * (w[0] + w[1]);
            out.push((t, a + d * t));
        }
    }
    out.push((1.0, b));
    out
}

/// How far from its start a path may stay in inflated space (escape rule), m.
pub(crate) const ESCAPE_RADIUS_M: f64 = 1.0;

/// The escape rule along one path: inflated (not occupied) space is allowed
/// within [`ESCAPE_RADIUS_M`] of the start until the path first reaches free
/// space; occupied space only in the start's own voxel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Escape {
    origin: Vector3<f64>,
    active: bool,
}

impl Escape {
    /// The rule for a path starting at `origin` (active when it is blocked).
    pub(crate) fn from(ck: &mut Checker<'_>, origin: Vector3<f64>) -> Self {
        Escape {
            origin,
            active: ck.inflated(origin),
        }
    }

    /// Whether `p`, the next point along the path, is blocked.
    pub(crate) fn blocked(&mut self, ck: &mut Checker<'_>, p: Vector3<f64>) -> bool {
        if !ck.inflated(p) {
            self.active = false;
            return false;
        }
        if !self.active || (p - self.origin).norm() > ESCAPE_RADIUS_M {
            return true;
        }
        let map = ck.map;
        map.is_occupied(p) && map.voxel_of(p) != map.voxel_of(self.origin)
    }
}

/// Whether the segment `a → b` is free, advancing `escape` along it.
pub(crate) fn segment_free(
    ck: &mut Checker<'_>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    escape: &mut Escape,
) -> bool {
    voxel_walk(a, b, ck.map.voxel_size_m())
        .into_iter()
        .all(|(_, p)| !escape.blocked(ck, p))
}

/// Whether a whole polyline is free under the escape rule from its start.
pub(crate) fn polyline_free(ck: &mut Checker<'_>, line: &Polyline) -> bool {
    let Some(&origin) = line.points().first() else {
        return true;
    };
    let mut escape = Escape::from(ck, origin);
    line.points()
        .windows(2)
        .all(|w| segment_free(ck, w[0], w[1], &mut escape))
}

/// Why A* found no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum GuideFailure {
    /// The start or the goal is outside the map window.
    OutsideWindow,
    /// Every cell reachable within the search box was expanded, and none of
    /// them is navigable (nowhere to stop short).
    NoPath,
    /// The expansion cap was reached first.
    ExpansionCap,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    idx: u32,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f; ties by index for determinism.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.idx.cmp(&self.idx))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Weighted A*: paths at most 1.5× the shortest, for an order of magnitude
/// fewer expansions in clutter (the optimiser straightens the guide anyway).
const HEURISTIC_WEIGHT: f64 = 1.5;

const CLOSED: u8 = 1;
const BLOCK_KNOWN: u8 = 2;
const BLOCKED: u8 = 4;

/// Reusable A* buffers over a box of map voxels.
#[derive(Debug, Clone, Default)]
pub(crate) struct AStar {
    stamp: Vec<u32>,
    generation: u32,
    g: Vec<f64>,
    parent: Vec<u32>,
    flags: Vec<u8>,
    heap: BinaryHeap<Open>,
    /// Expansions of the last search.
    pub(crate) expansions: usize,
}

impl AStar {
    /// A voxel path (as a shortened polyline) from `start` to `goal`, both
    /// inside the window, and whether it reaches the goal. Inflated (not
    /// occupied) voxels within [`ESCAPE_RADIUS_M`] of the start are
    /// traversable (escape rule). When the goal cannot be reached (or the
    /// expansion cap is hit) the path ends at the expanded navigable voxel
    /// nearest to the goal: the plan stops short on the way.
    pub(crate) fn search(
        &mut self,
        ck: &mut Checker<'_>,
        start: Vector3<f64>,
        goal: Vector3<f64>,
        margin_m: f64,
        max_expansions: usize,
    ) -> Result<(Polyline, bool), GuideFailure> {
        let map = ck.map;
        self.expansions = 0;
        let (Some(sv), Some(gv)) = (map.voxel_of(start), map.voxel_of(goal)) else {
            return Err(GuideFailure::OutsideWindow);
        };
        let (wmin, wmax) = map.window_voxels();
        let margin = (margin_m / map.voxel_size_m()).ceil() as i32;
        let bmin = sv.inf(&gv).add_scalar(-margin).sup(&wmin);
        let bmax = sv.sup(&gv).add_scalar(margin + 1).inf(&wmax);
        let dims = bmax - bmin;
        let n = dims.x as usize * dims.y as usize * dims.z as usize;
        if self.stamp.len() < n {
            self.stamp.resize(n, 0);
            self.g.resize(n, 0.0);
            self.parent.resize(n, 0);
            self.flags.resize(n, 0);
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.fill(0);
            self.generation = 1;
        }
        let generation = self.generation;
        let index = |v: Vector3<i32>| -> u32 {
            let l = v - bmin;
            (l.x + dims.x * (l.y + dims.y * l.z)) as u32
        };
        let voxel_of_index = |i: u32| -> Vector3<i32> {
            let i = i as i32;
            Vector3::<i32>::new(i % dims.x, (i / dims.x) % dims.y, i / (dims.x * dims.y)) + bmin
        };
        let escape_sq = (ESCAPE_RADIUS_M / map.voxel_size_m()).powi(2);
        let h = |v: Vector3<i32>| (v - gv).map(f64::from).norm();
        self.heap.clear();
        let (si, gi) = (index(sv), index(gv));
        self.stamp[si as usize] = generation;
        self.g[si as usize] = 0.0;
        self.parent[si as usize] = si;
        self.flags[si as usize] = 0;
        self.heap.push(Open { f: h(sv), idx: si });
        let mut neighbours = Vec::with_capacity(26);
        for z in -1..=1 {
            for y in -1..=1 {
                for x in -1..=1 {
                    if (x, y, z) != (0, 0, 0) {
                        let d = Vector3::<i32>::new(x, y, z);
                        neighbours.push((d, d.map(f64::from).norm()));
                    }
                }
            }
        }
        let mut found = false;
        // Nearest expanded navigable voxel to the goal (for stopping short).
        let mut best: Option<(f64, u32)> = None;
        while let Some(Open { idx, .. }) = self.heap.pop() {
            let iu = idx as usize;
            if self.flags[iu] & CLOSED != 0 {
                continue;
            }
            self.flags[iu] |= CLOSED;
            if idx == gi {
                found = true;
                break;
            }
            let v = voxel_of_index(idx);
            let hv = h(v);
            if best.is_none_or(|(b, _)| hv < b) && map.is_navigable(map.voxel_center(v)) {
                best = Some((hv, idx));
            }
            self.expansions += 1;
            if self.expansions > max_expansions {
                break;
            }
            let gv_here = self.g[iu];
            for &(d, cost) in &neighbours {
                let w = v + d;
                if w.any_lt(&bmin) || w.any_ge(&bmax) {
                    continue;
                }
                let wi = index(w);
                let wu = wi as usize;
                if self.stamp[wu] != generation {
                    self.stamp[wu] = generation;
                    self.flags[wu] = 0;
                    self.g[wu] = f64::INFINITY;
                }
                if self.flags[wu] & CLOSED != 0 {
                    continue;
                }
                if self.flags[wu] & BLOCK_KNOWN == 0 {
                    let c = map.voxel_center(w);
                    let blocked = ck.inflated(c)
                        && ((w - sv).map(f64::from).norm_squared() > escape_sq
                            || map.is_occupied(c))
                        && wi != gi;
                    self.flags[wu] |= BLOCK_KNOWN | if blocked { BLOCKED } else { 0 };
                }
                if self.flags[wu] & BLOCKED != 0 {
                    continue;
                }
                let g_new = gv_here + cost;
                if g_new < self.g[wu] {
                    self.g[wu] = g_new;
                    self.parent[wu] = idx;
                    self.heap.push(Open {
                        f: g_new + h(w) * HEURISTIC_WEIGHT,
                        idx: wi,
                    });
                }
            }
        }
        let end = if found {
            gi
        } else {
            match best {
                Some((_, b)) => b,
                None if self.expansions > max_expansions => return Err(GuideFailure::ExpansionCap),
                None => return Err(GuideFailure::NoPath),
            }
        };
        let mut voxels = vec![end];
        let mut cur = end;
        while cur != si {
            cur = self.parent[cur as usize];
            voxels.push(cur);
        }
        voxels.reverse();
        let mut points: Vec<Vector3<f64>> = voxels
            .iter()
            .map(|&i| map.voxel_center(voxel_of_index(i)))
            .collect();
        if let Some(p) = points.first_mut() {
            *p = start;
        }
        if let (true, Some(p)) = (found, points.last_mut()) {
            *p = goal;
        }
        Ok((shorten(ck, &points), found))
    }
}

/// Greedy line-of-sight shortening of a free point path (escape rule at its
/// start).
pub(crate) fn shorten(ck: &mut Checker<'_>, points: &[Vector3<f64>]) -> Polyline {
    if points.len() <= 2 {
        return Polyline::new(points.iter().copied());
    }
    let mut out = vec![points[0]];
    let mut i = 0;
    let mut escape = Escape::from(ck, points[0]);
    while i + 1 < points.len() {
        let mut j = i + 1;
        let mut at_j = escape;
        segment_free(ck, points[i], points[j], &mut at_j);
        while j + 1 < points.len() {
            let mut trial = escape;
            if !segment_free(ck, points[i], points[j + 1], &mut trial) {
                break;
            }
            j += 1;
            at_j = trial;
        }
        out.push(points[j]);
        escape = at_j;
        i = j;
    }
    Polyline::new(out)
}

/// A navigable voxel centre within `radius_m` of `goal` (known free, not
/// inflated), the nearest to it; among equally near ones, the nearest to
/// `toward` (the UAV), so the goal moves to the approach side.
pub(crate) fn nearest_navigable(
    map: &OccupancyMap,
    goal: Vector3<f64>,
    toward: Vector3<f64>,
    radius_m: f64,
) -> Option<Vector3<f64>> {
    let vox = map.voxel_size_m();
    let r = (radius_m / vox).ceil() as i32;
    let center = (goal / vox).floor().map(|c| c as i32);
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for z in -r..=r {
        for y in -r..=r {
            for x in -r..=r {
                let c = map.voxel_center(center + Vector3::<i32>::new(x, y, z));
                let d = (c - goal).norm();
                if d > radius_m || !map.is_navigable(c) {
                    continue;
                }
                // Distance first (quantised to a voxel), then approach side.
                let score = (d / vox).round() * 1e3 + (c - toward).norm();
                if best.is_none_or(|(s, _)| score < s) {
                    best = Some((score, c));
                }
            }
        }
    }
    best.map(|(_, c)| c)
}

/// Step between the samples of [`last_navigable_before_blocked`], as a
/// fraction of the voxel.
const SAMPLE_FRACTION: f64 = 0.5;

/// The last navigable point of `line` before its first blocked or unknown
/// point, scanning from the start; `None` when none is navigable.
pub(crate) fn last_navigable_before_blocked(
    map: &OccupancyMap,
    line: &Polyline,
) -> Option<Vector3<f64>> {
    let step = map.voxel_size_m() * SAMPLE_FRACTION;
    let n = (line.length() / step).ceil().max(1.0) as usize;
    let mut last = None;
    let mut left_start = false;
    for k in 0..=n {
        let p = line.point_at(line.length() * k as f64 / n as f64);
        if map.is_navigable(p) {
            last = Some(p);
            left_start = true;
        } else if left_start {
            break;
        }
    }
    last
}

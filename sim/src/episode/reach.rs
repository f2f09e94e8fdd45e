//! Reachability and the reference shortest path (the ℓ of SPL) in the true,
//! static scene.
//!
//! A coarse 3D grid ([`GRID_M`]) covers the scene extent plus
//! [`BORDER_M`] on every side and the altitude band. A node is free when its
//! centre keeps [`PATH_CLEARANCE_M`] from every static obstacle surface;
//! an edge between neighbours (26-connected) is free when every point of it
//! does, which the distance function's 1-Lipschitz bound usually proves
//! without a query and sphere tracing settles otherwise. A* finds the grid
//! path; a greedy line-of-sight shortcut then pulls it taut, so the length is
//! close to the true shortest collision-free path rather than a staircase.
//! Distances are queried lazily and cached per node, so one scene's grid is
//! shared by every search in it.

use fly0_edge::geometry::FloatComponentwise;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::Vector3;

use super::{ENDPOINT_MARGIN_M, VEHICLE_RADIUS_M};
use crate::collision::CollisionWorld;

/// Grid spacing (m).
pub const GRID_M: f64 = 1.0;

/// Free border round the scene extent (m).
pub const BORDER_M: f64 = 5.0;

/// Distance from the path (the body centre) to every obstacle surface (m)
/// at grid nodes and sphere-tracing samples: the body radius plus the
/// endpoint margin, so that every endpoint can be flown to and a flight
/// along the reference path is no near miss (see [`sphere_trace`]).
pub const PATH_CLEARANCE_M: f64 = VEHICLE_RADIUS_M + ENDPOINT_MARGIN_M;

/// Smallest sphere-tracing step (m): the resolution of segment checks.
const MIN_STEP_M: f64 = 0.05;

/// Farthest node the shortcut tries to see from each node (in path nodes):
/// bounds the cost on long, winding paths.
const SHORTCUT_WINDOW: usize = 64;

/// Passes of [`Reach::relax`].
const RELAX_PASSES: usize = 30;

/// The lazily evaluated grid of one scene.
pub struct Reach<'a> {
    world: &'a CollisionWorld,
    origin: Vector3<f64>,
    dims: [usize; 3],
    band: (f64, f64),
    /// Distance of each node to the nearest obstacle; NaN until queried.
    dist: Vec<f32>,
}

impl std::fmt::Debug for Reach<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reach")
            .field("dims", &self.dims)
            .finish_non_exhaustive()
    }
}

#[derive(Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    node: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f; ties broken by node index so searches are
        // deterministic.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Length of a polyline (m).
pub fn path_length(points: &[Vector3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

impl<'a> Reach<'a> {
    /// The grid over `extent_m` (centred on the origin) and the altitude
    /// `band`.
    pub fn new(world: &'a CollisionWorld, extent_m: [f64; 2], band: (f64, f64)) -> Self {
        let half_x = 0.5 * extent_m[0].max(0.0) + BORDER_M;
        let half_y = 0.5 * extent_m[1].max(0.0) + BORDER_M;
        let count = |span: f64| ((span / GRID_M).floor().max(0.0) as usize).saturating_add(1);
        let dims = [
            count(2.0 * half_x),
            count(2.0 * half_y),
            count((band.1 - band.0).max(0.0)),
        ];
        let len = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        Reach {
            world,
            origin: Vector3::new(-half_x, -half_y, band.0),
            dims,
            band,
            dist: vec![f32::NAN; len],
        }
    }

    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    fn coords(&self, node: usize) -> (usize, usize, usize) {
        let i = node % self.dims[0];
        let j = (node / self.dims[0]) % self.dims[1];
        let k = node / (self.dims[0] * self.dims[1]);
        (i, j, k)
    }

    fn position(&self, node: usize) -> Vector3<f64> {
        let (i, j, k) = self.coords(node);
        self.origin + GRID_M * Vector3::new(i as f64, j as f64, k as f64)
    }

    fn node_dist(&mut self, node: usize) -> f64 {
        let cached = self.dist.get(node).copied().unwrap_or(f32::NAN);
        if !cached.is_nan() {
            return f64::from(cached);
        }
        let d = self.world.distance_to_obstacle(self.position(node), 0.0);
        // f32 keeps the cache small; the sub-millimetre rounding is irrelevant
        // next to the 0.5 m clearance.
        if let Some(slot) = self.dist.get_mut(node) {
            *slot = d.min(1e6) as f32;
        }
        d
    }

    fn node_free(&mut self, node: usize) -> bool {
        self.node_dist(node) >= PATH_CLEARANCE_M
    }

    /// Whether the vehicle can fly the straight segment `a`–`b`: both ends in
    /// the band and every point [`PATH_CLEARANCE_M`] from obstacles.
    pub fn segment_free(&self, a: Vector3<f64>, b: Vector3<f64>) -> bool {
        let in_band = |p: Vector3<f64>| p.z >= self.band.0 - 1e-9 && p.z <= self.band.1 + 1e-9;
        if !(a.is_finite() && b.is_finite() && in_band(a) && in_band(b)) {
            return false;
        }
        sphere_trace(self.world, a, b, PATH_CLEARANCE_M)
    }

    fn edge_free(&mut self, a: usize, b: usize) -> bool {
        let (pa, pb) = (self.position(a), self.position(b));
        let half = 0.5 * (pb - pa).norm();
        let bound = self.node_dist(a).min(self.node_dist(b)) - half;
        bound >= PATH_CLEARANCE_M || sphere_trace(self.world, pa, pb, PATH_CLEARANCE_M)
    }

    /// Free nodes near `p` that `p` sees in a straight line, nearest first.
    fn snap(&mut self, p: Vector3<f64>) -> Option<usize> {
        let rel = (p - self.origin) / GRID_M;
        let base = [rel.x.floor(), rel.y.floor(), rel.z.floor()];
        let mut candidates = Vec::new();
        for dk in -1..=2 {
            for dj in -1..=2 {
                for di in -1..=2 {
                    let c = [
                        base[0] + di as f64,
                        base[1] + dj as f64,
                        base[2] + dk as f64,
                    ];
                    let inside = c
                        .iter()
                        .zip(self.dims)
                        .all(|(v, n)| *v >= 0.0 && *v < n as f64);
                    if inside {
                        let node = self.index(c[0] as usize, c[1] as usize, c[2] as usize);
                        candidates.push((node, (self.position(node) - p).norm()));
                    }
                }
            }
        }
        candidates.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        candidates.into_iter().map(|(n, _)| n).find(|n| {
            let q = self.position(*n);
            self.node_free(*n) && self.segment_free(p, q)
        })
    }

    fn neighbours(&self, node: usize) -> Vec<usize> {
        let (i, j, k) = self.coords(node);
        let mut out = Vec::with_capacity(26);
        for dk in -1i64..=1 {
            for dj in -1i64..=1 {
                for di in -1i64..=1 {
                    if di == 0 && dj == 0 && dk == 0 {
                        continue;
                    }
                    let (ni, nj, nk) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                    let inside = ni >= 0
                        && nj >= 0
                        && nk >= 0
                        && (ni as usize) < self.dims[0]
                        && (nj as usize) < self.dims[1]
                        && (nk as usize) < self.dims[2];
                    if inside {
                        out.push(self.index(ni as usize, nj as usize, nk as usize));
                    }
                }
            }
        }
        out
    }

    /// The shortest collision-free path from `from` to `to` (both in the
    /// band), as a taut polyline from `from` to `to`; `None` when `to` cannot
    /// be reached.
    pub fn shortest_path(
        &mut self,
        from: Vector3<f64>,
        to: Vector3<f64>,
    ) -> Option<Vec<Vector3<f64>>> {
        if self.segment_free(from, to) {
            return Some(vec![from, to]);
        }
        let start = self.snap(from)?;
        let goal = self.snap(to)?;
        let goal_pos = self.position(goal);
        let n = self.dist.len();
        let mut g = vec![f64::INFINITY; n];
        let mut parent = vec![usize::MAX; n];
        let mut closed = vec![false; n];
        let mut open = BinaryHeap::new();
        *g.get_mut(start)? = 0.0;
        open.push(Open {
            f: (self.position(start) - goal_pos).norm(),
            node: start,
        });
        let mut reached = false;
        while let Some(Open { node, .. }) = open.pop() {
            if closed[node] {
                continue;
            }
            closed[node] = true;
            if node == goal {
                reached = true;
                break;
            }
            let here = self.position(node);
            for next in self.neighbours(node) {
                if closed[next] || !self.node_free(next) {
                    continue;
                }
                let there = self.position(next);
                let cost = g[node] + (there - here).norm();
                if cost < g[next] && self.edge_free(node, next) {
                    g[next] = cost;
                    parent[next] = node;
                    open.push(Open {
                        f: cost + (there - goal_pos).norm(),
                        node: next,
                    });
                }
            }
        }
        if !reached {
            return None;
        }
        let mut nodes = vec![goal];
        let mut at = goal;
        while at != start {
            at = *parent.get(at)?;
            nodes.push(at);
        }
        nodes.reverse();
        let mut points = vec![from];
        points.extend(nodes.into_iter().map(|n| self.position(n)));
        points.push(to);
        let mut taut = self.shortcut(&points);
        self.relax(&mut taut);
        Some(taut)
    }

    /// Elastic-band relaxation: each interior vertex moves towards the
    /// midpoint of its neighbours as far as its two segments stay free. The
    /// shortcut's vertices are grid nodes; this pulls them onto the
    /// obstacles' clearance boundary, where the true shortest path bends.
    fn relax(&self, points: &mut [Vector3<f64>]) {
        for _ in 0..RELAX_PASSES {
            let mut moved = false;
            for i in 1..points.len().saturating_sub(1) {
                let (prev, here, next) = (points[i - 1], points[i], points[i + 1]);
                let mid = 0.5 * (prev + next);
                let mut t = 1.0;
                while t > 1.0 / 256.0 {
                    let p = here + (mid - here) * t;
                    t *= 0.5;
                    if (p - here).norm() < 1e-3 {
                        break;
                    }
                    if self.segment_free(prev, p) && self.segment_free(p, next) {
                        points[i] = p;
                        moved = true;
                        break;
                    }
                }
            }
            if !moved {
                break;
            }
        }
    }

    /// Greedy string pulling: from each kept point, jump to the farthest
    /// later point it sees.
    fn shortcut(&self, points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let Some(&first) = points.first() else {
            return Vec::new();
        };
        let mut out = vec![first];
        let last = points.len() - 1;
        let mut i = 0;
        while i < last {
            let far = (i + SHORTCUT_WINDOW).min(last);
            let mut j = far;
            while j > i + 1 && !self.segment_free(points[i], points[j]) {
                j -= 1;
            }
            out.push(points[j]);
            i = j;
        }
        out
    }
}

/// Sphere tracing: whether `a`–`b` keeps `clearance` from obstacles at every
/// sample, and so within half a [`MIN_STEP_M`] (2.5 cm) of it everywhere
/// between: with [`PATH_CLEARANCE_M`] the body then stays 0.525 m from
/// obstacles, outside the near-miss distance.
pub fn sphere_trace(
    world: &CollisionWorld,
    a: Vector3<f64>,
    b: Vector3<f64>,
    clearance: f64,
) -> bool {
    let len = (b - a).norm();
    let dir = if len > 0.0 {
        (b - a) / len
    } else {
        Vector3::zeros()
    };
    let mut t = 0.0;
    loop {
        let d = world.distance_to_obstacle(a + dir * t, 0.0);
        // NaN (a broken shape) counts as blocked.
        if d.is_nan() || d < clearance {
            return false;
        }
        if t >= len {
            return true;
        }
        // The distance function is 1-Lipschitz: nothing within d − clearance
        // of this point can violate the clearance.
        t = (t + (d - clearance).max(MIN_STEP_M)).min(len);
    }
}

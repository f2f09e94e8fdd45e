//! The sensors' ray caster: a bounding-volume hierarchy over the static
//! primitives of a scene plus a linear list of the moving ones, and the
//! ground plane z = 0 handled analytically.
//!
//! `parry3d` answers the same questions ([`crate::collision`]) and is what
//! the vehicle uses; this path exists because the camera and the LiDAR cast
//! about a million rays per frame and scan, where a specialised tracer over
//! three primitive types is several times faster. The tests check both
//! against each other on random rays.

use fly0_edge::geometry::Componentwise;
use nalgebra::Vector3;

use crate::geometry::{ray_box_turned, Aabb, Primitive};
use crate::scene::{object_id, Scene, GROUND_ID};

/// Colour of the bare ground (sRGB).
pub const GROUND_COLOR: [u8; 3] = [128, 112, 92];

/// Primitives per BVH leaf at most.
const LEAF_SIZE: usize = 4;
/// SAH bins per axis.
const BINS: usize = 12;
/// SAH cost of a node visit relative to one primitive test.
const TRAVERSAL_COST: f64 = 1.0;

fn half_area(b: &Aabb) -> f64 {
    let e = (b.max - b.min).sup(&Vector3::zeros());
    e.x * e.y + e.y * e.z + e.z * e.x
}

/// Longest side of a box piece in the tracer (m).
const MAX_PIECE_M: f64 = 8.0;

/// Cuts a box longer than [`MAX_PIECE_M`] along its x and y into equal
/// pieces (roads, lawns, building fronts, fences): the union is the same
/// solid, so every first hit is the same, but each piece has a tight
/// bounding sphere for the cone culling.
fn split_long_box(primitive: Primitive) -> Vec<Primitive> {
    let Primitive::Box {
        center,
        half_extents,
        yaw_rad,
    } = primitive
    else {
        return vec![primitive];
    };
    let nx = ((2.0 * half_extents.x / MAX_PIECE_M).ceil() as usize).clamp(1, 64);
    let ny = ((2.0 * half_extents.y / MAX_PIECE_M).ceil() as usize).clamp(1, 64);
    if nx == 1 && ny == 1 {
        return vec![primitive];
    }
    let half = Vector3::new(
        half_extents.x / nx as f64,
        half_extents.y / ny as f64,
        half_extents.z,
    );
    let mut out = Vec::with_capacity(nx * ny);
    for ix in 0..nx {
        for iy in 0..ny {
            let local = Vector3::new(
                -half_extents.x + half.x * (2 * ix + 1) as f64,
                -half_extents.y + half.y * (2 * iy + 1) as f64,
                0.0,
            );
            out.push(Primitive::Box {
                center: center + crate::geometry::rotate_z(local, yaw_rad),
                half_extents: half,
                yaw_rad,
            });
        }
    }
    out
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Range along the unit ray (m).
    pub range_m: f64,
    /// Outward unit normal at the hit.
    pub normal: Vector3<f64>,
    /// Instance id ([`GROUND_ID`] for the ground, `object_id(i)` for object `i`).
    pub instance: u32,
    /// Surface colour (sRGB).
    pub color: [u8; 3],
}

/// How a box's axes sit in the world, for the division-free slab test.
#[derive(Debug, Clone, Copy, PartialEq)]
enum BoxFrame {
    /// Yaw 0 or π: local (x, y) = s·(x, y) world.
    Aligned(f64),
    /// Yaw ±π/2: local (x, y) = s·(y, −x) world.
    Swapped(f64),
    /// Any other yaw: (cos, sin).
    Turned(f64, f64),
}

#[derive(Debug, Clone, Copy)]
struct Item {
    primitive: Primitive,
    frame: BoxFrame,
    bounds: Aabb,
    /// Bounding sphere: centre and radius.
    sphere: (Vector3<f64>, f64),
    color: [u8; 3],
    instance: u32,
}

/// Slab test in a box's own frame with the ray's inverse direction; the
/// entry distance and the entered axis, or `None`. Plain arrays: the
/// result names an axis by index, and the six plane distances are spelled
/// out so that the compiler keeps them in registers, branch-free.
#[inline]
fn slab(o: [f64; 3], inv: [f64; 3], h: [f64; 3], t_max: f64) -> Option<(f64, usize)> {
    // Branch-free slabs. An axis the ray is parallel to gives ±∞ for both
    // planes (a miss when outside, no bound when inside); a ray exactly in
    // a face plane gives NaN, which `min`/`max` ignore (no bound).
    let a0 = (-h[0] - o[0]) * inv[0];
    let b0 = (h[0] - o[0]) * inv[0];
    let a1 = (-h[1] - o[1]) * inv[1];
    let b1 = (h[1] - o[1]) * inv[1];
    let a2 = (-h[2] - o[2]) * inv[2];
    let b2 = (h[2] - o[2]) * inv[2];
    let (n0, n1, n2) = (a0.min(b0), a1.min(b1), a2.min(b2));
    let far = a0.max(b0).min(a1.max(b1)).min(a2.max(b2));
    let near = n0.max(n1).max(n2);
    // far = 0: the ray starts on a face and leaves (see crate::geometry).
    if !(near <= far && far > 0.0 && near <= t_max) {
        return None;
    }
    let axis = if near == n0 {
        0
    } else if near == n1 {
        1
    } else {
        2
    };
    Some((near, axis))
}

impl Item {
    fn new(primitive: Primitive, color: [u8; 3], instance: u32) -> Self {
        let frame = match primitive {
            Primitive::Box { yaw_rad, .. } => {
                let (sin, cos) = yaw_rad.sin_cos();
                if sin.abs() < 1e-12 {
                    BoxFrame::Aligned(cos.signum())
                } else if cos.abs() < 1e-12 {
                    BoxFrame::Swapped(sin.signum())
                } else {
                    BoxFrame::Turned(cos, sin)
                }
            }
            _ => BoxFrame::Aligned(1.0),
        };
        let bounds = primitive.aabb();
        Item {
            primitive,
            frame,
            bounds,
            sphere: (bounds.center(), 0.5 * (bounds.max - bounds.min).norm()),
            color,
            instance,
        }
    }

    #[inline]
    fn hit(
        &self,
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        inv: Vector3<f64>,
        t_max: f64,
    ) -> Option<crate::geometry::RayHit> {
        let Primitive::Box {
            center,
            half_extents,
            ..
        } = self.primitive
        else {
            return self.primitive.ray_hit(origin, dir, t_max);
        };
        let r = origin - center;
        let h = half_extents.to_array();
        let (o, inv_l) = match self.frame {
            BoxFrame::Aligned(s) => ([s * r.x, s * r.y, r.z], [s * inv.x, s * inv.y, inv.z]),
            BoxFrame::Swapped(s) => ([s * r.y, -s * r.x, r.z], [s * inv.y, -s * inv.x, inv.z]),
            BoxFrame::Turned(cos, sin) => {
                return ray_box_turned(origin, dir, t_max, center, half_extents, cos, sin)
            }
        };
        let (enter, axis) = slab(o, inv_l, h, t_max)?;
        if enter < 0.0 {
            return Some(crate::geometry::RayHit {
                t: 0.0,
                normal: -dir,
            });
        }
        let mut n = [0.0; 3];
        n[axis] = -inv_l[axis].signum();
        let normal = match self.frame {
            BoxFrame::Swapped(s) => Vector3::new(-s * n[1], s * n[0], n[2]),
            BoxFrame::Aligned(s) | BoxFrame::Turned(s, _) => Vector3::new(s * n[0], s * n[1], n[2]),
        };
        Some(crate::geometry::RayHit { t: enter, normal })
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Aabb,
    /// Leaf: first item; interior: index of the left child (right = +1).
    first: u32,
    /// Items in a leaf; 0 for an interior node.
    count: u32,
}

/// The static part of a scene, ready for ray casts.
#[derive(Debug, Clone)]
pub struct Tracer {
    items: Vec<Item>,
    nodes: Vec<Node>,
    /// Indices of the moving objects in the scene, and the scene objects.
    dynamic: Vec<(u32, crate::scene::SceneObject)>,
}

/// The scene at one instant: the static BVH plus the moving objects placed
/// at that time.
#[derive(Debug, Clone)]
pub struct Snapshot<'a> {
    tracer: &'a Tracer,
    moving: Vec<Item>,
    moving_bounds: Aabb,
}

impl Tracer {
    /// Builds the hierarchy over every static object of `scene`.
    pub fn new(scene: &Scene) -> Self {
        let mut items = Vec::new();
        let mut dynamic = Vec::new();
        for (i, object) in scene.objects.iter().enumerate() {
            let instance = object_id(i);
            if object.is_dynamic() {
                dynamic.push((instance, object.clone()));
                continue;
            }
            for part in object.world_parts(0.0) {
                for piece in split_long_box(part.primitive) {
                    items.push(Item::new(piece, part.color, instance));
                }
            }
        }
        let mut tracer = Tracer {
            items,
            nodes: Vec::new(),
            dynamic,
        };
        if !tracer.items.is_empty() {
            tracer.nodes.push(Node {
                bounds: Aabb::EMPTY,
                first: 0,
                count: 0,
            });
            let n = tracer.items.len();
            tracer.build(0, 0, n);
        }
        tracer
    }

    fn build(&mut self, node: usize, start: usize, end: usize) {
        let bounds = self.items[start..end]
            .iter()
            .fold(Aabb::EMPTY, |b, it| b.union(&it.bounds));
        let count = end - start;
        let leaf = Node {
            bounds,
            first: start as u32,
            count: count as u32,
        };
        if count <= 1 {
            self.nodes[node] = leaf;
            return;
        }
        let centroids = self.items[start..end].iter().fold(Aabb::EMPTY, |b, it| {
            let c = it.bounds.center();
            b.union(&Aabb { min: c, max: c })
        });
        // Binned surface-area heuristic over the three axes.
        let mut best: Option<(f64, usize, f64)> = None;
        let parent_area = half_area(&bounds).max(1e-12);
        for axis in 0..3 {
            let lo = centroids.min.to_array()[axis];
            let hi = centroids.max.to_array()[axis];
            if hi - lo < 1e-9 {
                continue;
            }
            let scale = BINS as f64 / (hi - lo);
            let mut bin_bounds = [Aabb::EMPTY; BINS];
            let mut bin_count = [0usize; BINS];
            for it in &self.items[start..end] {
                let c = it.bounds.center().to_array()[axis];
                let b = (((c - lo) * scale) as usize).min(BINS - 1);
                bin_count[b] += 1;
                bin_bounds[b] = bin_bounds[b].union(&it.bounds);
            }
            for split in 1..BINS {
                let (mut lb, mut ln, mut rb, mut rn) = (Aabb::EMPTY, 0, Aabb::EMPTY, 0);
                for b in 0..split {
                    lb = lb.union(&bin_bounds[b]);
                    ln += bin_count[b];
                }
                for b in split..BINS {
                    rb = rb.union(&bin_bounds[b]);
                    rn += bin_count[b];
                }
                if ln == 0 || rn == 0 {
                    continue;
                }
                let cost = TRAVERSAL_COST
                    + (half_area(&lb) * ln as f64 + half_area(&rb) * rn as f64) / parent_area;
                if best.is_none_or(|(c, _, _)| cost < c) {
                    best = Some((cost, axis, lo + split as f64 / scale));
                }
            }
        }
        let Some((cost, axis, position)) = best else {
            self.nodes[node] = leaf;
            return;
        };
        if count <= LEAF_SIZE && cost >= count as f64 {
            self.nodes[node] = leaf;
            return;
        }
        let slice = &mut self.items[start..end];
        slice.sort_by(|a, b| {
            let ca = a.bounds.center().to_array()[axis];
            let cb = b.bounds.center().to_array()[axis];
            ca.total_cmp(&cb)
        });
        let mid = start
            + slice
                .iter()
                .position(|it| it.bounds.center().to_array()[axis] >= position)
                .unwrap_or(count / 2)
                .clamp(1, count - 1);
        let left = self.nodes.len();
        let placeholder = Node {
            bounds: Aabb::EMPTY,
            first: 0,
            count: 0,
        };
        self.nodes.push(placeholder);
        self.nodes.push(placeholder);
        self.nodes[node] = Node {
            bounds,
            first: left as u32,
            count: 0,
        };
        self.build(left, start, mid);
        self.build(left + 1, mid, end);
    }

    /// Number of static primitives.
    pub fn static_primitives(&self) -> usize {
        self.items.len()
    }

    /// The scene at `t_s` seconds of scene time.
    pub fn at(&self, t_s: f64) -> Snapshot<'_> {
        let mut moving = Vec::new();
        for (instance, object) in &self.dynamic {
            for part in object.world_parts(t_s) {
                moving.push(Item::new(part.primitive, part.color, *instance));
            }
        }
        let moving_bounds = moving.iter().fold(Aabb::EMPTY, |b, it| b.union(&it.bounds));
        Snapshot {
            tracer: self,
            moving,
            moving_bounds,
        }
    }
}

/// The nearest surface found so far along one ray, and the range beyond
/// which nothing can beat it.
struct Nearest {
    limit: f64,
    best: Option<SurfaceHit>,
}

impl Nearest {
    /// Starts a cast with the ground plane; `Err` with the hit when the
    /// origin is at or below the ground.
    fn ground(
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        max_range_m: f64,
    ) -> Result<Self, SurfaceHit> {
        let ground = |range_m| SurfaceHit {
            range_m,
            normal: Vector3::z(),
            instance: GROUND_ID,
            color: GROUND_COLOR,
        };
        if origin.z <= 0.0 {
            return Err(ground(0.0));
        }
        let mut nearest = Nearest {
            limit: max_range_m,
            best: None,
        };
        if dir.z < 0.0 {
            let t = -origin.z / dir.z;
            if t <= nearest.limit {
                nearest.limit = t;
                nearest.best = Some(ground(t));
            }
        }
        Ok(nearest)
    }

    /// Keeps `item`'s hit if it is the nearest so far.
    #[inline]
    fn offer(&mut self, item: &Item, origin: Vector3<f64>, dir: Vector3<f64>, inv: Vector3<f64>) {
        if let Some(hit) = item.hit(origin, dir, inv, self.limit) {
            if hit.t <= self.limit {
                self.limit = hit.t;
                self.best = Some(SurfaceHit {
                    range_m: hit.t,
                    normal: hit.normal,
                    instance: item.instance,
                    color: item.color,
                });
            }
        }
    }
}

impl Snapshot<'_> {
    /// The first surface along the unit ray within `max_range_m`: objects
    /// and the ground plane. `None` is sky (or nothing within range).
    pub fn cast(
        &self,
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        max_range_m: f64,
    ) -> Option<SurfaceHit> {
        let mut nearest = match Nearest::ground(origin, dir, max_range_m) {
            Ok(nearest) => nearest,
            Err(underground) => return Some(underground),
        };
        let inv = dir.map(|c| 1.0 / c);
        let tracer = self.tracer;
        if let Some(root) = tracer.nodes.first() {
            // Stack of (node, entry distance); a node is skipped when the
            // best hit so far is nearer than its entry.
            let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
            if let Some((enter, _)) = root.bounds.ray_interval(origin, inv, nearest.limit) {
                stack.push((0, enter));
            }
            while let Some((index, enter)) = stack.pop() {
                if enter > nearest.limit {
                    continue;
                }
                let node = tracer.nodes[index as usize];
                if node.count > 0 {
                    let first = node.first as usize;
                    for item in &tracer.items[first..first + node.count as usize] {
                        nearest.offer(item, origin, dir, inv);
                    }
                    continue;
                }
                let left = node.first as usize;
                let a = tracer.nodes[left]
                    .bounds
                    .ray_interval(origin, inv, nearest.limit);
                let b = tracer.nodes[left + 1]
                    .bounds
                    .ray_interval(origin, inv, nearest.limit);
                let mut push = |child: usize, t: f64| stack.push((child as u32, t));
                // The far child first, so that the near one is popped first.
                match (a, b) {
                    (Some((ta, _)), Some((tb, _))) => {
                        if ta <= tb {
                            push(left + 1, tb);
                            push(left, ta);
                        } else {
                            push(left, ta);
                            push(left + 1, tb);
                        }
                    }
                    (Some((ta, _)), None) => push(left, ta),
                    (None, Some((tb, _))) => push(left + 1, tb),
                    (None, None) => {}
                }
            }
        }
        if !self.moving.is_empty()
            && self
                .moving_bounds
                .ray_interval(origin, inv, nearest.limit)
                .is_some()
        {
            for item in &self.moving {
                nearest.offer(item, origin, dir, inv);
            }
        }
        nearest.best
    }

    /// The primitives that rays inside a cone may hit: apex `origin`, unit
    /// `axis`, half-angle `half_angle_rad`, up to `max_range_m`; sorted by
    /// the nearest distance they can be hit at. Every ray whose direction
    /// is within the half-angle of the axis gets the same first hit from
    /// [`Snapshot::cast_among`] with this list as from [`Snapshot::cast`].
    pub fn cone_candidates(
        &self,
        origin: Vector3<f64>,
        axis: Vector3<f64>,
        half_angle_rad: f64,
        max_range_m: f64,
        out: &mut Vec<Candidate>,
    ) {
        out.clear();
        // angle(v, axis) ≤ half + asin(r/d), compared through cosines
        // (cos(half + β) = cos h·cos β − sin h·sin β) to avoid acos.
        let half = half_angle_rad + 1e-9;
        let (sin_h, cos_h) = half.min(std::f64::consts::PI).sin_cos();
        let touches = |center: Vector3<f64>, radius: f64| -> Option<f64> {
            let v = center - origin;
            let d = v.norm();
            if d <= radius {
                return Some(0.0);
            }
            if d - radius > max_range_m {
                return None;
            }
            let sin_b = radius / d;
            let cos_b = (1.0 - sin_b * sin_b).max(0.0).sqrt();
            // half + β ≥ π: the cone holds every direction.
            if half > std::f64::consts::FRAC_PI_2 && half + sin_b.asin() >= std::f64::consts::PI {
                return Some(d - radius);
            }
            let cos_limit = cos_h * cos_b - sin_h * sin_b;
            (v.dot(&axis) >= cos_limit * d).then_some(d - radius)
        };
        let sphere_of = |b: &Aabb| (b.center(), 0.5 * (b.max - b.min).norm());
        let tracer = self.tracer;
        if !tracer.nodes.is_empty() {
            let mut stack: Vec<u32> = Vec::with_capacity(64);
            stack.push(0);
            while let Some(index) = stack.pop() {
                let node = tracer.nodes[index as usize];
                let (c, r) = sphere_of(&node.bounds);
                if touches(c, r).is_none() {
                    continue;
                }
                if node.count > 0 {
                    let first = node.first as usize;
                    for (i, item) in tracer.items[first..first + node.count as usize]
                        .iter()
                        .enumerate()
                    {
                        if let Some(near) = touches(item.sphere.0, item.sphere.1) {
                            out.push(Candidate {
                                near_m: near,
                                moving: false,
                                index: (first + i) as u32,
                            });
                        }
                    }
                } else {
                    stack.push(node.first);
                    stack.push(node.first + 1);
                }
            }
        }
        for (i, item) in self.moving.iter().enumerate() {
            if let Some(near) = touches(item.sphere.0, item.sphere.1) {
                out.push(Candidate {
                    near_m: near,
                    moving: true,
                    index: i as u32,
                });
            }
        }
        out.sort_by(|a, b| a.near_m.total_cmp(&b.near_m));
    }

    /// [`Snapshot::cast`] restricted to `candidates` (from
    /// [`Snapshot::cone_candidates`] of a cone holding `dir`).
    pub fn cast_among(
        &self,
        candidates: &[Candidate],
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        max_range_m: f64,
    ) -> Option<SurfaceHit> {
        self.cast_among_where(candidates, origin, dir, max_range_m, |_| true)
    }

    /// [`Snapshot::cast_among`] that skips the candidates `i` for which
    /// `may_hit(i)` is false. The caller promises that the ray cannot hit
    /// those (the camera knows which pixels a primitive's bounds cover);
    /// then the hit is the same, bit for bit, as with every candidate:
    /// a primitive the ray misses never changes the nearest hit nor where
    /// the sorted walk stops, and the others keep their order, which is
    /// what settles exact ties.
    #[inline]
    pub fn cast_among_where(
        &self,
        candidates: &[Candidate],
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        max_range_m: f64,
        may_hit: impl Fn(usize) -> bool,
    ) -> Option<SurfaceHit> {
        let mut nearest = match Nearest::ground(origin, dir, max_range_m) {
            Ok(nearest) => nearest,
            Err(underground) => return Some(underground),
        };
        // The inverse direction (three divisions) only once a candidate is
        // to be tested: most camera rays test none.
        let mut inv = None;
        for (i, c) in candidates.iter().enumerate() {
            if c.near_m > nearest.limit {
                break;
            }
            if !may_hit(i) {
                continue;
            }
            let item = if c.moving {
                &self.moving[c.index as usize]
            } else {
                &self.tracer.items[c.index as usize]
            };
            let inv = *inv.get_or_insert_with(|| dir.map(|c| 1.0 / c));
            nearest.offer(item, origin, dir, inv);
        }
        nearest.best
    }
}

impl Snapshot<'_> {
    /// The axis-aligned bounds of a candidate's primitive: every hit on it
    /// lies inside.
    pub fn candidate_bounds(&self, candidate: &Candidate) -> Aabb {
        let item = if candidate.moving {
            &self.moving[candidate.index as usize]
        } else {
            &self.tracer.items[candidate.index as usize]
        };
        item.bounds
    }
}

/// A primitive a cone of rays may hit (see [`Snapshot::cone_candidates`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Nearest range at which it can be hit (m).
    pub near_m: f64,
    /// A moving object's part (else a static one).
    pub moving: bool,
    /// Index into the static or the moving list.
    pub index: u32,
}

/// The smallest half-angle (rad) of a cone around `axis` holding every
/// unit direction in `dirs`.
pub fn cone_half_angle(axis: Vector3<f64>, dirs: impl IntoIterator<Item = Vector3<f64>>) -> f64 {
    let min_cos = dirs.into_iter().map(|d| d.dot(&axis)).fold(1.0, f64::min);
    min_cos.clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::scene::generate::generate;
    use crate::scene::SceneKind;

    /// Casting among a cone's candidates gives what the full BVH gives.
    #[test]
    fn cone_candidates_lose_no_hit() {
        let (mut rays, mut ties) = (0usize, 0usize);
        for kind in [SceneKind::Campus, SceneKind::Park, SceneKind::Street] {
            let scene = generate(kind, 5).expect("gen");
            let tracer = Tracer::new(&scene);
            let mut rng = Rng::new(3);
            let mut candidates = Vec::new();
            for cone in 0..60 {
                let snapshot = tracer.at(cone as f64 * 0.7);
                let origin = Vector3::new(
                    rng.range(-20.0, 20.0),
                    rng.range(-15.0, 15.0),
                    rng.range(0.5, 8.0),
                );
                let axis =
                    Vector3::new(rng.gaussian(), rng.gaussian(), 0.5 * rng.gaussian()).normalize();
                let dirs: Vec<Vector3<f64>> = (0..40)
                    .map(|_| {
                        (axis + 0.08 * Vector3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()))
                            .normalize()
                    })
                    .collect();
                let half = cone_half_angle(axis, dirs.iter().copied());
                snapshot.cone_candidates(origin, axis, half, 100.0, &mut candidates);
                for d in dirs {
                    let a = snapshot.cast(origin, d, 100.0);
                    let b = snapshot.cast_among(&candidates, origin, d, 100.0);
                    // The same range always; the instance too, except where
                    // two surfaces tie exactly (overlapping road slabs).
                    assert_eq!(a.map(|h| h.range_m), b.map(|h| h.range_m), "{kind:?}");
                    rays += 1;
                    if a.map(|h| h.instance) != b.map(|h| h.instance) {
                        ties += 1;
                    }
                }
            }
        }
        assert!(ties * 100 <= rays, "{ties} instance ties in {rays} rays");
    }
}

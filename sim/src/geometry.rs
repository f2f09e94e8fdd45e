//! The solid primitives every scene is built from, with exact ray
//! intersection: boxes turned about the vertical, vertical cylinders and
//! spheres. The same primitives become `parry3d` shapes in
//! [`crate::collision`], which is the reference the tests check these
//! intersections against.
//!
//! Rays are `origin + t · direction` with a unit direction, so `t` is the
//! range in metres. A ray that starts inside a primitive hits it at `t = 0`
//! (solid primitives, as parry's `solid = true`); one that starts on its
//! surface and leaves it does not hit it (a camera resting on a road's top
//! face sees the sky), whatever the last bit of the origin's height.

use fly0_edge::geometry::Componentwise;
use nalgebra::Vector3;

/// Below this, a direction component is treated as parallel to a face.
const PARALLEL_EPS: f64 = 1e-12;

/// An axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: Vector3<f64>,
    /// Largest corner.
    pub max: Vector3<f64>,
}

impl Aabb {
    /// The empty box (union identity).
    pub const EMPTY: Aabb = Aabb {
        min: Vector3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
        max: Vector3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
    };

    /// The smallest box holding both.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb {
            min: self.min.inf(&other.min),
            max: self.max.sup(&other.max),
        }
    }

    /// The centre.
    pub fn center(&self) -> Vector3<f64> {
        (self.min + self.max) * 0.5
    }

    /// Entry and exit parameters of the ray `origin + t · dir` with the
    /// precomputed `inv_dir = 1 / dir`, clipped to `[0, t_max]`.
    pub fn ray_interval(
        &self,
        origin: Vector3<f64>,
        inv_dir: Vector3<f64>,
        t_max: f64,
    ) -> Option<(f64, f64)> {
        let t1 = (self.min - origin).component_mul(&inv_dir);
        let t2 = (self.max - origin).component_mul(&inv_dir);
        let lo = t1.inf(&t2);
        let hi = t1.sup(&t2);
        // NaN (0 · ∞ on a face) is dropped by max/min in the right direction.
        let enter = lo.x.max(lo.y).max(lo.z).max(0.0);
        let exit = hi.x.min(hi.y).min(hi.z).min(t_max);
        (enter <= exit).then_some((enter, exit))
    }
}

/// Where a ray met a primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Range along the unit ray (m).
    pub t: f64,
    /// Unit outward surface normal at the hit (world frame).
    pub normal: Vector3<f64>,
}

/// One solid primitive in the world frame (ENU, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// A box centred at `center`, turned by `yaw_rad` about world up.
    Box {
        /// Centre.
        center: Vector3<f64>,
        /// Half sizes along the box's own x, y and z.
        half_extents: Vector3<f64>,
        /// Rotation about world z (counter-clockwise from east).
        yaw_rad: f64,
    },
    /// A vertical cylinder standing on `base` (centre of its bottom disc).
    Cylinder {
        /// Centre of the bottom disc.
        base: Vector3<f64>,
        /// Radius.
        radius: f64,
        /// Height.
        height: f64,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        center: Vector3<f64>,
        /// Radius.
        radius: f64,
    },
}

/// Rotates `v` about world z by `angle_rad`.
pub fn rotate_z(v: Vector3<f64>, angle_rad: f64) -> Vector3<f64> {
    let (s, c) = angle_rad.sin_cos();
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

impl Primitive {
    /// The axis-aligned bounds.
    pub fn aabb(&self) -> Aabb {
        match *self {
            Primitive::Box {
                center,
                half_extents,
                yaw_rad,
            } => {
                let (s, c) = yaw_rad.sin_cos();
                let ex = (c * half_extents.x).abs() + (s * half_extents.y).abs();
                let ey = (s * half_extents.x).abs() + (c * half_extents.y).abs();
                let e = Vector3::new(ex, ey, half_extents.z);
                Aabb {
                    min: center - e,
                    max: center + e,
                }
            }
            Primitive::Cylinder {
                base,
                radius,
                height,
            } => Aabb {
                min: base - Vector3::new(radius, radius, 0.0),
                max: base + Vector3::new(radius, radius, height),
            },
            Primitive::Sphere { center, radius } => Aabb {
                min: center - Vector3::repeat(radius),
                max: center + Vector3::repeat(radius),
            },
        }
    }

    /// The same primitive moved by `offset` and turned by `yaw_rad` about
    /// the vertical through `pivot`.
    pub fn placed(&self, pivot: Vector3<f64>, yaw_rad: f64, offset: Vector3<f64>) -> Primitive {
        let place = |p: Vector3<f64>| pivot + rotate_z(p - pivot, yaw_rad) + offset;
        match *self {
            Primitive::Box {
                center,
                half_extents,
                yaw_rad: own,
            } => Primitive::Box {
                center: place(center),
                half_extents,
                yaw_rad: own + yaw_rad,
            },
            Primitive::Cylinder {
                base,
                radius,
                height,
            } => Primitive::Cylinder {
                base: place(base),
                radius,
                height,
            },
            Primitive::Sphere { center, radius } => Primitive::Sphere {
                center: place(center),
                radius,
            },
        }
    }

    /// The first intersection of the unit ray with this solid within
    /// `t_max`, or `None`.
    pub fn ray_hit(&self, origin: Vector3<f64>, dir: Vector3<f64>, t_max: f64) -> Option<RayHit> {
        match *self {
            Primitive::Box {
                center,
                half_extents,
                yaw_rad,
            } => ray_box(origin, dir, t_max, center, half_extents, yaw_rad),
            Primitive::Cylinder {
                base,
                radius,
                height,
            } => ray_cylinder(origin, dir, t_max, base, radius, height),
            Primitive::Sphere { center, radius } => ray_sphere(origin, dir, t_max, center, radius),
        }
    }
}

fn ray_box(
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    t_max: f64,
    center: Vector3<f64>,
    half: Vector3<f64>,
    yaw_rad: f64,
) -> Option<RayHit> {
    let (sin, cos) = yaw_rad.sin_cos();
    ray_box_turned(origin, dir, t_max, center, half, cos, sin)
}

/// [`Primitive::Box`] intersection with the yaw given as its cosine and
/// sine (precomputed by the tracer).
pub fn ray_box_turned(
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    t_max: f64,
    center: Vector3<f64>,
    half: Vector3<f64>,
    cos: f64,
    sin: f64,
) -> Option<RayHit> {
    // Into the box frame: rotate by -yaw.
    let rel = origin - center;
    let o = [cos * rel.x + sin * rel.y, -sin * rel.x + cos * rel.y, rel.z];
    let d = [cos * dir.x + sin * dir.y, -sin * dir.x + cos * dir.y, dir.z];
    let h = half.to_array();
    let mut enter = f64::NEG_INFINITY;
    let mut exit = f64::INFINITY;
    let mut axis = 0usize;
    for i in 0..3 {
        if d[i].abs() < PARALLEL_EPS {
            if o[i].abs() > h[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[i];
        let mut t1 = (-h[i] - o[i]) * inv;
        let mut t2 = (h[i] - o[i]) * inv;
        if t1 > t2 {
            std::mem::swap(&mut t1, &mut t2);
        }
        if t1 > enter {
            enter = t1;
            axis = i;
        }
        exit = exit.min(t2);
    }
    // exit = 0: the ray starts on the surface and leaves; it never enters.
    if enter > exit || exit <= 0.0 || enter > t_max {
        return None;
    }
    if enter < 0.0 {
        return Some(RayHit {
            t: 0.0,
            normal: -dir,
        });
    }
    let mut n = [0.0; 3];
    n[axis] = -d[axis].signum();
    // Back to the world: rotate by +yaw.
    let normal = Vector3::new(cos * n[0] - sin * n[1], sin * n[0] + cos * n[1], n[2]);
    Some(RayHit { t: enter, normal })
}

fn ray_cylinder(
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    t_max: f64,
    base: Vector3<f64>,
    radius: f64,
    height: f64,
) -> Option<RayHit> {
    let ox = origin.x - base.x;
    let oy = origin.y - base.y;
    let a = dir.x * dir.x + dir.y * dir.y;
    let c = ox * ox + oy * oy - radius * radius;
    let (side_in, side_out) = if a < PARALLEL_EPS {
        if c > 0.0 {
            return None;
        }
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        let b = 2.0 * (ox * dir.x + oy * dir.y);
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a))
    };
    let z0 = base.z;
    let z1 = base.z + height;
    let (cap_in, cap_out) = if dir.z.abs() < PARALLEL_EPS {
        if origin.z < z0 || origin.z > z1 {
            return None;
        }
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        let t0 = (z0 - origin.z) / dir.z;
        let t1 = (z1 - origin.z) / dir.z;
        (t0.min(t1), t0.max(t1))
    };
    let enter = side_in.max(cap_in);
    let exit = side_out.min(cap_out);
    // exit = 0: the ray starts on the surface and leaves; it never enters.
    if enter > exit || exit <= 0.0 || enter > t_max {
        return None;
    }
    if enter < 0.0 {
        return Some(RayHit {
            t: 0.0,
            normal: -dir,
        });
    }
    let normal = if side_in >= cap_in {
        let p = origin + dir * enter;
        Vector3::new(p.x - base.x, p.y - base.y, 0.0)
            .try_normalize(0.0)
            .unwrap_or(Vector3::x())
    } else {
        Vector3::new(0.0, 0.0, -dir.z.signum())
    };
    Some(RayHit { t: enter, normal })
}

fn ray_sphere(
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    t_max: f64,
    center: Vector3<f64>,
    radius: f64,
) -> Option<RayHit> {
    let oc = origin - center;
    let b = oc.dot(&dir);
    let c = oc.norm_squared() - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let t0 = -b - sq;
    let t1 = -b + sq;
    if t1 <= 0.0 || t0 > t_max {
        return None;
    }
    if t0 < 0.0 {
        return Some(RayHit {
            t: 0.0,
            normal: -dir,
        });
    }
    let p = origin + dir * t0;
    Some(RayHit {
        t: t0,
        normal: (p - center) / radius,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_face_distance_and_normal() {
        let b = Primitive::Box {
            center: Vector3::new(10.0, 0.0, 1.0),
            half_extents: Vector3::new(1.0, 2.0, 1.0),
            yaw_rad: 0.0,
        };
        let hit = b.ray_hit(Vector3::new(0.0, 0.0, 1.0), Vector3::x(), 100.0);
        let hit = hit.expect("hit");
        assert!((hit.t - 9.0).abs() < 1e-12);
        assert!((hit.normal - -Vector3::x()).norm() < 1e-12);
        assert!(b
            .ray_hit(Vector3::new(0.0, 0.0, 1.0), Vector3::x(), 8.0)
            .is_none());
        assert!(b
            .ray_hit(Vector3::new(0.0, 3.0, 1.0), Vector3::x(), 100.0)
            .is_none());
    }

    #[test]
    fn a_ray_leaving_a_face_it_starts_on_misses_and_one_entering_hits_at_zero() {
        // A road slab 0.05 m thick; the origin exactly on its top face.
        let road = Primitive::Box {
            center: Vector3::new(0.0, 0.0, 0.025),
            half_extents: Vector3::new(60.0, 4.0, 0.025),
            yaw_rad: 0.0,
        };
        let on_top = Vector3::new(0.0, 0.1, 0.05);
        let up = Vector3::new(0.0, 0.6, 0.8);
        assert!(road.ray_hit(on_top, up, 100.0).is_none());
        let down = Vector3::new(0.0, 0.6, -0.8);
        assert_eq!(road.ray_hit(on_top, down, 100.0).map(|h| h.t), Some(0.0));
        let ball = Primitive::Sphere {
            center: Vector3::zeros(),
            radius: 1.0,
        };
        assert!(ball.ray_hit(Vector3::x(), Vector3::x(), 10.0).is_none());
        assert_eq!(
            ball.ray_hit(Vector3::x(), -Vector3::x(), 10.0).map(|h| h.t),
            Some(0.0)
        );
    }

    #[test]
    fn turned_box_uses_its_own_axes() {
        // A 2 × 2 box turned 45°: its corner points at the origin.
        let b = Primitive::Box {
            center: Vector3::new(10.0, 0.0, 0.0),
            half_extents: Vector3::new(1.0, 1.0, 1.0),
            yaw_rad: std::f64::consts::FRAC_PI_4,
        };
        let hit = b
            .ray_hit(Vector3::zeros(), Vector3::x(), 100.0)
            .expect("hit");
        assert!((hit.t - (10.0 - 2f64.sqrt())).abs() < 1e-9);
        let aabb = b.aabb();
        assert!((aabb.max.x - (10.0 + 2f64.sqrt())).abs() < 1e-9);
    }

    #[test]
    fn cylinder_side_and_cap() {
        let c = Primitive::Cylinder {
            base: Vector3::new(5.0, 0.0, 0.0),
            radius: 0.5,
            height: 3.0,
        };
        let side = c
            .ray_hit(Vector3::new(0.0, 0.0, 1.0), Vector3::x(), 50.0)
            .expect("side");
        assert!((side.t - 4.5).abs() < 1e-12);
        assert!((side.normal - -Vector3::x()).norm() < 1e-9);
        let cap = c
            .ray_hit(Vector3::new(5.0, 0.0, 10.0), -Vector3::z(), 50.0)
            .expect("cap");
        assert!((cap.t - 7.0).abs() < 1e-12);
        assert!((cap.normal - Vector3::z()).norm() < 1e-12);
        assert!(c
            .ray_hit(Vector3::new(0.0, 0.0, 3.5), Vector3::x(), 50.0)
            .is_none());
    }

    #[test]
    fn sphere_and_inside_start() {
        let s = Primitive::Sphere {
            center: Vector3::new(0.0, 6.0, 0.0),
            radius: 1.0,
        };
        let hit = s
            .ray_hit(Vector3::zeros(), Vector3::y(), 50.0)
            .expect("hit");
        assert!((hit.t - 5.0).abs() < 1e-12);
        let inside = s
            .ray_hit(Vector3::new(0.0, 6.0, 0.0), Vector3::x(), 50.0)
            .expect("inside");
        assert_eq!(inside.t, 0.0);
    }

    #[test]
    fn aabb_interval() {
        let b = Aabb {
            min: Vector3::new(1.0, -1.0, -1.0),
            max: Vector3::new(2.0, 1.0, 1.0),
        };
        let inv = Vector3::x().map(|c: f64| 1.0 / c);
        let (a, z) = b.ray_interval(Vector3::zeros(), inv, 10.0).expect("hit");
        assert!((a - 1.0).abs() < 1e-12 && (z - 2.0).abs() < 1e-12);
        assert!(b.ray_interval(Vector3::zeros(), inv, 0.5).is_none());
    }
}

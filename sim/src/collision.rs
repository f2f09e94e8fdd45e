//! `parry3d` geometry of a scene: the reference for ray casts, and the
//! vehicle's collision and clearance queries.
//!
//! Every object part becomes a parry shape (`Cuboid`, `Cylinder`, `Ball`)
//! in one `Compound` per purpose: *obstacles* (everything except ground
//! cover, for the vehicle) and *surfaces* (everything, for ray casts).
//! Moving objects are placed at the query time. The ground plane z = 0 is
//! analytic: touching it is ground contact, not a collision.
//!
//! parry speaks the workspace's math library, nalgebra: a position is a
//! `Vector3` everywhere else and becomes parry's `Point3` only here.

use std::f64::consts::FRAC_PI_2;

use parry3d_f64::math::{Isometry, Point, Real};
use parry3d_f64::na::{Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::{self, PointQuery, Ray, RayCast};
use parry3d_f64::shape::{Ball, Compound, SharedShape};

use crate::geometry::Primitive;
use crate::scene::{Scene, SceneObject};

/// How close the vehicle body is to the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// Distance from the body's surface to the nearest obstacle surface (m);
    /// 0 when touching or intersecting; infinite in an empty scene.
    pub obstacle_m: f64,
    /// Height of the body's lowest point above the ground (m); ≤ 0 on it.
    pub ground_m: f64,
}

impl Clearance {
    /// The body intersects an obstacle (the ground does not count).
    pub fn colliding(&self) -> bool {
        self.obstacle_m <= 0.0
    }
}

fn to_point(p: Vector3<f64>) -> Point<Real> {
    Point::from(p)
}

/// The parry shape and pose of one primitive.
pub fn parry_shape(primitive: &Primitive) -> (Isometry<Real>, SharedShape) {
    match *primitive {
        Primitive::Box {
            center,
            half_extents,
            yaw_rad,
        } => (
            Isometry::from_parts(
                Translation3::new(center.x, center.y, center.z),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            ),
            SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
        ),
        Primitive::Cylinder {
            base,
            radius,
            height,
        } => (
            // parry's cylinders stand along their local y: turn y onto z.
            Isometry::from_parts(
                Translation3::new(base.x, base.y, base.z + 0.5 * height),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            ),
            SharedShape::cylinder(0.5 * height, radius),
        ),
        Primitive::Sphere { center, radius } => (
            Isometry::translation(center.x, center.y, center.z),
            SharedShape::ball(radius),
        ),
    }
}

fn compound(parts: Vec<(Isometry<Real>, SharedShape)>) -> Option<Compound> {
    (!parts.is_empty()).then(|| Compound::new(parts))
}

/// The parry world of a scene.
pub struct CollisionWorld {
    obstacles: Option<Compound>,
    surfaces: Option<Compound>,
    moving: Vec<SceneObject>,
}

impl std::fmt::Debug for CollisionWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionWorld")
            .field("moving", &self.moving.len())
            .finish_non_exhaustive()
    }
}

impl CollisionWorld {
    /// Builds the compounds of `scene`.
    pub fn new(scene: &Scene) -> Self {
        let mut obstacles = Vec::new();
        let mut surfaces = Vec::new();
        let mut moving = Vec::new();
        for object in &scene.objects {
            if object.is_dynamic() {
                moving.push(object.clone());
                continue;
            }
            for part in object.world_parts(0.0) {
                let shape = parry_shape(&part.primitive);
                if !object.class.is_ground_cover() {
                    obstacles.push(shape.clone());
                }
                surfaces.push(shape);
            }
        }
        CollisionWorld {
            obstacles: compound(obstacles),
            surfaces: compound(surfaces),
            moving,
        }
    }

    fn moving_shapes(&self, t_s: f64) -> Vec<(Isometry<Real>, SharedShape, bool)> {
        let mut out = Vec::new();
        for object in &self.moving {
            let solid = !object.class.is_ground_cover();
            for part in object.world_parts(t_s) {
                let (iso, shape) = parry_shape(&part.primitive);
                out.push((iso, shape, solid));
            }
        }
        out
    }

    /// Clearance of a ball of `radius_m` centred at `center` at scene time
    /// `t_s`.
    pub fn clearance(&self, center: Vector3<f64>, radius_m: f64, t_s: f64) -> Clearance {
        let ball = Ball::new(radius_m);
        let at = Isometry::translation(center.x, center.y, center.z);
        let mut best = f64::INFINITY;
        if let Some(obstacles) = &self.obstacles {
            if let Ok(d) = query::distance(&at, &ball, &Isometry::identity(), obstacles) {
                best = best.min(d);
            }
        }
        for (iso, shape, solid) in self.moving_shapes(t_s) {
            if !solid {
                continue;
            }
            if let Ok(d) = query::distance(&at, &ball, &iso, &*shape) {
                best = best.min(d);
            }
        }
        Clearance {
            obstacle_m: best.max(0.0),
            ground_m: center.z - radius_m,
        }
    }

    /// Whether a ball intersects an obstacle at `t_s` (parry's exact
    /// intersection test).
    pub fn intersects(&self, center: Vector3<f64>, radius_m: f64, t_s: f64) -> bool {
        let ball = Ball::new(radius_m);
        let at = Isometry::translation(center.x, center.y, center.z);
        let hit_static = self.obstacles.as_ref().is_some_and(|o| {
            query::intersection_test(&at, &ball, &Isometry::identity(), o).unwrap_or(false)
        });
        hit_static
            || self.moving_shapes(t_s).iter().any(|(iso, shape, solid)| {
                *solid && query::intersection_test(&at, &ball, iso, &**shape).unwrap_or(false)
            })
    }

    /// Distance from a point to the nearest obstacle surface (0 inside).
    pub fn distance_to_obstacle(&self, point: Vector3<f64>, t_s: f64) -> f64 {
        let p = to_point(point);
        let mut best = self.obstacles.as_ref().map_or(f64::INFINITY, |o| {
            o.distance_to_point(&Isometry::identity(), &p, true)
        });
        for (iso, shape, solid) in self.moving_shapes(t_s) {
            if solid {
                best = best.min(shape.distance_to_point(&iso, &p, true));
            }
        }
        best
    }

    /// Range of the first surface (objects or ground) along a unit ray.
    pub fn cast_ray(
        &self,
        origin: Vector3<f64>,
        dir: Vector3<f64>,
        max_range_m: f64,
        t_s: f64,
    ) -> Option<f64> {
        let ray = Ray::new(to_point(origin), dir);
        let mut best: Option<f64> = None;
        let mut keep = |t: f64| {
            if best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        if origin.z <= 0.0 {
            keep(0.0);
        } else if dir.z < 0.0 {
            let t = -origin.z / dir.z;
            if t <= max_range_m {
                keep(t);
            }
        }
        if let Some(surfaces) = &self.surfaces {
            if let Some(t) = surfaces.cast_ray(&Isometry::identity(), &ray, max_range_m, true) {
                keep(t);
            }
        }
        for (iso, shape, _) in self.moving_shapes(t_s) {
            if let Some(t) = shape.cast_ray(&iso, &ray, max_range_m, true) {
                keep(t);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::scene::generate::generate;
    use crate::scene::{Class, SceneKind};
    use crate::trace::Tracer;

    fn one_box_scene() -> Scene {
        Scene {
            name: "box".into(),
            kind: SceneKind::Custom,
            seed: None,
            extent_m: [40.0, 40.0],
            objects: vec![SceneObject::new(
                Class::Building,
                [10.0, 0.0, 0.0],
                0.0,
                [2.0, 4.0, 6.0],
            )],
        }
    }

    #[test]
    fn clearance_to_a_known_box() {
        let world = CollisionWorld::new(&one_box_scene());
        // Box faces at x = 9 and 11; a 0.25 m ball at x = 7 is 1.75 m away.
        let c = world.clearance(Vector3::new(7.0, 0.0, 3.0), 0.25, 0.0);
        assert!((c.obstacle_m - 1.75).abs() < 1e-9, "{c:?}");
        assert!((c.ground_m - 2.75).abs() < 1e-12);
        assert!(!c.colliding());
        assert!(world
            .clearance(Vector3::new(8.9, 0.0, 3.0), 0.25, 0.0)
            .colliding());
        assert!(world.intersects(Vector3::new(8.9, 0.0, 3.0), 0.25, 0.0));
        assert!(!world.intersects(Vector3::new(8.0, 0.0, 3.0), 0.25, 0.0));
        assert!((world.distance_to_obstacle(Vector3::new(7.0, 0.0, 3.0), 0.0) - 2.0).abs() < 1e-9);
        let t = world.cast_ray(Vector3::new(0.0, 0.0, 3.0), Vector3::x(), 50.0, 0.0);
        assert!((t.expect("hit") - 9.0).abs() < 1e-9);
    }

    #[test]
    fn ground_cover_is_not_an_obstacle() {
        let mut scene = one_box_scene();
        scene.objects = vec![SceneObject::new(
            Class::Road,
            [0.0; 3],
            0.0,
            [20.0, 6.0, 0.02],
        )];
        let world = CollisionWorld::new(&scene);
        let c = world.clearance(Vector3::new(0.0, 0.0, 0.2), 0.25, 0.0);
        assert!(!c.colliding());
        assert!(c.ground_m < 0.0);
    }

    /// The sensors' tracer and parry agree on random rays through generated
    /// scenes, moving objects included.
    #[test]
    fn tracer_agrees_with_parry() {
        for kind in [SceneKind::Campus, SceneKind::Park, SceneKind::Street] {
            let scene = generate(kind, 3).expect("gen");
            let world = CollisionWorld::new(&scene);
            let tracer = Tracer::new(&scene);
            let mut rng = Rng::new(99);
            for i in 0..400 {
                let t_s = (i % 7) as f64 * 1.5;
                let snapshot = tracer.at(t_s);
                let origin = Vector3::new(
                    rng.range(-30.0, 30.0),
                    rng.range(-15.0, 15.0),
                    rng.range(0.5, 12.0),
                );
                let dir = Vector3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()).normalize();
                let ours = snapshot.cast(origin, dir, 60.0).map(|h| h.range_m);
                let theirs = world.cast_ray(origin, dir, 60.0, t_s);
                match (ours, theirs) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).abs() < 1e-6, "{kind:?} ray {i}: {a} vs {b}")
                    }
                    (None, None) => {}
                    other => panic!("{kind:?} ray {i} from {origin} dir {dir}: {other:?}"),
                }
            }
        }
    }
}

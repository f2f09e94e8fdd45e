//! The scene model: a flat ground (z = 0) with objects of 17 classes, each
//! placed by its base centre, yaw and bounding size, optionally moving along
//! a path. Geometry is derived from the class ([`SceneObject::parts`]): a
//! tree is a trunk cylinder and a crown sphere, a fence is thin posts and
//! rails, and so on, so that an author only writes where things are and how
//! big they are.
//!
//! * [`file`]: the TOML/JSON scene format (documented in `sim/README.md`);
//! * [`generate`]: seeded procedural campus, park and street scenes.
//!
//! Ids in the instance buffer: [`SKY_ID`] (0), [`GROUND_ID`] (1), object `i`
//! of [`Scene::objects`] is `i + 2` ([`object_id`]).

pub mod file;
pub mod generate;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::{rotate_z, Primitive};

/// Instance id of pixels and points that hit nothing.
pub const SKY_ID: u32 = 0;
/// Instance id of the bare ground plane.
pub const GROUND_ID: u32 = 1;

/// The instance id of `Scene::objects[index]`.
pub fn object_id(index: usize) -> u32 {
    u32::try_from(index).map_or(u32::MAX, |i| i.saturating_add(2))
}

/// The object index of an instance id, if it names an object.
pub fn object_index(id: u32) -> Option<usize> {
    id.checked_sub(2).map(|i| i as usize)
}

/// Object categories (the paper's 17 classes of the real-world benchmark,
/// as listed in the simulator issue).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    /// Trunk and crown.
    Tree,
    /// A low round shrub.
    Bush,
    /// A street lamp: thin pole with a head.
    LampPost,
    /// A bare thin pole (bollard, flag pole, utility pole).
    Pole,
    /// A road sign: thin pole with a plate.
    Sign,
    /// A bench with seat, back and legs.
    Bench,
    /// A car: body, cabin and wheels.
    Car,
    /// A building block.
    Building,
    /// A gate: two pillars and a beam one can fly through.
    Gate,
    /// A road or path surface (ground cover, not an obstacle).
    Road,
    /// A lawn (ground cover, not an obstacle).
    Grass,
    /// A fountain: basin and column.
    Fountain,
    /// A statue on a pedestal.
    Statue,
    /// A litter bin.
    Bin,
    /// A fence of thin posts and rails.
    Fence,
    /// A bicycle (thin frame and wheels); may move.
    Bicycle,
    /// A pedestrian; may move.
    Pedestrian,
}

impl Class {
    /// Every class, in file order.
    pub const ALL: [Class; 17] = [
        Class::Tree,
        Class::Bush,
        Class::LampPost,
        Class::Pole,
        Class::Sign,
        Class::Bench,
        Class::Car,
        Class::Building,
        Class::Gate,
        Class::Road,
        Class::Grass,
        Class::Fountain,
        Class::Statue,
        Class::Bin,
        Class::Fence,
        Class::Bicycle,
        Class::Pedestrian,
    ];

    /// The name used in scene files (`lamp_post`).
    pub fn name(self) -> &'static str {
        match self {
            Class::Tree => "tree",
            Class::Bush => "bush",
            Class::LampPost => "lamp_post",
            Class::Pole => "pole",
            Class::Sign => "sign",
            Class::Bench => "bench",
            Class::Car => "car",
            Class::Building => "building",
            Class::Gate => "gate",
            Class::Road => "road",
            Class::Grass => "grass",
            Class::Fountain => "fountain",
            Class::Statue => "statue",
            Class::Bin => "bin",
            Class::Fence => "fence",
            Class::Bicycle => "bicycle",
            Class::Pedestrian => "pedestrian",
        }
    }

    /// The class from its file name.
    pub fn from_name(name: &str) -> Option<Class> {
        Class::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The class colour (sRGB) objects get when the file gives none.
    pub fn default_color(self) -> [u8; 3] {
        match self {
            Class::Tree => [46, 125, 50],
            Class::Bush => [104, 159, 56],
            Class::LampPost => [52, 54, 60],
            Class::Pole => [160, 160, 160],
            Class::Sign => [30, 90, 200],
            Class::Bench => [141, 85, 36],
            Class::Car => [200, 30, 30],
            Class::Building => [190, 170, 150],
            Class::Gate => [90, 60, 40],
            Class::Road => [70, 70, 75],
            Class::Grass => [120, 180, 80],
            Class::Fountain => [150, 190, 220],
            Class::Statue => [200, 200, 190],
            Class::Bin => [20, 110, 60],
            Class::Fence => [180, 150, 90],
            Class::Bicycle => [240, 200, 0],
            Class::Pedestrian => [230, 100, 160],
        }
    }

    /// A typical bounding size `[x, y, z]` (m), x along the object's yaw.
    pub fn default_size(self) -> [f64; 3] {
        match self {
            Class::Tree => [4.0, 4.0, 7.0],
            Class::Bush => [1.6, 1.6, 1.0],
            Class::LampPost => [0.6, 0.4, 5.0],
            Class::Pole => [0.12, 0.12, 4.0],
            Class::Sign => [0.1, 0.7, 2.5],
            Class::Bench => [1.8, 0.6, 0.9],
            Class::Car => [4.4, 1.8, 1.5],
            Class::Building => [16.0, 12.0, 12.0],
            Class::Gate => [0.6, 6.0, 4.0],
            Class::Road => [40.0, 7.0, 0.05],
            Class::Grass => [12.0, 12.0, 0.03],
            Class::Fountain => [4.0, 4.0, 2.5],
            Class::Statue => [1.2, 1.2, 3.0],
            Class::Bin => [0.5, 0.5, 1.0],
            Class::Fence => [10.0, 0.08, 1.2],
            Class::Bicycle => [1.75, 0.5, 1.05],
            Class::Pedestrian => [0.5, 0.4, 1.75],
        }
    }

    /// Ground cover (road, grass): seen by the sensors, not an obstacle for
    /// the vehicle (the ground itself is handled as ground contact).
    pub fn is_ground_cover(self) -> bool {
        matches!(self, Class::Road | Class::Grass)
    }

    /// Classes that may carry a [`Motion`].
    pub fn can_move(self) -> bool {
        matches!(self, Class::Pedestrian | Class::Bicycle)
    }
}

/// The kind of scene, as generated (or `custom` for hand-made files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// Buildings round a plaza with a fountain, paths and lawns.
    Campus,
    /// Lawns, trees, bushes, a path loop, benches and a fence.
    Park,
    /// A road with parked cars, buildings on both sides, lamps and signs.
    Street,
    /// Authored by hand.
    Custom,
}

impl SceneKind {
    /// The file name of the kind.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Campus => "campus",
            SceneKind::Park => "park",
            SceneKind::Street => "street",
            SceneKind::Custom => "custom",
        }
    }
}

/// A path an object walks or rides back and forth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Ground points `[x, y]` (m) visited after the object's own position;
    /// the path is then walked back, and so on.
    pub waypoints_m: Vec<[f64; 2]>,
    /// Speed along the path (m/s).
    pub speed_m_s: f64,
}

/// One object of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Its class.
    pub class: Class,
    /// Centre of its footprint on its base, world ENU (m); `z` is the base
    /// height (0 on the ground).
    pub position_m: [f64; 3],
    /// Heading of its x axis, degrees counter-clockwise from east.
    pub yaw_deg: f64,
    /// Bounding size `[x, y, z]` (m) in its own axes.
    pub size_m: [f64; 3],
    /// sRGB colour of its main parts.
    pub color: [u8; 3],
    /// Motion along a path, for pedestrians and bicycles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<Motion>,
}

/// One coloured primitive of an object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    /// Its geometry (object-local before [`Primitive::placed`]).
    pub primitive: Primitive,
    /// Its colour.
    pub color: [u8; 3],
}

fn scale_color(c: [u8; 3], f: f64) -> [u8; 3] {
    c.map(|v| (f64::from(v) * f).round().clamp(0.0, 255.0) as u8)
}

fn cuboid(center: Vector3<f64>, size: Vector3<f64>, color: [u8; 3]) -> Part {
    Part {
        primitive: Primitive::Box {
            center,
            half_extents: size * 0.5,
            yaw_rad: 0.0,
        },
        color,
    }
}

fn cylinder(x: f64, y: f64, z: f64, radius: f64, height: f64, color: [u8; 3]) -> Part {
    Part {
        primitive: Primitive::Cylinder {
            base: Vector3::new(x, y, z),
            radius,
            height,
        },
        color,
    }
}

fn sphere(center: Vector3<f64>, radius: f64, color: [u8; 3]) -> Part {
    Part {
        primitive: Primitive::Sphere { center, radius },
        color,
    }
}

impl SceneObject {
    /// An object with the class's default colour and no motion.
    pub fn new(class: Class, position_m: [f64; 3], yaw_deg: f64, size_m: [f64; 3]) -> Self {
        SceneObject {
            class,
            position_m,
            yaw_deg,
            size_m,
            color: class.default_color(),
            motion: None,
        }
    }

    /// The parts in the object's own frame: origin at the base centre, x
    /// along its heading, z up.
    pub fn parts(&self) -> Vec<Part> {
        let [sx, sy, sz] = self.size_m;
        let c = self.color;
        let dark = scale_color(c, 0.45);
        let small = sx.min(sy);
        match self.class {
            Class::Tree => {
                let crown_r = (small * 0.5).min(sz * 0.45);
                let trunk_h = (sz - 1.6 * crown_r).max(sz * 0.3);
                vec![
                    cylinder(
                        0.0,
                        0.0,
                        0.0,
                        (small * 0.06).max(0.06),
                        trunk_h,
                        [101, 67, 33],
                    ),
                    sphere(Vector3::new(0.0, 0.0, sz - crown_r), crown_r, c),
                ]
            }
            Class::Bush => {
                let r = (small * 0.5).min(sz);
                vec![sphere(Vector3::new(0.0, 0.0, sz - r), r, c)]
            }
            Class::LampPost => {
                let head_h = 0.2f64.min(sz * 0.1);
                vec![
                    cylinder(0.0, 0.0, 0.0, 0.06, sz - head_h, c),
                    cuboid(
                        Vector3::new(0.0, 0.0, sz - head_h * 0.5),
                        Vector3::new(sx, sy, head_h),
                        [250, 240, 200],
                    ),
                ]
            }
            Class::Pole => vec![cylinder(0.0, 0.0, 0.0, small * 0.5, sz, c)],
            Class::Sign => {
                let plate_h = (sy * 0.8).min(sz * 0.35);
                vec![
                    cylinder(
                        0.0,
                        0.0,
                        0.0,
                        0.04,
                        sz - plate_h * 0.5,
                        Class::LampPost.default_color(),
                    ),
                    cuboid(
                        Vector3::new(0.0, 0.0, sz - plate_h * 0.5),
                        Vector3::new(sx.min(0.05), sy, plate_h),
                        c,
                    ),
                ]
            }
            Class::Bench => {
                let seat_z = sz * 0.5;
                vec![
                    cuboid(
                        Vector3::new(0.0, 0.0, seat_z),
                        Vector3::new(sx, sy, 0.08),
                        c,
                    ),
                    cuboid(
                        Vector3::new(0.0, -sy * 0.45, seat_z + (sz - seat_z) * 0.5),
                        Vector3::new(sx, 0.06, sz - seat_z),
                        c,
                    ),
                    cuboid(
                        Vector3::new(-sx * 0.45, 0.0, seat_z * 0.5),
                        Vector3::new(0.06, sy, seat_z),
                        dark,
                    ),
                    cuboid(
                        Vector3::new(sx * 0.45, 0.0, seat_z * 0.5),
                        Vector3::new(0.06, sy, seat_z),
                        dark,
                    ),
                ]
            }
            Class::Car => {
                let wheel_h = sz * 0.3;
                let body_h = sz * 0.4;
                let mut parts = vec![
                    cuboid(
                        Vector3::new(0.0, 0.0, wheel_h * 0.5 + body_h * 0.5),
                        Vector3::new(sx, sy, body_h),
                        c,
                    ),
                    cuboid(
                        Vector3::new(
                            -sx * 0.05,
                            0.0,
                            wheel_h * 0.5 + body_h + (sz - wheel_h * 0.5 - body_h) * 0.5,
                        ),
                        Vector3::new(sx * 0.55, sy * 0.9, sz - wheel_h * 0.5 - body_h),
                        scale_color(c, 0.8),
                    ),
                ];
                for (fx, fy) in [(0.32, 0.42), (0.32, -0.42), (-0.32, 0.42), (-0.32, -0.42)] {
                    parts.push(cuboid(
                        Vector3::new(sx * fx, sy * fy, wheel_h * 0.5),
                        Vector3::new(wheel_h, sy * 0.16, wheel_h),
                        [25, 25, 25],
                    ));
                }
                parts
            }
            Class::Building => vec![cuboid(
                Vector3::new(0.0, 0.0, sz * 0.5),
                Vector3::new(sx, sy, sz),
                c,
            )],
            Class::Gate => {
                let pillar = sx.min(sy * 0.2);
                let beam_h = (sz * 0.12).max(0.2);
                vec![
                    cuboid(
                        Vector3::new(0.0, sy * 0.5 - pillar * 0.5, sz * 0.5),
                        Vector3::new(sx, pillar, sz),
                        c,
                    ),
                    cuboid(
                        Vector3::new(0.0, -sy * 0.5 + pillar * 0.5, sz * 0.5),
                        Vector3::new(sx, pillar, sz),
                        c,
                    ),
                    cuboid(
                        Vector3::new(0.0, 0.0, sz - beam_h * 0.5),
                        Vector3::new(sx, sy, beam_h),
                        scale_color(c, 0.8),
                    ),
                ]
            }
            Class::Road | Class::Grass => vec![cuboid(
                Vector3::new(0.0, 0.0, sz * 0.5),
                Vector3::new(sx, sy, sz),
                c,
            )],
            Class::Fountain => {
                let basin_h = (sz * 0.25).min(0.7);
                let top_r = (small * 0.12).max(0.2).min(sz * 0.3);
                vec![
                    cylinder(0.0, 0.0, 0.0, small * 0.5, basin_h, [180, 180, 175]),
                    cylinder(0.0, 0.0, 0.0, (small * 0.08).max(0.15), sz - top_r, c),
                    sphere(Vector3::new(0.0, 0.0, sz - top_r), top_r, c),
                ]
            }
            Class::Statue => {
                let ped_h = sz * 0.35;
                let head_r = (small * 0.15).max(0.1);
                vec![
                    cuboid(
                        Vector3::new(0.0, 0.0, ped_h * 0.5),
                        Vector3::new(sx, sy, ped_h),
                        [150, 150, 150],
                    ),
                    cylinder(
                        0.0,
                        0.0,
                        ped_h,
                        small * 0.25,
                        (sz - ped_h - 2.0 * head_r).max(0.01),
                        c,
                    ),
                    sphere(Vector3::new(0.0, 0.0, sz - head_r), head_r, c),
                ]
            }
            Class::Bin => vec![cylinder(0.0, 0.0, 0.0, small * 0.5, sz, c)],
            Class::Fence => {
                let mut parts = Vec::new();
                let posts = ((sx / 2.0).ceil() as usize).max(1);
                for i in 0..=posts {
                    let x = -sx * 0.5 + sx * i as f64 / posts as f64;
                    parts.push(cylinder(x, 0.0, 0.0, 0.04, sz, dark));
                }
                for z in [sz * 0.45, sz * 0.92] {
                    parts.push(cuboid(
                        Vector3::new(0.0, 0.0, z),
                        Vector3::new(sx, sy.min(0.05), 0.06),
                        c,
                    ));
                }
                parts
            }
            Class::Bicycle => {
                let wheel = (sz * 0.62).min(sx * 0.4);
                vec![
                    cuboid(
                        Vector3::new(sx * 0.5 - wheel * 0.5, 0.0, wheel * 0.5),
                        Vector3::new(wheel, 0.04, wheel),
                        [30, 30, 30],
                    ),
                    cuboid(
                        Vector3::new(-sx * 0.5 + wheel * 0.5, 0.0, wheel * 0.5),
                        Vector3::new(wheel, 0.04, wheel),
                        [30, 30, 30],
                    ),
                    cuboid(
                        Vector3::new(0.0, 0.0, wheel * 0.85),
                        Vector3::new(sx - wheel, 0.05, 0.05),
                        c,
                    ),
                    cylinder(
                        sx * 0.5 - wheel * 0.5,
                        0.0,
                        wheel * 0.5,
                        0.025,
                        (sz - wheel * 0.5).max(0.01),
                        c,
                    ),
                    cuboid(
                        Vector3::new(sx * 0.5 - wheel * 0.5, 0.0, sz - 0.02),
                        Vector3::new(0.04, sy, 0.04),
                        c,
                    ),
                ]
            }
            Class::Pedestrian => {
                let head_r = 0.11f64.min(sz * 0.08);
                vec![
                    cylinder(0.0, 0.0, 0.0, small * 0.5, (sz - 2.0 * head_r).max(0.01), c),
                    sphere(Vector3::new(0.0, 0.0, sz - head_r), head_r, [224, 172, 140]),
                ]
            }
        }
    }

    /// Where the object's base centre is and which way it faces at `t_s`
    /// seconds of scene time (static objects: always their position).
    pub fn pose_at(&self, t_s: f64) -> (Vector3<f64>, f64) {
        let base = Vector3::from(self.position_m);
        let yaw = self.yaw_deg.to_radians();
        let Some(motion) = &self.motion else {
            return (base, yaw);
        };
        let mut points = vec![Vector2::new(base.x, base.y)];
        points.extend(motion.waypoints_m.iter().map(|p| Vector2::from(*p)));
        let lengths: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
        let total: f64 = lengths.iter().sum();
        if total <= 0.0 || motion.speed_m_s <= 0.0 || !t_s.is_finite() {
            return (base, yaw);
        }
        let travelled = (motion.speed_m_s * t_s.max(0.0)).rem_euclid(2.0 * total);
        let (mut s, forward) = if travelled <= total {
            (travelled, true)
        } else {
            (2.0 * total - travelled, false)
        };
        for (i, len) in lengths.iter().enumerate() {
            if s <= *len || i + 1 == lengths.len() {
                let a = points[i];
                let b = points[i + 1];
                let f = if *len > 0.0 { (s / len).min(1.0) } else { 0.0 };
                let p = a + (b - a) * f;
                let dir = if forward { b - a } else { a - b };
                let heading = if dir.norm_squared() > 0.0 {
                    dir.y.atan2(dir.x)
                } else {
                    yaw
                };
                return (Vector3::new(p.x, p.y, base.z), heading);
            }
            s -= len;
        }
        (base, yaw)
    }

    /// The parts in the world frame at scene time `t_s`.
    pub fn world_parts(&self, t_s: f64) -> Vec<Part> {
        let (base, yaw) = self.pose_at(t_s);
        self.parts()
            .into_iter()
            .map(|p| Part {
                primitive: p.primitive.placed(Vector3::zeros(), yaw, base),
                color: p.color,
            })
            .collect()
    }

    /// Whether it moves.
    pub fn is_dynamic(&self) -> bool {
        self.motion.is_some()
    }

    /// Radius of the object's footprint circle (for placement).
    pub fn footprint_radius(&self) -> f64 {
        0.5 * (self.size_m[0].hypot(self.size_m[1]))
    }

    /// A point of the object's footprint rotated into the world (helper for
    /// the generator's layouts).
    pub fn local_to_world_xy(&self, local: Vector2<f64>) -> Vector2<f64> {
        let p = rotate_z(local.push(0.0), self.yaw_deg.to_radians());
        Vector2::new(self.position_m[0] + p.x, self.position_m[1] + p.y)
    }
}

/// A complete scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// A name for logs and file names.
    pub name: String,
    /// How it was made.
    pub kind: SceneKind,
    /// The generator seed, for generated scenes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Size `[x, y]` (m) of the ground area centred on the origin that the
    /// objects occupy (the ground plane itself is unbounded).
    pub extent_m: [f64; 2],
    /// The objects; object `i` has instance id `i + 2`.
    pub objects: Vec<SceneObject>,
}

impl Scene {
    /// Number of objects of each class, in [`Class::ALL`] order.
    pub fn class_counts(&self) -> [usize; 17] {
        let mut counts = [0; 17];
        for o in &self.objects {
            if let Some(i) = Class::ALL.iter().position(|c| *c == o.class) {
                counts[i] += 1;
            }
        }
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_has_parts_inside_its_size() {
        for class in Class::ALL {
            let o = SceneObject::new(class, [0.0; 3], 0.0, class.default_size());
            let parts = o.parts();
            assert!(!parts.is_empty(), "{class:?}");
            let [sx, sy, sz] = class.default_size();
            for p in parts {
                let b = p.primitive.aabb();
                // A bush is a sphere sunk into the ground (its lower part
                // is never seen); everything else stands on it.
                if class != Class::Bush {
                    assert!(b.min.z >= -1e-9, "{class:?} below ground: {b:?}");
                }
                assert!(b.max.z <= sz + 0.25 + 1e-9, "{class:?} too tall: {b:?}");
                assert!(
                    b.max.x <= sx * 0.5 + 0.25 && b.max.y <= sy * 0.5 + 0.25,
                    "{class:?}"
                );
            }
            assert_eq!(Class::from_name(class.name()), Some(class));
        }
    }

    #[test]
    fn moving_object_walks_back_and_forth() {
        let mut o = SceneObject::new(Class::Pedestrian, [0.0, 0.0, 0.0], 0.0, [0.5, 0.4, 1.75]);
        o.motion = Some(Motion {
            waypoints_m: vec![[10.0, 0.0]],
            speed_m_s: 1.0,
        });
        let (p, yaw) = o.pose_at(4.0);
        assert!((p.x - 4.0).abs() < 1e-12 && yaw.abs() < 1e-12);
        let (p, yaw) = o.pose_at(14.0);
        assert!((p.x - 6.0).abs() < 1e-12);
        assert!((yaw.abs() - std::f64::consts::PI).abs() < 1e-12);
        let (p, _) = o.pose_at(20.0);
        assert!(p.x.abs() < 1e-12);
    }

    #[test]
    fn ids_round_trip() {
        assert_eq!(object_index(object_id(5)), Some(5));
        assert_eq!(object_index(SKY_ID), None);
        assert_eq!(object_index(GROUND_ID), None);
    }
}

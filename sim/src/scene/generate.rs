//! Seeded procedural scenes. The same `(kind, seed)` always gives the same
//! scene, bit for bit.
//!
//! Every layout contains all 17 classes, repeated instances of the same
//! class (rows of trees, parked cars of the same colour, benches), thin
//! structures (poles, lamp posts, sign posts, fences, bicycles), occluders
//! (buildings, cars, bushes) and pedestrians and bicycles moving along the
//! paths. A disc of [`CLEAR_RADIUS_M`] round the origin (the take-off point)
//! is kept free of obstacles; ground cover may lie under it.
//!
//! * **campus** (100 × 100 m): a road along the south edge, a path north
//!   through a gate to a plaza with a fountain, buildings round it, lawns.
//! * **park** (80 × 80 m): one lawn, a square path loop, scattered trees and
//!   bushes, a fence round it with a gate, a kiosk and two parked cars.
//! * **street** (120 × 40 m): a road along x with pavements, parked cars on
//!   both sides, building rows, lamp posts and street trees; people and
//!   bicycles move on either side of the take-off area, not through it.

use nalgebra::Vector2;
use thiserror::Error;

use super::{Class, Motion, Scene, SceneKind, SceneObject};
use crate::rng::Rng;

/// Radius round the origin kept free of obstacles (m).
pub const CLEAR_RADIUS_M: f64 = 6.0;

/// Why no scene could be generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum GenerateError {
    /// `custom` scenes are authored, not generated.
    #[error("custom scenes are authored by hand; generate campus, park or street")]
    NotGenerated,
}

/// Car colours: repeated so that scenes have several cars of one colour.
const CAR_COLORS: [[u8; 3]; 7] = [
    [200, 30, 30],
    [30, 60, 200],
    [235, 235, 235],
    [25, 25, 25],
    [160, 165, 170],
    [230, 200, 20],
    [30, 140, 60],
];

fn round_to(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

struct Placer {
    rng: Rng,
    objects: Vec<SceneObject>,
    /// Footprint discs of placed obstacles.
    taken: Vec<(Vector2<f64>, f64)>,
    half_extent: Vector2<f64>,
}

impl Placer {
    fn new(seed: u64, extent: [f64; 2]) -> Self {
        Placer {
            rng: Rng::stream(seed, 1),
            objects: Vec::new(),
            taken: Vec::new(),
            half_extent: Vector2::new(extent[0], extent[1]) * 0.5,
        }
    }

    fn jitter(&mut self, size: [f64; 3], amount: f64) -> [f64; 3] {
        size.map(|s| round_to(s * self.rng.range(1.0 - amount, 1.0 + amount), 0.01).max(0.01))
    }

    /// Places an object unless it overlaps an obstacle, leaves the area or
    /// enters the take-off disc. Returns its index.
    fn place(
        &mut self,
        class: Class,
        at: Vector2<f64>,
        yaw_deg: f64,
        size: [f64; 3],
        margin: f64,
    ) -> Option<usize> {
        let obj = SceneObject::new(
            class,
            [round_to(at.x, 0.01), round_to(at.y, 0.01), 0.0],
            round_to(yaw_deg, 0.1),
            size,
        );
        let r = obj.footprint_radius();
        let p = Vector2::new(obj.position_m[0], obj.position_m[1]);
        if p.x.abs() > self.half_extent.x || p.y.abs() > self.half_extent.y {
            return None;
        }
        if class == Class::Fence {
            // Long and thin: its footprint disc would block everything
            // around it. Only the take-off disc is checked, exactly.
            let half = obj.local_to_world_xy(Vector2::new(obj.size_m[0] * 0.5, 0.0)) - p;
            if segment_distance_to_origin(p - half, p + half) < CLEAR_RADIUS_M {
                return None;
            }
        } else if !class.is_ground_cover() {
            if p.norm() < CLEAR_RADIUS_M + r {
                return None;
            }
            if self
                .taken
                .iter()
                .any(|(c, cr)| (*c - p).norm() < cr + r + margin)
            {
                return None;
            }
            self.taken.push((p, r));
        }
        self.objects.push(obj);
        Some(self.objects.len() - 1)
    }

    /// Places `count` objects at random points of a rectangle, with random
    /// heading and size jitter; gives up on a point after 30 tries.
    fn scatter(
        &mut self,
        class: Class,
        count: usize,
        lo: Vector2<f64>,
        hi: Vector2<f64>,
        jitter: f64,
    ) {
        for _ in 0..count {
            for _ in 0..30 {
                let at = Vector2::new(self.rng.range(lo.x, hi.x), self.rng.range(lo.y, hi.y));
                let yaw = self.rng.range(-180.0, 180.0);
                let size = self.jitter(class.default_size(), jitter);
                if self.place(class, at, yaw, size, 0.5).is_some() {
                    break;
                }
            }
        }
    }

    /// Places objects every `step` metres along a segment.
    fn row(
        &mut self,
        class: Class,
        from: Vector2<f64>,
        to: Vector2<f64>,
        step: f64,
        yaw_deg: f64,
        jitter: f64,
    ) {
        let len = (to - from).norm();
        let n = (len / step).floor() as usize;
        for i in 0..=n {
            let f = if n == 0 { 0.0 } else { i as f64 / n as f64 };
            let size = self.jitter(class.default_size(), jitter);
            self.place(class, from + (to - from) * f, yaw_deg, size, 0.2);
        }
    }

    fn ground(&mut self, class: Class, center: Vector2<f64>, size_xy: [f64; 2], yaw_deg: f64) {
        let h = class.default_size()[2];
        self.place(class, center, yaw_deg, [size_xy[0], size_xy[1], h], 0.0);
    }

    fn set_color(&mut self, index: Option<usize>, color: [u8; 3]) {
        if let Some(o) = index.and_then(|i| self.objects.get_mut(i)) {
            o.color = color;
        }
    }

    /// Gives the object a back-and-forth path unless the path passes the
    /// take-off disc.
    fn set_motion(&mut self, index: Option<usize>, waypoints: &[Vector2<f64>], speed_m_s: f64) {
        let Some(o) = index.and_then(|i| self.objects.get_mut(i)) else {
            return;
        };
        let mut prev = Vector2::new(o.position_m[0], o.position_m[1]);
        for w in waypoints {
            if segment_distance_to_origin(prev, *w) < CLEAR_RADIUS_M + 1.0 {
                return;
            }
            prev = *w;
        }
        o.motion = Some(Motion {
            waypoints_m: waypoints
                .iter()
                .map(|w| [round_to(w.x, 0.01), round_to(w.y, 0.01)])
                .collect(),
            speed_m_s: round_to(speed_m_s, 0.01),
        });
    }

    fn car_color(&mut self) -> [u8; 3] {
        // Red is drawn three times as often: repeated same-colour cars.
        let i = self.rng.below(CAR_COLORS.len() + 2);
        CAR_COLORS[if i >= CAR_COLORS.len() { 0 } else { i }]
    }

    fn walker(&mut self, class: Class, from: Vector2<f64>, to: Vector2<f64>, speed: f64) {
        let size = self.jitter(class.default_size(), 0.08);
        let d = to - from;
        let yaw = d.y.atan2(d.x).to_degrees();
        let idx = self.place(class, from, yaw, size, 0.3);
        self.set_motion(idx, &[to], speed);
    }
}

fn segment_distance_to_origin(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        (-a.dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t).norm()
}

fn v(x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(x, y)
}

/// Generates a scene of `kind` from `seed`.
pub fn generate(kind: SceneKind, seed: u64) -> Result<Scene, GenerateError> {
    let (extent, objects) = match kind {
        SceneKind::Campus => ([100.0, 100.0], campus(seed)),
        SceneKind::Park => ([80.0, 80.0], park(seed)),
        SceneKind::Street => ([120.0, 40.0], street(seed)),
        SceneKind::Custom => return Err(GenerateError::NotGenerated),
    };
    Ok(Scene {
        name: format!("{}-{seed}", kind.name()),
        kind,
        seed: Some(seed),
        extent_m: extent,
        objects,
    })
}

fn campus(seed: u64) -> Vec<SceneObject> {
    let mut p = Placer::new(seed, [100.0, 100.0]);
    // Ground cover first (it never blocks anything).
    p.ground(Class::Road, v(0.0, -20.0), [100.0, 7.0], 0.0);
    p.ground(Class::Road, v(0.0, 8.0), [4.0, 49.0], 0.0);
    for (x, y) in [(-16.0, 0.0), (16.0, 0.0), (-16.0, 30.0), (16.0, 30.0)] {
        let size = [
            round_to(p.rng.range(14.0, 22.0), 0.01),
            round_to(p.rng.range(12.0, 18.0), 0.01),
        ];
        p.ground(Class::Grass, v(x, y), size, 0.0);
    }
    // Plaza.
    p.place(Class::Fountain, v(0.0, 18.0), 0.0, [5.0, 5.0, 2.5], 1.0);
    for i in 0..6 {
        let a = i as f64 * 60.0 + 30.0;
        let dir = Vector2::new(a.to_radians().cos(), a.to_radians().sin());
        p.place(
            Class::Bench,
            v(0.0, 18.0) + dir * 6.0,
            a + 90.0,
            Class::Bench.default_size(),
            0.3,
        );
    }
    p.place(Class::Statue, v(-7.0, 26.0), 0.0, [1.4, 1.4, 3.2], 0.5);
    p.place(Class::Statue, v(7.0, 26.0), 0.0, [1.4, 1.4, 3.2], 0.5);
    p.place(
        Class::Bin,
        v(3.5, 12.0),
        0.0,
        Class::Bin.default_size(),
        0.2,
    );
    p.place(
        Class::Bin,
        v(-3.5, 12.0),
        0.0,
        Class::Bin.default_size(),
        0.2,
    );
    // Gate on the path, with bollards beside it.
    p.place(Class::Gate, v(0.0, -12.0), 90.0, [0.6, 6.0, 4.0], 0.2);
    for x in [-4.0, 4.0] {
        p.place(Class::Pole, v(x, -12.5), 0.0, [0.15, 0.15, 1.0], 0.1);
    }
    // Buildings.
    for (x, y) in [
        (-32.0, 28.0),
        (32.0, 28.0),
        (-32.0, 2.0),
        (32.0, 2.0),
        (0.0, 42.0),
    ] {
        let size = [
            round_to(p.rng.range(14.0, 22.0), 0.01),
            round_to(p.rng.range(10.0, 14.0), 0.01),
            round_to(p.rng.range(8.0, 20.0), 0.01),
        ];
        p.place(Class::Building, v(x, y), 0.0, size, 1.0);
    }
    // Lamp posts along the road, trees along the path.
    p.row(
        Class::LampPost,
        v(-45.0, -15.5),
        v(45.0, -15.5),
        12.0,
        0.0,
        0.05,
    );
    p.row(Class::Tree, v(-4.5, -4.0), v(-4.5, 10.0), 7.0, 0.0, 0.2);
    p.row(Class::Tree, v(4.5, -4.0), v(4.5, 10.0), 7.0, 0.0, 0.2);
    // Parked cars along the road.
    for i in 0..6 {
        let x = -35.0 + i as f64 * 12.0 + p.rng.range(-1.0, 1.0);
        let color = p.car_color();
        let size = p.jitter(Class::Car.default_size(), 0.05);
        let idx = p.place(Class::Car, v(x, -22.5), 0.0, size, 0.3);
        p.set_color(idx, color);
    }
    p.place(
        Class::Sign,
        v(-3.0, -16.0),
        90.0,
        Class::Sign.default_size(),
        0.2,
    );
    p.place(
        Class::Sign,
        v(20.0, -16.0),
        90.0,
        Class::Sign.default_size(),
        0.2,
    );
    p.scatter(Class::Pole, 2, v(-45.0, -17.0), v(45.0, -16.0), 0.1);
    // Fences along the west and east edges.
    p.place(Class::Fence, v(-47.0, 10.0), 90.0, [30.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(47.0, 10.0), 90.0, [30.0, 0.08, 1.2], 0.1);
    p.scatter(Class::Tree, 8, v(-45.0, -12.0), v(45.0, 45.0), 0.25);
    p.scatter(Class::Bush, 10, v(-40.0, -12.0), v(40.0, 40.0), 0.3);
    // Bicycles: two parked, two riding along the road.
    p.place(
        Class::Bicycle,
        v(2.5, -8.0),
        90.0,
        Class::Bicycle.default_size(),
        0.2,
    );
    p.place(
        Class::Bicycle,
        v(-2.5, 30.0),
        90.0,
        Class::Bicycle.default_size(),
        0.2,
    );
    p.walker(Class::Bicycle, v(-40.0, -18.5), v(40.0, -18.5), 4.0);
    p.walker(Class::Bicycle, v(40.0, -21.0), v(-40.0, -21.0), 3.5);
    // Pedestrians: some standing, most walking.
    p.walker(Class::Pedestrian, v(-1.0, 9.0), v(-1.0, 35.0), 1.3);
    p.walker(Class::Pedestrian, v(1.0, 36.0), v(1.0, 9.0), 1.1);
    p.walker(Class::Pedestrian, v(-30.0, -16.5), v(30.0, -16.5), 1.4);
    p.walker(Class::Pedestrian, v(-10.0, 18.0), v(10.0, 18.0), 1.2);
    p.scatter(Class::Pedestrian, 2, v(-20.0, 10.0), v(20.0, 30.0), 0.08);
    p.objects
}

fn park(seed: u64) -> Vec<SceneObject> {
    let mut p = Placer::new(seed, [80.0, 80.0]);
    p.ground(Class::Grass, v(0.0, 0.0), [78.0, 78.0], 0.0);
    // A square path loop at ±20 m and a spur to the gate at the south.
    p.ground(Class::Road, v(0.0, -20.0), [43.0, 3.0], 0.0);
    p.ground(Class::Road, v(0.0, 20.0), [43.0, 3.0], 0.0);
    p.ground(Class::Road, v(-20.0, 0.0), [3.0, 43.0], 0.0);
    p.ground(Class::Road, v(20.0, 0.0), [3.0, 43.0], 0.0);
    p.ground(Class::Road, v(0.0, -30.0), [3.0, 20.0], 0.0);
    p.place(Class::Fountain, v(0.0, 12.0), 0.0, [4.0, 4.0, 2.2], 1.0);
    p.place(
        Class::Statue,
        v(-12.0, -12.0),
        45.0,
        Class::Statue.default_size(),
        0.5,
    );
    // Benches and lamps along the loop.
    for (x, y, yaw) in [
        (-10.0, -22.0, 0.0),
        (10.0, -22.0, 0.0),
        (-10.0, 22.0, 180.0),
        (10.0, 22.0, 180.0),
        (-22.0, 8.0, -90.0),
        (22.0, -8.0, 90.0),
    ] {
        p.place(Class::Bench, v(x, y), yaw, Class::Bench.default_size(), 0.3);
    }
    for (x, y) in [
        (-22.0, -22.0),
        (22.0, -22.0),
        (-22.0, 22.0),
        (22.0, 22.0),
        (0.0, -22.0),
        (0.0, 22.0),
        (-22.0, 0.0),
        (22.0, 0.0),
    ] {
        p.place(
            Class::LampPost,
            v(x, y),
            0.0,
            Class::LampPost.default_size(),
            0.2,
        );
    }
    for (x, y) in [(-12.0, -22.2), (12.0, 22.2), (22.2, 12.0), (-22.2, -12.0)] {
        p.place(Class::Bin, v(x, y), 0.0, Class::Bin.default_size(), 0.1);
    }
    // Fence round the park, a gate in the south side.
    p.place(Class::Fence, v(-21.0, -39.0), 0.0, [36.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(21.0, -39.0), 0.0, [36.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(0.0, 39.0), 0.0, [78.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(-39.0, 0.0), 90.0, [76.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(39.0, 0.0), 90.0, [76.0, 0.08, 1.2], 0.1);
    p.place(Class::Gate, v(0.0, -39.0), 90.0, [0.6, 5.0, 3.5], 0.0);
    p.place(
        Class::Sign,
        v(3.0, -36.0),
        0.0,
        Class::Sign.default_size(),
        0.2,
    );
    p.place(
        Class::Sign,
        v(-23.0, 23.0),
        45.0,
        Class::Sign.default_size(),
        0.2,
    );
    p.row(Class::Pole, v(-3.0, -34.0), v(3.0, -34.0), 3.0, 0.0, 0.05);
    // A kiosk and two cars in a small car park in the north-east corner.
    p.place(Class::Building, v(30.0, 31.0), 0.0, [6.0, 4.0, 3.0], 0.5);
    for x in [24.0, 27.5] {
        let color = p.car_color();
        let idx = p.place(Class::Car, v(x, 26.0), 90.0, Class::Car.default_size(), 0.2);
        p.set_color(idx, color);
    }
    p.scatter(Class::Tree, 22, v(-37.0, -37.0), v(37.0, 37.0), 0.3);
    p.scatter(Class::Bush, 14, v(-36.0, -36.0), v(36.0, 36.0), 0.35);
    p.place(
        Class::Bicycle,
        v(-8.0, -18.0),
        0.0,
        Class::Bicycle.default_size(),
        0.2,
    );
    p.walker(Class::Bicycle, v(-19.5, -19.5), v(19.5, -19.5), 4.0);
    p.walker(Class::Bicycle, v(19.5, 19.5), v(19.5, -15.0), 3.0);
    p.walker(Class::Pedestrian, v(-20.5, 15.0), v(-20.5, -15.0), 1.2);
    p.walker(Class::Pedestrian, v(15.0, 20.5), v(-15.0, 20.5), 1.3);
    p.walker(Class::Pedestrian, v(20.5, -15.0), v(20.5, 15.0), 1.0);
    p.walker(Class::Pedestrian, v(-15.0, -20.5), v(15.0, -20.5), 1.4);
    p.walker(Class::Pedestrian, v(0.5, -38.0), v(0.5, -22.0), 1.1);
    p.scatter(Class::Pedestrian, 3, v(-30.0, -30.0), v(30.0, 30.0), 0.08);
    p.objects
}

fn street(seed: u64) -> Vec<SceneObject> {
    let mut p = Placer::new(seed, [120.0, 40.0]);
    p.ground(Class::Road, v(0.0, 0.0), [120.0, 8.0], 0.0);
    p.ground(Class::Road, v(0.0, 5.5), [120.0, 3.0], 0.0);
    p.ground(Class::Road, v(0.0, -5.5), [120.0, 3.0], 0.0);
    p.ground(Class::Grass, v(-40.0, 9.0), [20.0, 3.0], 0.0);
    p.ground(Class::Grass, v(35.0, -9.0), [24.0, 3.0], 0.0);
    // A gate into a courtyard and two small squares, before the buildings.
    p.place(Class::Gate, v(-2.0, 12.0), 90.0, [0.6, 5.0, 3.5], 0.5);
    p.place(Class::Fountain, v(36.0, -14.0), 0.0, [3.5, 3.5, 2.0], 0.5);
    p.place(
        Class::Statue,
        v(-38.0, 14.0),
        0.0,
        Class::Statue.default_size(),
        0.5,
    );
    // Building rows on both sides, with gaps.
    for side in [-1.0, 1.0] {
        let mut x = -58.0;
        while x < 55.0 {
            let w = round_to(p.rng.range(10.0, 20.0), 0.01);
            let d = round_to(p.rng.range(8.0, 10.0), 0.01);
            let h = round_to(p.rng.range(8.0, 25.0), 0.01);
            if !p.rng.chance(0.15) {
                p.place(
                    Class::Building,
                    v(x + w * 0.5, side * (11.0 + d * 0.5)),
                    0.0,
                    [w, d, h],
                    0.1,
                );
            }
            x += w + p.rng.range(1.0, 4.0);
        }
    }
    for (x, side) in [(-30.0, 1.0), (12.0, -1.0), (40.0, 1.0), (-50.0, -1.0)] {
        p.place(
            Class::Sign,
            v(x, side * 4.6),
            90.0,
            Class::Sign.default_size(),
            0.2,
        );
    }
    p.row(Class::Pole, v(-20.0, -4.3), v(-8.0, -4.3), 3.0, 0.0, 0.05);
    p.row(Class::Pole, v(8.0, 4.3), v(20.0, 4.3), 3.0, 0.0, 0.05);
    for (x, side) in [(-25.0, 1.0), (5.0, -1.0), (30.0, 1.0), (-40.0, -1.0)] {
        p.place(
            Class::Bin,
            v(x, side * 6.5),
            0.0,
            Class::Bin.default_size(),
            0.1,
        );
    }
    for (x, side) in [(-15.0, 1.0), (25.0, -1.0), (45.0, -1.0)] {
        let yaw = if side > 0.0 { 0.0 } else { 180.0 };
        p.place(
            Class::Bench,
            v(x, side * 6.6),
            yaw,
            Class::Bench.default_size(),
            0.2,
        );
    }
    p.row(
        Class::LampPost,
        v(-54.0, 6.8),
        v(54.0, 6.8),
        15.0,
        0.0,
        0.05,
    );
    p.row(
        Class::LampPost,
        v(-46.5, -6.8),
        v(46.5, -6.8),
        15.0,
        0.0,
        0.05,
    );
    p.row(Class::Tree, v(-47.0, 8.5), v(47.0, 8.5), 15.0, 0.0, 0.2);
    p.row(Class::Tree, v(-54.0, -8.5), v(54.0, -8.5), 15.0, 0.0, 0.2);
    p.place(Class::Fence, v(-38.0, 10.6), 0.0, [16.0, 0.08, 1.2], 0.1);
    p.place(Class::Fence, v(36.0, -10.6), 0.0, [20.0, 0.08, 1.2], 0.1);
    // Parked cars on both kerbs.
    for side in [-1.0, 1.0] {
        let mut x = -55.0 + p.rng.range(0.0, 4.0);
        while x < 55.0 {
            if p.rng.chance(0.75) {
                let color = p.car_color();
                let yaw = if side > 0.0 { 180.0 } else { 0.0 };
                let size = p.jitter(Class::Car.default_size(), 0.05);
                let idx = p.place(Class::Car, v(x, side * 3.0), yaw, size, 0.3);
                p.set_color(idx, color);
            }
            x += p.rng.range(5.5, 8.0);
        }
    }
    p.scatter(Class::Bush, 6, v(-55.0, 8.5), v(55.0, 9.8), 0.3);
    p.place(
        Class::Bicycle,
        v(-12.0, 6.3),
        0.0,
        Class::Bicycle.default_size(),
        0.1,
    );
    p.place(
        Class::Bicycle,
        v(18.0, -6.3),
        0.0,
        Class::Bicycle.default_size(),
        0.1,
    );
    p.walker(Class::Bicycle, v(-55.0, 1.5), v(-9.0, 1.5), 5.0);
    p.walker(Class::Bicycle, v(55.0, -1.5), v(9.0, -1.5), 4.5);
    for (from, to, speed) in [
        (v(-50.0, 5.2), v(-9.0, 5.2), 1.3),
        (v(45.0, 5.8), v(9.0, 5.8), 1.1),
        (v(-45.0, -5.2), v(-9.0, -5.2), 1.4),
        (v(50.0, -5.8), v(9.0, -5.8), 1.2),
        (v(-30.0, 5.5), v(-10.0, 5.5), 0.9),
        (v(30.0, -5.5), v(10.0, -5.5), 1.5),
    ] {
        p.walker(Class::Pedestrian, from, to, speed);
    }
    p.scatter(Class::Pedestrian, 2, v(-50.0, -6.0), v(50.0, 6.0), 0.08);
    p.objects
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scene_other_seed_other_scene() {
        for kind in [SceneKind::Campus, SceneKind::Park, SceneKind::Street] {
            let a = generate(kind, 11).expect("gen");
            let b = generate(kind, 11).expect("gen");
            assert_eq!(a, b);
            let c = generate(kind, 12).expect("gen");
            assert_ne!(a, c, "{kind:?}");
        }
        assert_eq!(
            generate(SceneKind::Custom, 1),
            Err(GenerateError::NotGenerated)
        );
    }

    #[test]
    fn every_layout_has_all_classes_repeats_and_movers() {
        for kind in [SceneKind::Campus, SceneKind::Park, SceneKind::Street] {
            for seed in 0..5 {
                let scene = generate(kind, seed).expect("gen");
                let counts = scene.class_counts();
                for (class, n) in Class::ALL.iter().zip(counts) {
                    assert!(n >= 1, "{kind:?} seed {seed}: no {class:?}");
                }
                let max_repeat = counts.iter().max().copied().unwrap_or(0);
                assert!(max_repeat >= 5, "{kind:?}: no repeated class");
                let movers = scene.objects.iter().filter(|o| o.is_dynamic()).count();
                assert!(movers >= 3, "{kind:?} seed {seed}: {movers} movers");
                for o in &scene.objects {
                    if !o.class.is_ground_cover() && o.class != Class::Fence {
                        let p = Vector2::new(o.position_m[0], o.position_m[1]);
                        assert!(p.norm() >= CLEAR_RADIUS_M, "{kind:?}: {o:?} on take-off");
                    }
                }
            }
        }
    }
}

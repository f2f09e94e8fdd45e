//! Synthetic scenes for planner tests and benchmarks: boxes and vertical
//! cylinders on a ground plane, seen by a LiDAR-like spherical scan whose
//! points are inserted into an [`OccupancyMap`] exactly as real scans are
//! (ray casting, log-odds, inflation). Not a sensor model for the simulator.
//!
//! Rays that hit nothing can be reported as max-range returns
//! ([`ScanPattern::max_range_returns`]) so that open space becomes known
//! free, or dropped like a real sensor looking at the sky (open space then
//! stays unknown).

use crate::geometry::Componentwise;
use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::Pose;
use crate::occupancy::{OccupancyMap, ScanError, ScanReport};
use crate::time::Nanos;

/// A solid of a scene (world ENU, metres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Shape {
    /// Axis-aligned box.
    Box {
        /// Minimum corner.
        min: Vector3<f64>,
        /// Maximum corner.
        max: Vector3<f64>,
    },
    /// Vertical cylinder from the ground up to `height`.
    Cylinder {
        /// Axis x.
        x: f64,
        /// Axis y.
        y: f64,
        /// Radius.
        radius: f64,
        /// Top z.
        height: f64,
    },
}

impl Shape {
    fn ray(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<f64> {
        match *self {
            Shape::Box { min, max } => {
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                for i in 0..3 {
                    if d[i].abs() < 1e-12 {
                        if o[i] < min[i] || o[i] > max[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / d[i];
                    let (a, b) = ((min[i] - o[i]) * inv, (max[i] - o[i]) * inv);
                    t0 = t0.max(a.min(b));
                    t1 = t1.min(a.max(b));
                    if t0 > t1 {
                        return None;
                    }
                }
                (t0 > 0.0).then_some(t0)
            }
            Shape::Cylinder {
                x,
                y,
                radius,
                height,
            } => {
                let (ox, oy) = (o.x - x, o.y - y);
                let a = d.x * d.x + d.y * d.y;
                if a < 1e-12 {
                    return None;
                }
                let b = ox * d.x + oy * d.y;
                let c = ox * ox + oy * oy - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                let z = o.z + t * d.z;
                (t > 0.0 && (0.0..=height).contains(&z)).then_some(t)
            }
        }
    }

    /// Whether `p` is inside the solid.
    pub fn contains(&self, p: Vector3<f64>) -> bool {
        match *self {
            Shape::Box { min, max } => p.all_ge(&min) && p.all_le(&max),
            Shape::Cylinder {
                x,
                y,
                radius,
                height,
            } => {
                (p.z >= 0.0 && p.z <= height)
                    && ((p.x - x).powi(2) + (p.y - y).powi(2)) <= radius * radius
            }
        }
    }
}

/// The rays of one scan.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ScanPattern {
    /// Lowest elevation, degrees.
    pub min_elevation_deg: f64,
    /// Highest elevation, degrees.
    pub max_elevation_deg: f64,
    /// Angular step in azimuth and elevation, degrees.
    pub step_deg: f64,
    /// Rays hitting nothing within 40 m give a point at 40 m (beyond the
    /// map's 30 m max range: cast free, no endpoint) instead of none.
    pub max_range_returns: bool,
}

impl Default for ScanPattern {
    fn default() -> Self {
        ScanPattern {
            min_elevation_deg: -60.0,
            max_elevation_deg: 60.0,
            step_deg: 1.5,
            max_range_returns: true,
        }
    }
}

/// Distance reported for rays that hit nothing, metres.
const NO_HIT_RANGE_M: f64 = 40.0;

/// A scene: a ground plane at z = 0 and solids.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct Scene {
    /// The solids.
    pub shapes: Vec<Shape>,
}

/// SplitMix64, for the random scenes.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Uniform in [0, 1).
    pub fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_unit()
    }
}

/// Height of walls that the UAV must not fly over (the map window's top at
/// low altitude is 7.6 m).
pub const TALL_M: f64 = 9.0;

impl Scene {
    /// A wall across x = 4 m with a 2.4 m gap centred at y = 2 m.
    pub fn wall_with_gap() -> Self {
        Scene {
            shapes: vec![
                Shape::Box {
                    min: Vector3::new(4.0, -14.0, 0.0),
                    max: Vector3::new(4.4, 0.8, TALL_M),
                },
                Shape::Box {
                    min: Vector3::new(4.0, 3.2, 0.0),
                    max: Vector3::new(4.4, 14.0, TALL_M),
                },
            ],
        }
    }

    /// Random pillars (radius 0.15–0.4 m, ≥ 2.2 m apart) over
    /// x ∈ [2, 11] m, y ∈ [−4, 4] m.
    pub fn pillar_forest(seed: u64) -> Self {
        let mut rng = SplitMix(seed);
        let mut shapes: Vec<Shape> = Vec::new();
        let mut centres: Vec<(f64, f64)> = Vec::new();
        for _ in 0..400 {
            if centres.len() >= 16 {
                break;
            }
            let (x, y) = (rng.range(2.0, 11.0), rng.range(-4.0, 4.0));
            if centres.iter().any(|&(a, b)| (a - x).hypot(b - y) < 2.2) {
                continue;
            }
            centres.push((x, y));
            shapes.push(Shape::Cylinder {
                x,
                y,
                radius: rng.range(0.15, 0.4),
                height: TALL_M,
            });
        }
        Scene { shapes }
    }

    /// A 2.0 m wide, 6 m long corridor along x (walls at |y| ≥ 1 m from
    /// x = 2 m to 8 m) in a wall across x = 2 m, so that the only way on is
    /// through it.
    pub fn narrow_corridor() -> Self {
        Scene {
            shapes: vec![
                Shape::Box {
                    min: Vector3::new(2.0, 1.0, 0.0),
                    max: Vector3::new(8.0, 1.4, TALL_M),
                },
                Shape::Box {
                    min: Vector3::new(2.0, -1.4, 0.0),
                    max: Vector3::new(8.0, -1.0, TALL_M),
                },
                Shape::Box {
                    min: Vector3::new(2.0, 1.0, 0.0),
                    max: Vector3::new(2.4, 14.0, TALL_M),
                },
                Shape::Box {
                    min: Vector3::new(2.0, -14.0, 0.0),
                    max: Vector3::new(2.4, -1.0, TALL_M),
                },
            ],
        }
    }

    /// A 2 m × 6 m block (x ∈ [4, 6], y ∈ [−3, 3]) between the start and a
    /// goal behind it.
    pub fn goal_behind_obstacle() -> Self {
        Scene {
            shapes: vec![Shape::Box {
                min: Vector3::new(4.0, -3.0, 0.0),
                max: Vector3::new(6.0, 3.0, TALL_M),
            }],
        }
    }

    /// A cluttered 30 m window: 60 random blocks and pillars of 1–7.5 m
    /// height, keeping `keep_clear` (radius 1.5 m) free.
    pub fn cluttered(seed: u64, keep_clear: &[Vector3<f64>]) -> Self {
        let mut rng = SplitMix(seed);
        let mut shapes = Vec::new();
        while shapes.len() < 60 {
            let (x, y) = (rng.range(-14.0, 14.0), rng.range(-14.0, 14.0));
            let h = rng.range(1.0, 7.5);
            let shape = if rng.next_unit() < 0.5 {
                let (sx, sy) = (rng.range(0.3, 2.5), rng.range(0.3, 2.5));
                Shape::Box {
                    min: Vector3::new(x, y, 0.0),
                    max: Vector3::new(x + sx, y + sy, h),
                }
            } else {
                Shape::Cylinder {
                    x,
                    y,
                    radius: rng.range(0.15, 0.6),
                    height: h,
                }
            };
            let near = keep_clear.iter().any(|c| {
                (-2..=2).any(|i| {
                    let p = *c + Vector3::new(0.0, 0.0, 0.5 * f64::from(i));
                    [0.0, 1.5].iter().any(|&r| {
                        (0..8).any(|k| {
                            let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
                            shape.contains(p + Vector3::new(r * a.cos(), r * a.sin(), 0.0))
                        })
                    })
                })
            });
            if !near {
                shapes.push(shape);
            }
        }
        Scene { shapes }
    }

    /// Distance along `d` (unit) from `o` to the first surface, ground included.
    pub fn ray(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<f64> {
        let mut t = if d.z < -1e-12 {
            -o.z / d.z
        } else {
            f64::INFINITY
        };
        for s in &self.shapes {
            if let Some(ts) = s.ray(o, d) {
                t = t.min(ts);
            }
        }
        t.is_finite().then_some(t)
    }

    /// Whether `p` is inside a solid or below ground.
    pub fn is_solid(&self, p: Vector3<f64>) -> bool {
        p.z < 0.0 || self.shapes.iter().any(|s| s.contains(p))
    }

    /// The points of a scan from `origin` (LiDAR frame = world orientation).
    pub fn scan(&self, origin: Vector3<f64>, pattern: &ScanPattern) -> Vec<Vector3<f32>> {
        let step = pattern.step_deg.max(0.1);
        let n_el = ((pattern.max_elevation_deg - pattern.min_elevation_deg) / step).floor() as i32;
        let n_az = (360.0 / step).floor() as i32;
        let mut points = Vec::with_capacity((n_el + 1) as usize * n_az as usize);
        for ie in 0..=n_el {
            let el = (pattern.min_elevation_deg + f64::from(ie) * step).to_radians();
            for ia in 0..n_az {
                let az = (f64::from(ia) * step).to_radians();
                let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                match self.ray(origin, d) {
                    Some(t) if t <= NO_HIT_RANGE_M => points.push((d * t).map(|c| c as f32)),
                    _ if pattern.max_range_returns => {
                        points.push((d * NO_HIT_RANGE_M).map(|c| c as f32))
                    }
                    _ => {}
                }
            }
        }
        points
    }

    /// Inserts one scan from `origin` at `stamp`.
    pub fn insert_scan(
        &self,
        map: &mut OccupancyMap,
        origin: Vector3<f64>,
        pattern: &ScanPattern,
        stamp: Nanos,
    ) -> Result<ScanReport, ScanError> {
        let points = self.scan(origin, pattern);
        // A pure translation is always a valid pose.
        let pose = Pose::new(origin, UnitQuaternion::identity()).unwrap_or(Pose::IDENTITY);
        map.insert_scan(&points, &pose, stamp)
    }
}

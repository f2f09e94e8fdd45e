//! A deterministic, Livox-Mid-360-like scan of a fixed synthetic scene.
//!
//! Used by the occupancy benchmark, the OctoMap side-by-side and tests; not a
//! sensor model for the simulator. The scene (world ENU, ground at z = 0) is a
//! ground plane, a few parked vehicles and containers, pillars and tree trunks
//! between 3 m and 25 m, and a ring of buildings 28–45 m away, so that
//! endpoints land at realistic ranges: ground returns out to ~16 m below the
//! horizon, obstacles in between, façades beyond the 30 m max range and sky
//! (no return) above them. The sensor sits 2 m above ground with a little yaw,
//! pitch and roll so that the rotation path is exercised.
//!
//! Rays follow a low-discrepancy pattern over 360° azimuth and −7°…+52°
//! elevation (the Mid-360 field of view); rays that hit nothing within 60 m
//! give no point, like the real sensor. Ranges carry ±1 cm of noise.

use crate::geometry::Componentwise;
use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::{Pose, PoseError};

/// A scan in the LiDAR frame together with the pose it was taken at.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticScan {
    /// Endpoints in the LiDAR frame, metres.
    pub points_in_lidar: Vec<Vector3<f32>>,
    /// Pose of the LiDAR in the world frame.
    pub world_from_lidar: Pose,
}

/// Lower edge of the Mid-360 vertical field of view, degrees.
pub const MIN_ELEVATION_DEG: f64 = -7.0;
/// Upper edge of the Mid-360 vertical field of view, degrees.
pub const MAX_ELEVATION_DEG: f64 = 52.0;
/// Rays that hit nothing closer than this give no point, metres.
pub const NO_RETURN_BEYOND_M: f64 = 60.0;

struct Aabb {
    min: Vector3<f64>,
    max: Vector3<f64>,
}

struct Cylinder {
    x: f64,
    y: f64,
    radius: f64,
    height: f64,
}

fn scene() -> (Vec<Aabb>, Vec<Cylinder>) {
    let b = |x0: f64, y0: f64, z0: f64, x1: f64, y1: f64, z1: f64| Aabb {
        min: Vector3::new(x0, y0, z0),
        max: Vector3::new(x1, y1, z1),
    };
    let mut boxes = vec![
        // Vehicles and containers.
        b(4.0, 2.0, 0.0, 8.5, 3.9, 1.6),
        b(-7.5, -4.0, 0.0, -5.6, 0.5, 1.5),
        b(10.0, -8.0, 0.0, 16.0, -5.5, 2.6),
        b(-14.0, 9.0, 0.0, -8.0, 11.5, 2.6),
        // Low buildings inside the window.
        b(-22.0, -20.0, 0.0, -12.0, -12.0, 7.0),
        b(14.0, 12.0, 0.0, 22.0, 24.0, 9.0),
        // A wall with a gap.
        b(-3.0, 14.0, 0.0, 3.0, 14.4, 3.0),
    ];
    // Ring of façades 28–45 m away; the tallest reach about 25 m.
    for k in 0..16 {
        let a = f64::from(k) * std::f64::consts::TAU / 16.0;
        let r = 30.0 + 8.0 * (0.5 + 0.5 * (3.0 * a).sin());
        let c = Vector3::new(r * a.cos(), r * a.sin(), 0.0);
        let h = 10.0 + 15.0 * (0.5 + 0.5 * (5.0 * a + 1.0).cos());
        boxes.push(Aabb {
            min: c - Vector3::new(5.0, 5.0, 0.0),
            max: c + Vector3::new(5.0, 5.0, h),
        });
    }
    let mut cylinders = Vec::new();
    for k in 0..24 {
        let a = f64::from(k) * 2.399_963_229_728_653; // golden angle
        let r = 3.0 + 22.0 * (f64::from(k) + 0.5) / 24.0;
        cylinders.push(Cylinder {
            x: r * a.cos(),
            y: r * a.sin(),
            radius: 0.15 + 0.35 * f64::from(k % 3) / 2.0,
            height: 3.0 + f64::from(k % 5) * 2.0,
        });
    }
    (boxes, cylinders)
}

fn ray_aabb(o: Vector3<f64>, d: Vector3<f64>, b: &Aabb) -> Option<f64> {
    let mut t0: f64 = 0.0;
    let mut t1 = f64::INFINITY;
    for i in 0..3 {
        if d[i].abs() < 1e-12 {
            if o[i] < b.min[i] || o[i] > b.max[i] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[i];
        let (mut ta, mut tb) = ((b.min[i] - o[i]) * inv, (b.max[i] - o[i]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some(t0)
}

fn ray_cylinder(o: Vector3<f64>, d: Vector3<f64>, c: &Cylinder) -> Option<f64> {
    let (ox, oy) = (o.x - c.x, o.y - c.y);
    let a = d.x * d.x + d.y * d.y;
    if a < 1e-12 {
        return None;
    }
    let bq = ox * d.x + oy * d.y;
    let cq = ox * ox + oy * oy - c.radius * c.radius;
    let disc = bq * bq - a * cq;
    if disc < 0.0 {
        return None;
    }
    let t = (-bq - disc.sqrt()) / a;
    let z = o.z + t * d.z;
    (t > 0.0 && (0.0..=c.height).contains(&z)).then_some(t)
}

/// SplitMix64: a tiny deterministic generator, enough for jitter and noise.
struct SplitMix(u64);

impl SplitMix {
    fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The scene's first surface along the ray `origin + t d` (`d` a unit
/// vector): the ground, a box or a cylinder; `None` beyond
/// [`NO_RETURN_BEYOND_M`].
fn first_hit(
    origin: Vector3<f64>,
    d: Vector3<f64>,
    boxes: &[Aabb],
    cylinders: &[Cylinder],
) -> Option<f64> {
    let mut t = f64::INFINITY;
    if d.z < -1e-9 {
        t = -origin.z / d.z;
    }
    for b in boxes {
        if let Some(tb) = ray_aabb(origin, d, b) {
            t = t.min(tb);
        }
    }
    for c in cylinders {
        if let Some(tc) = ray_cylinder(origin, d, c) {
            t = t.min(tc);
        }
    }
    (t <= NO_RETURN_BEYOND_M).then_some(t)
}

/// The sensor pose of both scan patterns: 2 m above ground with a little
/// yaw, pitch and roll.
fn sensor_pose() -> Result<Pose, PoseError> {
    let rotation = UnitQuaternion::from_euler_angles(-0.02, 0.03, 0.4);
    Pose::new(Vector3::new(0.3, -0.2, 2.0), rotation)
}

/// The return along LiDAR-frame direction `(azimuth, elevation)` with ±1 cm
/// of range noise, if the scene has a surface within range.
fn cast_return(
    world_from_lidar: &Pose,
    scene: &(Vec<Aabb>, Vec<Cylinder>),
    rng: &mut SplitMix,
    azimuth: f64,
    elevation: f64,
) -> Option<Vector3<f32>> {
    let dir_lidar = Vector3::new(
        elevation.cos() * azimuth.cos(),
        elevation.cos() * azimuth.sin(),
        elevation.sin(),
    );
    let d = world_from_lidar.transform_vector(dir_lidar);
    let t = first_hit(world_from_lidar.translation(), d, &scene.0, &scene.1)?;
    let range = t + 0.02 * (rng.next_unit() - 0.5);
    Some((dir_lidar * range).map(|c| c as f32))
}

/// Generates `n_points` returns of the fixed scene (fewer only if 20 × as
/// many rays all miss, which the scene does not allow). `seed` changes the
/// ray pattern's phase and the range noise; the scene itself is fixed.
pub fn livox_like_scan(n_points: usize, seed: u64) -> Result<SyntheticScan, PoseError> {
    let world_from_lidar = sensor_pose()?;
    let scene = scene();
    let mut rng = SplitMix(seed);
    let phase = (rng.next_unit(), rng.next_unit());
    let (el_lo, el_hi) = (
        MIN_ELEVATION_DEG.to_radians(),
        MAX_ELEVATION_DEG.to_radians(),
    );
    let mut points_in_lidar = Vec::with_capacity(n_points);
    // R2 low-discrepancy sequence (plastic number).
    const A1: f64 = 0.754_877_666_246_692_7;
    const A2: f64 = 0.569_840_290_998_053_2;
    let mut i = 0u64;
    while points_in_lidar.len() < n_points && i < 20 * n_points as u64 {
        i += 1;
        let u = (phase.0 + A1 * i as f64).fract();
        let v = (phase.1 + A2 * i as f64).fract();
        let azimuth = u * std::f64::consts::TAU;
        let elevation = el_lo + v * (el_hi - el_lo);
        if let Some(p) = cast_return(&world_from_lidar, &scene, &mut rng, azimuth, elevation) {
            points_in_lidar.push(p);
        }
    }
    Ok(SyntheticScan {
        points_in_lidar,
        world_from_lidar,
    })
}

/// A spinning multi-beam LiDAR's organised scan (an Ouster OS1-64 at 1024
/// columns is `spinning_scan(64, 1024, 16.6, seed)`): `columns` azimuths
/// evenly spaced over 360°, each with `rings` beams evenly spaced over
/// ±`half_fov_deg` of elevation, column by column as the sensor sends them.
/// Same scene and sensor pose as [`livox_like_scan`]. A beam with no return
/// within [`NO_RETURN_BEYOND_M`] gives the all-zero point of the driver, so
/// the scan always holds `rings × columns` points. `seed` changes the
/// azimuth phase and the range noise.
pub fn spinning_scan(
    rings: usize,
    columns: usize,
    half_fov_deg: f64,
    seed: u64,
) -> Result<SyntheticScan, PoseError> {
    let world_from_lidar = sensor_pose()?;
    let scene = scene();
    let mut rng = SplitMix(seed);
    let phase = rng.next_unit();
    let half_fov = half_fov_deg.to_radians();
    let mut points_in_lidar = Vec::with_capacity(rings * columns);
    for column in 0..columns {
        let azimuth = (column as f64 + phase) / columns as f64 * std::f64::consts::TAU;
        for ring in 0..rings {
            let up = if rings > 1 {
                ring as f64 / (rings - 1) as f64
            } else {
                0.5
            };
            let elevation = -half_fov + 2.0 * half_fov * up;
            points_in_lidar.push(
                cast_return(&world_from_lidar, &scene, &mut rng, azimuth, elevation)
                    .unwrap_or_else(Vector3::zeros),
            );
        }
    }
    Ok(SyntheticScan {
        points_in_lidar,
        world_from_lidar,
    })
}

/// A scan plus the map parameters it is inserted with, as exchanged with the
/// OctoMap harness in `bench/octomap`.
///
/// Wire layout, little-endian, no padding, no trailing bytes:
///
/// ```text
/// offset size
///   0     8   magic "FLY0SCN1"
///   8     4   u32 point count n
///  12     4   u32 reserved, 0
///  16    24   f64 x3  world_from_lidar translation, m
///  40    32   f64 x4  world_from_lidar rotation quaternion x, y, z, w
///  72    24   f64 x3  window minimum corner (world), m
///  96    24   f64 x3  window maximum corner (world), m
/// 120     8   f64     max range, m
/// 128     8   f64     voxel size, m
/// 136  12 n   f32 x3  points in the LiDAR frame, m
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ScanFile {
    /// The scan and its pose.
    pub scan: SyntheticScan,
    /// World window the Rust map used, `(min, max)`, m.
    pub window_m: (Vector3<f64>, Vector3<f64>),
    /// Max range the scan is inserted with, m.
    pub max_range_m: f64,
    /// Voxel size, m.
    pub voxel_size_m: f64,
}

/// Magic bytes opening a [`ScanFile`].
pub const SCAN_FILE_MAGIC: &[u8; 8] = b"FLY0SCN1";
const HEADER_LEN: usize = 136;

/// Why bytes are not a [`ScanFile`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanFileError {
    /// Fewer bytes than the header.
    #[error("scan file is {0} bytes, shorter than the {HEADER_LEN}-byte header")]
    TooShort(usize),
    /// The magic bytes do not match.
    #[error("not a Fly0 scan file (bad magic)")]
    BadMagic,
    /// The length does not match the point count.
    #[error("scan file has {actual} bytes, {expected} expected for its point count")]
    LengthMismatch {
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        actual: usize,
    },
    /// The stored pose is invalid.
    #[error("invalid pose: {0}")]
    Pose(#[from] PoseError),
}

impl ScanFile {
    /// Encodes to the layout above.
    pub fn to_bytes(&self) -> Vec<u8> {
        let pts = &self.scan.points_in_lidar;
        let mut out = Vec::with_capacity(HEADER_LEN + 12 * pts.len());
        out.extend_from_slice(SCAN_FILE_MAGIC);
        out.extend_from_slice(&(pts.len() as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        let pose = &self.scan.world_from_lidar;
        let (lo, hi) = self.window_m;
        for v in pose
            .translation()
            .to_array()
            .into_iter()
            .chain(pose.rotation_xyzw())
            .chain(lo.to_array())
            .chain(hi.to_array())
            .chain([self.max_range_m, self.voxel_size_m])
        {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for p in pts {
            for c in p.to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out
    }

    /// Decodes the layout above, refusing short, long or malformed input.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ScanFileError> {
        if bytes.len() < HEADER_LEN {
            return Err(ScanFileError::TooShort(bytes.len()));
        }
        if &bytes[..8] != SCAN_FILE_MAGIC {
            return Err(ScanFileError::BadMagic);
        }
        let u32_at = |at: usize| {
            let mut b = [0u8; 4];
            b.copy_from_slice(&bytes[at..at + 4]);
            u32::from_le_bytes(b)
        };
        let f64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            f64::from_le_bytes(b)
        };
        let n = u32_at(8) as usize;
        let expected = HEADER_LEN + 12 * n;
        if bytes.len() != expected {
            return Err(ScanFileError::LengthMismatch {
                expected,
                actual: bytes.len(),
            });
        }
        let v3 = |at: usize| Vector3::new(f64_at(at), f64_at(at + 8), f64_at(at + 16));
        let rotation_xyzw = [f64_at(40), f64_at(48), f64_at(56), f64_at(64)];
        let world_from_lidar = Pose::from_xyzw(v3(16), rotation_xyzw)?;
        let points_in_lidar = bytes[HEADER_LEN..]
            .chunks_exact(12)
            .map(|c| {
                let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                Vector3::<f32>::new(f(0), f(4), f(8))
            })
            .collect();
        Ok(ScanFile {
            scan: SyntheticScan {
                points_in_lidar,
                world_from_lidar,
            },
            window_m: (v3(72), v3(96)),
            max_range_m: f64_at(120),
            voxel_size_m: f64_at(128),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_file_round_trips_and_rejects_malformed_bytes() {
        let file = ScanFile {
            scan: livox_like_scan(100, 3).expect("valid pose"),
            window_m: (
                Vector3::new(-15.0, -15.0, -0.4),
                Vector3::new(15.0, 15.0, 7.6),
            ),
            max_range_m: 30.0,
            voxel_size_m: 0.2,
        };
        let bytes = file.to_bytes();
        assert_eq!(bytes.len(), 136 + 1200);
        assert_eq!(ScanFile::from_bytes(&bytes), Ok(file.clone()));
        assert_eq!(
            ScanFile::from_bytes(&bytes[..10]),
            Err(ScanFileError::TooShort(10))
        );
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            ScanFile::from_bytes(&long),
            Err(ScanFileError::LengthMismatch { .. })
        ));
        let mut bad = bytes;
        bad[0] = b'X';
        assert_eq!(ScanFile::from_bytes(&bad), Err(ScanFileError::BadMagic));
    }

    #[test]
    fn scan_is_deterministic_and_in_the_field_of_view() {
        let a = livox_like_scan(2000, 7).expect("valid pose");
        let b = livox_like_scan(2000, 7).expect("valid pose");
        assert_eq!(a, b);
        assert_eq!(a.points_in_lidar.len(), 2000);
        for p in &a.points_in_lidar {
            let r = p.norm();
            assert!(r > 0.5 && r < 60.1, "range {r}");
            let el = (p.z / r).asin().to_degrees();
            assert!((-7.01..=52.01).contains(&el), "elevation {el}");
        }
        // Some returns beyond the 30 m default max range, most well inside it.
        let far = a.points_in_lidar.iter().filter(|p| p.norm() > 30.0).count();
        assert!(far > 0 && far < 1000, "far returns {far}");
    }

    #[test]
    fn spinning_scan_is_organised_column_by_column() {
        let scan = spinning_scan(16, 64, 16.6, 2).expect("valid pose");
        assert_eq!(scan, spinning_scan(16, 64, 16.6, 2).expect("valid pose"));
        assert_eq!(scan.points_in_lidar.len(), 16 * 64);
        let returns: Vec<_> = scan
            .points_in_lidar
            .iter()
            .filter(|p| p.norm() > 0.0)
            .collect();
        assert!(returns.len() > 16 * 64 * 3 / 4, "{} returns", returns.len());
        for p in returns {
            let el = (p.z / p.norm()).asin().to_degrees();
            assert!((-16.61..=16.61).contains(&el), "elevation {el}");
        }
        // A column's beams share an azimuth and climb from the lowest ring.
        let column = &scan.points_in_lidar[16..32];
        let az = |p: &Vector3<f32>| p.y.atan2(p.x);
        let returns: Vec<_> = column.iter().filter(|p| p.norm() > 0.0).collect();
        for p in &returns {
            assert!((az(p) - az(returns[0])).abs() < 1e-3);
        }
        let el = |p: &Vector3<f32>| p.z / p.norm();
        assert!(returns.windows(2).all(|w| el(w[0]) < el(w[1])));
    }
}

//! A Livox-Mid-360-like LiDAR: 360° horizontal, −7° to 52° vertical,
//! 200 000 points/s (20 000 per 10 Hz scan), 0.1–40 m range, 2 cm range
//! noise (1 σ), mounted upright 0.10 m above the body origin.
//!
//! **Pattern.** The Mid-360 scans a non-repetitive pattern that fills its
//! field of view over time. Here point `n` of the sensor's life (scan `k`,
//! index `i`: `n = k·N + i`) takes its azimuth and elevation from the R2
//! low-discrepancy sequence (`α = 1/g, 1/g²`, g the plastic number):
//! azimuth `2π·frac(n/g)`, and `sin(elevation)` uniform between `sin(−7°)`
//! and `sin(52°)` from `frac(n/g²)`, so each scan covers the field evenly
//! (uniform in solid angle) and consecutive scans fill the gaps of the
//! previous ones.
//!
//! **Output.** Points of surfaces within range only (no return, no point),
//! in the LiDAR frame (x forward, y left, z up), with their instance ids
//! for metrics. All points of a scan use the pose at the scan stamp (no
//! motion distortion).

use fly0_edge::geometry::Pose;
use fly0_edge::time::Nanos;
use nalgebra::{UnitQuaternion, Vector3};

use crate::rng::hash_gaussian_fast;
use crate::trace::{cone_half_angle, Snapshot};

/// The plastic number, root of x³ = x + 1.
const PLASTIC: f64 = 1.324_717_957_244_746;

/// LiDAR parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarConfig {
    /// The LiDAR frame in the body frame.
    pub body_from_lidar: Pose,
    /// Points per scan (beams cast; fewer points come back).
    pub points_per_scan: usize,
    /// Lowest elevation (deg).
    pub elevation_min_deg: f64,
    /// Highest elevation (deg).
    pub elevation_max_deg: f64,
    /// Nearest return (m).
    pub range_min_m: f64,
    /// Farthest return (m).
    pub range_max_m: f64,
    /// Range noise, one standard deviation (m).
    pub range_noise_m: f64,
    /// Seed of the range noise.
    pub seed: u64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            body_from_lidar: Pose::new(Vector3::new(0.0, 0.0, 0.10), UnitQuaternion::identity())
                .expect("a constant unit quaternion is a valid pose"),
            points_per_scan: 20_000,
            elevation_min_deg: -7.0,
            elevation_max_deg: 52.0,
            range_min_m: 0.1,
            range_max_m: 40.0,
            range_noise_m: 0.02,
            seed: 0,
        }
    }
}

/// One scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarScan {
    /// Scan time.
    pub stamp: Nanos,
    /// Returns in the LiDAR frame (m).
    pub points_in_lidar: Vec<Vector3<f32>>,
    /// Instance id of each return (metrics only).
    pub instance: Vec<u32>,
    /// The LiDAR pose used (ground truth).
    pub world_from_lidar: Pose,
}

/// Unit beam direction (LiDAR frame) of the sensor's `n`-th beam.
pub fn beam_direction(config: &LidarConfig, n: u64) -> Vector3<f64> {
    let a1 = 1.0 / PLASTIC;
    let a2 = 1.0 / (PLASTIC * PLASTIC);
    let f1 = (0.5 + a1 * n as f64).fract();
    let f2 = (0.5 + a2 * n as f64).fract();
    let azimuth = std::f64::consts::TAU * f1;
    let s_lo = config.elevation_min_deg.to_radians().sin();
    let s_hi = config.elevation_max_deg.to_radians().sin();
    let s = s_lo + (s_hi - s_lo) * f2;
    let c = (1.0 - s * s).max(0.0).sqrt();
    Vector3::new(c * azimuth.cos(), c * azimuth.sin(), s)
}

/// Beams `first .. first + count` of the pattern, computed incrementally
/// (the same directions as [`beam_direction`] to rounding).
pub fn beam_directions(config: &LidarConfig, first: u64, count: usize) -> Vec<Vector3<f64>> {
    beam_pattern(config, first, count).0
}

/// The beams and the culling cell of each (azimuth cell × elevation cell,
/// from the pattern's own fractions).
fn beam_pattern(config: &LidarConfig, first: u64, count: usize) -> (Vec<Vector3<f64>>, Vec<u16>) {
    let a1 = 1.0 / PLASTIC;
    let a2 = 1.0 / (PLASTIC * PLASTIC);
    let s_lo = config.elevation_min_deg.to_radians().sin();
    let s_hi = config.elevation_max_deg.to_radians().sin();
    let mut f1 = (0.5 + a1 * first as f64).fract();
    let mut f2 = (0.5 + a2 * first as f64).fract();
    let (mut sin_az, mut cos_az) = (std::f64::consts::TAU * f1).sin_cos();
    let (sin_step, cos_step) = (std::f64::consts::TAU * a1).sin_cos();
    let mut out = Vec::with_capacity(count);
    let mut cells = Vec::with_capacity(count);
    for i in 0..count {
        if i % 1024 == 0 {
            // Re-anchor the rotation recurrence so rounding cannot build up.
            let exact = (std::f64::consts::TAU * f1).sin_cos();
            sin_az = exact.0;
            cos_az = exact.1;
        }
        let s = s_lo + (s_hi - s_lo) * f2;
        let c = (1.0 - s * s).max(0.0).sqrt();
        out.push(Vector3::new(c * cos_az, c * sin_az, s));
        let a = ((f1 * AZIMUTH_CELLS as f64) as usize).min(AZIMUTH_CELLS - 1);
        let e = ((f2 * ELEVATION_CELLS as f64) as usize).min(ELEVATION_CELLS - 1);
        cells.push((a * ELEVATION_CELLS + e) as u16);
        let next_sin = sin_az * cos_step + cos_az * sin_step;
        cos_az = cos_az * cos_step - sin_az * sin_step;
        sin_az = next_sin;
        f1 += a1;
        if f1 >= 1.0 {
            f1 -= 1.0;
        }
        f2 += a2;
        if f2 >= 1.0 {
            f2 -= 1.0;
        }
    }
    (out, cells)
}

/// Azimuth cells of the candidate culling.
const AZIMUTH_CELLS: usize = 64;
/// Elevation cells of the candidate culling.
const ELEVATION_CELLS: usize = 8;

/// Scans the snapshot from `world_from_body`; `scan_index` numbers the
/// sensor's scans (it selects the part of the pattern).
///
/// Beams are grouped into 32 × 4 angular cells; each cell casts only among
/// the primitives its cone of beams can reach (see
/// [`Snapshot::cone_candidates`]), which gives the same hits as casting
/// each beam through the whole scene.
pub fn scan(
    config: &LidarConfig,
    snapshot: &Snapshot<'_>,
    world_from_body: &Pose,
    stamp: Nanos,
    scan_index: u64,
) -> LidarScan {
    let world_from_lidar = world_from_body.compose(&config.body_from_lidar);
    let origin = world_from_lidar.translation();
    let rotation = world_from_lidar.rotation();
    let n = config.points_per_scan;
    let first = scan_index.wrapping_mul(n as u64);
    let (beams, beam_cells) = beam_pattern(config, first, n);
    let mut cells: Vec<Vec<u32>> = vec![Vec::new(); AZIMUTH_CELLS * ELEVATION_CELLS];
    for (i, c) in beam_cells.iter().enumerate() {
        cells[usize::from(*c)].push(i as u32);
    }
    // Range and instance of each beam's return (NaN range: none).
    let mut hits: Vec<(f32, u32)> = vec![(f32::NAN, 0); n];
    let rotation = rotation.to_rotation_matrix().into_inner();
    let mut candidates = Vec::new();
    for cell in &cells {
        if cell.is_empty() {
            continue;
        }
        let sum: Vector3<f64> = cell.iter().map(|&i| beams[i as usize]).sum();
        let axis = sum.try_normalize(0.0).unwrap_or(Vector3::x());
        let half = cone_half_angle(axis, cell.iter().map(|&i| beams[i as usize])) + 1e-9;
        let axis_world = rotation * axis;
        snapshot.cone_candidates(
            origin,
            axis_world,
            half,
            config.range_max_m,
            &mut candidates,
        );
        for &i in cell {
            let dir = rotation * beams[i as usize];
            if let Some(hit) = snapshot.cast_among(&candidates, origin, dir, config.range_max_m) {
                hits[i as usize] = (hit.range_m as f32, hit.instance);
            }
        }
    }
    let mut points_in_lidar = Vec::with_capacity(n);
    let mut instance = Vec::with_capacity(n);
    for (i, ((range_m, id), beam)) in hits.iter().zip(&beams).enumerate() {
        let range_m = f64::from(*range_m);
        if range_m.is_nan() || range_m < config.range_min_m {
            continue;
        }
        let noise =
            config.range_noise_m * hash_gaussian_fast(config.seed, stamp as u64, i as u64, 0x11DA);
        let range = (range_m + noise).max(config.range_min_m);
        points_in_lidar.push((*beam * range).map(|c| c as f32));
        instance.push(*id);
    }
    LidarScan {
        stamp,
        points_in_lidar,
        instance,
        world_from_lidar,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{object_id, Class, Scene, SceneKind, SceneObject, GROUND_ID};
    use crate::trace::Tracer;

    fn walls() -> Scene {
        // A closed room of four 40 m tall walls, inner faces at x = ±10,
        // y = ±10.
        let wall = |x: f64, y: f64, sx: f64, sy: f64| {
            SceneObject::new(Class::Building, [x, y, 0.0], 0.0, [sx, sy, 40.0])
        };
        Scene {
            name: "room".into(),
            kind: SceneKind::Custom,
            seed: None,
            extent_m: [30.0, 30.0],
            objects: vec![
                wall(11.0, 0.0, 2.0, 24.0),
                wall(-11.0, 0.0, 2.0, 24.0),
                wall(0.0, 11.0, 20.0, 2.0),
                wall(0.0, -11.0, 20.0, 2.0),
            ],
        }
    }

    #[test]
    fn pattern_covers_the_field_of_view() {
        let config = LidarConfig::default();
        let mut min_el = f64::MAX;
        let mut max_el = f64::MIN;
        let mut quadrants = [0usize; 4];
        for n in 0..20_000u64 {
            let d = beam_direction(&config, n);
            assert!((d.norm() - 1.0).abs() < 1e-12);
            let el = d.z.asin().to_degrees();
            min_el = min_el.min(el);
            max_el = max_el.max(el);
            let q =
                ((d.y.atan2(d.x) + std::f64::consts::PI) / std::f64::consts::FRAC_PI_2) as usize;
            quadrants[q.min(3)] += 1;
        }
        assert!((-7.0 - 1e-9..-6.9).contains(&min_el), "{min_el}");
        assert!(max_el <= 52.0 + 1e-9 && max_el > 51.9, "{max_el}");
        for q in quadrants {
            assert!((4_900..=5_100).contains(&q), "{quadrants:?}");
        }
        let fast = beam_directions(&config, 40_000, 20_000);
        for (i, d) in fast.iter().enumerate() {
            assert!((*d - beam_direction(&config, 40_000 + i as u64)).norm() < 1e-9);
        }
        // Consecutive scans do not repeat the pattern.
        assert!((beam_direction(&config, 5) - beam_direction(&config, 20_005)).norm() > 1e-3);
    }

    #[test]
    fn points_lie_on_the_known_walls_and_ground() {
        let scene = walls();
        let tracer = Tracer::new(&scene);
        let config = LidarConfig {
            range_noise_m: 0.0,
            ..LidarConfig::default()
        };
        let body = Pose::from_position_yaw(Vector3::new(0.5, -0.5, 1.9), 0.4).expect("pose");
        let s = scan(&config, &tracer.at(0.0), &body, 0, 3);
        // In a closed room every beam returns.
        assert_eq!(s.points_in_lidar.len(), 20_000);
        for (p, id) in s.points_in_lidar.iter().zip(&s.instance) {
            let w = s.world_from_lidar.transform_point(p.map(f64::from));
            let expected = match *id {
                i if i == object_id(0) => (w.x - 10.0).abs(),
                i if i == object_id(1) => (w.x + 10.0).abs(),
                i if i == object_id(2) => (w.y - 10.0).abs(),
                i if i == object_id(3) => (w.y + 10.0).abs(),
                i if i == GROUND_ID => w.z.abs(),
                other => panic!("unexpected id {other}"),
            };
            assert!(expected < 1e-4, "point {w} id {id}");
        }
        // The LiDAR sits 2.0 m up: ground returns start 2.0/tan(7°) ≈ 16.3 m
        // away, beyond the farthest corner (14.9 m), so there are none.
        assert!(!s.instance.contains(&GROUND_ID));
        // With noise the points scatter by about 2 cm along the beam.
        let noisy = scan(&LidarConfig::default(), &tracer.at(0.0), &body, 0, 3);
        let mut sum2 = 0.0;
        for (a, b) in noisy.points_in_lidar.iter().zip(&s.points_in_lidar) {
            sum2 += f64::from((a.norm() - b.norm()).powi(2));
        }
        let sd = (sum2 / s.points_in_lidar.len() as f64).sqrt();
        assert!((sd - 0.02).abs() < 0.002, "sd {sd}");
    }

    #[test]
    fn culled_scan_equals_brute_force_casts() {
        let scene = crate::scene::generate::generate(SceneKind::Street, 2).expect("gen");
        let tracer = Tracer::new(&scene);
        let snapshot = tracer.at(2.0);
        let config = LidarConfig {
            range_noise_m: 0.0,
            ..LidarConfig::default()
        };
        let body = Pose::from_position_yaw(Vector3::new(-20.0, 1.0, 1.5), 0.3).expect("pose");
        let s = scan(&config, &snapshot, &body, 0, 7);
        let mut expected = Vec::new();
        for beam in beam_directions(&config, 7 * 20_000, 20_000) {
            let dir = s.world_from_lidar.rotation() * beam;
            if let Some(hit) =
                snapshot.cast(s.world_from_lidar.translation(), dir, config.range_max_m)
            {
                if hit.range_m >= config.range_min_m {
                    expected.push(((beam * hit.range_m).map(|c| c as f32), hit.instance));
                }
            }
        }
        assert_eq!(expected.len(), s.points_in_lidar.len());
        for ((p, id), (q, jd)) in expected
            .iter()
            .zip(s.points_in_lidar.iter().zip(&s.instance))
        {
            assert_eq!(id, jd);
            assert!((*p - *q).norm() < 1e-5);
        }
    }

    #[test]
    fn open_sky_returns_fewer_points() {
        let scene = crate::scene::generate::generate(SceneKind::Park, 1).expect("gen");
        let tracer = Tracer::new(&scene);
        let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 3.0), 0.0).expect("pose");
        let s = scan(&LidarConfig::default(), &tracer.at(0.0), &body, 0, 0);
        assert!(!s.points_in_lidar.is_empty());
        assert!(s.points_in_lidar.len() < 20_000);
        assert!(s.points_in_lidar.iter().all(|p| p.norm() <= 40.1));
    }
}

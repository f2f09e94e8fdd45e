//! Visual-inertial odometry: what the drone believes its pose is. The
//! estimate is the ground truth seen through a slowly drifting frame,
//! `world_est_from_world = (R_z(δψ), δp)`, where the drift grows as a random
//! walk in time and with the distance flown, plus small white noise on each
//! published pose.
//!
//! Defaults (per axis, 1 σ): position random walk 0.01 m/√s horizontally,
//! 0.005 m/√s vertically; 0.5 % of the distance flown; yaw random walk
//! 0.0005 rad/√s plus 0.0005 rad per metre; white noise 5 mm and 2 mrad.
//! After a 100 m flight that is about 0.5 m and 0.05 rad of drift, in the
//! range of good VIO outdoors.

use fly0_edge::geometry::Pose;
use fly0_edge::time::Nanos;
use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::rotate_z;
use crate::rng::{hash_gaussian, Rng};

/// Drift and noise parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VioConfig {
    /// Horizontal position random walk (m/√s).
    pub walk_xy_m_per_sqrt_s: f64,
    /// Vertical position random walk (m/√s).
    pub walk_z_m_per_sqrt_s: f64,
    /// Position drift per metre flown (m/m, per axis).
    pub drift_per_m: f64,
    /// Yaw random walk (rad/√s).
    pub yaw_walk_rad_per_sqrt_s: f64,
    /// Yaw drift per metre flown (rad/m).
    pub yaw_drift_per_m: f64,
    /// White noise of a published position (m).
    pub position_noise_m: f64,
    /// White noise of a published yaw (rad).
    pub yaw_noise_rad: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for VioConfig {
    fn default() -> Self {
        VioConfig {
            walk_xy_m_per_sqrt_s: 0.01,
            walk_z_m_per_sqrt_s: 0.005,
            drift_per_m: 0.005,
            yaw_walk_rad_per_sqrt_s: 0.0005,
            yaw_drift_per_m: 0.0005,
            position_noise_m: 0.005,
            yaw_noise_rad: 0.002,
            seed: 0,
        }
    }
}

impl VioConfig {
    /// No drift and no noise: the estimate is the truth.
    pub fn perfect() -> Self {
        VioConfig {
            walk_xy_m_per_sqrt_s: 0.0,
            walk_z_m_per_sqrt_s: 0.0,
            drift_per_m: 0.0,
            yaw_walk_rad_per_sqrt_s: 0.0,
            yaw_drift_per_m: 0.0,
            position_noise_m: 0.0,
            yaw_noise_rad: 0.0,
            seed: 0,
        }
    }
}

/// The drifting estimator.
#[derive(Debug, Clone)]
pub struct Vio {
    config: VioConfig,
    rng: Rng,
    drift_position: Vector3<f64>,
    drift_yaw: f64,
    last_true: Option<Vector3<f64>>,
}

impl Vio {
    /// An estimator with zero drift at the start.
    pub fn new(config: VioConfig) -> Self {
        Vio {
            rng: Rng::stream(config.seed, 0x0000_0000_0000_0710),
            config,
            drift_position: Vector3::zeros(),
            drift_yaw: 0.0,
            last_true: None,
        }
    }

    /// Advances the drift by `dt_s` with the vehicle now at `true_position`.
    pub fn advance(&mut self, dt_s: f64, true_position: Vector3<f64>) {
        let c = self.config;
        let moved = self.last_true.map_or(0.0, |p| (true_position - p).norm());
        self.last_true = Some(true_position);
        let dt = dt_s.max(0.0);
        let sq = dt.sqrt();
        let walk = Vector3::new(
            c.walk_xy_m_per_sqrt_s * sq * self.rng.gaussian(),
            c.walk_xy_m_per_sqrt_s * sq * self.rng.gaussian(),
            c.walk_z_m_per_sqrt_s * sq * self.rng.gaussian(),
        );
        let distance = Vector3::new(
            self.rng.gaussian(),
            self.rng.gaussian(),
            0.5 * self.rng.gaussian(),
        ) * (c.drift_per_m * moved);
        self.drift_position += walk + distance;
        self.drift_yaw += c.yaw_walk_rad_per_sqrt_s * sq * self.rng.gaussian()
            + c.yaw_drift_per_m * moved * self.rng.gaussian();
    }

    /// The current drift: position offset (m) and yaw offset (rad).
    pub fn drift(&self) -> (Vector3<f64>, f64) {
        (self.drift_position, self.drift_yaw)
    }

    /// A world point as the estimator sees it (no white noise).
    pub fn estimate_point(&self, p_world: Vector3<f64>) -> Vector3<f64> {
        rotate_z(p_world, self.drift_yaw) + self.drift_position
    }

    /// The true world point the estimator calls `p_estimated` (the inverse
    /// of [`Vio::estimate_point`]): how a metric evaluator brings the
    /// edge's anchors back into the ground-truth frame.
    pub fn true_point(&self, p_estimated: Vector3<f64>) -> Vector3<f64> {
        rotate_z(p_estimated - self.drift_position, -self.drift_yaw)
    }

    /// A world vector (velocity) as the estimator sees it.
    pub fn estimate_vector(&self, v_world: Vector3<f64>) -> Vector3<f64> {
        rotate_z(v_world, self.drift_yaw)
    }

    /// The drifted pose without white noise (what the controller uses).
    pub fn estimate(&self, world_from_body: &Pose) -> Pose {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.drift_yaw)
            * world_from_body.rotation();
        Pose::new(self.estimate_point(world_from_body.translation()), rotation)
            .unwrap_or(*world_from_body)
    }

    /// The drifted pose with the white noise of a measurement at `stamp`
    /// (what is published).
    pub fn measure(&self, world_from_body: &Pose, stamp: Nanos) -> Pose {
        let base = self.estimate(world_from_body);
        let s = self.config.seed;
        let k = stamp as u64;
        let n = Vector3::new(
            hash_gaussian(s, k, 1, 0x7610),
            hash_gaussian(s, k, 2, 0x7610),
            hash_gaussian(s, k, 3, 0x7610),
        ) * self.config.position_noise_m;
        let yaw = self.config.yaw_noise_rad * hash_gaussian(s, k, 4, 0x7610);
        Pose::new(
            base.translation() + n,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * base.rotation(),
        )
        .unwrap_or(base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drift_grows_with_time_and_distance() {
        let mut still = Vio::new(VioConfig::default());
        let mut flying = Vio::new(VioConfig {
            seed: 1,
            ..VioConfig::default()
        });
        for i in 0..=10_000 {
            let t = f64::from(i) * 0.01;
            still.advance(0.01, Vector3::new(0.0, 0.0, 2.0));
            flying.advance(0.01, Vector3::new(t * 2.0, 0.0, 2.0));
        }
        // 100 s; the flyer covered 200 m.
        let (p_still, _) = still.drift();
        let (p_fly, yaw_fly) = flying.drift();
        assert!(p_still.norm() > 0.01 && p_still.norm() < 0.5, "{p_still}");
        assert!(p_fly.norm() > 0.05 && p_fly.norm() < 3.0, "{p_fly}");
        assert!(yaw_fly.abs() < 0.3);
        let truth = Pose::from_position_yaw(Vector3::new(200.0, 0.0, 2.0), 0.0).expect("pose");
        let est = flying.estimate(&truth);
        assert!((est.translation() - truth.translation()).norm() > 0.01);
        let back = flying.true_point(est.translation());
        assert!((back - truth.translation()).norm() < 1e-9, "{back}");
        let m1 = flying.measure(&truth, 5);
        assert_eq!(m1, flying.measure(&truth, 5));
        assert_ne!(m1, flying.measure(&truth, 6));
    }

    #[test]
    fn perfect_vio_is_the_truth() {
        let mut vio = Vio::new(VioConfig::perfect());
        vio.advance(1.0, Vector3::zeros());
        vio.advance(1.0, Vector3::new(5.0, 0.0, 0.0));
        let truth = Pose::from_position_yaw(Vector3::new(5.0, 1.0, 2.0), 0.7).expect("pose");
        assert_eq!(vio.measure(&truth, 9), truth);
    }
}

//! Uniform cubic B-splines: evaluation, derivative control points and the
//! boundary fits the planner needs.
//!
//! With control points `p_0 … p_n` and knot span `Δt`, segment `j`
//! (`0 ≤ j < n − 2`) covers `t ∈ [jΔt, (j+1)Δt)` and, with `u = t/Δt − j`,
//!
//! ```text
//! Φ(u) = 1/6 [ (1−u)³ p_j + (3u³ − 6u² + 4) p_{j+1} + (−3u³ + 3u² + 3u + 1) p_{j+2} + u³ p_{j+3} ]
//! ```
//!
//! The velocity is a quadratic B-spline with control points
//! `v_i = (p_{i+1} − p_i)/Δt`, the acceleration a linear one with
//! `a_i = (p_{i+2} − 2p_{i+1} + p_i)/Δt²` (convex hull: `‖Φ'(t)‖ ≤ max ‖v_i‖`
//! over the active ones, likewise for `Φ''`), the jerk is piecewise constant,
//! `(p_{j+3} − 3p_{j+2} + 3p_{j+1} − p_j)/Δt³`.
//!
//! At the start of segment 0 the state is `p = (p_0 + 4p_1 + p_2)/6`,
//! `v = (p_2 − p_0)/(2Δt)`, `a = (p_0 − 2p_1 + p_2)/Δt²`; three equal end
//! points make the curve end at rest there.

use crate::geometry::FloatComponentwise;
use nalgebra::Vector3;

/// Position, velocity and acceleration at one instant (world ENU, SI).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Kinematics {
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration, m/s².
    pub acceleration: Vector3<f64>,
}

/// A uniform cubic B-spline in the world frame, time measured in seconds
/// from its start. Always has at least 4 control points (one segment).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UniformBspline {
    control_points: Vec<Vector3<f64>>,
    knot_span_s: f64,
}

/// Least number of control points of a spline (one segment).
pub const MIN_CONTROL_POINTS: usize = 4;

impl UniformBspline {
    /// A spline from its control points; `None` with fewer than 4 points, a
    /// non-finite point or a knot span that is not finite and positive.
    pub fn new(control_points: Vec<Vector3<f64>>, knot_span_s: f64) -> Option<Self> {
        if control_points.len() < MIN_CONTROL_POINTS
            || !(knot_span_s.is_finite() && knot_span_s > 0.0)
            || control_points.iter().any(|p| !p.is_finite())
        {
            return None;
        }
        Some(UniformBspline {
            control_points,
            knot_span_s,
        })
    }

    /// A spline resting at `p` (four equal control points, knot span 1 s);
    /// a non-finite `p` becomes the origin.
    pub fn constant(p: Vector3<f64>) -> Self {
        let p = if p.is_finite() { p } else { Vector3::zeros() };
        UniformBspline {
            control_points: vec![p; MIN_CONTROL_POINTS],
            knot_span_s: 1.0,
        }
    }

    /// The control points.
    pub fn control_points(&self) -> &[Vector3<f64>] {
        &self.control_points
    }

    /// The knot span Δt, seconds.
    pub fn knot_span_s(&self) -> f64 {
        self.knot_span_s
    }

    /// Number of segments (`control points − 3`).
    pub fn segments(&self) -> usize {
        self.control_points.len() - 3
    }

    /// Duration, seconds.
    pub fn duration_s(&self) -> f64 {
        self.segments() as f64 * self.knot_span_s
    }

    /// State at `t_s` seconds from the start, clamped to `[0, duration]`
    /// (before the start: the start state; after the end: the end position,
    /// at rest only if the spline ends at rest).
    pub fn evaluate(&self, t_s: f64) -> Kinematics {
        let segs = self.segments();
        let dt = self.knot_span_s;
        let s = if t_s.is_finite() { t_s / dt } else { 0.0 };
        let (j, u) = if s >= segs as f64 {
            (segs - 1, 1.0)
        } else if s <= 0.0 {
            (0, 0.0)
        } else {
            let j = (s.floor() as usize).min(segs - 1);
            (j, s - j as f64)
        };
        let p = &self.control_points[j..j + 4];
        let (u2, u3) = (u * u, u * u * u);
        let w = 1.0 - u;
        let b = [
            w * w * w / 6.0,
            (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
            (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
            u3 / 6.0,
        ];
        let db = [
            -0.5 * w * w,
            0.5 * (3.0 * u2 - 4.0 * u),
            0.5 * (-3.0 * u2 + 2.0 * u + 1.0),
            0.5 * u2,
        ];
        let ddb = [w, 3.0 * u - 2.0, -3.0 * u + 1.0, u];
        let mut k = Kinematics::default();
        for i in 0..4 {
            k.position += p[i] * b[i];
            k.velocity += p[i] * db[i];
            k.acceleration += p[i] * ddb[i];
        }
        k.velocity /= dt;
        k.acceleration /= dt * dt;
        // Past the end the curve is held where it ended.
        if t_s > self.duration_s() {
            k.velocity = Vector3::zeros();
            k.acceleration = Vector3::zeros();
        }
        k
    }

    /// Largest velocity-control-point norm `max ‖v_i‖` over `i ≥ skip`, m/s
    /// (an upper bound of the curve's speed after the first `skip` spans).
    pub fn max_velocity_cp(&self, skip: usize) -> f64 {
        let dt = self.knot_span_s;
        self.control_points
            .windows(2)
            .skip(skip)
            .map(|w| ((w[1] - w[0]) / dt).norm())
            .fold(0.0, f64::max)
    }

    /// Largest acceleration-control-point norm `max ‖a_i‖` over `i ≥ skip`, m/s².
    pub fn max_acceleration_cp(&self, skip: usize) -> f64 {
        let dt2 = self.knot_span_s * self.knot_span_s;
        self.control_points
            .windows(3)
            .skip(skip)
            .map(|w| ((w[2] - 2.0 * w[1] + w[0]) / dt2).norm())
            .fold(0.0, f64::max)
    }
}

/// The three control points that make a spline start in `state` with knot
/// span `dt` (inverse of the start-state formulas in the module docs).
pub fn start_control_points(state: &Kinematics, dt: f64) -> [Vector3<f64>; 3] {
    let a_term = state.acceleration * (dt * dt);
    let p1 = state.position - a_term / 6.0;
    let p0 = p1 + a_term * 0.5 - state.velocity * dt;
    let p2 = p1 + a_term * 0.5 + state.velocity * dt;
    [p0, p1, p2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spline() -> UniformBspline {
        let pts = vec![
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.5, 1.0),
            Vector3::new(2.0, 1.5, 1.2),
            Vector3::new(3.5, 1.0, 1.4),
            Vector3::new(4.0, 0.0, 1.0),
            Vector3::new(5.0, -1.0, 1.0),
        ];
        UniformBspline::new(pts, 0.2).expect("valid")
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let s = spline();
        let h = 1e-6;
        for k in 1..40 {
            let t = k as f64 * 0.0149;
            let a = s.evaluate(t - h);
            let b = s.evaluate(t + h);
            let c = s.evaluate(t);
            let v_fd = (b.position - a.position) / (2.0 * h);
            let a_fd = (b.velocity - a.velocity) / (2.0 * h);
            assert!((v_fd - c.velocity).norm() < 1e-5, "t {t}");
            assert!((a_fd - c.acceleration).norm() < 1e-3, "t {t}");
        }
    }

    #[test]
    fn curve_is_continuous_across_knots() {
        let s = spline();
        for j in 1..s.segments() {
            let t = j as f64 * s.knot_span_s();
            let a = s.evaluate(t - 1e-9);
            let b = s.evaluate(t + 1e-9);
            assert!((a.position - b.position).norm() < 1e-6);
            assert!((a.velocity - b.velocity).norm() < 1e-5);
            assert!((a.acceleration - b.acceleration).norm() < 1e-3);
        }
    }

    #[test]
    fn start_fit_reproduces_the_state() {
        let state = Kinematics {
            position: Vector3::new(1.0, 2.0, 3.0),
            velocity: Vector3::new(2.0, -1.0, 0.5),
            acceleration: Vector3::new(-0.5, 1.5, 0.2),
        };
        let dt = 0.15;
        let [p0, p1, p2] = start_control_points(&state, dt);
        let s = UniformBspline::new(vec![p0, p1, p2, p2 + Vector3::x()], dt).expect("valid");
        let k = s.evaluate(0.0);
        assert!((k.position - state.position).norm() < 1e-12);
        assert!((k.velocity - state.velocity).norm() < 1e-12);
        assert!((k.acceleration - state.acceleration).norm() < 1e-9);
    }

    #[test]
    fn convex_hull_bounds_speed_and_acceleration() {
        let s = spline();
        let (vm, am) = (s.max_velocity_cp(0), s.max_acceleration_cp(0));
        for k in 0..=200 {
            let e = s.evaluate(k as f64 * s.duration_s() / 200.0);
            assert!(e.velocity.norm() <= vm + 1e-9);
            assert!(e.acceleration.norm() <= am + 1e-9);
        }
    }

    #[test]
    fn equal_end_points_end_at_rest_and_bad_input_is_refused() {
        let g = Vector3::new(2.0, 2.0, 2.0);
        let s = UniformBspline::new(vec![Vector3::zeros(), g, g, g], 0.1).expect("valid");
        let e = s.evaluate(s.duration_s());
        assert!((e.position - g).norm() < 1e-12);
        assert!(e.velocity.norm() < 1e-12 && e.acceleration.norm() < 1e-9);
        assert!(UniformBspline::new(vec![Vector3::zeros(); 3], 0.1).is_none());
        assert!(UniformBspline::new(vec![Vector3::zeros(); 4], 0.0).is_none());
        assert!(UniformBspline::new(vec![Vector3::repeat(f64::NAN); 4], 0.1).is_none());
        // NaN time does not panic.
        let _ = s.evaluate(f64::NAN);
    }
}

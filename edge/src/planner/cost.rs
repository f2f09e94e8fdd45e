//! The paper's objective `J = λ_s J_s + λ_c J_c + λ_d J_d` on the control
//! points of a uniform cubic B-spline, with analytic gradients.
//!
//! * `J_s = Σ ‖p_{i+3} − 3p_{i+2} + 3p_{i+1} − p_i‖²` over every third
//!   difference (jerk control points up to the factor Δt³);
//! * `J_c = Σ ρ(d_safe − d(p_i))`, `ρ(z) = z³` for `z > 0` and 0 otherwise,
//!   over the free control points (the fixed ones only add a constant), with
//!   `d` the clearance to the inflated obstacle set ([`super::field`]);
//! * `J_d = Σ max(0, ‖v_i‖² − v_max²)² + Σ max(0, ‖a_i‖² − a_max²)²` over
//!   every velocity and acceleration control point.
//!
//! Each function *adds* its gradient to `grad` (one entry per control point).

use std::ops::Range;

use nalgebra::Vector3;

/// `ρ(z) = z³` for `z > 0`, else 0 (paper, J_c).
pub fn rho(z: f64) -> f64 {
    if z > 0.0 {
        z * z * z
    } else {
        0.0
    }
}

/// `dρ/dz`.
fn rho_derivative(z: f64) -> f64 {
    if z > 0.0 {
        3.0 * z * z
    } else {
        0.0
    }
}

/// J_s and its gradient.
pub fn smoothness(q: &[Vector3<f64>], grad: &mut [Vector3<f64>]) -> f64 {
    let mut cost = 0.0;
    for i in 0..q.len().saturating_sub(3) {
        let jerk = q[i + 3] - 3.0 * q[i + 2] + 3.0 * q[i + 1] - q[i];
        cost += jerk.norm_squared();
        let g = 2.0 * jerk;
        grad[i] -= g;
        grad[i + 1] += 3.0 * g;
        grad[i + 2] -= 3.0 * g;
        grad[i + 3] += g;
    }
    cost
}

/// J_c and its gradient over the control points in `free`. `clearance(p)`
/// returns `d(p)` and `∇d(p)`.
pub fn collision(
    q: &[Vector3<f64>],
    free: Range<usize>,
    safe_distance_m: f64,
    mut clearance: impl FnMut(Vector3<f64>) -> (f64, Vector3<f64>),
    grad: &mut [Vector3<f64>],
) -> f64 {
    let mut cost = 0.0;
    for i in free {
        let (d, d_grad) = clearance(q[i]);
        let z = safe_distance_m - d;
        if z > 0.0 {
            cost += rho(z);
            grad[i] -= rho_derivative(z) * d_grad;
        }
    }
    cost
}

/// J_d and its gradient for knot span `dt`.
pub fn feasibility(
    q: &[Vector3<f64>],
    dt: f64,
    v_max: f64,
    a_max: f64,
    grad: &mut [Vector3<f64>],
) -> f64 {
    let mut cost = 0.0;
    let (v2, a2) = (v_max * v_max, a_max * a_max);
    for i in 0..q.len().saturating_sub(1) {
        let v = (q[i + 1] - q[i]) / dt;
        let excess = v.norm_squared() - v2;
        if excess > 0.0 {
            cost += excess * excess;
            // d/dv (excess²) = 4 excess v; dv/dq_{i+1} = 1/dt.
            let g = 4.0 * excess * v / dt;
            grad[i + 1] += g;
            grad[i] -= g;
        }
    }
    let dt2 = dt * dt;
    for i in 0..q.len().saturating_sub(2) {
        let a = (q[i + 2] - 2.0 * q[i + 1] + q[i]) / dt2;
        let excess = a.norm_squared() - a2;
        if excess > 0.0 {
            cost += excess * excess;
            let g = 4.0 * excess * a / dt2;
            grad[i + 2] += g;
            grad[i + 1] -= 2.0 * g;
            grad[i] += g;
        }
    }
    cost
}

/// The three terms of one evaluation, unweighted.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct CostTerms {
    /// J_s, m².
    pub smoothness: f64,
    /// J_c, m³.
    pub collision: f64,
    /// J_d, (m/s)⁴ + (m/s²)⁴.
    pub feasibility: f64,
}

/// Weights and limits of one objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// λ_s.
    pub smoothness: f64,
    /// λ_c.
    pub collision: f64,
    /// λ_d.
    pub feasibility: f64,
    /// d_safe, m.
    pub safe_distance_m: f64,
    /// v_max, m/s.
    pub max_velocity_m_s: f64,
    /// a_max, m/s².
    pub max_acceleration_m_s2: f64,
}

/// `J` for the control points `q` (knot span `dt`, free points `free`); the
/// gradient over all points is written (not added) to `grad`.
pub fn total(
    q: &[Vector3<f64>],
    free: Range<usize>,
    dt: f64,
    w: &Weights,
    clearance: impl FnMut(Vector3<f64>) -> (f64, Vector3<f64>),
    grad: &mut [Vector3<f64>],
) -> (f64, CostTerms) {
    Scratch::default().total(q, free, dt, w, clearance, grad)
}

/// Allocation-free objective evaluation for the solver: same value and
/// gradient as [`total`], with one scratch buffer per term kept by the caller.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    gs: Vec<Vector3<f64>>,
    gc: Vec<Vector3<f64>>,
    gd: Vec<Vector3<f64>>,
}

impl Scratch {
    /// [`total`] without allocating once the buffers have grown.
    pub(crate) fn total(
        &mut self,
        q: &[Vector3<f64>],
        free: Range<usize>,
        dt: f64,
        w: &Weights,
        clearance: impl FnMut(Vector3<f64>) -> (f64, Vector3<f64>),
        grad: &mut [Vector3<f64>],
    ) -> (f64, CostTerms) {
        let n = q.len();
        for b in [&mut self.gs, &mut self.gc, &mut self.gd] {
            b.clear();
            b.resize(n, Vector3::zeros());
        }
        let terms = CostTerms {
            smoothness: smoothness(q, &mut self.gs),
            collision: collision(q, free, w.safe_distance_m, clearance, &mut self.gc),
            feasibility: feasibility(
                q,
                dt,
                w.max_velocity_m_s,
                w.max_acceleration_m_s2,
                &mut self.gd,
            ),
        };
        for (i, g) in grad.iter_mut().enumerate().take(n) {
            *g = w.smoothness * self.gs[i] + w.collision * self.gc[i] + w.feasibility * self.gd[i];
        }
        let j = w.smoothness * terms.smoothness
            + w.collision * terms.collision
            + w.feasibility * terms.feasibility;
        (j, terms)
    }
}

//! A compact L-BFGS minimiser with a Lewis–Overton weak-Wolfe line search
//! (the scheme of the `lbfgs.hpp` that Ego-Planner's successors ship).
//!
//! Why not a crate: `argmin` pulls `anyhow`, `paste`, `rand_xoshiro`,
//! `web-time` and `argmin-math`, and its executor clones the parameter
//! vector into its state every iteration — heavy for a 20 ms loop whose
//! target is ~1 ms per replan; `liblbfgs` (0.1.0, `anyhow` + `log`) has seen
//! no release since its first; `optimization` is unmaintained (`rand` 0.7);
//! `lbfgs` (korken89, lean and maintained) only provides the two-loop
//! recursion for a problem size fixed at construction, so the line search —
//! the larger part — would still be ours. This file is that part plus the
//! 30-line two-loop recursion, allocation-free once its buffers have grown,
//! and it stops on iteration and evaluation caps rather than a clock, so a
//! replan is deterministic.

/// Solver limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfgsParams {
    /// History length m.
    pub memory: usize,
    /// Iteration cap.
    pub max_iterations: u32,
    /// Stop when `‖∇f‖∞ < gradient_tolerance`.
    pub gradient_tolerance: f64,
    /// Stop when the objective fell by less than `cost_tolerance ·
    /// max(1, |f|)` over the last [`COST_PAST`] iterations (liblbfgs' `delta`).
    pub cost_tolerance: f64,
    /// Line-search trial cap per iteration.
    pub max_line_search: u32,
    /// Armijo constant c₁.
    pub c1: f64,
    /// Curvature constant c₂ (weak Wolfe).
    pub c2: f64,
}

impl Default for LbfgsParams {
    fn default() -> Self {
        LbfgsParams {
            memory: 8,
            max_iterations: 100,
            gradient_tolerance: 1e-5,
            cost_tolerance: 0.0,
            max_line_search: 30,
            c1: 1e-4,
            c2: 0.9,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LbfgsStatus {
    /// The gradient fell below the tolerance.
    Converged,
    /// The objective stopped decreasing (cost tolerance).
    Stalled,
    /// The iteration cap was reached (the iterate is still the best found).
    MaxIterations,
    /// No step satisfying the Wolfe conditions was found (the iterate is the
    /// best found; typical at a kink of the objective).
    LineSearchFailed,
    /// The objective was not finite at the starting point.
    NonFiniteStart,
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LbfgsReport {
    /// How it ended.
    pub status: LbfgsStatus,
    /// Iterations taken.
    pub iterations: u32,
    /// Objective evaluations.
    pub evaluations: u32,
    /// Objective at the start.
    pub initial_cost: f64,
    /// Objective at the returned point.
    pub final_cost: f64,
}

/// Iterations over which the cost decrease is measured.
pub const COST_PAST: usize = 3;

/// Reusable solver buffers.
#[derive(Debug, Clone, Default)]
pub struct Lbfgs {
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    rho: Vec<f64>,
    alpha: Vec<f64>,
    g: Vec<f64>,
    d: Vec<f64>,
    x_prev: Vec<f64>,
    g_prev: Vec<f64>,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm_inf(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

impl Lbfgs {
    /// Minimises `f` from `x` (overwritten with the result). `f(x, g)` returns
    /// the objective and writes its gradient to `g`.
    pub fn minimize(
        &mut self,
        x: &mut [f64],
        params: &LbfgsParams,
        mut f: impl FnMut(&[f64], &mut [f64]) -> f64,
    ) -> LbfgsReport {
        let n = x.len();
        let m = params.memory.max(1);
        for v in [&mut self.g, &mut self.d, &mut self.x_prev, &mut self.g_prev] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.s.resize_with(m, Vec::new);
        self.y.resize_with(m, Vec::new);
        for v in self.s.iter_mut().chain(self.y.iter_mut()) {
            v.clear();
            v.resize(n, 0.0);
        }
        self.rho.clear();
        self.rho.resize(m, 0.0);
        self.alpha.clear();
        self.alpha.resize(m, 0.0);

        let mut evaluations = 1;
        let mut fx = f(x, &mut self.g);
        let mut report = LbfgsReport {
            status: LbfgsStatus::Converged,
            iterations: 0,
            evaluations,
            initial_cost: fx,
            final_cost: fx,
        };
        if !fx.is_finite() || self.g.iter().any(|v| !v.is_finite()) {
            report.status = LbfgsStatus::NonFiniteStart;
            return report;
        }
        if n == 0 || norm_inf(&self.g) < params.gradient_tolerance {
            return report;
        }
        let (mut stored, mut newest) = (0usize, 0usize);
        for (d, g) in self.d.iter_mut().zip(&self.g) {
            *d = -g;
        }
        let mut step = 1.0 / dot(&self.d, &self.d).sqrt().max(1e-12);
        let mut status = LbfgsStatus::MaxIterations;
        let mut iterations = 0;
        let mut history = [fx; COST_PAST];
        while iterations < params.max_iterations {
            iterations += 1;
            self.x_prev.copy_from_slice(x);
            self.g_prev.copy_from_slice(&self.g);
            let f_prev = fx;
            let mut dg0 = dot(&self.g, &self.d);
            if dg0.is_nan() || dg0 >= 0.0 {
                // Not a descent direction (lost curvature): restart from −g.
                for (d, g) in self.d.iter_mut().zip(&self.g) {
                    *d = -g;
                }
                stored = 0;
                dg0 = dot(&self.g, &self.d);
                step = 1.0 / dg0.abs().sqrt().max(1e-12);
            }
            // Lewis–Overton bisection for the weak Wolfe conditions.
            let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
            let mut t = step;
            let mut accepted = false;
            for _ in 0..params.max_line_search {
                for ((xi, xp), di) in x.iter_mut().zip(&self.x_prev).zip(&self.d) {
                    *xi = xp + t * di;
                }
                fx = f(x, &mut self.g);
                evaluations += 1;
                if !fx.is_finite() || fx > f_prev + params.c1 * t * dg0 {
                    hi = t;
                } else if dot(&self.g, &self.d) < params.c2 * dg0 {
                    lo = t;
                } else {
                    accepted = true;
                    break;
                }
                t = if hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    2.0 * lo
                };
            }
            if !accepted {
                if fx.is_finite() && fx < f_prev {
                    // Sufficient progress without the curvature condition:
                    // keep the point, drop the history.
                    stored = 0;
                } else {
                    x.copy_from_slice(&self.x_prev);
                    self.g.copy_from_slice(&self.g_prev);
                    fx = f_prev;
                    status = LbfgsStatus::LineSearchFailed;
                    break;
                }
            }
            if norm_inf(&self.g) < params.gradient_tolerance {
                status = LbfgsStatus::Converged;
                break;
            }
            let slot = iterations as usize % COST_PAST;
            if iterations as usize >= COST_PAST
                && history[slot] - fx <= params.cost_tolerance * fx.abs().max(1.0)
            {
                status = LbfgsStatus::Stalled;
                break;
            }
            history[slot] = fx;
            // Update the history with s = Δx, y = Δg when the curvature is
            // positive enough (keeps H positive definite).
            let (mut sy, mut yy) = (0.0, 0.0);
            for ((xi, xp), (gi, gp)) in x
                .iter()
                .zip(&self.x_prev)
                .zip(self.g.iter().zip(&self.g_prev))
            {
                let (si, yi) = (xi - xp, gi - gp);
                sy += si * yi;
                yy += yi * yi;
            }
            if sy > 1e-12 * yy && sy > 0.0 {
                let slot = if stored == 0 { 0 } else { (newest + 1) % m };
                for (si, (xi, xp)) in self.s[slot].iter_mut().zip(x.iter().zip(&self.x_prev)) {
                    *si = xi - xp;
                }
                for (yi, (gi, gp)) in self.y[slot].iter_mut().zip(self.g.iter().zip(&self.g_prev)) {
                    *yi = gi - gp;
                }
                self.rho[slot] = 1.0 / sy;
                newest = slot;
                stored = (stored + 1).min(m);
            }
            // Two-loop recursion: d = −H g.
            for (d, g) in self.d.iter_mut().zip(&self.g) {
                *d = -g;
            }
            if stored > 0 {
                for k in 0..stored {
                    let i = (newest + m - k) % m;
                    let a = self.rho[i] * dot(&self.s[i], &self.d);
                    self.alpha[i] = a;
                    for (d, y) in self.d.iter_mut().zip(&self.y[i]) {
                        *d -= a * y;
                    }
                }
                let (s, y) = (&self.s[newest], &self.y[newest]);
                let gamma = dot(s, y) / dot(y, y).max(1e-300);
                for d in self.d.iter_mut() {
                    *d *= gamma;
                }
                for k in (0..stored).rev() {
                    let i = (newest + m - k) % m;
                    let b = self.rho[i] * dot(&self.y[i], &self.d);
                    let a = self.alpha[i];
                    for (d, s) in self.d.iter_mut().zip(&self.s[i]) {
                        *d += (a - b) * s;
                    }
                }
                step = 1.0;
            } else {
                step = 1.0 / dot(&self.d, &self.d).sqrt().max(1e-12);
            }
        }
        report.status = status;
        report.iterations = iterations;
        report.evaluations = evaluations;
        report.final_cost = fx;
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_the_rosenbrock_function() {
        let mut x = [-1.2, 1.0, -1.2, 1.0];
        let mut solver = Lbfgs::default();
        let params = LbfgsParams {
            max_iterations: 500,
            gradient_tolerance: 1e-8,
            ..LbfgsParams::default()
        };
        let report = solver.minimize(&mut x, &params, |x, g| {
            let mut f = 0.0;
            g.fill(0.0);
            for i in (0..x.len()).step_by(2) {
                let (a, b) = (x[i], x[i + 1]);
                f += 100.0 * (b - a * a).powi(2) + (1.0 - a).powi(2);
                g[i] += -400.0 * a * (b - a * a) - 2.0 * (1.0 - a);
                g[i + 1] += 200.0 * (b - a * a);
            }
            f
        });
        assert_eq!(report.status, LbfgsStatus::Converged, "{report:?}");
        for v in x {
            assert!((v - 1.0).abs() < 1e-5, "{x:?}");
        }
        assert!(report.final_cost < report.initial_cost);
    }

    #[test]
    fn quadratic_converges_fast_and_nan_start_is_reported() {
        let mut x = [3.0, -4.0, 10.0];
        let mut solver = Lbfgs::default();
        let report = solver.minimize(&mut x, &LbfgsParams::default(), |x, g| {
            let w = [1.0, 10.0, 100.0];
            let mut f = 0.0;
            for i in 0..3 {
                f += 0.5 * w[i] * x[i] * x[i];
                g[i] = w[i] * x[i];
            }
            f
        });
        assert_eq!(report.status, LbfgsStatus::Converged);
        assert!(report.iterations < 20, "{report:?}");
        let mut y = [1.0];
        let r = solver.minimize(&mut y, &LbfgsParams::default(), |_, g| {
            g[0] = 0.0;
            f64::NAN
        });
        assert_eq!(r.status, LbfgsStatus::NonFiniteStart);
        assert_eq!(y, [1.0]);
    }
}

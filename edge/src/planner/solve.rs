//! One local solve: initial control points (warm shift of the previous spline
//! or a velocity profile along a path), L-BFGS on the paper's objective,
//! time re-allocation, and the collision check that accepts the result.

use crate::geometry::Componentwise;
use std::ops::Range;

use nalgebra::Vector3;

use super::bspline::{start_control_points, Kinematics, UniformBspline, MIN_CONTROL_POINTS};
use super::config::PlannerConfig;
use super::cost::{self, CostTerms, Weights};
use super::field::ClearanceField;
use super::guide::{voxel_walk, Checker, Escape, Polyline};
use super::lbfgs::{Lbfgs, LbfgsParams, LbfgsStatus};
use crate::occupancy::OccupancyMap;

/// Fewest segments of a planned spline (≥ 1 free control point).
const MIN_SEGMENTS: usize = 4;

/// Position `s(t)` along a path of length `length` for a trapezoidal speed
/// profile from `u0` (clamped ≥ 0) to rest, cruise `v`, acceleration `a`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Profile {
    length: f64,
    u0: f64,
    v_peak: f64,
    a1: f64,
    t1: f64,
    d1: f64,
    t2: f64,
    a3: f64,
    t3: f64,
}

impl Profile {
    pub(crate) fn new(length: f64, u0: f64, v: f64, a: f64) -> Self {
        let length = length.max(0.0);
        let u0 = u0.max(0.0);
        if length <= 1e-9 {
            return Profile {
                length,
                u0: 0.0,
                v_peak: 0.0,
                a1: 0.0,
                t1: 0.0,
                d1: 0.0,
                t2: 0.0,
                a3: a,
                t3: 0.0,
            };
        }
        if u0 * u0 / (2.0 * a) >= length {
            // Cannot stop at `a` within the path: brake at the rate that can.
            let a3 = u0 * u0 / (2.0 * length);
            return Profile {
                length,
                u0,
                v_peak: u0,
                a1: 0.0,
                t1: 0.0,
                d1: 0.0,
                t2: 0.0,
                a3,
                t3: u0 / a3,
            };
        }
        // Peak speed: reach it from u0 and brake to 0 within the length.
        let v_peak = v.min(((2.0 * a * length + u0 * u0) / 2.0).sqrt()).max(0.0);
        let (a1, t1) = if v_peak >= u0 {
            (a, (v_peak - u0) / a)
        } else {
            (-a, (u0 - v_peak) / a)
        };
        let d1 = 0.5 * (u0 + v_peak) * t1;
        let d3 = v_peak * v_peak / (2.0 * a);
        let d2 = (length - d1 - d3).max(0.0);
        let t2 = if v_peak > 1e-9 { d2 / v_peak } else { 0.0 };
        Profile {
            length,
            u0,
            v_peak,
            a1,
            t1,
            d1,
            t2,
            a3: a,
            t3: v_peak / a,
        }
    }

    pub(crate) fn duration_s(&self) -> f64 {
        self.t1 + self.t2 + self.t3
    }

    pub(crate) fn at(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        if t < self.t1 {
            return self.u0 * t + 0.5 * self.a1 * t * t;
        }
        let t = t - self.t1;
        if t < self.t2 {
            return self.d1 + self.v_peak * t;
        }
        let t = (t - self.t2).min(self.t3);
        let s = self.d1 + self.v_peak * self.t2 + self.v_peak * t - 0.5 * self.a3 * t * t;
        s.min(self.length)
    }
}

/// Control points for `path` (from the start position) with the given
/// profile speeds, starting in `start` and ending at rest at the path's end.
pub(crate) fn profile_control_points(
    path: &Polyline,
    start: &Kinematics,
    dt: f64,
    cruise_m_s: f64,
    accel_m_s2: f64,
) -> Vec<Vector3<f64>> {
    let tangent = path.tangent_at(0.0);
    let u0 = start.velocity.dot(&tangent).max(0.0);
    // The first knot continues the start's motion along the path: the
    // acceleration of a B-spline cannot jump, and the fixed start points hold
    // the start's acceleration at t = 0.
    let a0 = start
        .acceleration
        .dot(&tangent)
        .clamp(-accel_m_s2, accel_m_s2);
    let u1 = (u0 + a0 * dt).max(0.0);
    let first = (0.5 * (u0 + u1) * dt).min(path.length());
    let profile = Profile::new(path.length() - first, u1, cruise_m_s, accel_m_s2);
    let s_at = |t: f64| {
        if t <= dt {
            let t = t.max(0.0);
            (u0 * t + 0.5 * a0 * t * t).clamp(0.0, first)
        } else {
            first + profile.at(t - dt)
        }
    };
    let duration = dt + profile.duration_s();
    // Control point i sits at time (i − 1)Δt; one extra segment puts the
    // last three at or after the profile's end, so pinning them to the
    // target changes nothing (no acceleration spike at the end).
    let segments = ((duration / dt).ceil() as usize + 1).max(MIN_SEGMENTS);
    let target = path.last().unwrap_or(start.position);
    let mut q: Vec<Vector3<f64>> = (0..segments + 3)
        .map(|i| path.point_at(s_at((i as f64 - 1.0) * dt)))
        .collect();
    let fixed = start_control_points(start, dt);
    q[..3].copy_from_slice(&fixed);
    let n = q.len();
    for p in &mut q[n - 3..] {
        *p = target;
    }
    q
}

/// Where a solve's initial guess came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum InitialGuess {
    /// The previous spline shifted by whole knots (same local target).
    WarmShift,
    /// A velocity profile along the previous trajectory's path, extended
    /// along the guide path to the new local target.
    WarmExtended,
    /// A velocity profile along the guide path.
    Cold,
    /// The same at half the cruise speed (tried when the others fail).
    ColdSlow,
}

/// What one accepted solve did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SolveReport {
    /// Initial guess used by the accepted attempt.
    pub initial_guess: InitialGuess,
    /// Objective at the accepted attempt's initial guess.
    pub initial_cost: f64,
    /// L-BFGS iterations, all attempts and re-allocations together.
    pub iterations: u32,
    /// Objective evaluations, all together.
    pub evaluations: u32,
    /// Knot-span stretches applied.
    pub reallocations: u32,
    /// Re-optimisations with a raised collision weight after a failed check.
    pub rebounds: u32,
    /// Unweighted cost terms at the accepted solution.
    pub cost: CostTerms,
    /// Knot span of the accepted spline, s.
    pub knot_span_s: f64,
    /// Control points of the accepted spline.
    pub control_points: usize,
    /// Largest velocity / acceleration control point after the fixed start, m/s, m/s².
    pub max_velocity_m_s: f64,
    /// See `max_velocity_m_s`.
    pub max_acceleration_m_s2: f64,
    /// Status of the last L-BFGS run.
    pub last_status: LbfgsStatus,
}

/// Why a solve failed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum SolveFailure {
    /// v/a limits still exceeded after the last re-allocation; ratio is
    /// `max(v/v_max, sqrt(a/a_max))`.
    Infeasible {
        /// The ratio.
        ratio: f64,
    },
    /// The optimised trajectory enters inflated space `at_s` after its start.
    Collision {
        /// Time of the first blocked sample, s.
        at_s: f64,
    },
    /// The objective was not finite at the initial guess.
    NonFinite,
}

/// Solver state reused across replans.
#[derive(Debug, Clone, Default)]
pub(crate) struct Solver {
    pub(crate) field: ClearanceField,
    lbfgs: Lbfgs,
    scratch: cost::Scratch,
    grad: Vec<Vector3<f64>>,
    x: Vec<f64>,
}

/// Extra factor on top of the measured ratio when stretching the knot span,
/// so one stretch usually suffices.
const STRETCH_MARGIN: f64 = 1.03;

/// Feasibility-weight factor of each re-allocation.
const FEASIBILITY_FACTOR: f64 = 10.0;

/// Collision-weight factor of each rebound.
const REBOUND_FACTOR: f64 = 10.0;
/// Most rebounds per attempt.
const MAX_REBOUNDS: u32 = 2;

fn weights(c: &PlannerConfig) -> Weights {
    Weights {
        smoothness: c.lambda_smoothness,
        collision: c.lambda_collision,
        feasibility: c.lambda_feasibility,
        safe_distance_m: c.safe_distance_m,
        max_velocity_m_s: c.max_velocity_m_s,
        max_acceleration_m_s2: c.max_acceleration_m_s2,
    }
}

/// `max(v/v_max, sqrt(a/a_max))` over the control points after the fixed start.
pub(crate) fn limit_ratio(spline: &UniformBspline, c: &PlannerConfig) -> (f64, f64, f64) {
    // v_0, v_1 and a_0 depend only on the fixed start points.
    let v = spline.max_velocity_cp(2);
    let a = spline.max_acceleration_cp(1);
    let ratio = (v / c.max_velocity_m_s).max((a / c.max_acceleration_m_s2).sqrt());
    (ratio, v, a)
}

/// First time (s from the start) at which the spline is blocked under the
/// escape rule from its point at `from_s`. Samples lie ≤ half a voxel of
/// travel apart, and between two samples every voxel the chord passes
/// through is checked ([`voxel_walk`]), so a clipped voxel corner is not
/// stepped over. The spline leaves the chord by at most `a·Δt²/8` (well
/// under a millimetre at these steps).
pub(crate) fn first_collision(
    map: &OccupancyMap,
    spline: &UniformBspline,
    from_s: f64,
) -> Option<f64> {
    let vmax = spline.max_velocity_cp(0).max(0.1);
    let step = (0.5 * map.voxel_size_m() / vmax).min(spline.knot_span_s() / 2.0);
    let duration = spline.duration_s();
    let n = ((duration - from_s).max(0.0) / step).ceil() as usize;
    let mut ck = Checker::plain(map);
    let at = |k: usize| (from_s + k as f64 * step).min(duration);
    let mut previous = spline.evaluate(from_s).position;
    let mut escape = Escape::from(&mut ck, previous);
    if escape.blocked(&mut ck, previous) {
        return Some(from_s);
    }
    for k in 1..=n {
        let (t0, t1) = (at(k - 1), at(k));
        let next = spline.evaluate(t1).position;
        for (fraction, p) in voxel_walk(previous, next, map.voxel_size_m())
            .into_iter()
            .skip(1)
        {
            if escape.blocked(&mut ck, p) {
                return Some(t0 + fraction * (t1 - t0));
            }
        }
        previous = next;
    }
    None
}

/// Whether the limits hold within the tolerance.
pub(crate) fn within_limits(v: f64, a: f64, c: &PlannerConfig) -> bool {
    v <= c.max_velocity_m_s * (1.0 + c.limit_tolerance)
        && a <= c.max_acceleration_m_s2 * (1.0 + c.limit_tolerance)
}

impl Solver {
    /// Optimises the control points `q` (first and last three fixed) with
    /// knot span `dt`, re-allocating time (stretching `dt`, refitting the
    /// start to `start`) until the limits hold, then checks collisions,
    /// re-optimising with a raised collision weight if needed.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn solve(
        &mut self,
        map: &OccupancyMap,
        config: &PlannerConfig,
        start: &Kinematics,
        mut q: Vec<Vector3<f64>>,
        mut dt: f64,
        initial_guess: InitialGuess,
        report_in: Option<SolveReport>,
    ) -> Result<(UniformBspline, SolveReport), (SolveFailure, SolveReport)> {
        self.field.sync(map);
        let mut report = report_in.unwrap_or(SolveReport {
            initial_guess,
            initial_cost: f64::NAN,
            iterations: 0,
            evaluations: 0,
            reallocations: 0,
            rebounds: 0,
            cost: CostTerms::default(),
            knot_span_s: dt,
            control_points: q.len(),
            max_velocity_m_s: 0.0,
            max_acceleration_m_s2: 0.0,
            last_status: LbfgsStatus::Converged,
        });
        report.initial_guess = initial_guess;
        report.initial_cost = f64::NAN;
        let mut w = weights(config);
        let free = 3..q.len().saturating_sub(3);
        loop {
            // Time re-allocation loop.
            let mut reallocations = 0;
            let spline = loop {
                let (status, terms) =
                    self.optimise(map, config, &w, &mut q, free.clone(), dt, &mut report);
                report.last_status = status;
                report.cost = terms;
                if status == LbfgsStatus::NonFiniteStart {
                    return Err((SolveFailure::NonFinite, report));
                }
                let Some(spline) = UniformBspline::new(q.clone(), dt) else {
                    return Err((SolveFailure::NonFinite, report));
                };
                let (ratio, v, a) = limit_ratio(&spline, config);
                report.max_velocity_m_s = v;
                report.max_acceleration_m_s2 = a;
                if within_limits(v, a, config) {
                    break spline;
                }
                if reallocations >= config.max_reallocations {
                    return Err((SolveFailure::Infeasible { ratio }, report));
                }
                reallocations += 1;
                report.reallocations += 1;
                dt *= ratio * STRETCH_MARGIN;
                // A violation the stretch cannot remove (near the fixed
                // start) is hardened instead.
                w.feasibility *= FEASIBILITY_FACTOR;
                let fixed = start_control_points(start, dt);
                q[..3].copy_from_slice(&fixed);
            };
            report.knot_span_s = dt;
            report.control_points = q.len();
            match first_collision(map, &spline, 0.0) {
                None => return Ok((spline, report)),
                Some(at_s) => {
                    if report.rebounds >= MAX_REBOUNDS || free.is_empty() {
                        return Err((SolveFailure::Collision { at_s }, report));
                    }
                    report.rebounds += 1;
                    w.collision *= REBOUND_FACTOR;
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn optimise(
        &mut self,
        map: &OccupancyMap,
        config: &PlannerConfig,
        w: &Weights,
        q: &mut [Vector3<f64>],
        free: Range<usize>,
        dt: f64,
        report: &mut SolveReport,
    ) -> (LbfgsStatus, CostTerms) {
        let inflation = map.config().inflation_radius_m;
        let cap = inflation + w.safe_distance_m;
        let n_free = free.len();
        self.grad.clear();
        self.grad.resize(q.len(), Vector3::zeros());
        if n_free == 0 {
            let Solver {
                field,
                scratch,
                grad,
                ..
            } = self;
            let (_, terms) = scratch.total(
                q,
                free,
                dt,
                w,
                |p| field.clearance(map, p, inflation, cap),
                grad,
            );
            return (LbfgsStatus::Converged, terms);
        }
        self.x.clear();
        for p in &q[free.clone()] {
            self.x.extend_from_slice(&p.to_array());
        }
        let params = LbfgsParams {
            memory: config.lbfgs_memory,
            max_iterations: config.max_iterations,
            gradient_tolerance: config.gradient_tolerance,
            cost_tolerance: config.cost_tolerance,
            ..LbfgsParams::default()
        };
        let Solver {
            field,
            lbfgs,
            scratch,
            grad,
            x,
        } = self;
        let start = free.start;
        let lbfgs_report = lbfgs.minimize(x, &params, |xv, g| {
            for (k, c) in xv.chunks_exact(3).enumerate() {
                q[start + k] = Vector3::new(c[0], c[1], c[2]);
            }
            let (j, _) = scratch.total(
                q,
                free.clone(),
                dt,
                w,
                |p| field.clearance(map, p, inflation, cap),
                grad,
            );
            for (k, gc) in g.chunks_exact_mut(3).enumerate() {
                gc.copy_from_slice(&grad[start + k].to_array());
            }
            j
        });
        // The last evaluation may be a rejected trial: write back the result.
        for (k, c) in x.chunks_exact(3).enumerate() {
            q[start + k] = Vector3::new(c[0], c[1], c[2]);
        }
        let (_, terms) = scratch.total(
            q,
            free,
            dt,
            w,
            |p| field.clearance(map, p, inflation, cap),
            grad,
        );
        if report.initial_cost.is_nan() {
            report.initial_cost = lbfgs_report.initial_cost;
        }
        report.iterations += lbfgs_report.iterations;
        report.evaluations += lbfgs_report.evaluations + 1;
        (lbfgs_report.status, terms)
    }
}

/// The minimum number of control points for an optimisable spline.
pub(crate) const MIN_OPTIMISABLE: usize = MIN_CONTROL_POINTS + 3;

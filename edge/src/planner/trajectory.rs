//! A planned trajectory: a uniform cubic B-spline anchored at an absolute
//! time, with a rate-limited yaw profile, sampled into controller setpoints.

use std::f64::consts::{PI, TAU};

use nalgebra::Vector3;

use super::bspline::{Kinematics, UniformBspline};
use super::config::YawMode;
use crate::time::{secs, to_secs, Nanos};

/// One controller setpoint (world ENU, SI units).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Setpoint {
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration (feed-forward), m/s².
    pub acceleration: Vector3<f64>,
    /// Heading, rad, counter-clockwise from east, in (−π, π].
    pub yaw_rad: f64,
    /// Heading rate, rad/s.
    pub yaw_rate: f64,
}

/// What a trajectory was planned for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum TrajectoryKind {
    /// Towards a tracked anchor.
    Track,
    /// To a hover point.
    Hover,
    /// Towards the take-off point.
    ReturnHome,
    /// Vertical climb.
    TakeOff,
    /// Vertical descent (not collision-checked: the ground is the target).
    Land,
    /// Braking to rest at a_max after planning failed.
    SafeStop,
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// Yaw knots (unwrapped, rad) at a fixed period from the trajectory start.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
struct YawProfile {
    period_s: f64,
    values: Vec<f64>,
}

/// Inputs of the yaw profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct YawSettings {
    pub(crate) mode: YawMode,
    pub(crate) max_rate_rad_s: f64,
    pub(crate) min_speed_m_s: f64,
}

impl YawProfile {
    fn plan(spline: &UniformBspline, start_yaw: f64, goal: Vector3<f64>, s: &YawSettings) -> Self {
        let period_s = spline.knot_span_s();
        let max_step = s.max_rate_rad_s * period_s;
        let main = (spline.duration_s() / period_s).ceil() as usize;
        // Enough extra knots to finish any turn after the trajectory ends.
        let extra = (PI / max_step).ceil() as usize + 1;
        let mut values = Vec::with_capacity(main + 2);
        let start = if start_yaw.is_finite() {
            start_yaw
        } else {
            0.0
        };
        values.push(start);
        let mut desired = start;
        for k in 1..=main + extra {
            let kin = spline.evaluate(k as f64 * period_s);
            match s.mode {
                YawMode::AlongMotion => {
                    let v = kin.velocity.xy();
                    if v.norm() > s.min_speed_m_s {
                        desired = v.y.atan2(v.x);
                    }
                }
                YawMode::AtGoal => {
                    let d = (goal - kin.position).xy();
                    if d.norm() > 0.5 {
                        desired = d.y.atan2(d.x);
                    }
                }
            }
            let prev = values[values.len() - 1];
            let step = wrap_angle(desired - prev).clamp(-max_step, max_step);
            values.push(prev + step);
            if k >= main && wrap_angle(desired - (prev + step)).abs() < 1e-9 {
                break;
            }
        }
        YawProfile { period_s, values }
    }

    fn sample(&self, t_s: f64) -> (f64, f64) {
        let n = self.values.len();
        let s = t_s / self.period_s;
        if s.is_nan() || s <= 0.0 {
            return (self.values[0], 0.0);
        }
        let k = s.floor() as usize;
        if k + 1 >= n {
            return (self.values[n - 1], 0.0);
        }
        let (a, b) = (self.values[k], self.values[k + 1]);
        let u = s - k as f64;
        (a + (b - a) * u, (b - a) / self.period_s)
    }
}

/// What a trajectory is for, besides its curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Meta {
    pub(crate) kind: TrajectoryKind,
    pub(crate) goal: Vector3<f64>,
    pub(crate) reaches_goal: bool,
    pub(crate) planned_at: Nanos,
}

/// A trajectory the controller can sample at any time.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Trajectory {
    spline: UniformBspline,
    start: Nanos,
    yaw: YawProfile,
    kind: TrajectoryKind,
    goal: Vector3<f64>,
    reaches_goal: bool,
    planned_at: Nanos,
}

impl Trajectory {
    pub(crate) fn new(
        spline: UniformBspline,
        start: Nanos,
        start_yaw: f64,
        meta: Meta,
        yaw: &YawSettings,
    ) -> Self {
        let yaw = YawProfile::plan(&spline, start_yaw, meta.goal, yaw);
        Trajectory {
            spline,
            start,
            yaw,
            kind: meta.kind,
            goal: meta.goal,
            reaches_goal: meta.reaches_goal,
            planned_at: meta.planned_at,
        }
    }

    /// The setpoint at `t` (before the start: the start state; after the
    /// end: at rest at the end point with the final yaw).
    pub fn sample(&self, t: Nanos) -> Setpoint {
        let t_s = to_secs(t.saturating_sub(self.start));
        let k = self.spline.evaluate(t_s);
        let (yaw, yaw_rate) = self.yaw.sample(t_s);
        Setpoint {
            position: k.position,
            velocity: k.velocity,
            acceleration: k.acceleration,
            yaw_rad: wrap_angle(yaw),
            yaw_rate,
        }
    }

    /// Position, velocity and acceleration at `t`.
    pub fn kinematics(&self, t: Nanos) -> Kinematics {
        self.spline.evaluate(to_secs(t.saturating_sub(self.start)))
    }

    /// The spline (time 0 is [`Trajectory::start`]).
    pub fn spline(&self) -> &UniformBspline {
        &self.spline
    }

    /// Time of the spline's start (may be up to one knot span before the
    /// step that planned it: warm starts shift by whole knots).
    pub fn start(&self) -> Nanos {
        self.start
    }

    /// Time at which it comes to rest at its end point.
    pub fn end(&self) -> Nanos {
        self.start.saturating_add(secs(self.spline.duration_s()))
    }

    /// The end point (the local target).
    pub fn end_position(&self) -> Vector3<f64> {
        self.spline.evaluate(self.spline.duration_s()).position
    }

    /// What it was planned for.
    pub fn kind(&self) -> TrajectoryKind {
        self.kind
    }

    /// The (adjusted) goal of the request it serves.
    pub fn goal(&self) -> Vector3<f64> {
        self.goal
    }

    /// Whether it ends at the goal (else at the horizon's local target).
    pub fn reaches_goal(&self) -> bool {
        self.reaches_goal
    }

    /// When it was planned.
    pub fn planned_at(&self) -> Nanos {
        self.planned_at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_is_in_range() {
        for a in [-10.0, -PI, -3.0, 0.0, 3.0, PI, 7.0, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12, "{a} -> {w}");
            assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }

    #[test]
    fn yaw_turns_towards_motion_within_the_rate_limit() {
        // Straight line along +y at ~2 m/s; start facing east.
        let pts: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new(0.0, 0.3 * i as f64, 2.0))
            .collect();
        let spline = UniformBspline::new(pts, 0.15).expect("valid");
        let settings = YawSettings {
            mode: YawMode::AlongMotion,
            max_rate_rad_s: 0.5,
            min_speed_m_s: 0.3,
        };
        let meta = Meta {
            kind: TrajectoryKind::Track,
            goal: Vector3::zeros(),
            reaches_goal: true,
            planned_at: 0,
        };
        let traj = Trajectory::new(spline, 0, 0.0, meta, &settings);
        let mut prev = traj.sample(0).yaw_rad;
        for k in 1..400 {
            let sp = traj.sample(secs(k as f64 * 0.01));
            assert!(sp.yaw_rate.abs() <= 0.5 + 1e-9);
            assert!(wrap_angle(sp.yaw_rad - prev).abs() <= 0.5 * 0.01 + 1e-9);
            prev = sp.yaw_rad;
        }
        // π/2 at 0.5 rad/s takes ~3.1 s.
        assert!((traj.sample(secs(3.5)).yaw_rad - PI / 2.0).abs() < 1e-6);
    }
}

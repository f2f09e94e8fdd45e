//! Quadrotor dynamics and a PX4-like multicopter position controller.
//!
//! **Dynamics** (world ENU, body FLU): a rigid body whose collective thrust
//! acts along body z; `a = R·(0, 0, T) − g·ẑ − c_d·v`. The attitude (thrust
//! direction) follows the commanded one as a first-order lag
//! (τ = 0.08 s), the thrust magnitude with τ = 0.03 s, yaw with a rate limit
//! (90°/s). The ground z = 0 is a contact: the vehicle rests on it, sliding
//! stops, and it is *landed* while thrust is below weight.
//!
//! **Controller** (PX4's cascade, `mc_pos_control` defaults): position
//! error → velocity setpoint (`MPC_XY_P` 0.95, `MPC_Z_P` 1.0) plus velocity
//! feed-forward, limited to 12 m/s horizontally, 3 m/s up, 1.5 m/s down
//! (or tighter per-target limits); velocity error → acceleration (PI:
//! `MPC_XY_VEL_P_ACC` 1.8, `MPC_XY_VEL_I_ACC` 0.4, `MPC_Z_VEL_P_ACC` 4.0,
//! `MPC_Z_VEL_I_ACC` 2.0) plus acceleration feed-forward; horizontal
//! acceleration limited by the 35° tilt limit; thrust-to-weight at most 2.
//! Per axis, a NaN position falls back to velocity control, a NaN velocity
//! to acceleration only, as PX4's `trajectory_setpoint` does.
//!
//! The controller runs on the *estimated* state (what PX4's EKF believes,
//! see [`crate::vio`]), the dynamics on the true one.

use fly0_edge::geometry::Componentwise;
use fly0_edge::geometry::Pose;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use fly0_edge::px4::frames::wrap_pi;

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.806_65;

/// What the controller should track. NaN components are "not set".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionTarget {
    /// Position (m, ENU), NaN per axis when not controlled.
    pub position: Vector3<f64>,
    /// Velocity feed-forward or setpoint (m/s), NaN per axis when unset.
    pub velocity: Vector3<f64>,
    /// Acceleration feed-forward (m/s²), NaN per axis when unset.
    pub acceleration: Vector3<f64>,
    /// Heading (rad, ENU), `None` to keep the current one.
    pub yaw_rad: Option<f64>,
    /// Yaw rate (rad/s), used when `yaw_rad` is `None`.
    pub yaw_rate_rad_s: Option<f64>,
    /// Extra limit on horizontal speed (m/s).
    pub max_speed_xy_m_s: f64,
    /// Extra limit on climb rate (m/s).
    pub max_speed_up_m_s: f64,
    /// Extra limit on descent rate (m/s).
    pub max_speed_down_m_s: f64,
}

impl PositionTarget {
    /// Hold at a position and heading with the vehicle's own limits.
    pub fn hold(position: Vector3<f64>, yaw_rad: f64) -> Self {
        PositionTarget {
            position,
            velocity: Vector3::repeat(f64::NAN),
            acceleration: Vector3::repeat(f64::NAN),
            yaw_rad: Some(yaw_rad),
            yaw_rate_rad_s: None,
            max_speed_xy_m_s: f64::INFINITY,
            max_speed_up_m_s: f64::INFINITY,
            max_speed_down_m_s: f64::INFINITY,
        }
    }
}

/// The autopilot's demand on the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Demand {
    /// Motors off (disarmed).
    Idle,
    /// Armed, tracking a target.
    Track(PositionTarget),
}

/// Vehicle and controller parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleConfig {
    /// Body radius used for collisions (m).
    pub body_radius_m: f64,
    /// Attitude time constant (s).
    pub attitude_tau_s: f64,
    /// Thrust time constant (s).
    pub thrust_tau_s: f64,
    /// Yaw rate limit (rad/s).
    pub max_yaw_rate_rad_s: f64,
    /// Yaw P gain (1/s).
    pub yaw_p: f64,
    /// Linear drag (1/s).
    pub drag_per_s: f64,
    /// Thrust-to-weight ratio.
    pub thrust_to_weight: f64,
    /// Tilt limit (rad).
    pub max_tilt_rad: f64,
    /// Position gains (1/s): horizontal, vertical.
    pub pos_p: [f64; 2],
    /// Velocity P gains (1/s): horizontal, vertical.
    pub vel_p: [f64; 2],
    /// Velocity I gains (1/s²): horizontal, vertical.
    pub vel_i: [f64; 2],
    /// Speed limits (m/s): horizontal, up, down.
    pub max_speed: [f64; 3],
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            body_radius_m: 0.25,
            attitude_tau_s: 0.08,
            thrust_tau_s: 0.03,
            max_yaw_rate_rad_s: 90f64.to_radians(),
            yaw_p: 2.8,
            drag_per_s: 0.1,
            thrust_to_weight: 2.0,
            max_tilt_rad: 35f64.to_radians(),
            pos_p: [0.95, 1.0],
            vel_p: [1.8, 4.0],
            vel_i: [0.4, 2.0],
            max_speed: [12.0, 3.0, 1.5],
        }
    }
}

/// The true vehicle state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Position (m, ENU).
    pub position: Vector3<f64>,
    /// Velocity (m/s, ENU).
    pub velocity: Vector3<f64>,
    /// `world_from_body` rotation.
    pub attitude: UnitQuaternion<f64>,
    /// Body angular rate (rad/s, FLU), from the attitude change.
    pub angular_rate: Vector3<f64>,
    /// Collective specific thrust (m/s²).
    pub thrust: f64,
    /// Resting on the ground.
    pub landed: bool,
}

impl VehicleState {
    /// At rest on the ground at `position` facing `yaw_rad`.
    pub fn at_rest(position: Vector3<f64>, yaw_rad: f64) -> Self {
        VehicleState {
            position: Vector3::new(position.x, position.y, position.z.max(0.0)),
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            angular_rate: Vector3::zeros(),
            thrust: 0.0,
            landed: position.z <= 0.0,
        }
    }

    /// The body pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.position, self.attitude).unwrap_or(Pose::IDENTITY)
    }

    /// Heading (rad, ENU).
    pub fn yaw_rad(&self) -> f64 {
        let f = self.attitude * Vector3::x();
        f.y.atan2(f.x)
    }
}

/// Quadrotor with its position controller.
#[derive(Debug, Clone)]
pub struct Vehicle {
    config: VehicleConfig,
    state: VehicleState,
    vel_integral: Vector3<f64>,
    yaw_command: f64,
}

fn finite_or(v: f64, fallback: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        fallback
    }
}

impl Vehicle {
    /// A vehicle in `state`.
    pub fn new(config: VehicleConfig, state: VehicleState) -> Self {
        let yaw = state.yaw_rad();
        Vehicle {
            config,
            state,
            vel_integral: Vector3::zeros(),
            yaw_command: yaw,
        }
    }

    /// The true state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The parameters.
    pub fn config(&self) -> &VehicleConfig {
        &self.config
    }

    /// The acceleration the controller asks for, from the estimated
    /// position and velocity.
    fn control(
        &mut self,
        dt: f64,
        target: &PositionTarget,
        est_p: Vector3<f64>,
        est_v: Vector3<f64>,
    ) -> Vector3<f64> {
        let c = self.config;
        let mut vel_sp = Vector3::repeat(f64::NAN);
        let p = target.position.to_array();
        let v_ff = target.velocity.to_array();
        let ep = est_p.to_array();
        for i in 0..3 {
            let gain = if i < 2 { c.pos_p[0] } else { c.pos_p[1] };
            let value = if p[i].is_finite() {
                gain * (p[i] - ep[i]) + finite_or(v_ff[i], 0.0)
            } else {
                v_ff[i]
            };
            match i {
                0 => vel_sp.x = value,
                1 => vel_sp.y = value,
                _ => vel_sp.z = value,
            }
        }
        // Speed limits (PX4 limits the horizontal norm and z separately).
        let max_xy = c.max_speed[0].min(target.max_speed_xy_m_s);
        if vel_sp.x.is_finite() && vel_sp.y.is_finite() {
            let h = vel_sp.xy();
            let n = h.norm();
            if n > max_xy {
                let s = max_xy / n;
                vel_sp.x *= s;
                vel_sp.y *= s;
            }
        }
        if vel_sp.z.is_finite() {
            let up = c.max_speed[1].min(target.max_speed_up_m_s);
            let down = c.max_speed[2].min(target.max_speed_down_m_s);
            vel_sp.z = vel_sp.z.clamp(-down, up);
        }
        let a_ff = target.acceleration.to_array();
        let vs = vel_sp.to_array();
        let ev = est_v.to_array();
        let mut integral = self.vel_integral.to_array();
        let mut acc = [0.0; 3];
        for i in 0..3 {
            let (kp, ki) = if i < 2 {
                (c.vel_p[0], c.vel_i[0])
            } else {
                (c.vel_p[1], c.vel_i[1])
            };
            let ff = finite_or(a_ff[i], 0.0);
            if vs[i].is_finite() {
                let err = vs[i] - ev[i];
                integral[i] = (integral[i] + ki * err * dt).clamp(-3.0, 3.0);
                acc[i] = kp * err + integral[i] + ff;
            } else {
                integral[i] = 0.0;
                acc[i] = ff;
            }
        }
        self.vel_integral = Vector3::from(integral);
        let mut acc = Vector3::from(acc);
        // Tilt limit: horizontal acceleration at most g·tan(tilt) (at hover
        // thrust), and the total thrust within the motors' range.
        let max_h = GRAVITY * c.max_tilt_rad.tan();
        let h = acc.xy();
        if h.norm() > max_h {
            let s = max_h / h.norm();
            acc.x *= s;
            acc.y *= s;
        }
        acc.z = acc
            .z
            .clamp(-0.9 * GRAVITY, (c.thrust_to_weight - 1.0) * GRAVITY);
        acc
    }

    /// Advances the vehicle by `dt_s` under `demand`; `estimate` is what
    /// the autopilot believes (position, velocity, yaw), in the estimator's
    /// world frame.
    pub fn step(
        &mut self,
        dt_s: f64,
        demand: &Demand,
        estimate: (Vector3<f64>, Vector3<f64>, f64),
    ) {
        let c = self.config;
        let dt = dt_s.clamp(0.0, 0.1);
        if dt == 0.0 {
            return;
        }
        let (est_p, est_v, est_yaw) = estimate;
        // Commanded thrust vector and yaw.
        let (thrust_dir_cmd, thrust_cmd) = match demand {
            Demand::Idle => {
                self.vel_integral = Vector3::zeros();
                (Vector3::z(), 0.0)
            }
            Demand::Track(target) => {
                let acc = self.control(dt, target, est_p, est_v);
                // The estimator's frame is turned by its yaw drift relative
                // to the world; the thrust acts in the true world, so undo
                // the turn (small) by using the heading difference.
                let yaw_offset = wrap_pi(est_yaw - self.state.yaw_rad());
                let acc_world = crate::geometry::rotate_z(acc, -yaw_offset);
                let f = acc_world + Vector3::z() * GRAVITY;
                let yaw_goal = match (target.yaw_rad, target.yaw_rate_rad_s) {
                    (Some(y), _) if y.is_finite() => y - yaw_offset,
                    (_, Some(rate)) if rate.is_finite() => self.yaw_command + rate * dt,
                    _ => self.yaw_command,
                };
                let err = wrap_pi(yaw_goal - self.yaw_command);
                let rate = (c.yaw_p * err).clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s);
                self.yaw_command = wrap_pi(self.yaw_command + rate * dt);
                (f.try_normalize(0.0).unwrap_or(Vector3::z()), f.norm())
            }
        };
        if matches!(demand, Demand::Idle) {
            self.yaw_command = self.state.yaw_rad();
        }
        // First-order attitude and thrust response.
        let s = &mut self.state;
        let body_z = s.attitude * Vector3::z();
        let alpha = (dt / c.attitude_tau_s).min(1.0);
        let new_z = (body_z + (thrust_dir_cmd - body_z) * alpha)
            .try_normalize(0.0)
            .unwrap_or(Vector3::z());
        let beta = (dt / c.thrust_tau_s).min(1.0);
        s.thrust += (thrust_cmd.min(c.thrust_to_weight * GRAVITY) - s.thrust) * beta;
        // Attitude from the body z axis and the yaw command.
        let heading = Vector3::new(self.yaw_command.cos(), self.yaw_command.sin(), 0.0);
        let y_axis = new_z
            .cross(&heading)
            .try_normalize(0.0)
            .unwrap_or(Vector3::y());
        let x_axis = y_axis.cross(&new_z);
        let new_attitude = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_columns(&[x_axis, y_axis, new_z]),
        ));
        let delta = s.attitude.conjugate() * new_attitude;
        // No axis when the attitude did not change: the rate is zero then.
        s.angular_rate = match delta.axis_angle() {
            Some((axis, angle)) if angle.is_finite() => axis.into_inner() * (angle / dt),
            _ => Vector3::zeros(),
        };
        s.attitude = new_attitude;
        // Translation.
        let acc = new_z * s.thrust - Vector3::z() * GRAVITY - s.velocity * c.drag_per_s;
        s.velocity += acc * dt;
        s.position += s.velocity * dt;
        // Ground contact.
        if s.position.z <= 0.0 {
            s.position.z = 0.0;
            if s.velocity.z < 0.0 {
                s.velocity.z = 0.0;
            }
            if s.thrust < GRAVITY {
                s.velocity = Vector3::zeros();
                s.landed = true;
                // Resting on the ground levels the airframe.
                s.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_command);
            }
        } else if s.position.z > 0.05 {
            s.landed = false;
        }
        if s.landed {
            self.vel_integral.x = 0.0;
            self.vel_integral.y = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(v: &Vehicle) -> (Vector3<f64>, Vector3<f64>, f64) {
        let s = v.state();
        (s.position, s.velocity, s.yaw_rad())
    }

    fn fly(v: &mut Vehicle, target: PositionTarget, seconds: f64) {
        let dt = 1.0 / 250.0;
        for _ in 0..(seconds / dt) as usize {
            let est = truth(v);
            v.step(dt, &Demand::Track(target), est);
        }
    }

    #[test]
    fn takes_off_and_holds_a_position() {
        let mut v = Vehicle::new(
            VehicleConfig::default(),
            VehicleState::at_rest(Vector3::zeros(), 0.0),
        );
        assert!(v.state().landed);
        let goal = Vector3::new(5.0, -3.0, 4.0);
        fly(&mut v, PositionTarget::hold(goal, 1.0), 15.0);
        let s = v.state();
        assert!((s.position - goal).norm() < 0.05, "{:?}", s.position);
        assert!(s.velocity.norm() < 0.05);
        assert!(!s.landed);
        assert!((wrap_pi(s.yaw_rad() - 1.0)).abs() < 0.01);
    }

    #[test]
    fn speed_limits_and_lag_are_respected() {
        let mut v = Vehicle::new(
            VehicleConfig::default(),
            VehicleState::at_rest(Vector3::new(0.0, 0.0, 5.0), 0.0),
        );
        v.state.landed = false;
        v.state.thrust = GRAVITY;
        let dt = 1.0 / 250.0;
        let mut max_up: f64 = 0.0;
        let mut max_xy: f64 = 0.0;
        let mut target = PositionTarget::hold(Vector3::new(100.0, 0.0, 30.0), 0.0);
        target.max_speed_xy_m_s = 4.0;
        for i in 0..2500 {
            let est = truth(&v);
            v.step(dt, &Demand::Track(target), est);
            max_up = max_up.max(v.state().velocity.z);
            max_xy = max_xy.max(v.state().velocity.xy().norm());
            if i == 25 {
                // 0.1 s in: still far from the commanded speed (lag).
                assert!(v.state().velocity.x < 1.0);
            }
        }
        assert!(max_up <= 3.0 * 1.1, "{max_up}");
        assert!(max_xy <= 4.0 * 1.1, "{max_xy}");
        assert!(max_xy > 3.5);
    }

    #[test]
    fn velocity_only_target_and_idle_falls() {
        let mut v = Vehicle::new(
            VehicleConfig::default(),
            VehicleState::at_rest(Vector3::new(0.0, 0.0, 3.0), 0.0),
        );
        v.state.thrust = GRAVITY;
        let mut target = PositionTarget::hold(Vector3::repeat(f64::NAN), 0.0);
        target.velocity = Vector3::new(1.0, 0.0, 0.0);
        target.position = Vector3::new(f64::NAN, f64::NAN, 3.0);
        fly(&mut v, target, 8.0);
        assert!((v.state().velocity.x - 1.0).abs() < 0.05);
        assert!((v.state().position.z - 3.0).abs() < 0.1);
        // Motors off: falls and rests on the ground.
        for _ in 0..1000 {
            let est = truth(&v);
            v.step(0.004, &Demand::Idle, est);
        }
        assert!(v.state().landed);
        assert_eq!(v.state().position.z, 0.0);
        assert_eq!(v.state().velocity, Vector3::zeros());
    }
}

//! A MAVLink autopilot that behaves like PX4 for what Fly0 uses. Sans-I/O:
//! [`Autopilot::handle_datagram`] takes received bytes and `now`,
//! [`Autopilot::poll`] takes `now` and the vehicle's estimated state and
//! returns the datagrams to send and the [`Demand`] on the vehicle. The
//! UDP adapter is [`udp`].
//!
//! # Identity and telemetry
//!
//! System 1, component 1 (`MAV_COMP_ID_AUTOPILOT1`), MAVLink 2 (the
//! encoder and decoder of `fly0_edge::px4::wire`). `HEARTBEAT` at 1 Hz
//! (`MAV_TYPE_QUADROTOR`, `MAV_AUTOPILOT_PX4`, `base_mode` with
//! `CUSTOM_MODE_ENABLED` and `SAFETY_ARMED` when armed, PX4 custom mode),
//! `LOCAL_POSITION_NED`, `ATTITUDE_QUATERNION` and `ODOMETRY` (pose
//! `LOCAL_NED`, velocity `BODY_FRD`, estimator VIO) at 50 Hz,
//! `EXTENDED_SYS_STATE` (landed state) at 5 Hz. Telemetry is the
//! *estimated* state (VIO drift included), as PX4 reports its EKF.
//!
//! # Commands (`COMMAND_LONG` and `COMMAND_INT`, answered by `COMMAND_ACK`)
//!
//! | command | accepted when | otherwise |
//! |---|---|---|
//! | `COMPONENT_ARM_DISARM` p1=1 | in POSCTL, HOLD, TAKEOFF, or OFFBOARD with a live stream | `TEMPORARILY_REJECTED` |
//! | `COMPONENT_ARM_DISARM` p1=0 | landed, or p2 = 21196 (force) | `TEMPORARILY_REJECTED` |
//! | `DO_SET_MODE` p1 custom, p2 main, p3 sub | POSCTL, AUTO.LOITER/TAKEOFF/LAND/RTL; OFFBOARD only after ≥ 1 s of setpoints (no gap > 0.5 s) | `TEMPORARILY_REJECTED` (OFFBOARD, TAKEOFF disarmed), `DENIED` (modes needing RC or a mission), `UNSUPPORTED` (unknown) |
//! | `NAV_TAKEOFF` p7 AMSL or NaN (2.5 m) | armed | `DENIED` |
//! | `NAV_LAND`, `NAV_RETURN_TO_LAUNCH` | always | |
//! | `SET_MESSAGE_INTERVAL`, `REQUEST_MESSAGE` | always (`AUTOPILOT_VERSION` is sent on request) | |
//! | anything else | | `UNSUPPORTED` |
//!
//! Non-finite or out-of-range parameters are `DENIED`. Commands addressed to
//! another system or component are ignored and counted.
//!
//! # Setpoints (`SET_POSITION_TARGET_LOCAL_NED`)
//!
//! Frame `MAV_FRAME_LOCAL_NED` only. The type mask is honoured per axis:
//! a position axis that is not ignored is controlled, else its velocity,
//! else acceleration only; yaw, else yaw rate, else the heading is kept.
//! `FORCE_SET`, other frames, non-finite values in used fields and masks
//! that ignore everything are refused and counted; the previous setpoint
//! stays. Setpoints are taken in any mode and flown in OFFBOARD.
//!
//! # Modes and failsafes
//!
//! * TAKEOFF climbs at 1.5 m/s (`MPC_TKO_SPEED`) to the take-off altitude
//!   above home, then HOLD.
//! * LAND descends at 0.7 m/s (`MPC_LAND_SPEED`); 2 s after touchdown it
//!   disarms (`COM_DISARM_LAND`) and switches to HOLD.
//! * RTL climbs to 10 m (`RTL_RETURN_ALT`; PX4's default is 60 m), flies
//!   home at 5 m/s, then lands as LAND. Home is where the vehicle armed.
//! * POSCTL and HOLD hold position (there are no sticks in simulation).
//! * Armed on the ground in POSCTL/HOLD without taking off for 10 s: disarm
//!   (`COM_DISARM_PRFLT`).
//! * OFFBOARD with no setpoint for more than 1 s (`COM_OF_LOSS_T`): HOLD at
//!   the current position (`COM_OBL_RC_ACT` = hold).

pub mod udp;

use fly0_edge::geometry::Componentwise;
use std::f64::consts::FRAC_PI_2;

use fly0_edge::px4::frames::{
    enu_from_ned, enu_yaw_from_ned, frd_from_flu, ned_frd_from_enu_flu, ned_from_enu, quat_to_wxyz,
};
use fly0_edge::px4::wire::{decode, Encoder};
use fly0_edge::px4::{AutoSubMode, FlightMode, PositionSubMode};
use fly0_edge::time::{secs, Nanos};
use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavEstimatorType, MavFrame, MavLandedState, MavMessage, MavModeFlag,
    MavProtocolCapability, MavResult, MavState, MavType, MavVtolState, ATTITUDE_QUATERNION_DATA,
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, ODOMETRY_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::MavHeader;
use nalgebra::{UnitQuaternion, Vector3};

use crate::vehicle::{Demand, PositionTarget};

/// `param2` of a forced disarm.
const FORCE_DISARM_MAGIC: f32 = 21196.0;
/// MAVLink message id of `AUTOPILOT_VERSION`.
const AUTOPILOT_VERSION_ID: f32 = 148.0;

/// Autopilot parameters (PX4 parameter names in the field docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotConfig {
    /// Our system id (`MAV_SYS_ID`).
    pub system_id: u8,
    /// Our component id (autopilot 1).
    pub component_id: u8,
    /// Heartbeat period (s).
    pub heartbeat_period_s: f64,
    /// Position, attitude and odometry rate (Hz).
    pub telemetry_rate_hz: f64,
    /// Landed-state rate (Hz).
    pub extended_state_rate_hz: f64,
    /// Setpoint stream needed before OFFBOARD is accepted (s).
    pub offboard_min_stream_s: f64,
    /// A gap longer than this restarts the stream (s).
    pub offboard_stream_gap_s: f64,
    /// `COM_OF_LOSS_T`: no setpoint for this long in OFFBOARD → HOLD (s).
    pub offboard_loss_timeout_s: f64,
    /// `MIS_TAKEOFF_ALT` (m above home).
    pub takeoff_altitude_m: f64,
    /// `MPC_TKO_SPEED` (m/s).
    pub takeoff_speed_m_s: f64,
    /// `MPC_LAND_SPEED` (m/s).
    pub land_speed_m_s: f64,
    /// `RTL_RETURN_ALT` (m above home).
    pub rtl_altitude_m: f64,
    /// Horizontal speed of the return (m/s).
    pub rtl_speed_m_s: f64,
    /// `COM_DISARM_LAND` (s).
    pub disarm_after_land_s: f64,
    /// `COM_DISARM_PRFLT` (s).
    pub preflight_disarm_s: f64,
    /// Altitude of home above mean sea level (m), for `NAV_TAKEOFF` p7.
    pub home_amsl_m: f64,
}

impl Default for AutopilotConfig {
    fn default() -> Self {
        AutopilotConfig {
            system_id: 1,
            component_id: 1,
            heartbeat_period_s: 1.0,
            telemetry_rate_hz: 50.0,
            extended_state_rate_hz: 5.0,
            offboard_min_stream_s: 1.0,
            offboard_stream_gap_s: 0.5,
            offboard_loss_timeout_s: 1.0,
            takeoff_altitude_m: 2.5,
            takeoff_speed_m_s: 1.5,
            land_speed_m_s: 0.7,
            rtl_altitude_m: 10.0,
            rtl_speed_m_s: 5.0,
            disarm_after_land_s: 2.0,
            preflight_disarm_s: 10.0,
            home_amsl_m: 0.0,
        }
    }
}

/// What the autopilot knows about the vehicle (estimated, world ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleView {
    /// Position (m).
    pub position: Vector3<f64>,
    /// Velocity (m/s).
    pub velocity: Vector3<f64>,
    /// `world_from_body` rotation (FLU).
    pub attitude: UnitQuaternion<f64>,
    /// Body rates (rad/s, FLU).
    pub angular_rate: Vector3<f64>,
    /// On the ground.
    pub landed: bool,
}

impl VehicleView {
    fn yaw(&self) -> f64 {
        let f = self.attitude * Vector3::x();
        f.y.atan2(f.x)
    }
}

/// Phases of RTL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtlPhase {
    /// Climbing to the return altitude.
    Climb,
    /// Flying home.
    Return,
    /// Descending over home.
    Descend,
}

/// The autopilot's own mode (PX4 navigation state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// POSCTL (holds position: no sticks).
    Position,
    /// AUTO.LOITER.
    Hold,
    /// AUTO.TAKEOFF.
    Takeoff,
    /// AUTO.LAND.
    Land,
    /// AUTO.RTL.
    Rtl(RtlPhase),
    /// OFFBOARD.
    Offboard,
}

impl Mode {
    /// The PX4 flight mode reported in the heartbeat.
    pub fn flight_mode(self) -> FlightMode {
        match self {
            Mode::Position => FlightMode::Position(PositionSubMode::Position),
            Mode::Hold => FlightMode::Auto(AutoSubMode::Loiter),
            Mode::Takeoff => FlightMode::Auto(AutoSubMode::Takeoff),
            Mode::Land => FlightMode::Auto(AutoSubMode::Land),
            Mode::Rtl(_) => FlightMode::Auto(AutoSubMode::Rtl),
            Mode::Offboard => FlightMode::Offboard,
        }
    }
}

/// Counts of what was received and what was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AutopilotCounters {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes outside frames, truncated, bad-CRC, unknown or malformed frames.
    pub bad_frames: u64,
    /// Frames addressed to another system or component.
    pub not_for_us: u64,
    /// Messages this autopilot does not handle.
    pub unhandled: u64,
    /// Commands answered.
    pub commands: u64,
    /// Commands answered with anything but `ACCEPTED`.
    pub commands_refused: u64,
    /// Setpoints accepted.
    pub setpoints: u64,
    /// Setpoints refused (frame, mask, non-finite).
    pub setpoints_refused: u64,
    /// Offboard-loss failsafes.
    pub offboard_losses: u64,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    started: Nanos,
    last: Nanos,
    target: PositionTarget,
}

/// The PX4-like autopilot.
#[derive(Debug, Clone)]
pub struct Autopilot {
    config: AutopilotConfig,
    encoder: Encoder,
    boot: Option<Nanos>,
    mode: Mode,
    armed: bool,
    home: Vector3<f64>,
    hold_point: Vector3<f64>,
    hold_yaw: f64,
    takeoff_alt: f64,
    landed_since: Option<Nanos>,
    armed_on_ground_since: Option<Nanos>,
    stream: Option<Stream>,
    next_heartbeat: Nanos,
    next_telemetry: Nanos,
    next_extended: Nanos,
    counters: AutopilotCounters,
    pending: Vec<Vec<u8>>,
}

fn result_of(ok: bool, refusal: MavResult) -> MavResult {
    if ok {
        MavResult::MAV_RESULT_ACCEPTED
    } else {
        refusal
    }
}

impl Autopilot {
    /// A disarmed autopilot in POSCTL with home at `home` (ENU).
    pub fn new(config: AutopilotConfig, home: Vector3<f64>) -> Self {
        Autopilot {
            encoder: Encoder::new(config.system_id, config.component_id),
            config,
            boot: None,
            mode: Mode::Position,
            armed: false,
            home,
            hold_point: home,
            hold_yaw: FRAC_PI_2,
            takeoff_alt: config.takeoff_altitude_m,
            landed_since: None,
            armed_on_ground_since: None,
            stream: None,
            next_heartbeat: 0,
            next_telemetry: 0,
            next_extended: 0,
            counters: AutopilotCounters::default(),
            pending: Vec::new(),
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Whether the motors are armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Counters.
    pub fn counters(&self) -> &AutopilotCounters {
        &self.counters
    }

    /// Home (ENU, estimator frame).
    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    fn boot_ms(&self, now: Nanos) -> u32 {
        let since = now - self.boot.unwrap_or(now);
        (since / 1_000_000).clamp(0, i64::from(u32::MAX)) as u32
    }

    fn send(&mut self, message: &MavMessage) {
        let bytes = self.encoder.encode(message);
        self.pending.push(bytes);
    }

    fn stream_ready(&self, now: Nanos) -> bool {
        self.stream.is_some_and(|s| {
            now - s.last <= secs(self.config.offboard_stream_gap_s)
                && now - s.started >= secs(self.config.offboard_min_stream_s)
        })
    }

    fn enter_hold(&mut self, view: &VehicleView) {
        self.mode = Mode::Hold;
        self.hold_point = view.position;
        self.hold_yaw = view.yaw();
    }

    /// Feeds one received datagram. Replies (acks) are queued for the next
    /// [`Autopilot::poll`].
    pub fn handle_datagram(&mut self, now: Nanos, bytes: &[u8], view: &VehicleView) {
        self.boot.get_or_insert(now);
        let decoded = decode(bytes);
        if decoded.garbage_bytes > 0 {
            self.counters.bad_frames += 1;
        }
        self.counters.bad_frames += decoded.errors.len() as u64;
        for frame in decoded.frames {
            self.counters.frames += 1;
            self.handle_message(now, &frame.header, &frame.message, view);
        }
    }

    fn addressed_to_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.config.system_id)
            && (component == 0 || component == self.config.component_id)
    }

    fn handle_message(
        &mut self,
        now: Nanos,
        header: &MavHeader,
        message: &MavMessage,
        view: &VehicleView,
    ) {
        if header.system_id == self.config.system_id
            && header.component_id == self.config.component_id
        {
            // Our own echo (e.g. a broadcast looped back).
            return;
        }
        match message {
            MavMessage::HEARTBEAT(_) => {}
            MavMessage::COMMAND_LONG(m) => {
                if !self.addressed_to_us(m.target_system, m.target_component) {
                    self.counters.not_for_us += 1;
                    return;
                }
                let params = [
                    m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7,
                ];
                self.command(now, header, m.command, params, view);
            }
            MavMessage::COMMAND_INT(m) => {
                if !self.addressed_to_us(m.target_system, m.target_component) {
                    self.counters.not_for_us += 1;
                    return;
                }
                let params = [
                    m.param1, m.param2, m.param3, m.param4, m.x as f32, m.y as f32, m.z,
                ];
                self.command(now, header, m.command, params, view);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                if !self.addressed_to_us(m.target_system, m.target_component) {
                    self.counters.not_for_us += 1;
                    return;
                }
                match parse_setpoint(m) {
                    Some(target) => {
                        self.counters.setpoints += 1;
                        let gap = secs(self.config.offboard_stream_gap_s);
                        let started = match self.stream {
                            Some(s) if now - s.last <= gap => s.started,
                            _ => now,
                        };
                        self.stream = Some(Stream {
                            started,
                            last: now,
                            target,
                        });
                    }
                    None => self.counters.setpoints_refused += 1,
                }
            }
            _ => self.counters.unhandled += 1,
        }
    }

    fn command(
        &mut self,
        now: Nanos,
        header: &MavHeader,
        command: MavCmd,
        p: [f32; 7],
        view: &VehicleView,
    ) {
        use MavResult::*;
        let result = match command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if p[0] == 1.0 {
                    let allowed = match self.mode {
                        Mode::Position | Mode::Hold | Mode::Takeoff => true,
                        Mode::Offboard => self.stream_ready(now),
                        Mode::Land | Mode::Rtl(_) => false,
                    };
                    if self.armed {
                        MAV_RESULT_ACCEPTED
                    } else if allowed && view.landed {
                        self.armed = true;
                        self.home = view.position;
                        self.armed_on_ground_since = Some(now);
                        if matches!(self.mode, Mode::Position | Mode::Hold) {
                            self.hold_point = view.position;
                            self.hold_yaw = view.yaw();
                        }
                        MAV_RESULT_ACCEPTED
                    } else {
                        MAV_RESULT_TEMPORARILY_REJECTED
                    }
                } else if p[0] == 0.0 {
                    let ok = !self.armed || view.landed || p[1] == FORCE_DISARM_MAGIC;
                    if ok {
                        self.armed = false;
                    }
                    result_of(ok, MAV_RESULT_TEMPORARILY_REJECTED)
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => self.set_mode(now, p, view),
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if !self.armed {
                    MAV_RESULT_DENIED
                } else {
                    let alt = if p[6].is_nan() {
                        Some(self.config.takeoff_altitude_m)
                    } else if p[6].is_finite() {
                        let rel = f64::from(p[6]) - self.config.home_amsl_m;
                        (rel > 0.5).then_some(rel)
                    } else {
                        None
                    };
                    match alt {
                        Some(a) => {
                            self.start_takeoff(a, view);
                            MAV_RESULT_ACCEPTED
                        }
                        None => MAV_RESULT_DENIED,
                    }
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.mode = Mode::Land;
                self.hold_point = view.position;
                self.hold_yaw = view.yaw();
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.start_rtl(view);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => MAV_RESULT_ACCEPTED,
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                if p[0] == AUTOPILOT_VERSION_ID {
                    self.send_version();
                }
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        self.counters.commands += 1;
        if result != MAV_RESULT_ACCEPTED {
            self.counters.commands_refused += 1;
        }
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: header.system_id,
            target_component: header.component_id,
        });
        self.send(&ack);
    }

    fn set_mode(&mut self, now: Nanos, p: [f32; 7], view: &VehicleView) -> MavResult {
        use MavResult::*;
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits();
        if !p[0].is_finite() || !p[1].is_finite() || !p[2].is_finite() {
            return MAV_RESULT_DENIED;
        }
        if (p[0] as u32) & u32::from(custom) == 0 {
            return MAV_RESULT_UNSUPPORTED;
        }
        let mode = FlightMode::from_main_sub(p[1] as u8, p[2] as u8);
        match mode {
            FlightMode::Offboard => {
                if self.stream_ready(now) {
                    self.mode = Mode::Offboard;
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_TEMPORARILY_REJECTED
                }
            }
            FlightMode::Position(PositionSubMode::Position) => {
                self.mode = Mode::Position;
                self.hold_point = view.position;
                self.hold_yaw = view.yaw();
                MAV_RESULT_ACCEPTED
            }
            FlightMode::Auto(AutoSubMode::Loiter) => {
                self.enter_hold(view);
                MAV_RESULT_ACCEPTED
            }
            FlightMode::Auto(AutoSubMode::Takeoff) => {
                if self.armed {
                    self.start_takeoff(self.config.takeoff_altitude_m, view);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_TEMPORARILY_REJECTED
                }
            }
            FlightMode::Auto(AutoSubMode::Land) => {
                self.mode = Mode::Land;
                self.hold_point = view.position;
                MAV_RESULT_ACCEPTED
            }
            FlightMode::Auto(AutoSubMode::Rtl) => {
                self.start_rtl(view);
                MAV_RESULT_ACCEPTED
            }
            FlightMode::Unknown { .. }
            | FlightMode::Auto(AutoSubMode::Unknown(_))
            | FlightMode::Position(PositionSubMode::Unknown(_)) => MAV_RESULT_UNSUPPORTED,
            _ => MAV_RESULT_DENIED,
        }
    }

    fn start_takeoff(&mut self, altitude_m: f64, view: &VehicleView) {
        self.mode = Mode::Takeoff;
        self.takeoff_alt = self.home.z + altitude_m;
        self.hold_point = Vector3::new(view.position.x, view.position.y, self.takeoff_alt);
        self.hold_yaw = view.yaw();
    }

    fn start_rtl(&mut self, view: &VehicleView) {
        self.mode = Mode::Rtl(RtlPhase::Climb);
        self.hold_point = view.position;
        self.hold_yaw = view.yaw();
    }

    fn send_version(&mut self) {
        let msg = MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            // 1.15.0 release, PX4's version encoding (major.minor.patch.type).
            flight_sw_version: 0x010F_00FF,
            uid: 0x00F1_7051_0000_0001,
            ..Default::default()
        });
        self.send(&msg);
    }

    /// Runs the mode logic and failsafes at `now`, queues telemetry that is
    /// due, and returns the datagrams to send and the demand on the vehicle.
    pub fn poll(&mut self, now: Nanos, view: &VehicleView) -> (Vec<Vec<u8>>, Demand) {
        self.boot.get_or_insert(now);
        let demand = self.update(now, view);
        self.telemetry(now, view);
        (std::mem::take(&mut self.pending), demand)
    }

    fn update(&mut self, now: Nanos, view: &VehicleView) -> Demand {
        let c = self.config;
        // Offboard loss.
        if self.mode == Mode::Offboard {
            let fresh = self
                .stream
                .is_some_and(|s| now - s.last <= secs(c.offboard_loss_timeout_s));
            if !fresh {
                self.counters.offboard_losses += 1;
                self.enter_hold(view);
            }
        }
        // Landed bookkeeping.
        if view.landed {
            self.landed_since.get_or_insert(now);
        } else {
            self.landed_since = None;
            self.armed_on_ground_since = None;
        }
        let landed_for = self.landed_since.map_or(0, |t| now - t);
        if self.armed {
            match self.mode {
                Mode::Land | Mode::Rtl(RtlPhase::Descend)
                    if view.landed && landed_for >= secs(c.disarm_after_land_s) =>
                {
                    self.armed = false;
                    self.enter_hold(view);
                }
                Mode::Position | Mode::Hold if view.landed => {
                    let since = *self.armed_on_ground_since.get_or_insert(now);
                    if now - since >= secs(c.preflight_disarm_s) {
                        self.armed = false;
                    }
                }
                _ => {}
            }
        }
        if !self.armed {
            return Demand::Idle;
        }
        let here = view.position;
        match self.mode {
            Mode::Position | Mode::Hold => {
                if view.landed && self.hold_point.z <= here.z + 0.3 {
                    Demand::Idle
                } else {
                    Demand::Track(PositionTarget::hold(self.hold_point, self.hold_yaw))
                }
            }
            Mode::Takeoff => {
                if here.z >= self.takeoff_alt - 0.2 {
                    self.mode = Mode::Hold;
                    self.hold_point.z = self.takeoff_alt;
                }
                let mut t = PositionTarget::hold(self.hold_point, self.hold_yaw);
                t.max_speed_up_m_s = c.takeoff_speed_m_s;
                Demand::Track(t)
            }
            Mode::Land => Demand::Track(self.descend_target(self.hold_point)),
            Mode::Rtl(phase) => {
                let alt = (self.home.z + c.rtl_altitude_m).max(self.hold_point.z);
                match phase {
                    RtlPhase::Climb => {
                        if view.landed && landed_for > 0 {
                            // RTL on the ground: nothing to do.
                            return Demand::Idle;
                        }
                        if here.z >= alt - 0.3 {
                            self.mode = Mode::Rtl(RtlPhase::Return);
                        }
                        Demand::Track(PositionTarget::hold(
                            Vector3::new(self.hold_point.x, self.hold_point.y, alt),
                            self.hold_yaw,
                        ))
                    }
                    RtlPhase::Return => {
                        let goal = Vector3::new(self.home.x, self.home.y, alt);
                        if (goal - here).xy().norm() < 0.5 {
                            self.mode = Mode::Rtl(RtlPhase::Descend);
                        }
                        let mut t = PositionTarget::hold(goal, self.hold_yaw);
                        t.max_speed_xy_m_s = c.rtl_speed_m_s;
                        Demand::Track(t)
                    }
                    RtlPhase::Descend => Demand::Track(self.descend_target(self.home)),
                }
            }
            Mode::Offboard => match self.stream {
                Some(s) => Demand::Track(s.target),
                None => Demand::Track(PositionTarget::hold(self.hold_point, self.hold_yaw)),
            },
        }
    }

    fn descend_target(&self, over: Vector3<f64>) -> PositionTarget {
        let mut t = PositionTarget::hold(Vector3::new(over.x, over.y, f64::NAN), self.hold_yaw);
        t.velocity = Vector3::new(f64::NAN, f64::NAN, -self.config.land_speed_m_s);
        t
    }

    fn telemetry(&mut self, now: Nanos, view: &VehicleView) {
        let c = self.config;
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + secs(c.heartbeat_period_s);
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode.flight_mode().to_custom_mode(),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: base,
                system_status: if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            });
            self.send(&hb);
        }
        if now >= self.next_extended {
            self.next_extended = now + secs(1.0 / c.extended_state_rate_hz);
            let landed_state = match (view.landed, self.armed, self.mode) {
                (true, _, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                (false, _, Mode::Takeoff) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                (false, _, Mode::Land | Mode::Rtl(RtlPhase::Descend)) => {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                }
                _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            };
            let msg = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state,
            });
            self.send(&msg);
        }
        if now >= self.next_telemetry {
            // Drift-free schedule at the nominal rate.
            let period = secs(1.0 / c.telemetry_rate_hz);
            self.next_telemetry = if self.next_telemetry == 0 || now - self.next_telemetry > period
            {
                now + period
            } else {
                self.next_telemetry + period
            };
            let boot_ms = self.boot_ms(now);
            let p = ned_from_enu(view.position);
            let v = ned_from_enu(view.velocity);
            let q = quat_to_wxyz(ned_frd_from_enu_flu(view.attitude));
            let rates = frd_from_flu(view.angular_rate);
            self.send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: boot_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
            }));
            self.send(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: boot_ms,
                q1: q[0],
                q2: q[1],
                q3: q[2],
                q4: q[3],
                rollspeed: rates.x as f32,
                pitchspeed: rates.y as f32,
                yawspeed: rates.z as f32,
                repr_offset_q: [0.0; 4],
            }));
            let v_body = frd_from_flu(view.attitude.conjugate() * view.velocity);
            let mut unknown = [0.0f32; 21];
            unknown[0] = f32::NAN;
            let since = now - self.boot.unwrap_or(now);
            self.send(&MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: u64::try_from(since / 1000).unwrap_or(0),
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                q,
                vx: v_body.x as f32,
                vy: v_body.y as f32,
                vz: v_body.z as f32,
                rollspeed: rates.x as f32,
                pitchspeed: rates.y as f32,
                yawspeed: rates.z as f32,
                pose_covariance: unknown,
                velocity_covariance: unknown,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
                quality: 100,
            }));
        }
    }
}

/// The ENU target of a setpoint, or `None` when PX4 would refuse it.
pub fn parse_setpoint(m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Option<PositionTarget> {
    if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return None;
    }
    let mask = m.type_mask.bits();
    let ignored = |bit: u16| mask & (1 << bit) != 0;
    if ignored(9) {
        // FORCE_SET: forces are not supported (PX4 neither).
        return None;
    }
    let pick = |bit: u16, v: f32| -> Result<f64, ()> {
        if ignored(bit) {
            Ok(f64::NAN)
        } else if v.is_finite() {
            Ok(f64::from(v))
        } else {
            Err(())
        }
    };
    let read = || -> Result<_, ()> {
        let pos = Vector3::new(pick(0, m.x)?, pick(1, m.y)?, pick(2, m.z)?);
        let vel = Vector3::new(pick(3, m.vx)?, pick(4, m.vy)?, pick(5, m.vz)?);
        let acc = Vector3::new(pick(6, m.afx)?, pick(7, m.afy)?, pick(8, m.afz)?);
        let yaw = pick(10, m.yaw)?;
        let yaw_rate = pick(11, m.yaw_rate)?;
        Ok((pos, vel, acc, yaw, yaw_rate))
    };
    let (pos, vel, acc, yaw, yaw_rate) = read().ok()?;
    if [pos, vel, acc]
        .iter()
        .all(|v| v.to_array().iter().all(|c| c.is_nan()))
    {
        // Nothing to track.
        return None;
    }
    // NED → ENU keeps NaN components NaN (they are swapped, not mixed).
    let mut target = PositionTarget::hold(enu_from_ned(pos), 0.0);
    target.velocity = enu_from_ned(vel);
    target.acceleration = enu_from_ned(acc);
    target.yaw_rad = yaw.is_finite().then(|| enu_yaw_from_ned(yaw));
    target.yaw_rate_rad_s = yaw_rate.is_finite().then_some(-yaw_rate);
    Some(target)
}

#[cfg(test)]
mod tests;

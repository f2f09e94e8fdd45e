//! PX4 offboard link over MAVLink 2: setpoints out, commands with
//! acknowledgement, vehicle state in. The one place where PX4's NED/FRD
//! frames and MAVLink bytes exist; everything this module hands out is in
//! Fly0's frames (world ENU, body FLU).
//!
//! Layers, innermost first:
//!
//! * [`frames`]: ENU/FLU ↔ NED/FRD (vectors, yaw, attitude).
//! * [`mode`]: PX4 custom-mode decoding (main and sub modes).
//! * [`wire`]: MAVLink 2 encoding and a datagram decoder that types every
//!   byte it cannot use.
//! * [`setpoint`], [`command`], [`state`]: the messages we send and receive,
//!   converted at the boundary.
//! * [`session`]: [`OffboardSession`], the sans-I/O protocol state machine
//!   (heartbeat, 50 Hz stream, OFFBOARD gate, command retries, sequences,
//!   link-loss timer). Time is an input.
//! * [`link`]: [`Px4Link`], the only I/O: a `UdpSocket` pump thread.
//!
//! See the crate README (`edge/README.md`, *PX4 offboard link*) for
//! connection strings, ids, the type mask, the command sequence, state
//! decoding and the link-loss rule.

pub mod address;
pub mod command;
pub mod config;
pub mod frames;
pub mod link;
pub mod mode;
pub mod session;
pub mod setpoint;
pub mod state;
pub mod wire;

#[cfg(test)]
mod session_tests;

pub use address::{AddressError, ConnectionAddress};
pub use command::{AbortReason, Command, CommandOutcome, Denial};
pub use config::{Px4Config, Px4ConfigError};
pub use link::{monotonic_now, IoCounters, LinkError, Px4Link};
pub use mode::{AutoSubMode, FlightMode, PositionSubMode};
pub use session::{
    CommandTicket, Event, LinkCounters, LinkStatus, OffboardSession, Sequence, SequenceError,
    SequenceFailure, StartOrder,
};
pub use setpoint::{Setpoint, SetpointError, SetpointField, SETPOINT_TYPE_MASK};
pub use state::{TelemetryRejection, VehicleState};

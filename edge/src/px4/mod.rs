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
//! * [`transport`] (feature `service`): the only I/O, a UDP socket or a
//!   serial line split into a reader and a writer.
//! * [`link`] (feature `service`): [`Px4Link`], the session alone pumped
//!   over a transport by a thread with the wall clock (tools and tests; the
//!   flight loop owns its own session).
//!
//! See the crate README (`edge/README.md`, *PX4 offboard link*) for
//! connection strings, ids, the type mask, the command sequence, state
//! decoding and the link-loss rule.

pub mod address;
pub mod command;
pub mod config;
pub mod frames;
#[cfg(feature = "service")]
pub mod link;
pub mod mode;
pub mod session;
pub mod setpoint;
pub mod state;
#[cfg(feature = "service")]
pub mod transport;
pub mod wire;

#[cfg(test)]
mod session_tests;

pub use address::{AddressError, ConnectionAddress};
pub use command::{AbortReason, Command, CommandOutcome, Denial};
pub use config::Px4Config;
#[cfg(feature = "service")]
pub use link::{IoCounters, Px4Link};
pub use mode::{AutoSubMode, FlightMode, PositionSubMode};
pub use session::{
    CommandTicket, Event, LinkCounters, LinkStatus, OffboardSession, Sequence, SequenceError,
    SequenceFailure, StartOrder,
};
pub use setpoint::{Setpoint, SetpointError, SetpointField, SETPOINT_TYPE_MASK};
pub use state::{TelemetryRejection, VehicleState};
#[cfg(feature = "service")]
pub use transport::{LinkError, Received, Transport, TransportReader, TransportWriter};

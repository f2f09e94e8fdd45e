//! `fly0-edge`: the drone side of Fly0.
//!
//! The core of this crate is sans-I/O: plain structs and functions that take
//! their inputs (grounding, depth frame, intrinsics, extrinsics, pose at capture
//! time, map, `now`) and return decisions. Nothing in the core reads a clock,
//! opens a socket or touches a file; adapters (zenoh, MAVLink, recorder) live
//! beside it and are the only place where the outside world is touched.
//!
//! Frames follow `DESIGN.md`: world ENU (origin at take-off, ground at z = 0),
//! body FLU, camera optical (x right, y down, z forward). Time is `i64`
//! nanoseconds supplied by the caller.

// Shared vocabulary.
pub mod config;
pub mod geometry;
pub mod time;

// The semantic-to-geometric interface (sans-I/O core).
pub mod anchor;
pub mod camera;
pub mod clause;
pub mod goal;
pub mod interface;
pub mod lift;
pub mod mission;
pub mod occupancy;
pub mod planner;
pub mod projection;
pub mod schedule;

// The pilot that strings the core together for one mission, and the
// flight loop around it (PX4 session, sensor intake, missions, status,
// records), both sans-I/O.
pub mod flight_loop;
pub mod pilot;
// Record → replay of the core's anchor decisions (sans-I/O).
pub mod replay;

// Adapters. The PX4 protocol and the recorder's encoding are sans-I/O; the
// PX4 transport (sockets, serial) is behind the `service` feature.
pub mod px4;
pub mod recorder;
// JPEG decoding of untrusted bytes.
pub mod jpeg;
// ROS 2 sensor messages in and the drone's intent out (sans-I/O).
pub mod ros2;

// Fixtures of this crate's types for tests (not part of the shipped API).
#[cfg(any(test, feature = "test-support"))]
pub mod test_support;

// The `fly0-edge` service (feature `service`, on by default): the flight
// loop over zenoh, UDP or serial, the clock and signals.
#[cfg(feature = "service")]
pub mod service;
// The one wall clock (monotonic), for the service and the PX4 link tool.
#[cfg(feature = "service")]
pub mod clock;

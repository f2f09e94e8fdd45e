//! `fly0-sim`: the simulated world Fly0 flies in, so that the edge cannot
//! tell it from the real thing.
//!
//! * [`scene`]: the scene model (17 classes), the TOML/JSON file format and
//!   the seeded procedural generator (campus, park, street);
//! * [`geometry`], [`trace`]: solid primitives and the sensors' ray caster;
//! * [`collision`]: the same scene in `parry3d` (reference ray casts, the
//!   vehicle's collision and clearance);
//! * [`camera`]: the RGB-D camera (896×896 colour, z-depth, instance ids,
//!   PNG export);
//! * [`lidar`]: the Livox-Mid-360-like LiDAR;
//! * [`vio`]: the drifting pose estimate;
//! * [`vehicle`]: quadrotor dynamics and the PX4-like position controller;
//! * [`autopilot`]: the PX4-like MAVLink autopilot (sans-I/O) and its UDP
//!   transport;
//! * [`world`]: everything advanced together in lock-step virtual time;
//! * [`realtime`]: the same world paced by the wall clock;
//! * [`publish`]: its sensors on zenoh for the `fly0-edge` service;
//! * [`plot`]: the top-down picture of a flight.
//!
//! Frames and units follow `DESIGN.md`: world ENU, body FLU, camera optical;
//! NED appears only inside [`autopilot`]. Time is `i64` nanoseconds handed
//! in by the caller; randomness comes from seeds ([`rng`]).

pub mod autopilot;
pub mod camera;
pub mod collision;
pub mod geometry;
pub mod lidar;
pub mod plot;
pub mod publish;
pub mod realtime;
pub mod rng;
pub mod scene;
pub mod trace;
pub mod vehicle;
pub mod vio;
pub mod world;

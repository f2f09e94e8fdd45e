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
//! * [`mllm`]: the simulated OpenAI-compatible grounding model (it sees
//!   only the JPEG and the prompt), its calibrated profiles, HTTP server
//!   with fault switches, and the calibration check;
//! * [`world`]: everything advanced together in lock-step virtual time;
//! * [`realtime`]: the same world paced by the wall clock;
//! * [`flight`]: one flight of the whole system in lock-step (world,
//!   vehicle, the edge's pilot and PX4 session, the cloud's grounding
//!   pipeline calling the simulated model in-process);
//! * [`runner`]: episodes × seeds flown in parallel and scored;
//! * [`demo`]: the demo flight (scene, instruction, picture);
//! * [`live`]: the demo as separate processes in real time, and the
//!   world's ground-truth log;
//! * [`publish`]: its sensors on zenoh for the `fly0-edge` service;
//! * [`network_table`]: the network-degradation table of `run --network` folders;
//! * [`stats`]: Wilson intervals and exact McNemar tests for the tables;
//! * [`publish_ros2`]: the same sensors as ROS 2 messages (`world --ros2`);
//! * [`plot`]: the top-down picture of a flight;
//! * [`episode`]: benchmark episodes (JSONL format, ground truth by the
//!   paper's rule, reachability, the seeded generator);
//! * [`metrics`]: per-episode flight metrics from ground truth and their
//!   aggregation (JSONL, Markdown).
//!
//! Frames and units follow `DESIGN.md`: world ENU, body FLU, camera optical;
//! NED appears only inside [`autopilot`]. Time is `i64` nanoseconds handed
//! in by the caller; randomness comes from seeds ([`rng`]).

pub mod autopilot;
pub mod camera;
pub mod collision;
pub mod demo;
pub mod episode;
pub mod flight;
pub mod geometry;
pub mod lidar;
pub mod live;
pub mod metrics;
pub mod mllm;
pub mod network_table;
pub mod plot;
pub mod publish;
pub mod publish_ros2;
pub mod realtime;
pub mod rng;
pub mod runner;
pub mod scene;
pub mod stats;
pub mod trace;
pub mod vehicle;
pub mod vio;
pub mod world;

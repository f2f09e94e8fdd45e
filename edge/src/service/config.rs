//! The service's configuration: one TOML file (`deploy/edge.example.toml`
//! documents every key), unknown keys refused, then the few command-line
//! flags people change often laid over it.
//!
//! ```toml
//! uav = "uav-1"
//! on_exit = "hover"
//!
//! [zenoh]
//! mode = "peer"
//! connect = ["tcp/127.0.0.1:7447"]
//!
//! [px4]
//! connection = "udpin:0.0.0.0:14540"
//!
//! [core.mission]
//! failsafe = "land"
//! ```

use crate::geometry::Componentwise;
use std::path::{Path, PathBuf};

use fly0_proto::config_error::{at_least, check, positive_finite, Rule};
use fly0_proto::keys::KeyId;
use fly0_proto::ConfigError;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::camera::forward_camera_mount;
use crate::config::CoreConfig;
use crate::flight_loop::LoopConfig;
pub use crate::flight_loop::OnExit;
use crate::geometry::Pose;
use crate::pilot::PilotConfig;
use crate::planner::PlannerConfig;
use crate::px4::Px4Config;
use crate::recorder::RecorderConfig;

/// The `[zenoh]` table: the settings every Fly0 process shares
/// (`fly0_proto::zenoh_settings`), with the edge's defaults (no endpoint:
/// the operator says where the cloud is).
pub use fly0_proto::zenoh_settings::{ZenohMode, ZenohSettings};

/// The edge's own rule over the shared zenoh checks: no router mode. A
/// drone routing for others would carry their traffic over its radio link,
/// and its lease-based link-loss handling assumes it is a leaf.
fn validate_zenoh(zenoh: &ZenohSettings) -> Result<(), ConfigError> {
    check(
        zenoh.mode != ZenohMode::Router,
        "zenoh.mode",
        format!("{:?}", zenoh.mode.as_str()),
        || Rule::OneOf(&["peer", "client"]),
    )?;
    zenoh.validate()
}

/// The pilot's own fields and the sensor mounts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PilotSection {
    /// Time the cloud may spend on one query (ms).
    pub query_budget_ms: u32,
    /// Extra wait for the link both ways (ms).
    pub link_allowance_ms: u32,
    /// The newest frame older than this is not sent (s).
    pub max_capture_age_s: f64,
    /// JPEG quality of the grounding image (1–100).
    pub jpeg_quality: u8,
    /// Camera position in the body frame (FLU, m); the camera looks along
    /// body x (`camera::forward_camera_mount`).
    pub camera_position_m: [f64; 3],
    /// LiDAR position in the body frame (FLU, m), mounted upright.
    pub lidar_position_m: [f64; 3],
}

impl Default for PilotSection {
    fn default() -> Self {
        let p = PilotConfig::default();
        PilotSection {
            query_budget_ms: p.query_budget_ms,
            link_allowance_ms: p.link_allowance_ms,
            max_capture_age_s: p.max_capture_age_s,
            jpeg_quality: p.jpeg_quality,
            camera_position_m: p.body_from_camera.translation().to_array(),
            lidar_position_m: p.body_from_lidar.translation().to_array(),
        }
    }
}

/// The flight recorder.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderSection {
    /// Where to write the MCAP file; none: no recording.
    pub path: Option<PathBuf>,
    /// Chunk close period by stamp (s): what a SIGKILL can lose.
    pub flush_period_s: f64,
    /// Chunk close size (bytes).
    pub chunk_size_bytes: u64,
    /// Period of pose records (s).
    pub pose_period_s: f64,
    /// Period of occupancy-map records (s).
    pub map_period_s: f64,
}

impl Default for RecorderSection {
    fn default() -> Self {
        let r = RecorderConfig::default();
        RecorderSection {
            path: None,
            flush_period_s: r.flush_period_s,
            chunk_size_bytes: r.chunk_size_bytes,
            pose_period_s: LoopConfig::DEFAULT_POSE_PERIOD_S,
            map_period_s: LoopConfig::DEFAULT_MAP_PERIOD_S,
        }
    }
}

impl RecorderSection {
    /// The recorder's own configuration.
    pub fn recorder_config(&self) -> RecorderConfig {
        RecorderConfig {
            flush_period_s: self.flush_period_s,
            chunk_size_bytes: self.chunk_size_bytes,
        }
    }
}

/// Where the sensor streams come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorSource {
    /// Fly0's own encoding on `fly0/uav/{uav}/sensor/{camera,lidar,vio}`.
    #[default]
    Fly0,
    /// ROS 2 topics through `zenoh-bridge-ros2dds` (`[ros2]` names them).
    Ros2Bridge,
    /// ROS 2 topics through `rmw_zenoh` (`[ros2]` names them).
    RmwZenoh,
}

/// The sensor inputs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSection {
    /// Fly0's own streams, or a ROS 2 sensor stack (`[ros2]`).
    pub source: SensorSource,
    /// A camera frame or scan without a pose in its header takes the latest
    /// VIO/PX4 estimate, if it is no older than this (s); otherwise it is
    /// dropped (a pose from seconds ago would misplace every point).
    pub max_estimate_age_s: f64,
    /// Sensor messages waiting for the flight loop beyond this are dropped
    /// and counted, so that a slow loop never piles up camera frames.
    pub max_queued: usize,
}

impl Default for SensorSection {
    fn default() -> Self {
        SensorSection {
            source: SensorSource::Fly0,
            max_estimate_age_s: LoopConfig::DEFAULT_MAX_ESTIMATE_AGE_S,
            max_queued: 32,
        }
    }
}

/// Where the sensor mounts come from on a ROS 2 drone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MountSource {
    /// `/tf_static`: body → camera and body → LiDAR, waited for at start.
    #[default]
    TfStatic,
    /// `pilot.camera_position_m` and `pilot.lidar_position_m`.
    Config,
}

/// The ROS 2 side (`sensors.source = "ros2-bridge" | "rmw-zenoh"`): topic
/// names as ROS knows them, frames, and the outputs for RViz or Foxglove.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Section {
    /// `ROS_DOMAIN_ID` (rmw_zenoh keys start with it).
    pub domain_id: u32,
    /// Colour image: `sensor_msgs/Image`, or `CompressedImage` (JPEG) when
    /// `colour_compressed`.
    pub colour_topic: String,
    /// Whether the colour topic is a JPEG `CompressedImage`.
    pub colour_compressed: bool,
    /// Depth aligned to the colour image (`16UC1` mm or `32FC1` m).
    pub depth_topic: String,
    /// The colour camera's `CameraInfo`.
    pub camera_info_topic: String,
    /// `sensor_msgs/PointCloud2`.
    pub lidar_topic: String,
    /// `nav_msgs/Odometry` (VIO or LIO).
    pub odometry_topic: String,
    /// `tf2_msgs/TFMessage` with the sensor mounts.
    pub tf_static_topic: String,
    /// Where the mounts come from.
    pub mounts: MountSource,
    /// How long the start waits for the mounts on `/tf_static` (s).
    pub tf_wait_s: f64,
    /// Largest colour–depth stamp difference of one frame (s).
    pub max_pair_gap_s: f64,
    /// Largest odometry gap a frame's pose is interpolated across (s).
    pub max_pose_gap_s: f64,
    /// The frame ids the inputs must carry.
    pub frames: crate::ros2::Ros2Frames,
    /// Publish the outputs below.
    pub publish_outputs: bool,
    /// `geometry_msgs/PoseStamped`: the vehicle.
    pub pose_topic: String,
    /// `geometry_msgs/PoseStamped`: the active anchor.
    pub anchor_topic: String,
    /// `geometry_msgs/PoseStamped`: the goal.
    pub goal_topic: String,
    /// `nav_msgs/Path`: the planned trajectory.
    pub path_topic: String,
    /// `visualization_msgs/MarkerArray`: anchor, goal and mode.
    pub markers_topic: String,
}

impl Default for Ros2Section {
    fn default() -> Self {
        let timing = crate::ros2::input::InputTiming::default();
        Ros2Section {
            domain_id: 0,
            colour_topic: "/camera/color/image_raw".into(),
            colour_compressed: false,
            depth_topic: "/camera/aligned_depth_to_color/image_raw".into(),
            camera_info_topic: "/camera/color/camera_info".into(),
            lidar_topic: "/lidar/points".into(),
            odometry_topic: "/odom".into(),
            tf_static_topic: "/tf_static".into(),
            mounts: MountSource::TfStatic,
            tf_wait_s: 10.0,
            max_pair_gap_s: timing.max_pair_gap_s,
            max_pose_gap_s: timing.max_pose_gap_s,
            frames: crate::ros2::Ros2Frames::default(),
            publish_outputs: true,
            pose_topic: "/fly0/pose".into(),
            anchor_topic: "/fly0/anchor".into(),
            goal_topic: "/fly0/goal".into(),
            path_topic: "/fly0/path".into(),
            markers_topic: "/fly0/markers".into(),
        }
    }
}

impl Ros2Section {
    /// The key convention of `source`, or none for Fly0's own streams.
    pub fn convention(&self, source: SensorSource) -> Option<fly0_proto::ros2::keys::Convention> {
        use fly0_proto::ros2::keys::Convention;
        match source {
            SensorSource::Fly0 => None,
            SensorSource::Ros2Bridge => Some(Convention::Ros2Bridge),
            SensorSource::RmwZenoh => Some(Convention::RmwZenoh {
                domain: self.domain_id,
            }),
        }
    }

    /// The ROS 2 topic name of an output.
    pub fn output_topic(&self, topic: crate::ros2::outputs::OutputTopic) -> &str {
        use crate::ros2::outputs::OutputTopic;
        match topic {
            OutputTopic::Pose => &self.pose_topic,
            OutputTopic::Anchor => &self.anchor_topic,
            OutputTopic::Goal => &self.goal_topic,
            OutputTopic::Path => &self.path_topic,
            OutputTopic::Markers => &self.markers_topic,
        }
    }

    /// The zenoh key an output is published on under `convention`.
    pub fn output_key(
        &self,
        topic: crate::ros2::outputs::OutputTopic,
        convention: fly0_proto::ros2::keys::Convention,
    ) -> String {
        convention.publish_key(
            self.output_topic(topic),
            topic.type_name(),
            topic.type_hash(),
        )
    }

    /// The pairing and interpolation windows.
    pub fn timing(&self) -> crate::ros2::input::InputTiming {
        crate::ros2::input::InputTiming {
            max_pair_gap_s: self.max_pair_gap_s,
            max_pose_gap_s: self.max_pose_gap_s,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("ros2.tf_wait_s", self.tf_wait_s),
            ("ros2.max_pair_gap_s", self.max_pair_gap_s),
            ("ros2.max_pose_gap_s", self.max_pose_gap_s),
        ] {
            positive_finite(field, value)?;
        }
        let f = &self.frames;
        for (field, topic) in [
            ("ros2.colour_topic", &self.colour_topic),
            ("ros2.depth_topic", &self.depth_topic),
            ("ros2.camera_info_topic", &self.camera_info_topic),
            ("ros2.lidar_topic", &self.lidar_topic),
            ("ros2.odometry_topic", &self.odometry_topic),
            ("ros2.tf_static_topic", &self.tf_static_topic),
            ("ros2.pose_topic", &self.pose_topic),
            ("ros2.anchor_topic", &self.anchor_topic),
            ("ros2.goal_topic", &self.goal_topic),
            ("ros2.path_topic", &self.path_topic),
            ("ros2.markers_topic", &self.markers_topic),
            ("ros2.frames.world", &f.world),
            ("ros2.frames.body", &f.body),
            ("ros2.frames.camera", &f.camera),
            ("ros2.frames.lidar", &f.lidar),
        ] {
            // A ROS name: non-empty, and a zenoh key chunk (no wildcards).
            let valid = !topic.trim_start_matches('/').is_empty()
                && !topic.contains(['*', '$', '?', '#', ' '])
                && !topic.contains("//");
            check(valid, field, format!("{topic:?}"), || {
                Rule::Other(
                    "a ROS 2 name: non-empty, no wildcards, spaces or empty segments".into(),
                )
            })?;
        }
        Ok(())
    }
}

/// The service's timing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopSection {
    /// Status publication rate (Hz), at most the 50 Hz loop rate.
    pub status_rate_hz: f64,
    /// How long the exit action may wait for PX4's acknowledgement (s).
    pub exit_timeout_s: f64,
}

impl Default for LoopSection {
    fn default() -> Self {
        LoopSection {
            status_rate_hz: LoopConfig::DEFAULT_STATUS_RATE_HZ,
            exit_timeout_s: LoopConfig::DEFAULT_EXIT_TIMEOUT_S,
        }
    }
}

/// The cloud side of the link.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloudSection {
    /// The replicas whose groundings this edge accepts (replica ids, as in
    /// their certificates). Empty: any replica that announces itself, and
    /// the plain key while none does. Set it wherever the router enforces
    /// access control, so that only these names are asked.
    pub replicas: Vec<KeyId>,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceConfig {
    /// The UAV id used in every key (`fly0/uav/{uav}/…`).
    pub uav: Option<String>,
    /// What to do with the vehicle on SIGINT/SIGTERM.
    pub on_exit: OnExit,
    /// The zenoh session.
    pub zenoh: ZenohSettings,
    /// Which cloud replicas to trust.
    pub cloud: CloudSection,
    /// The PX4 link.
    pub px4: Px4Config,
    /// Query timing, JPEG quality, sensor mounts.
    pub pilot: PilotSection,
    /// The edge core's constants (paper values by default).
    pub core: CoreConfig,
    /// The local planner.
    pub planner: PlannerConfig,
    /// The flight recorder.
    pub recorder: RecorderSection,
    /// Sensor inputs.
    pub sensors: SensorSection,
    /// The ROS 2 topics, frames and outputs (`sensors.source`).
    pub ros2: Ros2Section,
    /// Loop timing.
    #[serde(rename = "loop")]
    pub timing: LoopSection,
}

/// The command-line flags that override the file (`None`: keep the file's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--uav`.
    pub uav: Option<String>,
    /// `--mavlink`.
    pub mavlink: Option<String>,
    /// `--zenoh-mode`.
    pub zenoh_mode: Option<ZenohMode>,
    /// `--zenoh-connect` (replaces the file's list when given).
    pub zenoh_connect: Vec<String>,
    /// `--zenoh-listen` (replaces the file's list when given).
    pub zenoh_listen: Vec<String>,
    /// `--record`.
    pub record: Option<PathBuf>,
    /// `--on-exit`.
    pub on_exit: Option<OnExit>,
}

/// The default UAV id when neither the file nor the flags name one.
pub const DEFAULT_UAV: &str = "uav-1";

/// A validated configuration, ready to run.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The UAV id.
    pub uav: KeyId,
    /// Everything else, overrides applied.
    pub config: ServiceConfig,
    /// The pilot configuration built from it.
    pub pilot: PilotConfig,
}

impl ServiceConfig {
    /// Parses a TOML document over the defaults.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::parse("config file", e))
    }

    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::read(path, &e))?;
        toml::from_str(&text).map_err(|e| ConfigError::parse(path.display().to_string(), e))
    }

    /// Lays the flags over the file.
    pub fn apply(&mut self, o: &Overrides) {
        if let Some(uav) = &o.uav {
            self.uav = Some(uav.clone());
        }
        if let Some(mavlink) = &o.mavlink {
            self.px4.connection = mavlink.clone();
        }
        if let Some(mode) = o.zenoh_mode {
            self.zenoh.mode = mode;
        }
        if !o.zenoh_connect.is_empty() {
            self.zenoh.connect = o.zenoh_connect.clone();
        }
        if !o.zenoh_listen.is_empty() {
            self.zenoh.listen = o.zenoh_listen.clone();
        }
        if let Some(record) = &o.record {
            self.recorder.path = Some(record.clone());
        }
        if let Some(on_exit) = o.on_exit {
            self.on_exit = on_exit;
        }
    }

    /// The pilot configuration the sections describe.
    pub fn pilot_config(&self) -> Result<PilotConfig, ConfigError> {
        let p = &self.pilot;
        let mount = |field, xyz: [f64; 3]| {
            check(
                xyz.iter().all(|v| v.is_finite()),
                field,
                format!("{xyz:?}"),
                || Rule::Finite,
            )
            .map(|()| Vector3::from(xyz))
        };
        let camera = mount("pilot.camera_position_m", p.camera_position_m)?;
        let lidar = mount("pilot.lidar_position_m", p.lidar_position_m)?;
        let invalid_mount = |field: &'static str, xyz: [f64; 3]| {
            move |e: crate::geometry::PoseError| {
                ConfigError::invalid(field, format!("{xyz:?}"), Rule::Other(e.to_string().into()))
            }
        };
        Ok(PilotConfig {
            core: self.core.clone(),
            planner: self.planner.clone(),
            body_from_camera: forward_camera_mount(camera).map_err(invalid_mount(
                "pilot.camera_position_m",
                p.camera_position_m,
            ))?,
            body_from_lidar: Pose::new(lidar, UnitQuaternion::identity())
                .map_err(invalid_mount("pilot.lidar_position_m", p.lidar_position_m))?,
            query_budget_ms: p.query_budget_ms,
            link_allowance_ms: p.link_allowance_ms,
            max_capture_age_s: p.max_capture_age_s,
            jpeg_quality: p.jpeg_quality,
        })
    }

    /// Validates everything (each part with its own rules) and resolves the
    /// UAV id.
    pub fn into_settings(self) -> Result<Settings, ConfigError> {
        let id = self.uav.clone().unwrap_or_else(|| DEFAULT_UAV.to_owned());
        let uav = KeyId::new(id.clone()).map_err(|e| {
            ConfigError::invalid("uav", format!("{id:?}"), Rule::Other(e.to_string().into()))
        })?;
        self.core.validate().map_err(|e| e.within("core"))?;
        self.planner.validate().map_err(|e| e.within("planner"))?;
        self.px4.validate().map_err(|e| e.within("px4"))?;
        validate_zenoh(&self.zenoh)?;
        let pilot = self.pilot_config()?;
        pilot.validate()?;
        for (field, value) in [
            (
                "sensors.max_estimate_age_s",
                self.sensors.max_estimate_age_s,
            ),
            ("loop.status_rate_hz", self.timing.status_rate_hz),
            ("loop.exit_timeout_s", self.timing.exit_timeout_s),
            ("recorder.flush_period_s", self.recorder.flush_period_s),
            ("recorder.pose_period_s", self.recorder.pose_period_s),
            ("recorder.map_period_s", self.recorder.map_period_s),
        ] {
            positive_finite(field, value)?;
        }
        at_least(
            "recorder.chunk_size_bytes",
            self.recorder.chunk_size_bytes,
            1,
        )?;
        at_least("sensors.max_queued", self.sensors.max_queued, 1)?;
        self.ros2.validate()?;
        Ok(Settings {
            uav,
            config: self,
            pilot,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn overrides() -> Overrides {
        Overrides {
            zenoh_connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Overrides::default()
        }
    }

    #[test]
    fn an_empty_file_with_an_endpoint_gives_the_defaults() {
        let mut c = ServiceConfig::from_toml("").unwrap();
        c.apply(&overrides());
        let s = c.into_settings().unwrap();
        assert_eq!(s.uav.as_str(), DEFAULT_UAV);
        assert_eq!(s.pilot, PilotConfig::default());
        assert_eq!(s.config.px4, Px4Config::default());
        assert_eq!(s.config.on_exit, OnExit::Hover);
        assert_eq!(s.config.zenoh.mode, ZenohMode::Peer);
        assert!(!s.config.zenoh.multicast_scouting);
        assert!(s.config.recorder.path.is_none());
    }

    #[test]
    fn file_sections_reach_their_parts() {
        let text = r#"
            uav = "drone-7"
            on_exit = "land"
            [zenoh]
            mode = "client"
            connect = ["tcp/10.0.0.1:7447"]
            [px4]
            connection = "serial:/dev/ttyACM0:921600"
            [pilot]
            query_budget_ms = 1500
            lidar_position_m = [0.0, 0.0, 0.1]
            [core.mission]
            takeoff_altitude_m = 4.0
            [planner]
            max_velocity_m_s = 2.0
            [recorder]
            path = "/tmp/flight.mcap"
            [loop]
            status_rate_hz = 5.0
        "#;
        let s = ServiceConfig::from_toml(text)
            .unwrap()
            .into_settings()
            .unwrap();
        assert_eq!(s.uav.as_str(), "drone-7");
        assert_eq!(s.config.on_exit, OnExit::Land);
        assert_eq!(s.config.zenoh.connect, vec!["tcp/10.0.0.1:7447"]);
        assert_eq!(s.config.px4.connection, "serial:/dev/ttyACM0:921600");
        assert_eq!(s.pilot.query_budget_ms, 1500);
        assert_eq!(
            s.pilot.body_from_lidar.translation(),
            Vector3::new(0.0, 0.0, 0.1)
        );
        assert_eq!(s.pilot.core.mission.takeoff_altitude_m, 4.0);
        assert_eq!(s.pilot.planner.max_velocity_m_s, 2.0);
        assert_eq!(s.config.timing.status_rate_hz, 5.0);
        // Untouched fields keep their defaults.
        assert_eq!(
            s.pilot.link_allowance_ms,
            PilotConfig::default().link_allowance_ms
        );
        assert_eq!(
            s.pilot.body_from_camera,
            PilotConfig::default().body_from_camera
        );
    }

    #[test]
    fn flags_override_the_file() {
        let text = r#"
            uav = "from-file"
            on_exit = "hover"
            [zenoh]
            connect = ["tcp/10.0.0.1:7447"]
            listen = ["tcp/0.0.0.0:7448"]
            [px4]
            connection = "udpin:0.0.0.0:14540"
        "#;
        let mut c = ServiceConfig::from_toml(text).unwrap();
        c.apply(&Overrides {
            uav: Some("from-flag".into()),
            mavlink: Some("udpout:127.0.0.1:14580".into()),
            zenoh_mode: None,
            zenoh_connect: vec!["tcp/127.0.0.1:9000".into()],
            zenoh_listen: Vec::new(),
            record: Some("f.mcap".into()),
            on_exit: Some(OnExit::Land),
        });
        let s = c.into_settings().unwrap();
        assert_eq!(s.uav.as_str(), "from-flag");
        assert_eq!(s.config.px4.connection, "udpout:127.0.0.1:14580");
        assert_eq!(s.config.zenoh.connect, vec!["tcp/127.0.0.1:9000"]);
        // Not given on the command line: the file's list stays.
        assert_eq!(s.config.zenoh.listen, vec!["tcp/0.0.0.0:7448"]);
        assert_eq!(s.config.recorder.path, Some(PathBuf::from("f.mcap")));
        assert_eq!(s.config.on_exit, OnExit::Land);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let err = ServiceConfig::from_toml("[pilot]\nquery_budget = 3\n").unwrap_err();
        assert!(err.to_string().contains("query_budget"), "{err}");
        let err = ServiceConfig::from_toml("[core.lift]\nmin_valid = 0.3\n").unwrap_err();
        assert!(err.to_string().contains("min_valid"), "{err}");
        let err = ServiceConfig::from_toml("on_exit = \"crash\"\n").unwrap_err();
        assert!(err.to_string().contains("crash"), "{err}");

        let settings = |text: &str| {
            let mut c = ServiceConfig::from_toml(text).unwrap();
            c.apply(&overrides());
            c.into_settings()
        };
        // Each refusal names the field by its path in the file.
        let field = |text: &str| {
            let err = settings(text).unwrap_err();
            err.field().map(str::to_owned).ok_or(err)
        };
        let is = |name: &str| Ok(name.to_owned());
        assert_eq!(
            field("[core.lift]\nmin_valid_ratio = 1.5\n"),
            is("core.lift.min_valid_ratio")
        );
        assert_eq!(
            field("[core.occupancy]\nvoxel_size_m = 0.0\n"),
            is("core.occupancy.voxel_size_m")
        );
        assert_eq!(
            field("[core.mission.clause]\nnot_visible_updates = 0\n"),
            is("core.mission.clause.not_visible_updates")
        );
        assert_eq!(
            field("[planner]\nhorizon_m = -1.0\n"),
            is("planner.horizon_m")
        );
        assert_eq!(
            field("[pilot]\njpeg_quality = 0\n"),
            is("pilot.jpeg_quality")
        );
        let err = settings("uav = \"a/b\"\n").unwrap_err();
        assert_eq!(err.field(), Some("uav"));
        assert!(err.to_string().contains("a/b"), "{err}");
        let err = settings("[zenoh]\nmode = \"router\"\n").unwrap_err();
        assert_eq!(err.field(), Some("zenoh.mode"));
        assert_eq!(
            field("[loop]\nstatus_rate_hz = 0.0\n"),
            is("loop.status_rate_hz")
        );
        assert_eq!(
            field("[recorder]\nchunk_size_bytes = 0\n"),
            is("recorder.chunk_size_bytes")
        );
        let err = settings("[px4]\nsetpoint_rate_hz = -1.0\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "px4.setpoint_rate_hz = -1: must be positive and finite"
        );
    }

    /// The deployed example parses, validates, and differs from the
    /// defaults only where it says so (the simulator's endpoint and LiDAR).
    #[test]
    fn the_example_file_is_valid_and_documents_the_defaults() {
        let text = include_str!("../../../deploy/edge.example.toml");
        let s = ServiceConfig::from_toml(text)
            .unwrap()
            .into_settings()
            .unwrap();
        assert_eq!(s.uav.as_str(), DEFAULT_UAV);
        assert_eq!(s.config.zenoh.connect, vec!["tcp/127.0.0.1:7448"]);
        // Reconnection faster than zenoh's default (cloud/tests/zenohd_restart.rs).
        let zenoh = &s.config.zenoh;
        assert_eq!(
            (zenoh.retry_period_init_ms, zenoh.retry_period_max_ms),
            (Some(250), Some(1000))
        );
        assert_eq!(s.config.px4, Px4Config::default());
        let expected = PilotConfig {
            body_from_lidar: Pose::new(Vector3::new(0.0, 0.0, 0.1), UnitQuaternion::identity())
                .unwrap(),
            ..PilotConfig::default()
        };
        assert_eq!(s.pilot, expected);
        let defaults = ServiceConfig::default();
        assert_eq!(s.config.sensors, defaults.sensors);
        assert_eq!(s.config.timing, defaults.timing);
        assert_eq!(s.config.recorder, defaults.recorder);
        assert_eq!(s.config.ros2, defaults.ros2);
        assert_eq!(s.config.cloud, defaults.cloud);
    }

    /// The example's commented secure tables, uncommented, make a valid
    /// drone on the fleet's secure link.
    #[test]
    fn the_examples_secure_tables_parse_when_uncommented() {
        let text = include_str!("../../../deploy/edge.example.toml");
        let mut secure = String::from(
            "[zenoh]\nmode = \"client\"\n\
            connect = [\"tls/fly0.example.org:7447\", \"tcp/127.0.0.1:7448\"]\n",
        );
        let mut on = false;
        for line in text.lines() {
            if line == "# [zenoh.tls]" || line == "# [cloud]" {
                on = true;
            }
            if on {
                match line.strip_prefix("# ") {
                    Some(l) if l.starts_with('[') || l.contains(" = ") => {
                        secure.push_str(l);
                        secure.push('\n');
                    }
                    _ => on = false,
                }
            }
        }
        let s = ServiceConfig::from_toml(&secure)
            .unwrap()
            .into_settings()
            .unwrap();
        let tls = s.config.zenoh.tls.as_ref().expect("the tls table");
        assert_eq!(tls.certificate, PathBuf::from("/etc/fly0/pki/uav-1.pem"));
        let replicas: Vec<&str> = s.config.cloud.replicas.iter().map(KeyId::as_str).collect();
        assert_eq!(replicas, ["cloud-a", "cloud-b"]);
    }

    #[test]
    fn a_ros2_drone_names_its_source_topics_and_frames() {
        let text = r#"
            [zenoh]
            connect = ["tcp/127.0.0.1:7447"]
            [sensors]
            source = "rmw-zenoh"
            [ros2]
            domain_id = 7
            lidar_topic = "/os_cloud_node/points"
            mounts = "config"
            [ros2.frames]
            lidar = "os_sensor"
        "#;
        let s = ServiceConfig::from_toml(text)
            .unwrap()
            .into_settings()
            .unwrap();
        let c = &s.config;
        assert_eq!(c.sensors.source, SensorSource::RmwZenoh);
        assert_eq!(
            c.ros2.convention(c.sensors.source),
            Some(fly0_proto::ros2::keys::Convention::RmwZenoh { domain: 7 })
        );
        assert_eq!(c.ros2.frames.lidar, "os_sensor");
        assert_eq!(c.ros2.frames.body, "base_link");
        assert_eq!(c.ros2.mounts, MountSource::Config);
        for (key, bad) in [
            ("lidar_topic", r#""/lidar/*""#),
            ("odometry_topic", r#""""#),
            ("colour_topic", r#""/camera//image""#),
            ("max_pose_gap_s", "0.0"),
        ] {
            let text =
                format!("[zenoh]\nconnect = [\"tcp/127.0.0.1:7447\"]\n[ros2]\n{key} = {bad}\n");
            let err = ServiceConfig::from_toml(&text)
                .unwrap()
                .into_settings()
                .unwrap_err();
            assert_eq!(err.field(), Some(format!("ros2.{key}").as_str()), "{err}");
        }
        assert!(ServiceConfig::from_toml("[sensors]\nsource = \"ros1\"\n").is_err());
    }

    #[test]
    fn zenoh_needs_an_endpoint_and_builds_without_scouting() {
        let err = ServiceConfig::default().into_settings().unwrap_err();
        assert_eq!(err.field(), Some("zenoh.connect"));
        let z = ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447");
        validate_zenoh(&z).unwrap();
        let config = z.to_zenoh().unwrap();
        let json = format!("{config}");
        assert!(json.contains("127.0.0.1:7447"), "{json}");
        let bad = ZenohSettings::peer_connecting_to("not an endpoint");
        assert_eq!(bad.to_zenoh().unwrap_err().field(), Some("zenoh.connect"));
        let router = ZenohSettings {
            mode: ZenohMode::Router,
            ..z
        };
        let err = validate_zenoh(&router).unwrap_err();
        assert_eq!(err.rule(), Some(&Rule::OneOf(&["peer", "client"])));
    }

    #[test]
    fn the_zenoh_lease_and_reconnect_keys_read_from_the_file() {
        let text = "[zenoh]\nconnect = [\"tcp/10.0.0.1:7447\"]\nlease_ms = 4000\n\
                    keep_alive = 4\nretry_period_max_ms = 2000\n";
        let s = ServiceConfig::from_toml(text)
            .unwrap()
            .into_settings()
            .unwrap();
        assert_eq!(s.config.zenoh.lease_ms, Some(4000));
        assert_eq!(s.config.zenoh.retry_period_max_ms, Some(2000));
        let err = ServiceConfig::from_toml("[zenoh]\nmode = \"hub\"\n").unwrap_err();
        assert!(err.to_string().contains("hub"), "{err}");
        let err = ServiceConfig::from_toml("[zenoh]\nconnect = [\"tcp/a:1\"]\nlease_ms = 0\n")
            .unwrap()
            .into_settings()
            .unwrap_err();
        assert_eq!(err.field(), Some("zenoh.lease_ms"));
    }
}

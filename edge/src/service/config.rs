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

use fly0_proto::keys::KeyId;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;
use thiserror::Error;

use crate::camera::forward_camera_mount;
use crate::config::{CoreConfig, CoreConfigError};
use crate::flight_loop::LoopConfig;
pub use crate::flight_loop::OnExit;
use crate::geometry::Pose;
use crate::pilot::{PilotConfig, PilotConfigError};
use crate::planner::{PlannerConfig, PlannerConfigError};
use crate::px4::{Px4Config, Px4ConfigError};
use crate::recorder::RecorderConfig;

/// Why the configuration is unusable. Each names the key at fault.
#[derive(Debug, Error)]
pub enum ServiceConfigError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The TOML does not parse, has a wrong type or an unknown key.
    #[error("config file: {0}")]
    Toml(String),
    /// The UAV id is not a valid key segment.
    #[error("uav = {id:?}: {detail}")]
    Uav {
        /// The id given.
        id: String,
        /// Why it is refused.
        detail: String,
    },
    /// The edge core's constants.
    #[error(transparent)]
    Core(#[from] CoreConfigError),
    /// The pilot section.
    #[error(transparent)]
    Pilot(#[from] PilotConfigError),
    /// The planner section.
    #[error("planner: {0}")]
    Planner(#[from] PlannerConfigError),
    /// The px4 section.
    #[error("px4: {0}")]
    Px4(#[from] Px4ConfigError),
    /// A service value out of range.
    #[error("{field} is invalid: {rule}")]
    Invalid {
        /// Dotted key.
        field: &'static str,
        /// The rule it breaks.
        rule: String,
    },
}

/// The zenoh session.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer` or `client`.
    pub mode: String,
    /// Endpoints to connect to (`tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Multicast scouting. Off: only the endpoints above, so that a proxy
    /// (the chaos proxy in tests) can sit in the path.
    pub multicast_scouting: bool,
    /// A zenoh JSON5 file to start from; the keys above are applied over it.
    pub config_file: Option<PathBuf>,
}

impl Default for ZenohSettings {
    fn default() -> Self {
        ZenohSettings {
            mode: "peer".to_owned(),
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            config_file: None,
        }
    }
}

impl ZenohSettings {
    /// Refuses what cannot work: an unknown mode, or no endpoint at all with
    /// scouting off (the session would never meet anyone).
    pub fn validate(&self) -> Result<(), ServiceConfigError> {
        if !matches!(self.mode.as_str(), "peer" | "client") {
            return Err(ServiceConfigError::Invalid {
                field: "zenoh.mode",
                rule: format!("{:?} must be \"peer\" or \"client\"", self.mode),
            });
        }
        if self.mode == "client" && self.connect.is_empty() {
            return Err(ServiceConfigError::Invalid {
                field: "zenoh.connect",
                rule: "a client needs at least one endpoint to connect to".into(),
            });
        }
        if self.connect.is_empty()
            && self.listen.is_empty()
            && !self.multicast_scouting
            && self.config_file.is_none()
        {
            return Err(ServiceConfigError::Invalid {
                field: "zenoh.connect",
                rule: "no endpoint to connect to or listen on, and scouting is off \
                       (give --zenoh-connect or --zenoh-listen)"
                    .into(),
            });
        }
        Ok(())
    }

    /// The zenoh configuration.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, ServiceConfigError> {
        let mut config = match &self.config_file {
            Some(path) => {
                zenoh::Config::from_file(path).map_err(|e| ServiceConfigError::Invalid {
                    field: "zenoh.config_file",
                    rule: format!("{}: {e}", path.display()),
                })?
            }
            None => zenoh::Config::default(),
        };
        let list = |v: &[String]| serde_json::to_string(v).map_err(|e| e.to_string());
        let entries = [
            (
                "mode",
                serde_json::to_string(&self.mode).map_err(|e| e.to_string()),
            ),
            ("connect/endpoints", list(&self.connect)),
            ("listen/endpoints", list(&self.listen)),
            (
                "scouting/multicast/enabled",
                Ok(self.multicast_scouting.to_string()),
            ),
        ];
        for (key, value) in entries {
            let value = value.map_err(|rule| ServiceConfigError::Invalid {
                field: "zenoh",
                rule,
            })?;
            config
                .insert_json5(key, &value)
                .map_err(|e| ServiceConfigError::Invalid {
                    field: "zenoh",
                    rule: format!("{key} = {value}: {e}"),
                })?;
        }
        Ok(config)
    }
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

/// The sensor inputs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSection {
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
            max_estimate_age_s: LoopConfig::DEFAULT_MAX_ESTIMATE_AGE_S,
            max_queued: 32,
        }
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
    pub zenoh_mode: Option<String>,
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
    pub fn from_toml(text: &str) -> Result<Self, ServiceConfigError> {
        toml::from_str(text).map_err(|e| ServiceConfigError::Toml(e.to_string()))
    }

    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self, ServiceConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ServiceConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        ServiceConfig::from_toml(&text)
    }

    /// Lays the flags over the file.
    pub fn apply(&mut self, o: &Overrides) {
        if let Some(uav) = &o.uav {
            self.uav = Some(uav.clone());
        }
        if let Some(mavlink) = &o.mavlink {
            self.px4.connection = mavlink.clone();
        }
        if let Some(mode) = &o.zenoh_mode {
            self.zenoh.mode = mode.clone();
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
    pub fn pilot_config(&self) -> Result<PilotConfig, ServiceConfigError> {
        let p = &self.pilot;
        let mount = |field, xyz: [f64; 3]| {
            if xyz.iter().all(|v| v.is_finite()) {
                Ok(Vector3::from(xyz))
            } else {
                Err(ServiceConfigError::Invalid {
                    field,
                    rule: "must be finite".into(),
                })
            }
        };
        let camera = mount("pilot.camera_position_m", p.camera_position_m)?;
        let lidar = mount("pilot.lidar_position_m", p.lidar_position_m)?;
        let invalid_mount = |field| {
            move |e: crate::geometry::PoseError| ServiceConfigError::Invalid {
                field,
                rule: e.to_string(),
            }
        };
        Ok(PilotConfig {
            core: self.core.clone(),
            planner: self.planner.clone(),
            body_from_camera: forward_camera_mount(camera)
                .map_err(invalid_mount("pilot.camera_position_m"))?,
            body_from_lidar: Pose::new(lidar, UnitQuaternion::identity())
                .map_err(invalid_mount("pilot.lidar_position_m"))?,
            query_budget_ms: p.query_budget_ms,
            link_allowance_ms: p.link_allowance_ms,
            max_capture_age_s: p.max_capture_age_s,
            jpeg_quality: p.jpeg_quality,
        })
    }

    /// Validates everything (each part with its own rules) and resolves the
    /// UAV id.
    pub fn into_settings(self) -> Result<Settings, ServiceConfigError> {
        let id = self.uav.clone().unwrap_or_else(|| DEFAULT_UAV.to_owned());
        let uav = KeyId::new(id.clone()).map_err(|e| ServiceConfigError::Uav {
            id,
            detail: e.to_string(),
        })?;
        self.core.validate()?;
        self.planner.validate()?;
        self.px4.validate()?;
        self.zenoh.validate()?;
        let pilot = self.pilot_config()?;
        pilot.validate()?;
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ServiceConfigError::Invalid {
                    field,
                    rule: format!("{value} must be positive and finite"),
                })
            }
        };
        positive(
            "sensors.max_estimate_age_s",
            self.sensors.max_estimate_age_s,
        )?;
        positive("loop.status_rate_hz", self.timing.status_rate_hz)?;
        positive("loop.exit_timeout_s", self.timing.exit_timeout_s)?;
        positive("recorder.flush_period_s", self.recorder.flush_period_s)?;
        positive("recorder.pose_period_s", self.recorder.pose_period_s)?;
        positive("recorder.map_period_s", self.recorder.map_period_s)?;
        if self.recorder.chunk_size_bytes == 0 {
            return Err(ServiceConfigError::Invalid {
                field: "recorder.chunk_size_bytes",
                rule: "must be > 0".into(),
            });
        }
        if self.sensors.max_queued == 0 {
            return Err(ServiceConfigError::Invalid {
                field: "sensors.max_queued",
                rule: "must be > 0".into(),
            });
        }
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
        assert_eq!(s.config.zenoh.mode, "peer");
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
        let err = settings("[core.lift]\nmin_valid_ratio = 1.5\n").unwrap_err();
        assert!(err.to_string().contains("lift.min_valid_ratio"), "{err}");
        let err = settings("[pilot]\njpeg_quality = 0\n").unwrap_err();
        assert!(err.to_string().contains("jpeg_quality"), "{err}");
        let err = settings("uav = \"a/b\"\n").unwrap_err();
        assert!(err.to_string().contains("a/b"), "{err}");
        let err = settings("[zenoh]\nmode = \"router\"\n").unwrap_err();
        assert!(err.to_string().contains("zenoh.mode"), "{err}");
        let err = settings("[loop]\nstatus_rate_hz = 0.0\n").unwrap_err();
        assert!(err.to_string().contains("loop.status_rate_hz"), "{err}");
        let err = settings("[px4]\nsetpoint_rate_hz = -1.0\n").unwrap_err();
        assert!(err.to_string().contains("px4"), "{err}");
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
    }

    #[test]
    fn zenoh_needs_an_endpoint_and_builds_without_scouting() {
        let err = ServiceConfig::default().into_settings().unwrap_err();
        assert!(err.to_string().contains("--zenoh-connect"), "{err}");
        let z = ZenohSettings {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..ZenohSettings::default()
        };
        z.validate().unwrap();
        let config = z.to_zenoh().unwrap();
        let json = format!("{config}");
        assert!(json.contains("127.0.0.1:7447"), "{json}");
        let bad = ZenohSettings {
            connect: vec!["not an endpoint".into()],
            ..ZenohSettings::default()
        };
        assert!(bad.to_zenoh().is_err());
    }
}

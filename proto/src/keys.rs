//! Zenoh key expressions for every channel of the data-flow picture in
//! `DESIGN.md`. Build keys only through these functions, so a rename happens
//! in one place and an id can never inject `/`, `*` or `$` into a key.
//!
//! ```text
//! fly0/uav/{uav}/grounding         edge → cloud   query (get) / queryable, one per UAV
//! fly0/uav/{uav}/grounding/replica/{replica}
//!                                  edge → cloud   the same query, addressed to one replica
//! fly0/uav/{uav}/mission           operator → edge  query: instruction in, mission id back
//! fly0/uav/{uav}/status            edge → anyone  publication, ≥ 5 Hz
//! fly0/uav/{uav}/sensor/{sensor}   sim/drivers → edge  publication (camera, lidar, vio)
//! fly0/cloud/replica/{replica}     cloud          liveliness token, one per replica
//! ```

use std::fmt;

/// Root of every Fly0 key.
pub const ROOT: &str = "fly0";

/// What the cloud's queryable declares: grounding queries of every UAV.
pub const GROUNDING_ALL_UAVS: &str = "fly0/uav/*/grounding";

/// The start of the key a replica answers addressed queries on; see
/// [`grounding_at_replica_all_uavs`].
const AT_REPLICA: &str = "/replica/";

/// What the edge watches to know which cloud replicas are alive.
pub const CLOUD_REPLICAS_ALL: &str = "fly0/cloud/replica/*";

/// Longest id accepted in a key chunk.
pub const MAX_ID_LEN: usize = 64;

/// An id usable as one key chunk: 1 to 64 characters from `[A-Za-z0-9_.-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(transparent)]
pub struct KeyId(String);

/// Why a string is not a [`KeyId`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyIdError {
    /// Empty id.
    #[error("id is empty")]
    Empty,
    /// Longer than [`MAX_ID_LEN`].
    #[error("id is {0} characters long; at most 64 are allowed")]
    TooLong(usize),
    /// A character outside `[A-Za-z0-9_.-]`.
    #[error("id contains {0:?}; only letters, digits, '_', '.' and '-' are allowed")]
    BadChar(char),
}

impl KeyId {
    /// Validates an id.
    pub fn new(id: impl Into<String>) -> Result<Self, KeyIdError> {
        let id = id.into();
        if id.is_empty() {
            return Err(KeyIdError::Empty);
        }
        if id.chars().count() > MAX_ID_LEN {
            return Err(KeyIdError::TooLong(id.chars().count()));
        }
        if let Some(bad) = id
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-')))
        {
            return Err(KeyIdError::BadChar(bad));
        }
        Ok(KeyId(id))
    }

    /// The id text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for KeyId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for KeyId {
    type Err = KeyIdError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        KeyId::new(s)
    }
}

impl<'de> serde::Deserialize<'de> for KeyId {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let id = String::deserialize(deserializer)?;
        KeyId::new(id).map_err(serde::de::Error::custom)
    }
}

/// A sensor stream published to the edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Sensor {
    /// RGB-D camera frames (image, aligned depth, intrinsics, capture stamp).
    Camera,
    /// LiDAR scans in the sensor frame.
    Lidar,
    /// Visual-inertial odometry pose estimates.
    Vio,
}

impl Sensor {
    /// The key chunk of this sensor.
    pub const fn as_str(self) -> &'static str {
        match self {
            Sensor::Camera => "camera",
            Sensor::Lidar => "lidar",
            Sensor::Vio => "vio",
        }
    }
}

/// Grounding queries of one UAV.
pub fn grounding(uav: &KeyId) -> String {
    format!("{ROOT}/uav/{uav}/grounding")
}

/// Grounding queries of one UAV addressed to one replica, so that a client
/// can spread its queries over the live replicas (zenoh itself sends a
/// query to one complete queryable, always the same one).
pub fn grounding_at_replica(uav: &KeyId, replica: &KeyId) -> String {
    format!("{}{AT_REPLICA}{replica}", grounding(uav))
}

/// What one replica declares for the queries addressed to it.
pub fn grounding_at_replica_all_uavs(replica: &KeyId) -> String {
    format!("{GROUNDING_ALL_UAVS}{AT_REPLICA}{replica}")
}

/// Mission input of one UAV (an instruction in, a mission id back).
pub fn mission(uav: &KeyId) -> String {
    format!("{ROOT}/uav/{uav}/mission")
}

/// Status publication of one UAV.
pub fn status(uav: &KeyId) -> String {
    format!("{ROOT}/uav/{uav}/status")
}

/// One sensor stream of one UAV.
pub fn sensor(uav: &KeyId, sensor: Sensor) -> String {
    format!("{ROOT}/uav/{uav}/sensor/{}", sensor.as_str())
}

/// Liveliness token of one cloud replica.
pub fn cloud_replica(replica: &KeyId) -> String {
    format!("{ROOT}/cloud/replica/{replica}")
}

/// The UAV id in a grounding key (`fly0/uav/{uav}/grounding`, addressed to a
/// replica or not), so the cloud can check that a query's metadata names
/// the UAV whose key it came on.
pub fn uav_of_grounding_key(key: &str) -> Option<KeyId> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix("/uav/")?;
    let (uav, after) = rest.split_once("/grounding")?;
    let well_formed = after.is_empty()
        || after
            .strip_prefix(AT_REPLICA)
            .is_some_and(|replica| KeyId::new(replica).is_ok());
    if !well_formed {
        return None;
    }
    KeyId::new(uav).ok()
}

/// The replica id in a liveliness key (`fly0/cloud/replica/{replica}`).
pub fn replica_of_liveliness_key(key: &str) -> Option<KeyId> {
    let id = key.strip_prefix(CLOUD_REPLICAS_ALL.trim_end_matches('*'))?;
    KeyId::new(id).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uav() -> KeyId {
        KeyId::new("uav-1").unwrap()
    }

    #[test]
    fn every_channel_has_its_key() {
        assert_eq!(grounding(&uav()), "fly0/uav/uav-1/grounding");
        assert_eq!(mission(&uav()), "fly0/uav/uav-1/mission");
        assert_eq!(status(&uav()), "fly0/uav/uav-1/status");
        assert_eq!(
            sensor(&uav(), Sensor::Camera),
            "fly0/uav/uav-1/sensor/camera"
        );
        assert_eq!(sensor(&uav(), Sensor::Lidar), "fly0/uav/uav-1/sensor/lidar");
        assert_eq!(sensor(&uav(), Sensor::Vio), "fly0/uav/uav-1/sensor/vio");
        let replica = KeyId::new("cloud-a").unwrap();
        assert_eq!(cloud_replica(&replica), "fly0/cloud/replica/cloud-a");
        assert_eq!(
            grounding_at_replica(&uav(), &replica),
            "fly0/uav/uav-1/grounding/replica/cloud-a"
        );
        assert_eq!(
            grounding_at_replica_all_uavs(&replica),
            "fly0/uav/*/grounding/replica/cloud-a"
        );
    }

    #[test]
    fn wildcards_match_the_per_id_keys() {
        assert_eq!(GROUNDING_ALL_UAVS.replace('*', "uav-1"), grounding(&uav()));
        let replica = KeyId::new("r1").unwrap();
        assert_eq!(
            CLOUD_REPLICAS_ALL.replace('*', "r1"),
            cloud_replica(&replica)
        );
        assert_eq!(
            grounding_at_replica_all_uavs(&replica).replace('*', "uav-1"),
            grounding_at_replica(&uav(), &replica)
        );
    }

    #[test]
    fn ids_cannot_inject_key_syntax() {
        for bad in ["a/b", "*", "**", "$x", "a?b", "a#b", "a b", ""] {
            assert!(KeyId::new(bad).is_err(), "{bad:?}");
        }
        assert_eq!(KeyId::new("x".repeat(65)), Err(KeyIdError::TooLong(65)));
        assert!(KeyId::new("x".repeat(64)).is_ok());
        assert!(serde_json::from_str::<KeyId>("\"a/b\"").is_err());
    }

    #[test]
    fn uav_id_is_read_back_from_a_grounding_key() {
        assert_eq!(uav_of_grounding_key(&grounding(&uav())), Some(uav()));
        assert_eq!(uav_of_grounding_key("fly0/uav/a/b/grounding"), None);
        assert_eq!(uav_of_grounding_key("fly0/uav/uav-1/status"), None);
        let replica = KeyId::new("cloud-a").unwrap();
        let addressed = grounding_at_replica(&uav(), &replica);
        assert_eq!(uav_of_grounding_key(&addressed), Some(uav()));
        for bad in [
            "fly0/uav/uav-1/groundings",
            "fly0/uav/uav-1/grounding/replica/",
            "fly0/uav/uav-1/grounding/replica/a/b",
            "fly0/uav/uav-1/grounding/other/cloud-a",
        ] {
            assert_eq!(uav_of_grounding_key(bad), None, "{bad}");
        }
    }

    #[test]
    fn replica_id_is_read_back_from_its_liveliness_key() {
        let replica = KeyId::new("cloud-a").unwrap();
        assert_eq!(
            replica_of_liveliness_key(&cloud_replica(&replica)),
            Some(replica)
        );
        assert_eq!(replica_of_liveliness_key("fly0/cloud/replica/"), None);
        assert_eq!(replica_of_liveliness_key("fly0/uav/uav-1/status"), None);
    }
}

//! The zenoh key of a ROS 2 topic.
//!
//! * `zenoh-bridge-ros2dds` routes a DDS topic `/a/b` to the key `a/b` (the
//!   name without its leading slash) and a payload of the message's CDR
//!   bytes, encapsulation header included.
//! * `rmw_zenoh` (ROS 2 Jazzy and later) puts a topic's samples on
//!   `<domain>/<topic>/<package>::msg::dds_::<Type>_/<type hash>`, the same
//!   CDR bytes as payload; a subscriber matches any hash with `*`.

/// Which convention the ROS 2 side follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convention {
    /// `zenoh-bridge-ros2dds`: the topic name is the key.
    Ros2Bridge,
    /// `rmw_zenoh`: domain, topic, DDS type name and type hash.
    RmwZenoh {
        /// The ROS domain id (`ROS_DOMAIN_ID`).
        domain: u32,
    },
}

/// `pkg/msg/Type` → `pkg::msg::dds_::Type_`, the DDS name rmw_zenoh keys use.
pub fn dds_type_name(type_name: &str) -> String {
    match type_name.rsplit_once('/') {
        Some((namespace, name)) => format!("{}::dds_::{name}_", namespace.replace('/', "::")),
        None => format!("{type_name}_"),
    }
}

impl Convention {
    /// The key expression a subscriber to `topic` of `type_name` declares.
    pub fn subscribe_key(&self, topic: &str, type_name: &str) -> String {
        let topic = topic.trim_start_matches('/');
        match self {
            Convention::Ros2Bridge => topic.to_owned(),
            Convention::RmwZenoh { domain } => {
                format!("{domain}/{topic}/{}/*", dds_type_name(type_name))
            }
        }
    }

    /// The key a publisher of `topic` puts on; `type_hash` is rmw_zenoh's
    /// `RIHS01_…` hash of the type (unused by the bridge).
    pub fn publish_key(&self, topic: &str, type_name: &str, type_hash: &str) -> String {
        let topic = topic.trim_start_matches('/');
        match self {
            Convention::Ros2Bridge => topic.to_owned(),
            Convention::RmwZenoh { domain } => {
                format!("{domain}/{topic}/{}/{type_hash}", dds_type_name(type_name))
            }
        }
    }
}

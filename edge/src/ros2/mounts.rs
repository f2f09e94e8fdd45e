//! The sensor mounts from `/tf_static`: the camera's and the LiDAR's pose
//! in the body frame, composed along the static transform tree (drivers
//! often publish `base_link → camera_link → camera_color_optical_frame`).

use std::collections::HashMap;

use fly0_proto::ros2::msgs::TfMessage;
use fly0_proto::ros2::Ros2Message;
use nalgebra::Vector3;

use super::input::Ros2InputError;
use crate::geometry::Pose;

/// A tree deeper than this is taken as a cycle.
const MAX_DEPTH: usize = 32;

/// The static transforms received so far: each child frame's pose in its
/// parent.
#[derive(Debug, Clone, Default)]
pub struct StaticTransforms {
    parent_of: HashMap<String, (String, Pose)>,
}

impl StaticTransforms {
    /// Takes a `TFMessage` payload; returns how many transforms it held.
    /// A transform that is not rigid refuses the whole message (nothing of
    /// it is kept).
    pub fn offer(&mut self, payload: &[u8]) -> Result<usize, Ros2InputError> {
        let message = TfMessage::decode(payload)?;
        let mut parsed = Vec::with_capacity(message.transforms.len());
        for t in &message.transforms {
            let (p, q) = (t.transform.position, t.transform.orientation);
            let pose = Pose::from_xyzw(Vector3::new(p.x, p.y, p.z), [q.x, q.y, q.z, q.w]).map_err(
                |e| {
                    Ros2InputError::Pose(format!(
                        "{} → {}: {e}",
                        t.header.frame_id, t.child_frame_id
                    ))
                },
            )?;
            parsed.push((
                t.child_frame_id.to_owned(),
                (t.header.frame_id.to_owned(), pose),
            ));
        }
        let n = parsed.len();
        self.parent_of.extend(parsed);
        Ok(n)
    }

    /// `root_from_frame`, if the tree links the two.
    pub fn resolve(&self, root: &str, frame: &str) -> Option<Pose> {
        let mut root_from_frame = Pose::IDENTITY;
        let mut at = frame;
        for _ in 0..MAX_DEPTH {
            if at == root {
                return Some(root_from_frame);
            }
            let (parent, parent_from_at) = self.parent_of.get(at)?;
            root_from_frame = parent_from_at.compose(&root_from_frame);
            at = parent;
        }
        None
    }
}

//! Which cloud replica a grounding query goes to.
//!
//! zenoh sends a query on the plain grounding key to one complete queryable,
//! always the same one, so the edge spreads its queries itself: it watches
//! the replicas' liveliness tokens and sends each query to the replica
//! [`fly0_proto::routing::owner`] picks, on that replica's addressed key.
//! With no replica known (before the tokens arrive, or with a cloud that
//! announces none) the query goes to the plain key and zenoh picks.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use fly0_proto::keys::{self, KeyId};
use fly0_proto::routing;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use super::zenoh_error::IoError;

/// The replicas this edge has seen alive, shared with the liveliness callback.
#[derive(Debug, Clone, Default)]
pub struct LiveReplicas {
    live: Arc<Mutex<BTreeSet<KeyId>>>,
}

impl LiveReplicas {
    /// Watches `fly0/cloud/replica/*` on `session`, tokens declared before
    /// included. The subscriber must be kept for the watch to go on.
    pub fn watch(
        session: &zenoh::Session,
    ) -> Result<(LiveReplicas, zenoh::pubsub::Subscriber<()>), IoError> {
        let replicas = LiveReplicas::default();
        let watched = replicas.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(keys::CLOUD_REPLICAS_ALL)
            .history(true)
            .callback(move |sample| {
                watched.apply(sample.kind(), sample.key_expr().as_str());
            })
            .wait()
            .map_err(|e| IoError {
                what: "watching the cloud replicas",
                detail: e.to_string(),
            })?;
        Ok((replicas, subscriber))
    }

    /// Applies one liveliness change (a token put or deleted on `key`).
    pub fn apply(&self, kind: SampleKind, key: &str) {
        let Some(replica) = keys::replica_of_liveliness_key(key) else {
            tracing::warn!(%key, "liveliness token that is not a replica id: ignored");
            return;
        };
        let Ok(mut live) = self.live.lock() else {
            return;
        };
        let changed = match kind {
            SampleKind::Put => live.insert(replica.clone()),
            SampleKind::Delete => live.remove(&replica),
        };
        if changed {
            tracing::info!(%replica, ?kind, live = live.len(), "cloud replicas changed");
        }
    }

    /// The replicas seen alive now.
    pub fn ids(&self) -> Vec<KeyId> {
        self.live
            .lock()
            .map(|live| live.iter().cloned().collect())
            .unwrap_or_default()
    }

    /// The key to send query `request_id` of `uav` on: its owner's addressed
    /// key, or the plain key while no replica is known.
    pub fn key_for(&self, uav: &KeyId, request_id: u64) -> String {
        let Ok(live) = self.live.lock() else {
            return keys::grounding(uav);
        };
        match routing::owner(live.iter(), uav, request_id) {
            Some(replica) => keys::grounding_at_replica(uav, replica),
            None => keys::grounding(uav),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn id(s: &str) -> KeyId {
        KeyId::new(s).unwrap()
    }

    #[test]
    fn queries_spread_over_the_live_replicas_and_follow_them() {
        let replicas = LiveReplicas::default();
        let uav = id("uav-1");
        assert_eq!(replicas.key_for(&uav, 7), "fly0/uav/uav-1/grounding");

        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-a");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-b");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-b");
        assert_eq!(replicas.ids(), [id("cloud-a"), id("cloud-b")]);
        let to_a = (0..200)
            .filter(|r| replicas.key_for(&uav, *r).ends_with("/replica/cloud-a"))
            .count();
        let to_b = (0..200)
            .filter(|r| replicas.key_for(&uav, *r).ends_with("/replica/cloud-b"))
            .count();
        assert_eq!(to_a + to_b, 200);
        assert!(to_a > 50 && to_b > 50, "split {to_a}/{to_b}");

        replicas.apply(SampleKind::Delete, "fly0/cloud/replica/cloud-a");
        assert!((0..200)
            .all(|r| replicas.key_for(&uav, r) == "fly0/uav/uav-1/grounding/replica/cloud-b"));
        replicas.apply(SampleKind::Delete, "fly0/cloud/replica/cloud-b");
        assert_eq!(replicas.key_for(&uav, 7), "fly0/uav/uav-1/grounding");
    }

    #[test]
    fn a_token_that_is_not_a_replica_id_changes_nothing() {
        let replicas = LiveReplicas::default();
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/");
        replicas.apply(SampleKind::Put, "fly0/uav/uav-1/status");
        assert!(replicas.ids().is_empty());
    }
}

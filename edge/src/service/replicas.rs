//! Which cloud replica a grounding query goes to.
//!
//! zenoh sends a query on the plain grounding key to one complete queryable,
//! always the same one, so the edge spreads its queries itself: it watches
//! the replicas' liveliness tokens and sends each query to the replica
//! [`fly0_proto::routing::owner`] picks, on that replica's addressed key.
//! With no replica known (before the tokens arrive, or with a cloud that
//! announces none) the query goes to the plain key and zenoh picks.
//!
//! With a list of trusted replicas (`[cloud] replicas`, [`ReplicaTrust`])
//! only their tokens count (any other is ignored and counted in
//! `replica_tokens_refused`), every query is addressed to one of them, and
//! none is sent while none of them is alive. Names are all the edge can
//! check: that a token or an answer on `…/replica/cloud-a` comes from
//! cloud-a's holder is the router's access control's to ensure (only the
//! certificate named cloud-a may declare them; `deploy/SECURITY.md`).

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use crate::flight_loop::status::{bump, LoopCounters};

use fly0_proto::keys::{self, KeyId};
use fly0_proto::routing;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use super::zenoh_error::IoError;

/// Which replicas the edge sends its queries to.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum ReplicaTrust {
    /// Any replica that announces itself (and the plain key while none
    /// does): a laptop demo, a router without access control.
    #[default]
    Any,
    /// Only these; never the plain key.
    Only(BTreeSet<KeyId>),
}

impl ReplicaTrust {
    /// `Any` for an empty list, else `Only` those.
    pub fn from_list(replicas: &[KeyId]) -> Self {
        if replicas.is_empty() {
            ReplicaTrust::Any
        } else {
            ReplicaTrust::Only(replicas.iter().cloned().collect())
        }
    }

    fn trusts(&self, replica: &KeyId) -> bool {
        match self {
            ReplicaTrust::Any => true,
            ReplicaTrust::Only(trusted) => trusted.contains(replica),
        }
    }
}

/// The replicas this edge has seen alive, shared with the liveliness callback.
#[derive(Debug, Clone, Default)]
pub struct LiveReplicas {
    live: Arc<Mutex<BTreeSet<KeyId>>>,
    trust: Arc<ReplicaTrust>,
    counters: Arc<LoopCounters>,
}

impl LiveReplicas {
    /// No replica seen yet; only `trust`'s will count. Refused tokens are
    /// counted in `counters`.
    pub fn new(trust: ReplicaTrust, counters: Arc<LoopCounters>) -> Self {
        LiveReplicas {
            live: Arc::default(),
            trust: Arc::new(trust),
            counters,
        }
    }

    /// Watches `fly0/cloud/replica/*` on `session` trusting any replica.
    pub fn watch(
        session: &zenoh::Session,
    ) -> Result<(LiveReplicas, zenoh::pubsub::Subscriber<()>), IoError> {
        LiveReplicas::default().watching(session)
    }

    /// Watches `fly0/cloud/replica/*` on `session`, tokens declared before
    /// included. The subscriber must be kept for the watch to go on.
    pub fn watching(
        self,
        session: &zenoh::Session,
    ) -> Result<(LiveReplicas, zenoh::pubsub::Subscriber<()>), IoError> {
        let replicas = self;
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
        if !self.trust.trusts(&replica) {
            if kind == SampleKind::Put {
                let before = bump(&self.counters.replica_tokens_refused);
                if before == 0 {
                    tracing::warn!(%replica, "a replica not in [cloud] replicas announced itself: ignored (later ones at debug)");
                } else {
                    tracing::debug!(%replica, "untrusted replica token ignored");
                }
            }
            return;
        }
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
    /// key, or while no replica is known the plain key (trusting any) or
    /// none (trusting only some).
    pub fn key_for(&self, uav: &KeyId, request_id: u64) -> Option<String> {
        let owner = self.live.lock().ok().and_then(|live| {
            routing::owner(live.iter(), uav, request_id)
                .map(|replica| keys::grounding_at_replica(uav, replica))
        });
        match (owner, self.trust.as_ref()) {
            (Some(key), _) => Some(key),
            (None, ReplicaTrust::Any) => Some(keys::grounding(uav)),
            (None, ReplicaTrust::Only(_)) => None,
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
        let key_for = |r| replicas.key_for(&uav, r).unwrap();
        assert_eq!(key_for(7), "fly0/uav/uav-1/grounding");

        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-a");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-b");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-b");
        assert_eq!(replicas.ids(), [id("cloud-a"), id("cloud-b")]);
        let to_a = (0..200)
            .filter(|r| key_for(*r).ends_with("/replica/cloud-a"))
            .count();
        let to_b = (0..200)
            .filter(|r| key_for(*r).ends_with("/replica/cloud-b"))
            .count();
        assert_eq!(to_a + to_b, 200);
        assert!(to_a > 50 && to_b > 50, "split {to_a}/{to_b}");

        replicas.apply(SampleKind::Delete, "fly0/cloud/replica/cloud-a");
        assert!((0..200).all(|r| key_for(r) == "fly0/uav/uav-1/grounding/replica/cloud-b"));
        replicas.apply(SampleKind::Delete, "fly0/cloud/replica/cloud-b");
        assert_eq!(key_for(7), "fly0/uav/uav-1/grounding");
    }

    #[test]
    fn trusting_some_replicas_ignores_the_others_and_never_uses_the_plain_key() {
        let counters = Arc::new(LoopCounters::default());
        let trust = ReplicaTrust::from_list(&[id("cloud-a")]);
        let replicas = LiveReplicas::new(trust, counters.clone());
        let uav = id("uav-1");
        assert_eq!(replicas.key_for(&uav, 7), None, "none alive: nothing sent");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/rogue");
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/rogue");
        assert!(replicas.ids().is_empty());
        assert_eq!(replicas.key_for(&uav, 7), None);
        assert_eq!(counters.snapshot().replica_tokens_refused, 2);
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/cloud-a");
        assert!((0..50).all(|r| replicas.key_for(&uav, r).as_deref()
            == Some("fly0/uav/uav-1/grounding/replica/cloud-a")));
        // A delete of an untrusted token is not counted again.
        replicas.apply(SampleKind::Delete, "fly0/cloud/replica/rogue");
        assert_eq!(counters.snapshot().replica_tokens_refused, 2);
        assert_eq!(ReplicaTrust::from_list(&[]), ReplicaTrust::Any);
    }

    #[test]
    fn a_token_that_is_not_a_replica_id_changes_nothing() {
        let replicas = LiveReplicas::default();
        replicas.apply(SampleKind::Put, "fly0/cloud/replica/");
        replicas.apply(SampleKind::Put, "fly0/uav/uav-1/status");
        assert!(replicas.ids().is_empty());
    }
}

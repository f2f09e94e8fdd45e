//! The zenoh adapter: a queryable on `fly0/uav/*/grounding` for every UAV, a
//! liveliness token `fly0/cloud/replica/{replica}`, and admission control.
//!
//! * The queryable is declared **complete**, so with several replicas behind
//!   one router a query of the default target (`BestMatching`) goes to one
//!   replica and is answered once.
//! * At most `max_concurrency` queries are processed at once and
//!   `queue_capacity` wait for a slot; a query beyond that is answered
//!   `overloaded` at once instead of waiting for a deadline it cannot meet.
//! * With `shard_across_replicas` the queryable is not complete: every
//!   replica receives every query and only its owner answers ([`owner`]:
//!   rendezvous hashing of uav and request id over the live replicas, known
//!   from their liveliness tokens); the others drop it unanswered.
//! * Receipt time is taken when the query leaves zenoh's channel; the
//!   grounder sheds a query whose deadline has passed by the time it gets a
//!   slot, without calling the model.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::keys::{self, KeyId};
use tokio::sync::Semaphore;

use crate::config::{Config, ServiceConfig};
use crate::error::{Error, Result};
use crate::grounder::{lenient_request_id, Grounder};

/// A running service replica.
pub struct Service {
    session: zenoh::Session,
    task: tokio::task::JoinHandle<()>,
    token: Option<zenoh::liveliness::LivelinessToken>,
    membership_task: Option<tokio::task::JoinHandle<()>>,
    replica: KeyId,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("replica", &self.replica)
            .finish()
    }
}

/// Slots for queries: processing plus waiting.
struct Admission {
    slots: Arc<Semaphore>,
    admitted: AtomicUsize,
    capacity: usize,
}

/// Gives an admitted query's place back when dropped.
struct Admitted(Arc<Admission>);

impl Drop for Admitted {
    fn drop(&mut self) {
        self.0.admitted.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Admission {
    fn try_admit(self: &Arc<Self>) -> Option<Admitted> {
        let before = self.admitted.fetch_add(1, Ordering::AcqRel);
        if before >= self.capacity {
            self.admitted.fetch_sub(1, Ordering::AcqRel);
            None
        } else {
            Some(Admitted(self.clone()))
        }
    }
}

/// Rendezvous (highest-random-weight) hashing: which of `replicas` owns the
/// query `request_id` of `uav`. Every replica computes the same owner from
/// the same set, and removing a replica moves only the queries it owned.
/// Sans-I/O.
pub fn owner<'a>(
    replicas: impl IntoIterator<Item = &'a str>,
    uav: &str,
    request_id: u64,
) -> Option<&'a str> {
    replicas
        .into_iter()
        .max_by_key(|replica| (weight(replica, uav, request_id), *replica))
}

/// FNV-1a over the three ids, then the splitmix64 finaliser so that close
/// request ids spread.
fn weight(replica: &str, uav: &str, request_id: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = replica
        .bytes()
        .chain([0xFF])
        .chain(uav.bytes())
        .chain([0xFF])
        .chain(request_id.to_le_bytes());
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^= h >> 30;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// The live replicas as this replica sees them (itself always included).
struct Membership {
    me: String,
    live: Mutex<BTreeSet<String>>,
}

impl Membership {
    fn owns(&self, uav: &str, request_id: u64) -> bool {
        let Ok(live) = self.live.lock() else {
            return true;
        };
        let me = self.me.as_str();
        let others = live.iter().map(String::as_str).filter(|r| *r != me);
        owner(others.chain([me]), uav, request_id) == Some(me)
    }
}

fn zenoh_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Zenoh(format!("{what}: {e}"))
}

impl Service {
    /// Opens a zenoh session from the config and starts serving on it.
    pub async fn open(config: &Config, grounder: Arc<Grounder>) -> Result<Self> {
        let replica = KeyId::new(config.replica.clone())
            .map_err(|e| Error::Config(format!("replica: {e}")))?;
        let session = zenoh::open(config.zenoh.to_zenoh()?)
            .await
            .map_err(|e| zenoh_error("opening the session", e))?;
        Self::start(session, replica, grounder, &config.service).await
    }

    /// Starts serving on an open session.
    pub async fn start(
        session: zenoh::Session,
        replica: KeyId,
        grounder: Arc<Grounder>,
        limits: &ServiceConfig,
    ) -> Result<Self> {
        let queryable = session
            .declare_queryable(keys::GROUNDING_ALL_UAVS)
            .complete(!limits.shard_across_replicas)
            .await
            .map_err(|e| zenoh_error("declaring the queryable", e))?;
        let token = session
            .liveliness()
            .declare_token(keys::cloud_replica(&replica))
            .await
            .map_err(|e| zenoh_error("declaring the liveliness token", e))?;
        let mut membership = None;
        let mut membership_task = None;
        if limits.shard_across_replicas {
            let replicas = session
                .liveliness()
                .declare_subscriber(keys::CLOUD_REPLICAS_ALL)
                .history(true)
                .await
                .map_err(|e| zenoh_error("watching the replicas", e))?;
            let m = Arc::new(Membership {
                me: replica.as_str().to_owned(),
                live: Mutex::new(BTreeSet::new()),
            });
            let watched = m.clone();
            membership_task = Some(tokio::spawn(async move {
                let prefix = keys::CLOUD_REPLICAS_ALL.trim_end_matches('*');
                while let Ok(sample) = replicas.recv_async().await {
                    let Some(id) = sample.key_expr().as_str().strip_prefix(prefix) else {
                        continue;
                    };
                    if let Ok(mut live) = watched.live.lock() {
                        match sample.kind() {
                            zenoh::sample::SampleKind::Put => live.insert(id.to_owned()),
                            zenoh::sample::SampleKind::Delete => live.remove(id),
                        };
                        tracing::info!(replicas = ?*live, "replica membership changed");
                    }
                }
            }));
            membership = Some(m);
        }
        let admission = Arc::new(Admission {
            slots: Arc::new(Semaphore::new(limits.max_concurrency.max(1))),
            admitted: AtomicUsize::new(0),
            capacity: limits.max_concurrency.max(1) + limits.queue_capacity,
        });
        tracing::info!(
            replica = %replica,
            key = keys::GROUNDING_ALL_UAVS,
            model = grounder.model(),
            endpoint = grounder.endpoint(),
            coordinates = grounder.profile().name(),
            "serving grounding queries"
        );
        let task = tokio::spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let receipt = grounder.now_nanos();
                if let Some(membership) = &membership {
                    let uav = keys::uav_of_grounding_key(query.key_expr().as_str());
                    let request_id = query
                        .attachment()
                        .and_then(|a| lenient_request_id(&a.to_bytes()))
                        .unwrap_or(0);
                    if !membership.owns(uav.as_ref().map_or("", KeyId::as_str), request_id) {
                        continue; // another replica answers; dropping sends the final
                    }
                }
                let grounder = grounder.clone();
                let Some(admitted) = admission.try_admit() else {
                    tokio::spawn(async move {
                        let attachment = query.attachment().map(|a| a.to_bytes());
                        let reply = grounder.overloaded(attachment.as_deref(), receipt);
                        send(&query, &reply).await;
                    });
                    continue;
                };
                let slots = admission.slots.clone();
                tokio::spawn(async move {
                    let metrics = grounder.metrics().clone();
                    metrics.queued_add(1);
                    let permit = slots.acquire_owned().await;
                    metrics.queued_add(-1);
                    metrics.in_flight_add(1);
                    let payload = query.payload().map(|p| p.to_bytes()).unwrap_or_default();
                    let attachment = query.attachment().map(|a| a.to_bytes());
                    let grounded = grounder
                        .answer(
                            query.key_expr().as_str(),
                            &payload,
                            attachment.as_deref(),
                            receipt,
                        )
                        .await;
                    send(&query, &grounded.reply).await;
                    metrics.in_flight_add(-1);
                    drop(permit);
                    drop(admitted);
                });
            }
            tracing::info!("queryable closed");
        });
        Ok(Service {
            session,
            task,
            token: Some(token),
            membership_task,
            replica,
        })
    }

    /// The zenoh session (to watch liveliness or ask queries in tests).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// This replica's id.
    pub fn replica(&self) -> &KeyId {
        &self.replica
    }

    /// Withdraws the liveliness token, stops serving and closes the session.
    pub async fn close(mut self) {
        if let Some(token) = self.token.take() {
            if let Err(e) = token.undeclare().await {
                tracing::warn!(error = %e, "undeclaring the liveliness token");
            }
        }
        self.task.abort();
        if let Some(task) = self.membership_task.take() {
            task.abort();
        }
        if let Err(e) = self.session.close().await {
            tracing::warn!(error = %e, "closing the zenoh session");
        }
    }
}

async fn send(query: &zenoh::query::Query, reply: &GroundingReply) {
    if let Err(e) = query.reply(query.key_expr().clone(), reply.encode()).await {
        tracing::warn!(request_id = reply.request_id, error = %e, "sending the reply");
    }
}

/// The one reply a client gets for a query; for tests and the bench.
pub async fn ask(
    session: &zenoh::Session,
    uav: &KeyId,
    payload: Vec<u8>,
    attachment: Vec<u8>,
    timeout: std::time::Duration,
) -> Result<GroundingReply> {
    let replies = session
        .get(keys::grounding(uav))
        .payload(payload)
        .attachment(attachment)
        .timeout(timeout)
        .await
        .map_err(|e| zenoh_error("get", e))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|e| zenoh_error("no reply", e))?;
    let sample = reply.result().map_err(|e| {
        zenoh_error(
            "error reply",
            String::from_utf8_lossy(&e.payload().to_bytes()),
        )
    })?;
    GroundingReply::decode(&sample.payload().to_bytes())
        .map_err(|e| Error::Zenoh(format!("undecodable reply: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rendezvous_owner_is_shared_spread_and_stable() {
        let two = ["cloud-a", "cloud-b"];
        let mut a = 0;
        for id in 0..1000 {
            let o = owner(two, "uav-1", id).unwrap();
            // Order of the set does not matter.
            assert_eq!(owner(["cloud-b", "cloud-a"], "uav-1", id), Some(o));
            a += usize::from(o == "cloud-a");
        }
        assert!((400..=600).contains(&a), "cloud-a owns {a} of 1000");
        // Adding a replica moves only queries to it.
        for id in 0..1000 {
            let before = owner(two, "uav-2", id).unwrap();
            let after = owner(["cloud-a", "cloud-b", "cloud-c"], "uav-2", id).unwrap();
            assert!(after == before || after == "cloud-c");
        }
        assert_eq!(owner(std::iter::empty(), "uav-1", 1), None);
    }

    #[test]
    fn a_replica_always_counts_itself() {
        let m = Membership {
            me: "cloud-a".into(),
            live: Mutex::new(BTreeSet::new()),
        };
        assert!((0..100).all(|id| m.owns("uav-1", id)));
        if let Ok(mut live) = m.live.lock() {
            live.insert("cloud-b".into());
        }
        let mine = (0..100).filter(|id| m.owns("uav-1", *id)).count();
        assert!(mine > 20 && mine < 80, "{mine}");
    }
}

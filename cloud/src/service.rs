//! The zenoh adapter: a queryable on `fly0/uav/*/grounding` for every UAV,
//! one on this replica's addressed key
//! `fly0/uav/*/grounding/replica/{replica}`, a liveliness token
//! `fly0/cloud/replica/{replica}`, and admission control.
//!
//! * Both queryables are declared **complete**, so with several replicas
//!   behind one router a query of the default target (`BestMatching`) goes to
//!   one replica and is answered once. On the plain key zenoh picks the same
//!   replica every time; clients that spread their load address a replica
//!   chosen with [`fly0_proto::routing::owner`] (the edge does).
//! * At most `max_concurrency` queries are processed at once and
//!   `queue_capacity` wait for a slot; a query beyond that is answered
//!   `overloaded` at once instead of waiting for a deadline it cannot meet.
//! * Receipt time is taken when the query leaves zenoh's channel; the
//!   grounder sheds a query whose deadline has passed by the time it gets a
//!   slot, without calling the model.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::keys::{self, KeyId};
use tokio::sync::Semaphore;

use crate::config::{Config, ServiceConfig};
use crate::error::{Error, Result};
use crate::grounder::Grounder;

/// A running service replica.
pub struct Service {
    session: zenoh::Session,
    task: tokio::task::JoinHandle<()>,
    token: Option<zenoh::liveliness::LivelinessToken>,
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

fn zenoh_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Zenoh(format!("{what}: {e}"))
}

impl Service {
    /// Opens a zenoh session from the config and starts serving on it.
    pub async fn open(config: &Config, grounder: Arc<Grounder>) -> Result<Self> {
        let replica = config.replica_id()?;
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
        let plain = session
            .declare_queryable(keys::GROUNDING_ALL_UAVS)
            .complete(true)
            .await
            .map_err(|e| zenoh_error("declaring the queryable", e))?;
        let addressed_key = keys::grounding_at_replica_all_uavs(&replica);
        let addressed = session
            .declare_queryable(addressed_key.as_str())
            .complete(true)
            .await
            .map_err(|e| zenoh_error("declaring the addressed queryable", e))?;
        let token = session
            .liveliness()
            .declare_token(keys::cloud_replica(&replica))
            .await
            .map_err(|e| zenoh_error("declaring the liveliness token", e))?;
        let admission = Arc::new(Admission {
            slots: Arc::new(Semaphore::new(limits.max_concurrency.max(1))),
            admitted: AtomicUsize::new(0),
            capacity: limits.max_concurrency.max(1) + limits.queue_capacity,
        });
        tracing::info!(
            replica = %replica,
            key = keys::GROUNDING_ALL_UAVS,
            addressed = %addressed_key,
            model = grounder.model(),
            endpoint = grounder.endpoint(),
            coordinates = grounder.profile().name(),
            "serving grounding queries"
        );
        let task = tokio::spawn(async move {
            loop {
                let query = tokio::select! {
                    q = plain.recv_async() => q,
                    q = addressed.recv_async() => q,
                };
                let Ok(query) = query else { break };
                let receipt = grounder.now_nanos();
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

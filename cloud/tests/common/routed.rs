//! Helpers of the tests with replicas behind a router: zenoh configs on
//! loopback, one query's every reply with the key it came back on, and a
//! bounded wait for the replicas the edge sees alive.

use std::time::Duration;

use fly0_cloud::config::{ZenohMode, ZenohSettings};
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::keys::KeyId;

use fly0_tests::wait_until_async;

use super::{query, T};

/// A session config: `router` listens on `port`, anything else connects to it.
pub fn zenoh_config(mode: ZenohMode, port: u16) -> zenoh::Config {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (connect, listen) = if mode == ZenohMode::Router {
        (Vec::new(), vec![endpoint])
    } else {
        (vec![endpoint], Vec::new())
    };
    ZenohSettings {
        mode,
        connect,
        listen,
        ..ZenohSettings::default()
    }
    .to_zenoh()
    .unwrap()
}

/// What one get brought back.
#[derive(Debug, Default)]
pub struct Replies {
    /// Each reply with the key it came back on.
    pub ok: Vec<(String, GroundingReply)>,
    /// Error replies (zenoh's `Timeout` among them), as text.
    pub errors: Vec<String>,
}

/// Every reply to query `id` sent on `key` within `timeout` (the get ends
/// when every queryable it reached is done).
pub async fn replies_on(edge: &zenoh::Session, key: &str, id: u64, timeout: Duration) -> Replies {
    let query = query(id, 2000);
    let (payload, attachment) = query.encode();
    let replies = edge
        .get(key)
        .payload(payload.to_vec())
        .attachment(attachment)
        .timeout(timeout)
        .await
        .unwrap();
    let mut out = Replies::default();
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => out.ok.push((
                sample.key_expr().as_str().to_owned(),
                GroundingReply::decode(&sample.payload().to_bytes()).unwrap(),
            )),
            Err(e) => out.errors.push(
                e.payload()
                    .try_to_string()
                    .map_or_else(|_| "?".into(), |t| t.into_owned()),
            ),
        }
    }
    out
}

/// Waits (bounded) until the edge sees exactly `want` alive.
pub async fn wait_for_replicas(live: &LiveReplicas, want: &[&str]) {
    let want: Vec<KeyId> = want.iter().map(|r| KeyId::new(*r).unwrap()).collect();
    let what = format!("the edge to see replicas {want:?}");
    wait_until_async(&what, T, Duration::from_millis(20), || {
        let seen = live.ids();
        let done = seen == want;
        async move {
            done.then_some(())
                .ok_or_else(|| format!("it sees {seen:?}"))
        }
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
}

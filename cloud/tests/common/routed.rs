//! Helpers of the tests with replicas behind a router: a real `zenohd` on
//! loopback, zenoh configs on loopback, one query's every reply with the
//! key it came back on, and a bounded wait for the replicas the edge sees
//! alive.

use std::time::Duration;

use fly0_cloud::config::{ZenohMode, ZenohSettings};
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::keys::KeyId;

use fly0_tests::wait_until_async;

use super::{query, zenohd, T};

/// A real `zenohd` listening on plain TCP `127.0.0.1:port` (no scouting),
/// once it accepts connections; killed on drop.
pub async fn plain_zenohd(port: u16) -> tokio::process::Child {
    let router = tokio::process::Command::new(zenohd())
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .arg("--no-multicast-scouting")
        .env("RUST_LOG", "error")
        .stdout(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    wait_for_router(port).await;
    router
}

/// Waits (bounded) until a router accepts TCP connections on `port`.
pub async fn wait_for_router(port: u16) {
    let what = format!("zenohd to listen on 127.0.0.1:{port}");
    wait_until_async(&what, T, Duration::from_millis(5), || {
        tokio::net::TcpStream::connect(("127.0.0.1", port))
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
}

/// A queryable on `key` that answers every query at once with `who`.
pub async fn answering(
    session: &zenoh::Session,
    key: &str,
    who: &str,
) -> zenoh::query::Queryable<()> {
    let who = who.to_owned();
    session
        .declare_queryable(key.to_owned())
        .callback(move |query| {
            let who = who.clone();
            tokio::spawn(async move {
                let _ = query.reply(query.key_expr().clone(), who).await;
            });
        })
        .await
        .unwrap()
}

/// What a stand-in replica declares; dropped, it is gone.
pub struct StandInReplica {
    _plain: zenoh::query::Queryable<()>,
    _addressed: zenoh::query::Queryable<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// A stand-in replica on `session`, declared as `fly0-cloud serve` does:
/// the plain and the addressed grounding queryables, answering every query
/// at once with the replica's id (the link is under test, not the model),
/// and its liveliness token.
pub async fn stand_in_replica(session: &zenoh::Session, replica: &KeyId) -> StandInReplica {
    use fly0_proto::keys;
    let addressed = keys::grounding_at_replica_all_uavs(replica);
    StandInReplica {
        _plain: answering(session, keys::GROUNDING_ALL_UAVS, replica.as_str()).await,
        _addressed: answering(session, &addressed, replica.as_str()).await,
        _token: session
            .liveliness()
            .declare_token(keys::cloud_replica(replica))
            .await
            .unwrap(),
    }
}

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

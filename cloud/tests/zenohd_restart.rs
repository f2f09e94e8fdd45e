//! The router restarted under the fleet: a real `zenohd` is SIGKILLed, left
//! down for a second, and started again on the same port, while a replica
//! and an edge (both zenoh clients, as deployed) stay up.
//!
//! Checked, with zenoh's reconnection defaults and with the retry settings
//! the deploy files recommend (`retry_period_init_ms = 250`,
//! `retry_period_max_ms = 1000`):
//! * the first query sent the moment the router listens again, and the
//!   first sent the moment the edge sees the replica's token again — the
//!   moment zenoh 1.10 is reported to lose a query although its timeout is
//!   long — each end within their timeout (a reply, an error reply, or no
//!   reply), never later: the edge sees them as unanswered, not as a hang;
//! * the edge sees the replica's token again and a query is answered, both
//!   within a bound; the time they take is printed (the figures in
//!   `bench/RESULTS.md` come from this output).
#![allow(clippy::unwrap_used)]

mod common;

use std::time::{Duration, Instant};

use common::routed::{plain_zenohd, stand_in_replica};
use common::*;
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::keys::{self, KeyId};
use fly0_proto::{ZenohMode, ZenohSettings};
use fly0_tests::{free_tcp_port, wait_until_async};

/// A query's timeout here: the edge's query budget plus its link
/// allowance, as `ZenohIo::ask` sets it.
const QUERY_TIMEOUT: Duration = Duration::from_millis(2000);

fn id(s: &str) -> KeyId {
    KeyId::new(s).unwrap()
}

/// How one get ended (printed with `Debug`).
#[derive(Debug)]
enum Ended {
    Reply,
    ErrorReply(#[allow(dead_code)] String),
    NoReply,
}

async fn ask(edge: &zenoh::Session, key: &str) -> (Ended, Duration) {
    let t = Instant::now();
    let replies = within!(T, edge.get(key).timeout(QUERY_TIMEOUT)).unwrap();
    let mut ended = Ended::NoReply;
    while let Ok(reply) = within!(T, replies.recv_async()) {
        ended = match reply.result() {
            Ok(_) => Ended::Reply,
            Err(e) => Ended::ErrorReply(
                e.payload()
                    .try_to_string()
                    .map_or_else(|_| "?".into(), |s| s.into_owned()),
            ),
        };
    }
    (ended, t.elapsed())
}

/// One restart; the seconds from "listening again" until the edge sees the
/// replica and until a query is answered.
async fn restart(retry: Option<(u64, u64)>) -> (f64, f64) {
    let port = free_tcp_port().unwrap();
    let mut router = plain_zenohd(port).await;
    let settings = ZenohSettings {
        mode: ZenohMode::Client,
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        retry_period_init_ms: retry.map(|r| r.0),
        retry_period_max_ms: retry.map(|r| r.1),
        ..ZenohSettings::default()
    };
    let replica = within!(T, zenoh::open(settings.to_zenoh().unwrap())).unwrap();
    let cloud_a = id("cloud-a");
    let _replica = stand_in_replica(&replica, &cloud_a).await;
    let edge = within!(T, zenoh::open(settings.to_zenoh().unwrap())).unwrap();
    let (live, _watch) = LiveReplicas::watch(&edge).unwrap();
    let key = keys::grounding_at_replica(&id("uav-1"), &cloud_a);
    let answered = || async {
        match ask(&edge, &key).await {
            (Ended::Reply, _) => Ok(()),
            (other, _) => Err(format!("{other:?}")),
        }
    };
    wait_until_async("a first answer", T, Duration::from_millis(20), answered)
        .await
        .unwrap_or_else(|e| panic!("{e}"));

    // Down for a second, then up again on the same port.
    router.start_kill().unwrap();
    router.wait().await.unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    router = plain_zenohd(port).await;
    let up = Instant::now();
    let (first, took) = ask(&edge, &key).await;
    eprintln!("the query sent as the router came back: {first:?} after {took:?}");
    assert!(
        took <= QUERY_TIMEOUT + Duration::from_millis(500),
        "the first query after the restart hung for {took:?}"
    );
    let seen = {
        let what = "the edge to see the replica again";
        wait_until_async(what, T, Duration::from_millis(10), || {
            let ids = live.ids();
            async move {
                (!ids.is_empty())
                    .then(|| up.elapsed())
                    .ok_or(format!("{ids:?}"))
            }
        })
        .await
        .unwrap_or_else(|e| panic!("{e}"))
    };
    // The moment the replica's queryable is back: the query must end in
    // time, answered or not.
    let (back, took) = ask(&edge, &key).await;
    eprintln!("the query sent as the replica reappeared: {back:?} after {took:?}");
    assert!(
        took <= QUERY_TIMEOUT + Duration::from_millis(500),
        "the query sent as the replica reappeared hung for {took:?}"
    );
    wait_until_async(
        "an answer after the restart",
        T,
        Duration::from_millis(20),
        answered,
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let recovered = up.elapsed();
    within!(T, edge.close()).unwrap();
    within!(T, replica.close()).unwrap();
    router.start_kill().unwrap();
    (seen.as_secs_f64(), recovered.as_secs_f64())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_router_loses_no_query_to_a_hang_and_the_fleet_comes_back() {
    for (name, retry) in [
        ("zenoh's defaults", None),
        ("retry 250..1000 ms", Some((250, 1000))),
    ] {
        let (seen, answered) = restart(retry).await;
        eprintln!(
            "{name}: after a 1 s outage the edge saw the replica {seen:.2} s and had an \
             answer {answered:.2} s after the router listened again"
        );
    }
}

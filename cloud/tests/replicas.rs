//! Two replicas behind one zenoh router (an in-process router session, the
//! same routing code as `zenohd`; `zenohd_replicas.rs` runs the real one
//! with replica processes), each with its own model endpoint.
//!
//! * On the plain key every query is answered exactly once (both queryables
//!   are complete), by whichever replica zenoh picks.
//! * The edge's replica choice (`LiveReplicas`, rendezvous hashing over the
//!   liveliness tokens) sends each query to one replica's addressed key: each
//!   is answered once, by the replica it was sent to, and both take a share.
//! * When one replica closes, its token goes, and every later query goes to
//!   the other.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::routed::*;
use common::*;
use fly0_cloud::config::Config;
use fly0_cloud::{Grounder, Metrics, Service};
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::cloud_to_edge::Outcome;
use fly0_proto::keys::{self, KeyId};
use fly0_proto::ZenohMode;
use fly0_tests::free_tcp_port;

/// zenoh's timeout of the tests' gets.
const GET: Duration = Duration::from_secs(3);

fn replica_config(url: &str, replica: &str, port: u16) -> Config {
    let mut c = config(url, "Qwen/Qwen2.5-VL-7B-Instruct");
    c.replica = replica.into();
    c.zenoh.mode = fly0_cloud::config::ZenohMode::Client;
    c.zenoh.connect = vec![format!("tcp/127.0.0.1:{port}")];
    c.zenoh.listen = Vec::new();
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queries_spread_over_two_replicas_each_answered_once_and_survive_a_loss() {
    let model_a = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let model_b = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let port = free_tcp_port().unwrap();
    let router = within!(T, zenoh::open(zenoh_config(ZenohMode::Router, port))).unwrap();
    let start = |url: String, name: &'static str| async move {
        let config = replica_config(&url, name, port);
        let grounder =
            Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
        Service::open(&config, grounder).await.unwrap()
    };
    let a = within!(T, start(model_a.url(), "cloud-a"));
    let b = within!(T, start(model_b.url(), "cloud-b"));
    let edge = within!(T, zenoh::open(zenoh_config(ZenohMode::Client, port))).unwrap();
    let (live, _watch) = LiveReplicas::watch(&edge).unwrap();
    within!(T, wait_for_replicas(&live, &["cloud-a", "cloud-b"]));
    // Routing settles.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let uav = KeyId::new("uav-1").unwrap();
    let served = |m: &Fixture| m.seen().len();
    // The plain key: once each, by the replica zenoh picks.
    for id in 0..10 {
        let replies = within!(T, replies_on(&edge, &keys::grounding(&uav), id, GET)).ok;
        assert_eq!(replies.len(), 1, "answered exactly once: {replies:?}");
        assert_eq!(replies[0].1.request_id, id);
    }
    let plain = (served(&model_a), served(&model_b));
    eprintln!("plain key: cloud-a {}, cloud-b {}", plain.0, plain.1);
    assert_eq!(plain.0 + plain.1, 10);

    // The edge's choice: once each, by the owner, both take a share.
    for id in 100..140 {
        let key = live.key_for(&uav, id).unwrap();
        let replies = within!(T, replies_on(&edge, &key, id, GET)).ok;
        assert_eq!(replies.len(), 1, "answered exactly once: {replies:?}");
        let (reply_key, reply) = &replies[0];
        assert_eq!(reply_key, &key, "answered by the replica it was sent to");
        assert_eq!(reply.request_id, id);
        assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
    }
    let spread = (served(&model_a) - plain.0, served(&model_b) - plain.1);
    eprintln!("addressed: cloud-a {}, cloud-b {}", spread.0, spread.1);
    assert_eq!(spread.0 + spread.1, 40);
    assert!(spread.0 >= 8 && spread.1 >= 8, "load spread: {spread:?}");

    // cloud-a leaves: its token goes, and all later queries go to cloud-b.
    within!(T, a.close());
    within!(T, wait_for_replicas(&live, &["cloud-b"]));
    let before = served(&model_b);
    for id in 200..220 {
        let key = live.key_for(&uav, id).unwrap();
        assert_eq!(key, keys::grounding_at_replica(&uav, b.replica()));
        let replies = within!(T, replies_on(&edge, &key, id, GET)).ok;
        assert_eq!(replies.len(), 1, "answered exactly once: {replies:?}");
    }
    assert_eq!(served(&model_b) - before, 20);

    // A query addressed to the replica that left ends with no reply.
    let gone = keys::grounding_at_replica(&uav, &KeyId::new("cloud-a").unwrap());
    assert!(within!(T, replies_on(&edge, &gone, 300, GET)).ok.is_empty());

    within!(T, edge.close()).unwrap();
    within!(T, b.close());
    within!(T, router.close()).unwrap();
}

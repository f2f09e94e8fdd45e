//! Two replicas behind one zenoh router (an in-process router session, the
//! same routing code as `zenohd`), each with its own model endpoint: every
//! query is answered exactly once, both replicas are announced, and when one
//! is closed mid-run the other keeps serving.
//!
//! By default the queryables are complete and zenoh routes a default
//! (`BestMatching`) query to the first complete queryable it knows, so one
//! replica takes the load while both are up; with `shard_across_replicas`
//! both receive every query and the owner by rendezvous hashing answers, so
//! the load spreads. The split is printed.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use fly0_cloud::config::{Config, ZenohConfig};
use fly0_cloud::{Grounder, Metrics, Service};
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome};
use fly0_proto::keys;

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn zenoh(mode: &str, port: u16) -> zenoh::Config {
    let (connect, listen) = if mode == "router" {
        (Vec::new(), vec![format!("tcp/127.0.0.1:{port}")])
    } else {
        (vec![format!("tcp/127.0.0.1:{port}")], Vec::new())
    };
    ZenohConfig {
        mode: mode.into(),
        connect,
        listen,
        multicast_scouting: false,
        config_file: None,
    }
    .to_zenoh()
    .unwrap()
}

fn replica_config(url: &str, replica: &str, port: u16) -> Config {
    let mut c = config(url, "Qwen/Qwen2.5-VL-7B-Instruct");
    c.replica = replica.into();
    c.zenoh.mode = "client".into();
    c.zenoh.connect = vec![format!("tcp/127.0.0.1:{port}")];
    c.zenoh.listen = Vec::new();
    c
}

/// Every reply to one query (the get ends when all queryables are done).
async fn all_replies(
    edge: &zenoh::Session,
    payload: &[u8],
    attachment: &[u8],
) -> Vec<GroundingReply> {
    let replies = edge
        .get(keys::grounding(
            &fly0_proto::keys::KeyId::new("uav-1").unwrap(),
        ))
        .payload(payload.to_vec())
        .attachment(attachment.to_vec())
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push(GroundingReply::decode(&sample.payload().to_bytes()).unwrap());
        }
    }
    out
}

async fn live_replicas(edge: &zenoh::Session) -> Vec<String> {
    let tokens = edge.liveliness().get("fly0/cloud/replica/*").await.unwrap();
    let mut out = Vec::new();
    while let Ok(token) = tokens.recv_async().await {
        if let Ok(sample) = token.result() {
            out.push(sample.key_expr().as_str().to_owned());
        }
    }
    out.sort();
    out
}

async fn two_replicas(shard: bool) {
    let model_a = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let model_b = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let port = free_port();
    let router = within!(T, zenoh::open(zenoh("router", port))).unwrap();
    let start = |url: String, name: &'static str| async move {
        let mut config = replica_config(&url, name, port);
        config.service.shard_across_replicas = shard;
        let grounder =
            Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
        Service::open(&config, grounder).await.unwrap()
    };
    let a = within!(T, start(model_a.url(), "cloud-a"));
    let b = within!(T, start(model_b.url(), "cloud-b"));
    let edge = within!(T, zenoh::open(zenoh("client", port))).unwrap();

    let t = Instant::now();
    while within!(T, live_replicas(&edge))
        != ["fly0/cloud/replica/cloud-a", "fly0/cloud/replica/cloud-b"]
    {
        assert!(t.elapsed() < T, "replicas not announced");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // Routing and membership settle.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let queries: Vec<_> = (0..40).map(|id| query(id, 2000)).collect();
    for q in &queries {
        let (payload, attachment) = q.encode();
        let replies = within!(T, all_replies(&edge, payload, &attachment));
        assert_eq!(replies.len(), 1, "answered exactly once: {replies:?}");
        assert_eq!(replies[0].request_id, q.request_id());
        assert!(matches!(replies[0].outcome, Outcome::Grounded { .. }));
    }
    let (served_a, served_b) = (model_a.seen().len(), model_b.seen().len());
    assert_eq!(served_a + served_b, 40);
    eprintln!("shard={shard}: split while both are up: cloud-a {served_a}, cloud-b {served_b}");
    if shard {
        assert!(served_a > 0 && served_b > 0, "load spread");
    }

    // Close the replica that served more; the other takes over.
    let (survivor, survivor_model) = if served_a >= served_b {
        within!(T, a.close());
        (b, &model_b)
    } else {
        within!(T, b.close());
        (a, &model_a)
    };
    let before = survivor_model.seen().len();
    let t = Instant::now();
    let mut answered = 0;
    let mut id = 100;
    while answered < 10 {
        assert!(
            t.elapsed() < Duration::from_secs(15),
            "the survivor did not take over"
        );
        let q = query(id, 2000);
        let (payload, attachment) = q.encode();
        let replies = within!(T, all_replies(&edge, payload, &attachment));
        assert!(replies.len() <= 1, "answered more than once: {replies:?}");
        if replies.len() == 1 {
            assert!(matches!(replies[0].outcome, Outcome::Grounded { .. }));
            answered += 1;
            id += 1;
        } else {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    assert_eq!(survivor_model.seen().len() - before, 10);
    let live = within!(T, live_replicas(&edge));
    assert_eq!(live, [keys::cloud_replica(survivor.replica())]);

    within!(T, edge.close()).unwrap();
    within!(T, survivor.close());
    within!(T, router.close()).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn complete_replicas_answer_each_query_once_and_survive_a_loss() {
    two_replicas(false).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sharded_replicas_spread_the_load_and_survive_a_loss() {
    two_replicas(true).await;
}

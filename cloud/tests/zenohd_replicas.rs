//! Two `fly0-cloud serve` processes behind a real `zenohd` router (built by
//! `./ci.sh` with `cargo install zenohd`, found through `FLY0_ZENOHD`), each
//! with its own model endpoint, and the edge's replica choice as the client.
//!
//! Queries go out one after another while both replicas serve; one replica
//! is then killed (SIGKILL, no goodbye) while its model is working on a
//! query. Checked:
//! * no query is ever answered twice;
//! * while both are up, each query is answered by the replica it was sent
//!   to, and both take a share;
//! * the query in flight at the kill ends at once with no reply (the router
//!   finalises it; no timeout), only queries sent to the killed replica go
//!   unanswered, and once its token is gone every query is answered by the
//!   survivor.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Stdio;
use std::time::{Duration, Instant};

use common::routed::*;
use common::*;
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::cloud_to_edge::Outcome;
use fly0_proto::keys::{self, KeyId};
use fly0_proto::routing;
use fly0_proto::ZenohMode;
use fly0_tests::free_tcp_port;
use tokio::process::{Child, Command};

fn start_replica(name: &str, model_url: &str, router_port: u16) -> Child {
    Command::new(env!("CARGO_BIN_EXE_fly0-cloud"))
        .args(["serve", "--mllm-url", model_url])
        .args(["--model", "Qwen/Qwen2.5-VL-7B-Instruct"])
        .args(["--replica", name, "--mode", "client"])
        .args(["--connect", &format!("tcp/127.0.0.1:{router_port}")])
        .args(["--ops", ""])
        .env("RUST_LOG", "warn")
        .env_remove("FLY0_MLLM_URL")
        .env_remove("FLY0_MLLM_MODEL")
        .env_remove("FLY0_ZENOH_LISTEN")
        .env_remove("FLY0_ZENOH_CONNECT")
        .stdout(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap()
}

/// One query of the run: where it was sent and which replicas answered.
struct Sent {
    to: String,
    answered_by: Vec<String>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replica_behind_zenohd_loses_only_its_own_queries() {
    let uav = KeyId::new("uav-1").unwrap();
    let (cloud_a, cloud_b) = (
        KeyId::new("cloud-a").unwrap(),
        KeyId::new("cloud-b").unwrap(),
    );
    let both = [cloud_a.clone(), cloud_b.clone()];
    let owned_by_a = |id: u64| routing::owner(&both, &uav, id) == Some(&cloud_a);
    // cloud-a's model answers its share of the first 40 queries, then hangs.
    let share_a = (0..40).filter(|id| owned_by_a(*id)).count();
    let mut script_a = vec![Script::ok(vllm_ok(VALID)); share_a];
    script_a.push(Script::Hang);
    let model_a = Fixture::start(script_a).await;
    let model_b = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let port = free_tcp_port().unwrap();
    let mut router = plain_zenohd(port).await;
    let mut a = start_replica("cloud-a", &model_a.url(), port);
    let mut b = start_replica("cloud-b", &model_b.url(), port);

    let edge = within!(T, zenoh::open(zenoh_config(ZenohMode::Client, port))).unwrap();
    let (live, _watch) = LiveReplicas::watch(&edge).unwrap();
    within!(T, wait_for_replicas(&live, &["cloud-a", "cloud-b"]));
    tokio::time::sleep(Duration::from_millis(300)).await; // routing settles

    let at_a = keys::grounding_at_replica(&uav, &cloud_a);
    let at_b = keys::grounding_at_replica(&uav, &cloud_b);
    let mut sent: Vec<Sent> = Vec::new();
    let ask = |id: u64| {
        let key = live.key_for(&uav, id).unwrap();
        let edge = &edge;
        async move {
            let replies = within!(T, replies_on(edge, &key, id, Duration::from_secs(3))).ok;
            for (_, reply) in &replies {
                assert_eq!(reply.request_id, id);
                assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
            }
            Sent {
                to: key,
                answered_by: replies.into_iter().map(|(k, _)| k).collect(),
            }
        }
    };

    // Both up.
    for id in 0..40 {
        sent.push(ask(id).await);
    }
    for s in &sent {
        assert_eq!(s.answered_by, [s.to.as_str()], "once, by its replica");
    }
    assert_eq!(sent.iter().filter(|s| s.to == at_a).count(), share_a);
    eprintln!("both up: cloud-a {share_a}, cloud-b {} of 40", 40 - share_a);
    assert!(
        (8..=32).contains(&share_a),
        "load spread: cloud-a {share_a} of 40"
    );
    assert_eq!(model_a.seen().len() + model_b.seen().len(), 40);

    // A query to cloud-a reaches its model, which hangs; cloud-a is killed.
    let in_flight = (1000..).find(|id| owned_by_a(*id)).unwrap();
    assert_eq!(
        live.key_for(&uav, in_flight).as_deref(),
        Some(at_a.as_str())
    );
    let asked = {
        let (edge, key) = (edge.clone(), at_a.clone());
        tokio::spawn(
            async move { replies_on(&edge, &key, in_flight, Duration::from_secs(60)).await },
        )
    };
    let t = Instant::now();
    while model_a.seen().len() <= share_a {
        assert!(t.elapsed() < T, "the query did not reach cloud-a's model");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    a.start_kill().unwrap();
    let ended = within!(T, asked).unwrap();
    assert!(
        ended.ok.is_empty() && ended.errors.is_empty(),
        "ended with no reply, no timeout: {ended:?}"
    );

    // Queries keep going until 30 have been answered after the edge saw
    // cloud-a's token go.
    let mut id = in_flight + 1;
    let mut after_loss = 0;
    let t = Instant::now();
    while after_loss < 30 {
        assert!(t.elapsed() < T, "the survivor did not take over");
        let gone = live.ids() == [KeyId::new("cloud-b").unwrap()];
        let s = ask(id).await;
        if gone {
            assert_eq!(s.to, at_b, "sent to the survivor once cloud-a is gone");
            assert_eq!(s.answered_by, [at_b.as_str()], "answered by the survivor");
            after_loss += 1;
        }
        sent.push(s);
        id += 1;
    }
    let unanswered: Vec<&Sent> = sent.iter().filter(|s| s.answered_by.is_empty()).collect();
    eprintln!(
        "after the kill: the query in flight ended with no reply; {} later queries \
         unanswered, {} answered by cloud-b",
        unanswered.len(),
        after_loss
    );
    assert!(sent.iter().all(|s| s.answered_by.len() <= 1), "never twice");
    assert!(
        unanswered.iter().all(|s| s.to == at_a),
        "only queries sent to the killed replica are lost"
    );
    assert!(unanswered.len() <= 5, "{} lost", unanswered.len());
    // cloud-b's model saw exactly the queries cloud-b answered.
    let by_b = sent
        .iter()
        .filter(|s| s.answered_by == [at_b.as_str()])
        .count();
    assert_eq!(model_b.seen().len(), by_b);
    assert!(a.wait().await.is_ok());

    within!(T, edge.close()).unwrap();
    b.start_kill().unwrap();
    router.start_kill().unwrap();
}

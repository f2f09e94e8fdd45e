//! The service over real zenoh sessions in one process (peers on
//! 127.0.0.1, scouting off): a query as `proto/README.md` documents gets a
//! decoded reply; the replica's liveliness token is visible; a bad query is
//! answered with a typed rejection; a full service answers `overloaded`.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use fly0_cloud::config::{Config, ZenohSettings};
use fly0_cloud::service::{ask, Service};
use fly0_cloud::{Grounder, Metrics};
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};
use fly0_proto::keys::KeyId;
use fly0_tests::free_tcp_port;

fn service_config(url: &str, port: u16) -> Config {
    let mut c = config(url, "Qwen/Qwen2.5-VL-7B-Instruct");
    c.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    c.ops.listen = String::new();
    c
}

async fn client(port: u16) -> zenoh::Session {
    let z = ZenohSettings::peer_connecting_to(format!("tcp/127.0.0.1:{port}"));
    within!(T, zenoh::open(z.to_zenoh().unwrap())).unwrap()
}

/// Asks until routing is up (the first gets may find no queryable yet).
async fn ask_until_answered(
    session: &zenoh::Session,
    payload: &[u8],
    attachment: &[u8],
) -> GroundingReply {
    let uav = KeyId::new("uav-1").unwrap();
    let start = Instant::now();
    loop {
        match ask(
            session,
            &uav,
            payload.to_vec(),
            attachment.to_vec(),
            Duration::from_secs(3),
        )
        .await
        {
            Ok(reply) => return reply,
            Err(e) if start.elapsed() < Duration::from_secs(15) => {
                eprintln!("not yet: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("no reply over zenoh: {e}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_zenoh_query_gets_a_validated_reply() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let port = free_tcp_port().unwrap();
    let config = service_config(&server.url(), port);
    let grounder = Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
    let service = within!(T, Service::open(&config, grounder.clone())).unwrap();
    let edge = client(port).await;

    let good = query(42, 5000);
    let (payload, attachment) = good.encode();
    let reply = within!(T, ask_until_answered(&edge, payload, &attachment));
    assert_eq!(reply.request_id, 42);
    assert_eq!(reply.attempts, 1);
    match &reply.outcome {
        Outcome::Grounded {
            grounding,
            image,
            second,
        } => {
            assert_eq!(grounding.point().x, 448.0);
            assert_eq!((image.width, image.height), (896, 896));
            assert!(second.is_none());
        }
        other => panic!("{other:?}"),
    }

    // The replica announces itself.
    let start = Instant::now();
    loop {
        let tokens = within!(T, edge.liveliness().get("fly0/cloud/replica/*")).unwrap();
        if let Ok(token) = within!(T, tokens.recv_async()) {
            let key = token.result().unwrap().key_expr().as_str().to_owned();
            assert_eq!(key, "fly0/cloud/replica/cloud-1");
            break;
        }
        assert!(start.elapsed() < T, "no liveliness token");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // A wrong protocol version is a typed rejection, and the service stays up.
    let v2 = String::from_utf8(attachment.clone())
        .unwrap()
        .replace("\"v\":1", "\"v\":2");
    let reply = within!(T, ask_until_answered(&edge, payload, v2.as_bytes()));
    match &reply.outcome {
        Outcome::Rejected { reason, .. } => {
            assert_eq!(*reason, RejectionReason::UnsupportedVersion)
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(reply.request_id, 42);
    let reply = within!(T, ask_until_answered(&edge, payload, &attachment));
    assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
    assert_eq!(
        server.seen().len(),
        2,
        "the bad query never reached the model"
    );
    assert!(grounder
        .metrics()
        .render()
        .contains("fly0_cloud_queries_total 3\n"));

    within!(T, edge.close()).unwrap();
    within!(T, service.close());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_service_answers_overloaded_at_once() {
    let server = Fixture::start(vec![Script::Hang]).await;
    let port = free_tcp_port().unwrap();
    let mut config = service_config(&server.url(), port);
    config.service.max_concurrency = 1;
    config.service.queue_capacity = 0;
    let grounder = Arc::new(Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap());
    let service = within!(T, Service::open(&config, grounder.clone())).unwrap();
    let edge = client(port).await;

    // Routing up: a bad query is answered at once without taking a slot for long.
    let good = query(1, 1500);
    let (payload, attachment) = good.encode();
    let payload = payload.to_vec();
    within!(T, ask_until_answered(&edge, &payload, b"{}"));

    // The first query holds the only slot (the model hangs) …
    let first = {
        let edge = edge.clone();
        let (payload, attachment) = (payload.clone(), attachment.clone());
        tokio::spawn(async move {
            let uav = KeyId::new("uav-1").unwrap();
            ask(&edge, &uav, payload, attachment, Duration::from_secs(10)).await
        })
    };
    let start = Instant::now();
    while !grounder
        .metrics()
        .render()
        .contains("fly0_cloud_in_flight 1\n")
    {
        assert!(start.elapsed() < T, "the first query never started");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // … so the second is refused at once.
    let reply = within!(T, ask_until_answered(&edge, &payload, &attachment));
    match &reply.outcome {
        Outcome::Rejected { reason, .. } => assert_eq!(*reason, RejectionReason::Overloaded),
        other => panic!("{other:?}"),
    }
    assert_eq!(reply.attempts, 0);
    // The first ends at its deadline.
    let reply = within!(T, first).unwrap().unwrap();
    match &reply.outcome {
        Outcome::Rejected { reason, .. } => assert_eq!(*reason, RejectionReason::DeadlineExceeded),
        other => panic!("{other:?}"),
    }
    assert_eq!(grounder.metrics().rejected(RejectionReason::Overloaded), 1);

    within!(T, edge.close()).unwrap();
    within!(T, service.close());
}

//! The cloud's grounding pipeline (`fly0_cloud::Grounder`, its real HTTP
//! client) against the real `fly0-sim mllm` binary: a rendered frame of a
//! red car goes out as the query the edge would send, and the validated
//! grounding that comes back boxes the car. Also: the model-not-found
//! error of the server becomes a typed `model_error` rejection.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::Arc;

use common::mllm_server::{frame, start, MODEL};
use fly0_cloud::{Config, Grounder, Metrics};
use fly0_proto::cloud_to_edge::{Outcome, RejectionReason};
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::keys::KeyId;

fn query(jpeg: Vec<u8>, clause: &str) -> GroundingQuery {
    GroundingQuery::new(
        QueryRequest {
            uav: KeyId::new("uav-1").unwrap(),
            request_id: 42,
            clause: clause.into(),
            between: None,
            capture_stamp_nanos: 0,
            budget_ms: 10_000,
        },
        jpeg,
    )
    .unwrap()
}

fn grounder(url: String, model: &str) -> Grounder {
    let mut config = Config::default();
    config.mllm.url = url;
    config.mllm.model = model.into();
    Grounder::new(&config, None, Arc::new(Metrics::default())).unwrap()
}

/// One query through the grounder, on a runtime of its own, within 30 s.
fn ground(g: &Grounder, q: &GroundingQuery) -> fly0_cloud::Grounded {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        tokio::time::timeout(
            std::time::Duration::from_secs(30),
            g.ground(q, g.now_nanos()),
        )
        .await
        .expect("the grounder answers within 30 s")
    })
}

#[test]
fn the_cloud_grounds_a_rendered_frame_through_the_simulated_model() {
    let server = start(&[]);
    let (jpeg, truth) = frame();
    let g = grounder(format!("http://{}/v1", server.addr), MODEL);
    let q = query(jpeg, "fly to the front of the red car");
    let grounded = ground(&g, &q);
    assert_eq!(grounded.reply.request_id, 42);
    let Outcome::Grounded { grounding, .. } = grounded.reply.outcome else {
        panic!("{:?}", grounded.reply.outcome);
    };
    let p = grounding.point();
    let [x1, y1, x2, y2] = truth;
    assert!(
        p.x >= x1 - 20.0 && p.x <= x2 + 20.0 && p.y >= y1 - 20.0 && p.y <= y2 + 20.0,
        "point {p:?} is not on the car {truth:?}"
    );
    assert_eq!(grounding.relation(), fly0_proto::Relation::Front);
    assert!(grounded.reply.attempts >= 1);
}

#[test]
fn an_unknown_model_is_a_typed_model_error() {
    let server = start(&[]);
    let (jpeg, _) = frame();
    let g = grounder(format!("http://{}/v1", server.addr), "no-such-model");
    let q = query(jpeg, "fly to the red car");
    let grounded = ground(&g, &q);
    match grounded.reply.outcome {
        Outcome::Rejected { reason, detail } => {
            assert_eq!(reason, RejectionReason::ModelError);
            assert!(detail.contains("404"), "{detail}");
        }
        other => panic!("{other:?}"),
    }
}

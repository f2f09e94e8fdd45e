//! The grounding job driven in virtual time: a model that takes too long,
//! a 429 with `Retry-After`, the deadline in the middle of a repair, two
//! referents in parallel. Exact instants, no clock.

use std::sync::Arc;
use std::time::Duration;

use fly0_proto::cloud_to_edge::{Outcome, RejectionReason};
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::keys::KeyId;

use crate::job::{GroundingJob, ModelCall};
use crate::mllm::{CallError, HttpAnswer};
use crate::{Config, Grounder, Metrics};

const MS: i64 = 1_000_000;
const GOOD: &str =
    r#"{"point":[450,460],"box":[400,420,500,500],"relation":"none","confidence":0.8}"#;

fn grounder() -> Grounder {
    let mut config = Config::default();
    config.mllm.model = "Qwen/Qwen2.5-VL-32B-Instruct".into();
    // Not called: the job's driver here is virtual time.
    #[derive(Debug)]
    struct UnusedEndpointForTests;
    impl crate::mllm::ChatEndpoint for UnusedEndpointForTests {
        fn post(&self, _body: Vec<u8>) -> crate::mllm::ChatFuture<'_> {
            Box::pin(std::future::ready(Err(CallError::Connect("unused".into()))))
        }
        fn url(&self) -> &str {
            "in-process"
        }
        fn scrub(&self, text: &str) -> String {
            text.to_owned()
        }
    }
    Grounder::with_endpoint(
        &config,
        Arc::new(UnusedEndpointForTests),
        Arc::new(Metrics::default()),
    )
    .unwrap()
}

fn query(budget_ms: u32, between: Option<[String; 2]>) -> GroundingQuery {
    GroundingQuery::new(
        QueryRequest {
            uav: KeyId::new("uav-1").unwrap(),
            request_id: 7,
            clause: "fly to the red car".into(),
            between,
            capture_stamp_nanos: 0,
            budget_ms,
        },
        header_only_jpeg_for_tests(896, 896),
    )
    .unwrap()
}

fn ok(text: &str) -> Result<HttpAnswer, CallError> {
    let body = serde_json::json!({
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                     "finish_reason": "stop"}]
    });
    Ok(HttpAnswer {
        status: 200,
        body: body.to_string().into_bytes(),
        retry_after: None,
    })
}

fn rejection(outcome: &Outcome) -> (RejectionReason, &str) {
    match outcome {
        Outcome::Rejected { reason, detail } => (*reason, detail.as_str()),
        other => panic!("expected a rejection, got {other:?}"),
    }
}

fn one_call(calls: Vec<ModelCall>) -> ModelCall {
    assert_eq!(calls.len(), 1, "{calls:?}");
    calls.into_iter().next().unwrap()
}

/// A model that answers well, but only after 900 ms of a 500 ms budget:
/// the call is abandoned at the deadline, to the nanosecond, and the late
/// answer is ignored.
#[test]
fn a_slow_model_is_abandoned_at_the_deadline_and_its_late_answer_ignored() {
    let g = grounder();
    let mut model = |_: &[u8]| (ok(GOOD), 900 * MS);
    let (grounded, at) = g.ground_in_virtual_time(&query(500, None), 1_000 * MS, &mut model);
    assert_eq!(at, 1_500 * MS);
    let (reason, detail) = rejection(&grounded.reply.outcome);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
    assert!(detail.contains("abandoned"), "{detail}");
    assert_eq!(grounded.reply.attempts, 1);
    assert_eq!(grounded.reply.timings.total_us, 500_000);
    assert_eq!(grounded.reply.timings.model_us, 500_000);

    let mut job = GroundingJob::new(g.pipeline(), &query(500, None), 0);
    let call = one_call(job.poll(g.pipeline(), 0).calls);
    let done = job.poll(g.pipeline(), 500 * MS).done.unwrap();
    assert_eq!(
        rejection(&done.reply.outcome).0,
        RejectionReason::DeadlineExceeded
    );
    assert!(!job.awaits(call.id));
    assert!(!job.on_answer(g.pipeline(), 900 * MS, call.id, ok(GOOD)));
    assert!(job.is_finished() && job.poll(g.pipeline(), 901 * MS).done.is_none());
}

/// A 429 with `Retry-After: 0.2` waits 200 ms (longer than the 50 ms
/// backoff), then calls again and grounds.
#[test]
fn a_429_waits_for_its_retry_after_then_calls_again() {
    let g = grounder();
    let mut job = GroundingJob::new(g.pipeline(), &query(1_000, None), 0);
    let first = one_call(job.poll(g.pipeline(), 0).calls);
    let busy = Ok(HttpAnswer {
        status: 429,
        body: br#"{"error":{"message":"slow down"}}"#.to_vec(),
        retry_after: Some(Duration::from_millis(200)),
    });
    assert!(job.on_answer(g.pipeline(), 10 * MS, first.id, busy));
    let waiting = job.poll(g.pipeline(), 10 * MS);
    assert!(waiting.calls.is_empty());
    assert_eq!(waiting.wake_at, Some(210 * MS));
    assert!(job.poll(g.pipeline(), 209 * MS).calls.is_empty());
    let second = one_call(job.poll(g.pipeline(), 210 * MS).calls);
    assert_eq!(second.body, first.body, "the same prompt and image again");
    assert!(job.on_answer(g.pipeline(), 260 * MS, second.id, ok(GOOD)));
    let done = job.poll(g.pipeline(), 260 * MS).done.unwrap();
    assert!(matches!(done.reply.outcome, Outcome::Grounded { .. }));
    assert_eq!(done.reply.attempts, 2);
    assert_eq!(
        done.reply.timings.model_us, 60_000,
        "10 ms + 50 ms of calls"
    );
    assert_eq!(g.metrics().retries(), 1);
}

/// An invalid answer at 300 ms of 500 starts the repair (text only); the
/// repair is still out at 500 ms and is abandoned. An invalid answer with
/// less than the least model budget (20 ms) left sheds the repair.
#[test]
fn the_deadline_cuts_a_repair_or_sheds_it() {
    let g = grounder();
    let mut job = GroundingJob::new(g.pipeline(), &query(500, None), 0);
    let first = one_call(job.poll(g.pipeline(), 0).calls);
    assert!(job.on_answer(
        g.pipeline(),
        300 * MS,
        first.id,
        ok("the car is at 450, 460")
    ));
    let repair = one_call(job.poll(g.pipeline(), 300 * MS).calls);
    let text = String::from_utf8(repair.body).unwrap();
    assert!(!text.contains("image_url"), "the repair sends no image");
    assert!(job.poll(g.pipeline(), 499 * MS).done.is_none());
    let done = job.poll(g.pipeline(), 500 * MS).done.unwrap();
    let (reason, detail) = rejection(&done.reply.outcome);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
    assert!(detail.contains("model call 2 abandoned"), "{detail}");

    let mut job = GroundingJob::new(g.pipeline(), &query(500, None), 0);
    let first = one_call(job.poll(g.pipeline(), 0).calls);
    assert!(job.on_answer(g.pipeline(), 490 * MS, first.id, ok("no json here")));
    let done = job.poll(g.pipeline(), 490 * MS).done.unwrap();
    let (reason, detail) = rejection(&done.reply.outcome);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
    assert!(detail.contains("ran out after 1 model call"), "{detail}");
}

/// A query too old on arrival is rejected without a model call.
#[test]
fn a_query_with_no_time_left_is_shed_before_any_call() {
    let g = grounder();
    let mut job = GroundingJob::new(g.pipeline(), &query(10, None), 0);
    let poll = job.poll(g.pipeline(), 0);
    assert!(poll.calls.is_empty());
    let (reason, _) = rejection(&poll.done.unwrap().reply.outcome);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
}

/// "Between" asks for both referents at once; the reply waits for both.
#[test]
fn two_referents_are_asked_in_parallel() {
    let g = grounder();
    let between = Some(["the red car".to_owned(), "the tree".to_owned()]);
    let mut job = GroundingJob::new(g.pipeline(), &query(1_000, between), 0);
    let calls = job.poll(g.pipeline(), 0).calls;
    assert_eq!(calls.len(), 2);
    assert!(job.on_answer(g.pipeline(), 100 * MS, calls[1].id, ok(GOOD)));
    assert!(job.poll(g.pipeline(), 100 * MS).done.is_none());
    assert!(job.on_answer(g.pipeline(), 200 * MS, calls[0].id, ok(GOOD)));
    let done = job.poll(g.pipeline(), 200 * MS).done.unwrap();
    assert!(
        matches!(
            done.reply.outcome,
            Outcome::Grounded {
                second: Some(_),
                ..
            }
        ),
        "{:?}",
        done.reply.outcome
    );
    assert_eq!(done.reply.timings.model_us, 300_000, "100 ms + 200 ms");
}

/// A server error after the attempts are used up is a model error that
/// says how many calls were made.
#[test]
fn transient_errors_give_up_after_the_attempts() {
    let g = grounder();
    let mut model = |_: &[u8]| {
        let answer = Ok(HttpAnswer {
            status: 503,
            body: b"overloaded".to_vec(),
            retry_after: None,
        });
        (answer, 5 * MS)
    };
    let (grounded, at) = g.ground_in_virtual_time(&query(1_000, None), 0, &mut model);
    let (reason, detail) = rejection(&grounded.reply.outcome);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("gave up after 3 call(s)"), "{detail}");
    // 3 calls of 5 ms, backoffs of 50 and 100 ms.
    assert_eq!(at, 165 * MS);
}

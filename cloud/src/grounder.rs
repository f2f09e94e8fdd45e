//! The grounding pipeline: one query in, one reply out.
//!
//! ```text
//! decode (proto) ─▶ deadline check ─▶ prompt + JPEG data URL ─▶ model call ─┐
//!                                     ▲ JSON-mode fallback (no wait)        │
//!                                     └ 429/5xx/transport: backoff ◀────────┤
//! reply ◀─ proto parser ◀─ coordinate profile ◀─ answer text ◀──────────────┘
//!            └ invalid: one schema-repair call (text, error, schema only)
//! ```
//!
//! Every path ends in a [`GroundingReply`]: a validated grounding, or a typed
//! rejection with a detail. The pipeline itself is the sans-I/O
//! [`GroundingJob`] (built on [`crate::deadline`],
//! [`crate::json_mode`], [`crate::profile`], [`crate::chat`]); the
//! [`Grounder`] holds what jobs share (the endpoint's JSON-mode state, the
//! profile, the retry policy, the metrics) and drives a job with the wall
//! clock and the HTTP adapter in [`Grounder::ground`].

use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::task::Poll;
use std::time::Instant;

use fly0_proto::cloud_to_edge::{GroundingReply, RejectionReason};
use fly0_proto::edge_to_cloud::{GroundingQuery, MAX_ATTACHMENT_BYTES};
use fly0_proto::keys::uav_of_grounding_key;
use fly0_proto::{ImageSize, WireError};

use crate::config::{ApiKey, Config};
use crate::deadline::nanos_to_duration;
use crate::error::Result;
use crate::job::{CallId, GroundingJob, VirtualModel};
use crate::json_mode::JsonMode;
use crate::metrics::Metrics;
use crate::mllm::{CallError, ChatEndpoint, ChatFuture, HttpAnswer, MllmClient};
use crate::pipeline::Pipeline;
use crate::profile::CoordinateProfile;
use crate::reply::{CallStats, Rejection};

pub use crate::reply::Grounded;

/// The grounding service's core: the [`Pipeline`] every job shares, the
/// service clock, and the drivers that run a [`GroundingJob`].
#[derive(Debug)]
pub struct Grounder {
    pipeline: Pipeline,
    origin: Instant,
}

impl Grounder {
    /// A grounder for the configured endpoint.
    pub fn new(config: &Config, key: Option<ApiKey>, metrics: Arc<Metrics>) -> Result<Self> {
        config.validate()?;
        let client = MllmClient::new(&config.mllm, key)?;
        Self::with_endpoint(config, Arc::new(client), metrics)
    }

    /// A grounder that posts to `endpoint` instead of the configured URL
    /// (an in-process model); everything else comes from `config`.
    pub fn with_endpoint(
        config: &Config,
        endpoint: Arc<dyn ChatEndpoint>,
        metrics: Arc<Metrics>,
    ) -> Result<Self> {
        Ok(Grounder {
            pipeline: Pipeline::new(config, endpoint, metrics)?,
            origin: Instant::now(),
        })
    }

    /// What the jobs share.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// The service clock: nanoseconds since this grounder was built.
    pub fn now_nanos(&self) -> i64 {
        i64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(i64::MAX)
    }

    /// The model name.
    pub fn model(&self) -> &str {
        self.pipeline.model()
    }

    /// The coordinate profile in use.
    pub fn profile(&self) -> CoordinateProfile {
        self.pipeline.profile()
    }

    /// The JSON mode the next call will use.
    pub fn json_mode(&self) -> JsonMode {
        self.pipeline.json_mode()
    }

    /// The metrics.
    pub fn metrics(&self) -> &Arc<Metrics> {
        self.pipeline.metrics()
    }

    /// The model-server endpoint.
    pub fn endpoint(&self) -> &str {
        self.pipeline.client().url()
    }

    /// Answers a query as it came over zenoh: `key` is the key it was asked
    /// on, `payload` the JPEG, `attachment` the JSON metadata, and
    /// `receipt_nanos` when it arrived ([`Grounder::now_nanos`]).
    pub async fn answer(
        &self,
        key: &str,
        payload: &[u8],
        attachment: Option<&[u8]>,
        receipt_nanos: i64,
    ) -> Grounded {
        match decode_query(key, payload, attachment) {
            Ok(query) => self.ground(&query, receipt_nanos).await,
            Err((request_id, rejection)) => {
                self.metrics().query();
                tracing::debug!(request_id, reason = rejection.reason.as_str(), detail = %rejection.detail, "bad query");
                let reply = self.pipeline.reply(
                    request_id,
                    receipt_nanos,
                    self.now_nanos(),
                    &CallStats::default(),
                    Err(rejection),
                    ImageSize::GROUNDING,
                );
                self.metrics().reply(&reply);
                Grounded {
                    reply,
                    connection_failed: false,
                }
            }
        }
    }

    /// The `overloaded` reply to a query the service has no room for.
    pub fn overloaded(&self, attachment: Option<&[u8]>, receipt_nanos: i64) -> GroundingReply {
        self.metrics().query();
        let rejection = Rejection::new(
            RejectionReason::Overloaded,
            "the service is at capacity (every slot busy, queue full)",
        );
        let request_id = attachment.and_then(lenient_request_id).unwrap_or(0);
        let reply = self.pipeline.reply(
            request_id,
            receipt_nanos,
            self.now_nanos(),
            &CallStats::default(),
            Err(rejection),
            ImageSize::GROUNDING,
        );
        self.metrics().reply(&reply);
        reply
    }

    /// Grounds a decoded query received at `receipt_nanos`: the
    /// [`GroundingJob`] driven with the wall clock ([`Grounder::now_nanos`])
    /// and the endpoint. Calls the job no longer waits for (abandoned at
    /// the deadline) are dropped, which cancels their requests.
    pub async fn ground(&self, query: &GroundingQuery, receipt_nanos: i64) -> Grounded {
        let pipeline = &self.pipeline;
        let mut job = GroundingJob::new(pipeline, query, receipt_nanos);
        let mut calls: HashMap<CallId, ChatFuture<'_>> = HashMap::new();
        loop {
            let poll = job.poll(pipeline, self.now_nanos());
            if let Some(grounded) = poll.done {
                return grounded;
            }
            for call in poll.calls {
                calls.insert(call.id, pipeline.client().post(call.body));
            }
            calls.retain(|id, _| job.awaits(*id));
            let wait = nanos_to_duration(poll.wake_at.unwrap_or(0) - self.now_nanos());
            let mut sleep = std::pin::pin!(tokio::time::sleep(wait));
            let answered = std::future::poll_fn(|cx| {
                for (id, call) in calls.iter_mut() {
                    if let Poll::Ready(answer) = call.as_mut().poll(cx) {
                        return Poll::Ready(Some((*id, answer)));
                    }
                }
                match sleep.as_mut().poll(cx) {
                    Poll::Ready(()) => Poll::Ready(None),
                    Poll::Pending => Poll::Pending,
                }
            })
            .await;
            if let Some((id, answer)) = answered {
                calls.remove(&id);
                job.on_answer(pipeline, self.now_nanos(), id, answer);
            }
        }
    }

    /// Grounds `query`, received at `receipt_nanos`, with `model` in
    /// virtual time: the same job as [`Grounder::ground`], its waits and
    /// the model's latencies skipped rather than slept (the simulator's
    /// lock-step flights, and tests). Returns the reply and the instant it
    /// was ready.
    pub fn ground_in_virtual_time(
        &self,
        query: &GroundingQuery,
        receipt_nanos: i64,
        model: &mut impl VirtualModel,
    ) -> (Grounded, i64) {
        let pipeline = &self.pipeline;
        let mut job = GroundingJob::new(pipeline, query, receipt_nanos);
        let mut now = receipt_nanos;
        // Answers on their way: (arrives at, call, answer).
        let mut coming: Vec<(i64, CallId, std::result::Result<HttpAnswer, CallError>)> = Vec::new();
        loop {
            let poll = job.poll(pipeline, now);
            if let Some(grounded) = poll.done {
                return (grounded, now);
            }
            for call in poll.calls {
                let (answer, latency) = model.answer(&call.body);
                coming.push((now.saturating_add(latency.max(0)), call.id, answer));
            }
            coming.retain(|(_, id, _)| job.awaits(*id));
            // The job always names a wake-up while unfinished (its deadline
            // at the latest), so time moves on every turn.
            let wake_at = poll.wake_at.unwrap_or(now);
            let first = coming
                .iter()
                .enumerate()
                .min_by_key(|(_, (at, _, _))| *at)
                .map(|(i, (at, _, _))| (i, *at));
            match first {
                Some((index, at)) if at <= wake_at => {
                    let (at, id, answer) = coming.remove(index);
                    now = now.max(at);
                    job.on_answer(pipeline, now, id, answer);
                }
                _ => now = now.max(wake_at),
            }
        }
    }
}

/// Decodes a query, or the rejection to answer it with (and the request id
/// read leniently from the metadata, 0 when unreadable).
fn decode_query(
    key: &str,
    payload: &[u8],
    attachment: Option<&[u8]>,
) -> Result<GroundingQuery, (u64, Rejection)> {
    let Some(attachment) = attachment else {
        return Err((
            0,
            Rejection::new(
                RejectionReason::BadQuery,
                "the query has no attachment (the JSON metadata)",
            ),
        ));
    };
    let request_id = lenient_request_id(attachment).unwrap_or(0);
    let query = GroundingQuery::decode(payload, attachment).map_err(|error| {
        let reason = match error {
            WireError::UnsupportedVersion { .. } => RejectionReason::UnsupportedVersion,
            _ => RejectionReason::BadQuery,
        };
        (request_id, Rejection::new(reason, error.to_string()))
    })?;
    if uav_of_grounding_key(key).as_ref() != Some(query.uav()) {
        return Err((
            request_id,
            Rejection::new(
                RejectionReason::BadQuery,
                format!(
                    "the query names uav {:?} but was asked on {key:?}",
                    query.uav().as_str()
                ),
            ),
        ));
    }
    Ok(query)
}

/// `request_id` from query metadata that may be invalid otherwise (so a
/// rejection can still name the request).
pub fn lenient_request_id(attachment: &[u8]) -> Option<u64> {
    if attachment.len() > MAX_ATTACHMENT_BYTES {
        return None;
    }
    serde_json::from_slice::<serde_json::Value>(attachment)
        .ok()?
        .get("request_id")?
        .as_u64()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_proto::cloud_to_edge::Outcome;
    use fly0_proto::edge_to_cloud::QueryRequest;
    use fly0_proto::jpeg::header_only_jpeg_for_tests;
    use fly0_proto::keys::KeyId;
    use std::sync::Mutex;

    fn query(uav: &str) -> (Vec<u8>, Vec<u8>) {
        let q = GroundingQuery::new(
            QueryRequest {
                uav: KeyId::new(uav).unwrap(),
                request_id: 7,
                clause: "fly to the red car".into(),
                between: None,
                capture_stamp_nanos: 0,
                budget_ms: 1000,
            },
            header_only_jpeg_for_tests(896, 896),
        )
        .unwrap();
        let (payload, attachment) = q.encode();
        (payload.to_vec(), attachment)
    }

    #[test]
    fn queries_are_decoded_or_rejected_with_a_reason() {
        let (payload, attachment) = query("uav-1");
        let key = "fly0/uav/uav-1/grounding";
        assert!(decode_query(key, &payload, Some(&attachment)).is_ok());
        let (id, r) =
            decode_query("fly0/uav/uav-2/grounding", &payload, Some(&attachment)).unwrap_err();
        assert_eq!((id, r.reason), (7, RejectionReason::BadQuery));
        let (id, r) = decode_query(key, &payload, None).unwrap_err();
        assert_eq!((id, r.reason), (0, RejectionReason::BadQuery));
        let (id, r) = decode_query(key, b"not a jpeg", Some(&attachment)).unwrap_err();
        assert_eq!((id, r.reason), (7, RejectionReason::BadQuery));
        let v2 = String::from_utf8(attachment.clone())
            .unwrap()
            .replace("\"v\":1", "\"v\":2");
        let (id, r) = decode_query(key, &payload, Some(v2.as_bytes())).unwrap_err();
        assert_eq!((id, r.reason), (7, RejectionReason::UnsupportedVersion));
        let empty = String::from_utf8(attachment)
            .unwrap()
            .replace("fly to the red car", " ");
        let (_, r) = decode_query(key, &payload, Some(empty.as_bytes())).unwrap_err();
        assert_eq!(r.reason, RejectionReason::BadQuery);
        assert!(r.detail.contains("clause"), "{}", r.detail);
    }

    /// An in-process endpoint that answers from a script, in order, and
    /// keeps the bodies it was sent (a test double for a model).
    #[derive(Debug)]
    struct ScriptedEndpointForTests {
        answers: Mutex<Vec<&'static str>>,
        bodies: Mutex<Vec<String>>,
    }

    impl ChatEndpoint for ScriptedEndpointForTests {
        fn post(&self, body: Vec<u8>) -> crate::mllm::ChatFuture<'_> {
            self.bodies
                .lock()
                .unwrap()
                .push(String::from_utf8(body).unwrap());
            let text = self.answers.lock().unwrap().remove(0);
            let body = serde_json::json!({
                "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                             "finish_reason": "stop"}]
            });
            Box::pin(std::future::ready(Ok(crate::mllm::HttpAnswer {
                status: 200,
                body: body.to_string().into_bytes(),
                retry_after: None,
            })))
        }

        fn url(&self) -> &str {
            "in-process"
        }

        fn scrub(&self, text: &str) -> String {
            text.to_owned()
        }
    }

    #[test]
    fn an_in_process_endpoint_gets_the_same_prompt_parse_and_repair_path() {
        let endpoint = Arc::new(ScriptedEndpointForTests {
            answers: Mutex::new(vec![
                "Sure! The car is here: {\"point\": [450, 460]",
                "{\"point\":[450,460],\"box\":[400,420,500,500],\"relation\":\"none\",\"confidence\":0.8}",
            ]),
            bodies: Mutex::new(Vec::new()),
        });
        let mut config = Config::default();
        config.mllm.model = "Qwen/Qwen2.5-VL-32B-Instruct".into();
        let metrics = Arc::new(Metrics::default());
        let grounder = Grounder::with_endpoint(&config, endpoint.clone(), metrics).unwrap();
        assert_eq!(grounder.endpoint(), "in-process");
        let (payload, attachment) = query("uav-1");
        let q = decode_query("fly0/uav/uav-1/grounding", &payload, Some(&attachment)).unwrap();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let grounded = runtime.block_on(grounder.ground(&q, grounder.now_nanos()));
        assert_eq!(grounded.reply.attempts, 2, "one call and one repair");
        let Outcome::Grounded { grounding, .. } = grounded.reply.outcome else {
            panic!("{:?}", grounded.reply.outcome);
        };
        assert_eq!((grounding.point().x, grounding.point().y), (450.0, 460.0));
        let bodies = endpoint.bodies.lock().unwrap();
        assert!(bodies[0].contains("fly to the red car") && bodies[0].contains("image_url"));
        assert!(
            !bodies[1].contains("image_url"),
            "the repair sends no image"
        );
    }
}

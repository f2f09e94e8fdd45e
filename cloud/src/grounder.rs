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
//! rejection with a detail. The decisions are made by the sans-I/O modules
//! ([`crate::deadline`], [`crate::json_mode`], [`crate::profile`],
//! [`crate::chat`]); this module strings them together around the HTTP
//! adapter and the clock.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason, Timings};
use fly0_proto::edge_to_cloud::{GroundingQuery, MAX_ATTACHMENT_BYTES};
use fly0_proto::keys::uav_of_grounding_key;
use fly0_proto::prompt::{grounding_prompt, repair_prompt};
use fly0_proto::{Grounding, ImageSize, WireError};

use crate::chat::{jpeg_data_url, parse_answer, ChatRequest};
use crate::config::{ApiKey, Config};
use crate::deadline::{nanos_to_us, Deadline, RetryPolicy};
use crate::error::Result;
use crate::json_mode::{classify, error_message, Failure, JsonMode, Negotiation};
use crate::metrics::{CallResult, Metrics};
use crate::mllm::{CallError, ChatEndpoint, MllmClient};
use crate::profile::CoordinateProfile;

/// A reply and what a caller may want to know beyond it.
#[derive(Debug, Clone, PartialEq)]
pub struct Grounded {
    /// The reply to send.
    pub reply: GroundingReply,
    /// No connection to the model server could be made at all (the one-shot
    /// CLI exits 2 for it rather than 3).
    pub connection_failed: bool,
}

/// A typed rejection on its way into a reply.
#[derive(Debug, Clone, PartialEq)]
struct Rejection {
    reason: RejectionReason,
    detail: String,
}

impl Rejection {
    fn new(reason: RejectionReason, detail: impl Into<String>) -> Self {
        Rejection {
            reason,
            detail: detail.into(),
        }
    }
}

/// What the model calls of one query cost.
#[derive(Debug, Default)]
struct CallStats {
    attempts: u32,
    model_nanos: i64,
    first_call_nanos: Option<i64>,
    connect_failures: u32,
    answers: u32,
}

impl CallStats {
    fn merge(&mut self, other: CallStats) {
        self.attempts += other.attempts;
        self.model_nanos += other.model_nanos;
        self.first_call_nanos = match (self.first_call_nanos, other.first_call_nanos) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.connect_failures += other.connect_failures;
        self.answers += other.answers;
    }
}

/// The grounding service's core: model client, JSON-mode state of the
/// endpoint, coordinate profile, retry policy and metrics.
#[derive(Debug)]
pub struct Grounder {
    client: Arc<dyn ChatEndpoint>,
    model: String,
    profile: CoordinateProfile,
    negotiation: Mutex<Negotiation>,
    retry: RetryPolicy,
    min_call: Duration,
    max_tokens: u32,
    metrics: Arc<Metrics>,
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
        config.validate()?;
        let mllm = &config.mllm;
        let negotiation = Negotiation::new(mllm.json_mode);
        metrics.set_json_mode(negotiation.mode());
        Ok(Grounder {
            client: endpoint,
            model: mllm.model.clone(),
            profile: mllm.coordinates.resolve(&mllm.model, mllm.qwen_resize()),
            negotiation: Mutex::new(negotiation),
            retry: config.retry.policy(),
            min_call: Duration::from_millis(config.service.min_model_budget_ms),
            max_tokens: mllm.max_tokens,
            metrics,
            origin: Instant::now(),
        })
    }

    /// The service clock: nanoseconds since this grounder was built.
    pub fn now_nanos(&self) -> i64 {
        i64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(i64::MAX)
    }

    /// The model name.
    pub fn model(&self) -> &str {
        &self.model
    }

    /// The coordinate profile in use.
    pub fn profile(&self) -> CoordinateProfile {
        self.profile
    }

    /// The JSON mode the next call will use.
    pub fn json_mode(&self) -> JsonMode {
        self.negotiation.lock().map_or(JsonMode::None, |n| n.mode())
    }

    /// The metrics.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// The model-server endpoint.
    pub fn endpoint(&self) -> &str {
        self.client.url()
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
                self.metrics.query();
                tracing::debug!(request_id, reason = rejection.reason.as_str(), detail = %rejection.detail, "bad query");
                let reply = self.reply(
                    request_id,
                    receipt_nanos,
                    &CallStats::default(),
                    Err(rejection),
                    ImageSize::GROUNDING,
                );
                self.metrics.reply(&reply);
                Grounded {
                    reply,
                    connection_failed: false,
                }
            }
        }
    }

    /// The `overloaded` reply to a query the service has no room for.
    pub fn overloaded(&self, attachment: Option<&[u8]>, receipt_nanos: i64) -> GroundingReply {
        self.metrics.query();
        let rejection = Rejection::new(
            RejectionReason::Overloaded,
            "the service is at capacity (every slot busy, queue full)",
        );
        let request_id = attachment.and_then(lenient_request_id).unwrap_or(0);
        let reply = self.reply(
            request_id,
            receipt_nanos,
            &CallStats::default(),
            Err(rejection),
            ImageSize::GROUNDING,
        );
        self.metrics.reply(&reply);
        reply
    }

    /// Grounds a decoded query received at `receipt_nanos`.
    pub async fn ground(&self, query: &GroundingQuery, receipt_nanos: i64) -> Grounded {
        self.metrics.query();
        let deadline = Deadline::from_budget(receipt_nanos, query.budget_ms());
        let image = query.image_size();
        let mut stats = CallStats::default();
        let now = self.now_nanos();
        let result = if deadline.too_late_for(now, self.min_call) {
            Err(Rejection::new(
                RejectionReason::DeadlineExceeded,
                format!(
                    "{} ms of the {} ms budget were gone before the model could be called",
                    deadline.elapsed_us(now) / 1000,
                    query.budget_ms()
                ),
            ))
        } else {
            let url = jpeg_data_url(query.jpeg());
            match query.between() {
                None => self
                    .referent(query.clause(), None, &url, image, &deadline, &mut stats)
                    .await
                    .map(|g| (g, None)),
                Some([first, second]) => {
                    let mut other = CallStats::default();
                    let (a, b) = tokio::join!(
                        self.referent(
                            query.clause(),
                            Some(first.as_str()),
                            &url,
                            image,
                            &deadline,
                            &mut stats
                        ),
                        self.referent(
                            query.clause(),
                            Some(second.as_str()),
                            &url,
                            image,
                            &deadline,
                            &mut other
                        ),
                    );
                    stats.merge(other);
                    match (a, b) {
                        (Ok(a), Ok(b)) => Ok((a, Some(b))),
                        (Err(e), _) | (_, Err(e)) => Err(e),
                    }
                }
            }
        };
        if let Err(rejection) = &result {
            tracing::debug!(
                request_id = query.request_id(),
                uav = %query.uav(),
                reason = rejection.reason.as_str(),
                detail = %rejection.detail,
                "rejected"
            );
        }
        let connection_failed = stats.connect_failures > 0 && stats.answers == 0;
        let reply = self.reply(query.request_id(), receipt_nanos, &stats, result, image);
        self.metrics.reply(&reply);
        Grounded {
            reply,
            connection_failed,
        }
    }

    fn reply(
        &self,
        request_id: u64,
        receipt_nanos: i64,
        stats: &CallStats,
        result: Result<(Grounding, Option<Grounding>), Rejection>,
        image: ImageSize,
    ) -> GroundingReply {
        let end = self.now_nanos();
        let total_us = nanos_to_us(end - receipt_nanos);
        let timings = Timings {
            queue_us: stats
                .first_call_nanos
                .map_or(total_us, |t| nanos_to_us(t - receipt_nanos)),
            model_us: nanos_to_us(stats.model_nanos),
            total_us,
        };
        let outcome = match result {
            Ok((grounding, second)) => Outcome::Grounded {
                image,
                grounding,
                second,
            },
            Err(Rejection { reason, detail }) => Outcome::Rejected { reason, detail },
        };
        GroundingReply {
            request_id,
            model: self.model.clone(),
            attempts: stats.attempts,
            timings,
            outcome,
        }
    }

    /// Grounds one referent: the call, the parse, at most one repair.
    async fn referent(
        &self,
        clause: &str,
        referent: Option<&str>,
        image_url: &str,
        image: ImageSize,
        deadline: &Deadline,
        stats: &mut CallStats,
    ) -> Result<Grounding, Rejection> {
        let prompt = grounding_prompt(clause, referent, image);
        let text = self
            .complete(&prompt, Some(image_url), deadline, stats)
            .await?;
        let error = match self.profile.parse(&text, image) {
            Ok(grounding) => return Ok(grounding),
            Err(error) => error,
        };
        self.metrics.invalid_output(error.kind());
        self.metrics.repair_retry();
        tracing::debug!(kind = error.kind(), %error, "invalid model output; one schema-repair retry");
        let shown = self.profile.error_in_model_units(&error, image);
        let repair = repair_prompt(&text, &shown);
        let text = self.complete(&repair, None, deadline, stats).await?;
        self.profile.parse(&text, image).map_err(|error| {
            self.metrics.invalid_output(error.kind());
            Rejection::new(
                RejectionReason::InvalidOutput,
                format!("after the schema-repair retry: {error}"),
            )
        })
    }

    /// One prompt to answer text: JSON-mode fallback, transient retries with
    /// backoff, everything within the deadline.
    async fn complete(
        &self,
        prompt: &str,
        image_url: Option<&str>,
        deadline: &Deadline,
        stats: &mut CallStats,
    ) -> Result<String, Rejection> {
        let mut mode = self.json_mode();
        let mut failures = 0u32;
        let mut fallbacks = 0usize;
        loop {
            let now = self.now_nanos();
            if deadline.too_late_for(now, self.min_call) {
                return Err(Rejection::new(
                    RejectionReason::DeadlineExceeded,
                    format!("the budget ran out after {} model call(s)", stats.attempts),
                ));
            }
            let body = ChatRequest {
                model: &self.model,
                prompt,
                image_data_url: image_url,
                mode,
                max_tokens: self.max_tokens,
            }
            .body();
            stats.attempts += 1;
            stats.first_call_nanos.get_or_insert(now);
            let outcome =
                tokio::time::timeout(deadline.remaining(now), self.client.post(body)).await;
            stats.model_nanos += self.now_nanos() - now;
            let (detail, retry_after) = match outcome {
                Err(_elapsed) => {
                    self.metrics.call(CallResult::Abandoned);
                    return Err(Rejection::new(
                        RejectionReason::DeadlineExceeded,
                        format!("model call {} abandoned at the deadline", stats.attempts),
                    ));
                }
                Ok(Err(error)) => {
                    self.metrics.call(CallResult::TransportError);
                    if matches!(error, CallError::Connect(_)) {
                        stats.connect_failures += 1;
                    }
                    (error.to_string(), None)
                }
                Ok(Ok(answer)) if (200..300).contains(&answer.status) => {
                    stats.answers += 1;
                    match parse_answer(&answer.body) {
                        Ok(parsed) => {
                            self.metrics.call(CallResult::Ok);
                            if let Ok(mut n) = self.negotiation.lock() {
                                n.on_answer(mode);
                            }
                            if parsed.finish_reason.as_deref() == Some("length") {
                                tracing::debug!("model answer cut by max_tokens");
                            }
                            return Ok(parsed.text);
                        }
                        Err(error) => {
                            self.metrics.call(CallResult::TransportError);
                            (format!("HTTP {}: {error}", answer.status), None)
                        }
                    }
                }
                Ok(Ok(answer)) => {
                    stats.answers += 1;
                    self.metrics.call(CallResult::HttpError);
                    let detail = format!(
                        "HTTP {} from the model server: {}",
                        answer.status,
                        self.client.scrub(&error_message(&answer.body))
                    );
                    match classify(answer.status, &answer.body, mode) {
                        Failure::ModeUnsupported if fallbacks < JsonMode::ALL.len() => {
                            let next = self
                                .negotiation
                                .lock()
                                .ok()
                                .and_then(|mut n| n.on_unsupported(mode));
                            match next {
                                Some(next) => {
                                    if next != mode {
                                        self.metrics.fallback();
                                        self.metrics.set_json_mode(next);
                                        tracing::info!(from = mode.as_str(), to = next.as_str(), %detail, "model server refused the JSON mode; falling back");
                                    }
                                    mode = next;
                                    fallbacks += 1;
                                    continue;
                                }
                                None => {
                                    return Err(Rejection::new(RejectionReason::ModelError, detail))
                                }
                            }
                        }
                        Failure::Retryable => (detail, answer.retry_after),
                        Failure::ModeUnsupported | Failure::Fatal => {
                            return Err(Rejection::new(RejectionReason::ModelError, detail))
                        }
                    }
                }
            };
            failures += 1;
            let now = self.now_nanos();
            match self
                .retry
                .next_delay(failures, retry_after, now, deadline, self.min_call)
            {
                Some(delay) => {
                    self.metrics.retry();
                    tokio::time::sleep(delay).await;
                    mode = self.json_mode();
                }
                None => {
                    return Err(Rejection::new(
                        RejectionReason::ModelError,
                        format!("{detail} (gave up after {} call(s))", stats.attempts),
                    ))
                }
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
    use fly0_proto::edge_to_cloud::QueryRequest;
    use fly0_proto::jpeg::header_only_jpeg_for_tests;
    use fly0_proto::keys::KeyId;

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

    #[test]
    fn stats_merge_adds_up() {
        let mut a = CallStats {
            attempts: 1,
            model_nanos: 10,
            first_call_nanos: Some(5),
            connect_failures: 0,
            answers: 1,
        };
        a.merge(CallStats {
            attempts: 2,
            model_nanos: 20,
            first_call_nanos: Some(3),
            connect_failures: 1,
            answers: 0,
        });
        assert_eq!(
            (a.attempts, a.model_nanos, a.first_call_nanos),
            (3, 30, Some(3))
        );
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

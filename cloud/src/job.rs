//! One query's grounding as a sans-I/O state machine: prompt → model call
//! → parse → at most one schema repair, with the JSON-mode fallback,
//! backoff and retry on 429/5xx/transport errors, and the deadline's
//! shedding (no call started with less than the least model budget left)
//! and abandonment (a call still out at the deadline is given up).
//!
//! Time and the model calls are inputs and outputs, as in the edge's PX4
//! session: [`GroundingJob::poll`] takes `now` and hands out the calls to
//! make and when to poll again; [`GroundingJob::on_answer`] takes a call's
//! answer and when it came. The job never reads a clock, sleeps or posts.
//! Two drivers run it, both in [`crate::grounder`]: the service's
//! `Grounder::ground` with the wall clock and the HTTP client, and
//! `Grounder::ground_in_virtual_time` with a [`VirtualModel`] that says
//! how long each answer took (the simulator's lock-step flights, and the
//! tests). What the jobs of one endpoint share is the [`Pipeline`].
//!
//! ```text
//!  new ─▶ lane per referent (two for "between", in parallel)
//!   lane: Ready ─poll─▶ Calling{id} ─on_answer─▶ text ─parse─▶ Done(grounding)
//!           ▲  │            │  429/5xx/transport: Waiting{until} ──┐   │ invalid, first time:
//!           │  │            │  mode refused: Ready (next mode)     │   └▶ repair prompt, Ready
//!           │  └ too late ──┼──────────────────────────────▶ Done(deadline_exceeded)
//!           └───────────────┴ deadline passes while Calling ─▶ Done(abandoned)
//!  every lane Done ─▶ the reply (first lane's error wins), once
//! ```

use std::time::Duration;

use fly0_proto::cloud_to_edge::RejectionReason;
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::prompt::{grounding_prompt, repair_prompt};
use fly0_proto::{Grounding, ImageSize};

use crate::chat::{jpeg_data_url, parse_answer};
use crate::deadline::Deadline;
use crate::json_mode::{classify, error_message, Failure, JsonMode};
use crate::metrics::CallResult;
use crate::mllm::{CallError, HttpAnswer};
use crate::pipeline::Pipeline;
use crate::reply::{CallStats, Grounded, Rejection};

/// Names one model call of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CallId(u32);

/// A model call to make: post `body` and hand the answer to
/// [`GroundingJob::on_answer`] with `id`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCall {
    /// The call.
    pub id: CallId,
    /// The chat-completions JSON body.
    pub body: Vec<u8>,
}

/// What a poll asks of the driver.
#[derive(Debug, Default)]
pub struct JobPoll {
    /// Calls to start now.
    pub calls: Vec<ModelCall>,
    /// Poll again at this instant at the latest (none once done).
    pub wake_at: Option<i64>,
    /// The reply, on the poll that finishes the job (once).
    pub done: Option<Grounded>,
}

#[derive(Debug, Clone, PartialEq)]
enum Stage {
    /// The grounding prompt, with the image.
    Ground,
    /// The one schema-repair prompt (text, error, schema; no image).
    Repair,
}

#[derive(Debug, Clone, PartialEq)]
enum LaneState {
    /// A call is to be made at the next poll.
    Ready,
    /// A call is out.
    Calling { id: CallId, sent_at: i64 },
    /// Backing off until `until` after a transient failure.
    Waiting { until: i64 },
    /// Finished.
    Done(Result<Grounding, Rejection>),
}

/// One referent's prompt and where it stands.
#[derive(Debug, Clone)]
struct Lane {
    prompt: String,
    stage: Stage,
    mode: JsonMode,
    /// Transient failures of the current prompt.
    failures: u32,
    /// JSON-mode fallbacks of the current prompt.
    fallbacks: usize,
    state: LaneState,
}

impl Lane {
    fn new(prompt: String, mode: JsonMode) -> Self {
        Lane {
            prompt,
            stage: Stage::Ground,
            mode,
            failures: 0,
            fallbacks: 0,
            state: LaneState::Ready,
        }
    }

    fn done(&mut self, result: Result<Grounding, Rejection>) {
        self.state = LaneState::Done(result);
    }
}

/// One query being grounded (see the module documentation).
#[derive(Debug)]
pub struct GroundingJob {
    request_id: u64,
    image: ImageSize,
    image_url: String,
    budget_ms: u32,
    deadline: Deadline,
    lanes: Vec<Lane>,
    stats: CallStats,
    next_call: u32,
    started: bool,
    finished: bool,
}

impl GroundingJob {
    /// A job for `query` received at `receipt_nanos` (the driver's clock).
    pub fn new(pipeline: &Pipeline, query: &GroundingQuery, receipt_nanos: i64) -> Self {
        pipeline.metrics().query();
        let image = query.image_size();
        let mode = pipeline.json_mode();
        let lane = |referent: Option<&str>| {
            Lane::new(grounding_prompt(query.clause(), referent, image), mode)
        };
        let lanes = match query.between() {
            None => vec![lane(None)],
            Some([first, second]) => vec![lane(Some(first)), lane(Some(second))],
        };
        GroundingJob {
            request_id: query.request_id(),
            image,
            image_url: jpeg_data_url(query.jpeg()),
            budget_ms: query.budget_ms(),
            deadline: Deadline::from_budget(receipt_nanos, query.budget_ms()),
            lanes,
            stats: CallStats::default(),
            next_call: 0,
            started: false,
            finished: false,
        }
    }

    /// The query's deadline.
    pub fn deadline(&self) -> Deadline {
        self.deadline
    }

    /// Whether the job still waits for call `id` (a driver drops the
    /// others: abandoned at the deadline).
    pub fn awaits(&self, id: CallId) -> bool {
        self.lanes
            .iter()
            .any(|l| matches!(l.state, LaneState::Calling { id: i, .. } if i == id))
    }

    /// Whether the reply has been handed out.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Does what is due at `now`: abandons calls past the deadline, ends
    /// waits, starts calls (or sheds them when too little time is left),
    /// and hands out the reply once every referent is done.
    pub fn poll(&mut self, pipeline: &Pipeline, now: i64) -> JobPoll {
        let mut out = JobPoll::default();
        if self.finished {
            return out;
        }
        let min_call = pipeline.min_call();
        if !self.started {
            self.started = true;
            if self.deadline.too_late_for(now, min_call) {
                let rejection = Rejection::new(
                    RejectionReason::DeadlineExceeded,
                    format!(
                        "{} ms of the {} ms budget were gone before the model could be called",
                        self.deadline.elapsed_us(now) / 1000,
                        self.budget_ms
                    ),
                );
                for lane in &mut self.lanes {
                    lane.done(Err(rejection.clone()));
                }
            }
        }
        for index in 0..self.lanes.len() {
            match self.lanes[index].state {
                LaneState::Calling { sent_at, .. } if now >= self.deadline.expires_nanos => {
                    self.stats.model_nanos += now - sent_at;
                    pipeline.metrics().call(CallResult::Abandoned);
                    let detail = format!(
                        "model call {} abandoned at the deadline",
                        self.stats.attempts
                    );
                    self.lanes[index].done(Err(Rejection::new(
                        RejectionReason::DeadlineExceeded,
                        detail,
                    )));
                }
                LaneState::Waiting { until } if now >= until => {
                    let lane = &mut self.lanes[index];
                    lane.mode = pipeline.json_mode();
                    lane.state = LaneState::Ready;
                }
                _ => {}
            }
            if self.lanes[index].state == LaneState::Ready {
                if let Some(call) = self.start_call(pipeline, index, now) {
                    out.calls.push(call);
                }
            }
        }
        if self
            .lanes
            .iter()
            .all(|l| matches!(l.state, LaneState::Done(_)))
        {
            self.finished = true;
            out.done = Some(self.reply(pipeline, now));
            return out;
        }
        let waits = self.lanes.iter().filter_map(|l| match l.state {
            LaneState::Waiting { until } => Some(until),
            _ => None,
        });
        out.wake_at = Some(waits.fold(self.deadline.expires_nanos, i64::min));
        out
    }

    /// The answer to call `id`, received at `now`. An answer to a call the
    /// job no longer waits for (abandoned) is ignored; false then.
    pub fn on_answer(
        &mut self,
        pipeline: &Pipeline,
        now: i64,
        id: CallId,
        answer: Result<HttpAnswer, CallError>,
    ) -> bool {
        let Some(index) = self
            .lanes
            .iter()
            .position(|l| matches!(l.state, LaneState::Calling { id: i, .. } if i == id))
        else {
            tracing::debug!(?id, "answer to a call no longer awaited: ignored");
            return false;
        };
        if let LaneState::Calling { sent_at, .. } = self.lanes[index].state {
            self.stats.model_nanos += now - sent_at;
        }
        let metrics = pipeline.metrics();
        let mode = self.lanes[index].mode;
        let (detail, retry_after) = match answer {
            Err(error) => {
                metrics.call(CallResult::TransportError);
                if matches!(error, CallError::Connect(_)) {
                    self.stats.connect_failures += 1;
                }
                (error.to_string(), None)
            }
            Ok(answer) if (200..300).contains(&answer.status) => {
                self.stats.answers += 1;
                match parse_answer(&answer.body) {
                    Ok(parsed) => {
                        metrics.call(CallResult::Ok);
                        pipeline.on_mode_answered(mode);
                        if parsed.finish_reason.as_deref() == Some("length") {
                            tracing::debug!("model answer cut by max_tokens");
                        }
                        self.on_text(pipeline, index, &parsed.text);
                        return true;
                    }
                    Err(error) => {
                        metrics.call(CallResult::TransportError);
                        (format!("HTTP {}: {error}", answer.status), None)
                    }
                }
            }
            Ok(answer) => {
                self.stats.answers += 1;
                metrics.call(CallResult::HttpError);
                let detail = format!(
                    "HTTP {} from the model server: {}",
                    answer.status,
                    pipeline.scrub(&error_message(&answer.body))
                );
                match classify(answer.status, &answer.body, mode) {
                    Failure::ModeUnsupported
                        if self.lanes[index].fallbacks < JsonMode::ALL.len() =>
                    {
                        match pipeline.on_mode_refused(mode, &detail) {
                            Some(next) => {
                                let lane = &mut self.lanes[index];
                                lane.mode = next;
                                lane.fallbacks += 1;
                                lane.state = LaneState::Ready;
                            }
                            None => self.lanes[index]
                                .done(Err(Rejection::new(RejectionReason::ModelError, detail))),
                        }
                        return true;
                    }
                    Failure::Retryable => (detail, answer.retry_after),
                    Failure::ModeUnsupported | Failure::Fatal => {
                        self.lanes[index]
                            .done(Err(Rejection::new(RejectionReason::ModelError, detail)));
                        return true;
                    }
                }
            }
        };
        self.on_transient(pipeline, index, now, detail, retry_after);
        true
    }

    fn start_call(&mut self, pipeline: &Pipeline, index: usize, now: i64) -> Option<ModelCall> {
        if self.deadline.too_late_for(now, pipeline.min_call()) {
            let detail = format!(
                "the budget ran out after {} model call(s)",
                self.stats.attempts
            );
            self.lanes[index].done(Err(Rejection::new(
                RejectionReason::DeadlineExceeded,
                detail,
            )));
            return None;
        }
        let lane = &self.lanes[index];
        let image_url = (lane.stage == Stage::Ground).then_some(self.image_url.as_str());
        let body = pipeline.request_body(&lane.prompt, image_url, lane.mode);
        let id = CallId(self.next_call);
        self.next_call += 1;
        self.stats.attempts += 1;
        self.stats.first_call_nanos.get_or_insert(now);
        self.lanes[index].state = LaneState::Calling { id, sent_at: now };
        Some(ModelCall { id, body })
    }

    /// A transient failure: back off and call again, or give up.
    fn on_transient(
        &mut self,
        pipeline: &Pipeline,
        index: usize,
        now: i64,
        detail: String,
        retry_after: Option<Duration>,
    ) {
        let lane = &mut self.lanes[index];
        lane.failures += 1;
        let delay = pipeline.retry_policy().next_delay(
            lane.failures,
            retry_after,
            now,
            &self.deadline,
            pipeline.min_call(),
        );
        match delay {
            Some(delay) => {
                pipeline.metrics().retry();
                let nanos = i64::try_from(delay.as_nanos()).unwrap_or(i64::MAX);
                lane.state = LaneState::Waiting {
                    until: now.saturating_add(nanos),
                };
            }
            None => {
                let detail = format!("{detail} (gave up after {} call(s))", self.stats.attempts);
                lane.done(Err(Rejection::new(RejectionReason::ModelError, detail)));
            }
        }
    }

    /// The model's text: parsed, or repaired once.
    fn on_text(&mut self, pipeline: &Pipeline, index: usize, text: &str) {
        let profile = pipeline.profile();
        let metrics = pipeline.metrics();
        let image = self.image;
        let lane = &mut self.lanes[index];
        match (profile.parse(text, image), &lane.stage) {
            (Ok(grounding), _) => lane.done(Ok(grounding)),
            (Err(error), Stage::Ground) => {
                metrics.invalid_output(error.kind());
                metrics.repair_retry();
                tracing::debug!(kind = error.kind(), %error, "invalid model output; one schema-repair retry");
                let shown = profile.error_in_model_units(&error, image);
                // A new prompt: its own transient retries and fallbacks.
                *lane = Lane {
                    stage: Stage::Repair,
                    ..Lane::new(repair_prompt(text, &shown), pipeline.json_mode())
                };
            }
            (Err(error), Stage::Repair) => {
                metrics.invalid_output(error.kind());
                lane.done(Err(Rejection::new(
                    RejectionReason::InvalidOutput,
                    format!("after the schema-repair retry: {error}"),
                )));
            }
        }
    }

    fn reply(&self, pipeline: &Pipeline, now: i64) -> Grounded {
        let mut results = self.lanes.iter().map(|l| match &l.state {
            LaneState::Done(result) => result.clone(),
            // Unreachable: the reply is built once every lane is done.
            _ => Err(Rejection::new(RejectionReason::ModelError, "unfinished")),
        });
        let first = results
            .next()
            .unwrap_or_else(|| Err(Rejection::new(RejectionReason::ModelError, "no referent")));
        let result = match (first, results.next()) {
            (Ok(a), None) => Ok((a, None)),
            (Ok(a), Some(Ok(b))) => Ok((a, Some(b))),
            (Err(e), _) | (_, Some(Err(e))) => Err(e),
        };
        if let Err(rejection) = &result {
            tracing::debug!(
                request_id = self.request_id,
                reason = rejection.reason.as_str(),
                detail = %rejection.detail,
                "rejected"
            );
        }
        let connection_failed = self.stats.connect_failures > 0 && self.stats.answers == 0;
        let reply = pipeline.reply(
            self.request_id,
            self.deadline.receipt_nanos,
            now,
            &self.stats,
            result,
            self.image,
        );
        pipeline.metrics().reply(&reply);
        Grounded {
            reply,
            connection_failed,
        }
    }
}

/// A model in virtual time: the answer to one body, and how long it took
/// (ns). Calls of one job may overlap (two referents).
pub trait VirtualModel {
    /// Answers `body`.
    fn answer(&mut self, body: &[u8]) -> (Result<HttpAnswer, CallError>, i64);
}

impl<F> VirtualModel for F
where
    F: FnMut(&[u8]) -> (Result<HttpAnswer, CallError>, i64),
{
    fn answer(&mut self, body: &[u8]) -> (Result<HttpAnswer, CallError>, i64) {
        self(body)
    }
}

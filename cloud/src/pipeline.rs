//! What every grounding job of one model endpoint shares: the endpoint
//! (for its URL and its secret scrubbing), the model name, the coordinate
//! profile, the JSON-mode negotiation (one refusal teaches every job), the
//! retry policy, the least model budget, and the metrics. Sans-I/O: the
//! endpoint is never called here.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use fly0_proto::cloud_to_edge::GroundingReply;
use fly0_proto::{Grounding, ImageSize};

use crate::chat::ChatRequest;
use crate::config::Config;
use crate::deadline::RetryPolicy;
use crate::error::Result;
use crate::json_mode::{JsonMode, Negotiation};
use crate::metrics::Metrics;
use crate::mllm::ChatEndpoint;
use crate::profile::CoordinateProfile;
use crate::reply::{build_reply, CallStats, Rejection};

/// The shared state of the jobs of one endpoint.
#[derive(Debug)]
pub struct Pipeline {
    client: Arc<dyn ChatEndpoint>,
    model: String,
    profile: CoordinateProfile,
    negotiation: Mutex<Negotiation>,
    retry: RetryPolicy,
    min_call: Duration,
    max_tokens: u32,
    metrics: Arc<Metrics>,
}

impl Pipeline {
    /// The pipeline of `endpoint`, configured by `config` (validated here).
    pub fn new(
        config: &Config,
        endpoint: Arc<dyn ChatEndpoint>,
        metrics: Arc<Metrics>,
    ) -> Result<Self> {
        config.validate()?;
        let mllm = &config.mllm;
        let negotiation = Negotiation::new(mllm.json_mode);
        metrics.set_json_mode(negotiation.mode());
        Ok(Pipeline {
            client: endpoint,
            model: mllm.model.clone(),
            profile: mllm.coordinates.resolve(&mllm.model, mllm.qwen_resize()),
            negotiation: Mutex::new(negotiation),
            retry: config.retry.policy(),
            min_call: Duration::from_millis(config.service.min_model_budget_ms),
            max_tokens: mllm.max_tokens,
            metrics,
        })
    }

    /// The endpoint the calls go to.
    pub fn client(&self) -> &Arc<dyn ChatEndpoint> {
        &self.client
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

    pub(crate) fn reply(
        &self,
        request_id: u64,
        receipt_nanos: i64,
        end_nanos: i64,
        stats: &CallStats,
        result: Result<(Grounding, Option<Grounding>), Rejection>,
        image: ImageSize,
    ) -> GroundingReply {
        build_reply(
            &self.model,
            request_id,
            receipt_nanos,
            end_nanos,
            stats,
            result,
            image,
        )
    }

    /// The least time worth giving a model call.
    pub(crate) fn min_call(&self) -> Duration {
        self.min_call
    }

    /// The retry policy of transient failures.
    pub(crate) fn retry_policy(&self) -> &RetryPolicy {
        &self.retry
    }

    /// `text` without secrets (the endpoint's API key).
    pub(crate) fn scrub(&self, text: &str) -> String {
        self.client.scrub(text)
    }

    /// A chat-completions body for `prompt` (with the image, if given).
    pub(crate) fn request_body(
        &self,
        prompt: &str,
        image_data_url: Option<&str>,
        mode: JsonMode,
    ) -> Vec<u8> {
        ChatRequest {
            model: &self.model,
            prompt,
            image_data_url,
            mode,
            max_tokens: self.max_tokens,
        }
        .body()
    }

    /// The endpoint answered a call made in `mode`.
    pub(crate) fn on_mode_answered(&self, mode: JsonMode) {
        if let Ok(mut n) = self.negotiation.lock() {
            n.on_answer(mode);
        }
    }

    /// The endpoint refused `mode`: the mode to call with next, or none
    /// left. Shared by every job, so one refusal teaches them all.
    pub(crate) fn on_mode_refused(&self, mode: JsonMode, detail: &str) -> Option<JsonMode> {
        let next = self
            .negotiation
            .lock()
            .ok()
            .and_then(|mut n| n.on_unsupported(mode))?;
        if next != mode {
            self.metrics.fallback();
            self.metrics.set_json_mode(next);
            tracing::info!(from = mode.as_str(), to = next.as_str(), %detail, "model server refused the JSON mode; falling back");
        }
        Some(next)
    }
}

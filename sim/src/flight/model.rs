//! The simulated MLLM behind the cloud's grounder in lock-step runs: an
//! in-process model that answers at once and says how long the answer
//! would have taken, so that the cloud's [`GroundingJob`] runs in virtual
//! time ([`ground_in_virtual_time`]): its deadline shedding, abandonment,
//! repair and retry timing are the service's, with no copy here.
//!
//! [`GroundingJob`]: fly0_cloud::GroundingJob
//! [`ground_in_virtual_time`]: fly0_cloud::Grounder::ground_in_virtual_time

use fly0_cloud::mllm::{CallError, ChatEndpoint, ChatFuture, HttpAnswer};
use fly0_cloud::VirtualModel;

use crate::mllm::{SimMllm, SimResponse};

/// The model the lock-step grounder asks.
#[derive(Debug)]
pub struct LockstepModel {
    mllm: SimMllm,
}

impl LockstepModel {
    /// Wraps a simulated model.
    pub fn new(mllm: SimMllm) -> Self {
        LockstepModel { mllm }
    }

    /// The model's name, as its `/v1/models` reports it.
    pub fn model(&self) -> &str {
        self.mllm.model()
    }
}

fn http(response: SimResponse) -> HttpAnswer {
    HttpAnswer {
        status: response.status,
        body: response.body,
        retry_after: None,
    }
}

/// In virtual time: the answer and its modelled latency.
impl VirtualModel for &LockstepModel {
    fn answer(&mut self, body: &[u8]) -> (Result<HttpAnswer, CallError>, i64) {
        let response = self.mllm.respond(body);
        let latency = response.latency_nanos.max(0);
        (Ok(http(response)), latency)
    }
}

/// As an endpoint (the grounder's constructor wants one; the lock-step
/// flight drives the grounder in virtual time, not through `post`).
impl ChatEndpoint for LockstepModel {
    fn post(&self, body: Vec<u8>) -> ChatFuture<'_> {
        Box::pin(std::future::ready(Ok(http(self.mllm.respond(&body)))))
    }

    fn url(&self) -> &str {
        "in-process://fly0-sim/mllm"
    }

    fn scrub(&self, text: &str) -> String {
        text.to_owned()
    }
}

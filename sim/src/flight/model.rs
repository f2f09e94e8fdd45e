//! The simulated MLLM behind the cloud's grounder in lock-step runs: an
//! in-process [`ChatEndpoint`] that answers at once and adds up, in virtual
//! time, the latency each answer would have taken.

use std::sync::atomic::{AtomicI64, Ordering};

use fly0_cloud::mllm::{ChatEndpoint, ChatFuture, HttpAnswer};
use fly0_edge::time::Nanos;

use crate::mllm::SimMllm;

/// The endpoint the lock-step grounder posts to.
#[derive(Debug)]
pub struct LockstepModel {
    mllm: SimMllm,
    spent_nanos: AtomicI64,
}

impl LockstepModel {
    /// Wraps a simulated model.
    pub fn new(mllm: SimMllm) -> Self {
        LockstepModel {
            mllm,
            spent_nanos: AtomicI64::new(0),
        }
    }

    /// The model's name, as its `/v1/models` reports it.
    pub fn model(&self) -> &str {
        self.mllm.model()
    }

    /// The modelled latency of every answer since the last call.
    pub fn take_spent(&self) -> Nanos {
        self.spent_nanos.swap(0, Ordering::Relaxed)
    }
}

impl ChatEndpoint for LockstepModel {
    fn post(&self, body: Vec<u8>) -> ChatFuture<'_> {
        let response = self.mllm.respond(&body);
        self.spent_nanos
            .fetch_add(response.latency_nanos.max(0), Ordering::Relaxed);
        Box::pin(std::future::ready(Ok(HttpAnswer {
            status: response.status,
            body: response.body,
            retry_after: None,
        })))
    }

    fn url(&self) -> &str {
        "in-process://fly0-sim/mllm"
    }

    fn scrub(&self, text: &str) -> String {
        text.to_owned()
    }
}

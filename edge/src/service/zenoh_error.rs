//! The one error of a zenoh call, shared by the session's declarations
//! ([`super::zenoh_io`]) and the replica watch ([`super::replicas`]).

use thiserror::Error;

/// A zenoh call failed.
#[derive(Debug, Error)]
#[error("zenoh: {what}: {detail}")]
pub struct IoError {
    /// What was attempted.
    pub what: &'static str,
    /// zenoh's message.
    pub detail: String,
}

pub(crate) fn io_error(what: &'static str) -> impl FnOnce(zenoh::Error) -> IoError {
    move |e| IoError {
        what,
        detail: e.to_string(),
    }
}

//! The crate's error type: what can stop the service from starting or a
//! one-shot call from being made. Everything that goes wrong *while answering a
//! query* becomes a typed rejection in the reply instead (see
//! [`crate::grounder`]).

/// Result alias for the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Why the service (or a one-shot call) could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The config file, an environment override or a flag is invalid: the
    /// field, its value and the rule it breaks.
    #[error("invalid config: {0}")]
    Config(#[from] fly0_proto::ConfigError),
    /// Reading a file or binding a socket failed.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// The HTTP client could not be built.
    #[error("http client: {0}")]
    Http(String),
    /// Zenoh could not open a session or declare an entity.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

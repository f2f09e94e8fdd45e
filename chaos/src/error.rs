//! The crate's error type. Every variant maps to one HTTP status on the API.

/// Result alias for the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the proxy, its API or its configuration.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No proxy has this name.
    #[error("proxy not found: {0}")]
    ProxyNotFound(String),
    /// The proxy has no toxic of this name.
    #[error("toxic not found: {0}")]
    ToxicNotFound(String),
    /// The proxy has no timeline (none was ever started on it).
    #[error("no timeline on proxy: {0}")]
    TimelineNotFound(String),
    /// A proxy of this name already exists.
    #[error("proxy already exists: {0}")]
    ProxyExists(String),
    /// The proxy already has a toxic of this name.
    #[error("toxic already exists: {0}")]
    ToxicExists(String),
    /// The toxic is malformed: unknown type, bad stream, bad or absurd attribute.
    #[error("invalid toxic: {0}")]
    InvalidToxic(String),
    /// Any other malformed request: bad JSON, bad name, bad address.
    #[error("bad request: {0}")]
    BadRequest(String),
    /// The listen address is taken by another socket.
    #[error("listen address in use: {addr}")]
    AddrInUse {
        /// The address that could not be bound.
        addr: String,
    },
    /// A scenario (timeline) file or a config file is invalid.
    #[error("invalid config: {0}")]
    Config(String),
    /// An I/O error outside the per-connection pumps (binding, reading a file).
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// The control API answered something the client could not read.
    #[error("api client: {0}")]
    Client(String),
}

impl Error {
    /// The HTTP status this error is reported with (Toxiproxy's choices where it has one).
    pub fn status(&self) -> u16 {
        match self {
            Error::ProxyNotFound(_) | Error::ToxicNotFound(_) | Error::TimelineNotFound(_) => 404,
            Error::ProxyExists(_) | Error::ToxicExists(_) | Error::AddrInUse { .. } => 409,
            Error::InvalidToxic(_) | Error::BadRequest(_) | Error::Config(_) => 400,
            Error::Io(_) | Error::Client(_) => 500,
        }
    }
}

/// The message of `e` without the `invalid config:` prefix, for nesting context.
pub(crate) fn inner(e: Error) -> String {
    match e {
        Error::Config(m) => m,
        other => other.to_string(),
    }
}

//! The HTTP adapter: one `POST {url}/chat/completions` per call over
//! `reqwest` (rustls), nothing else. The URL is fixed when the client is
//! built; redirects are not followed, so no answer and no query can send the
//! service anywhere else.

use std::time::Duration;

use fly0_proto::config_error::Rule;
use fly0_proto::ConfigError;
use reqwest::header::{HeaderValue, AUTHORIZATION, CONTENT_TYPE, RETRY_AFTER};

use crate::config::{ApiKey, MllmConfig};
use crate::deadline::parse_retry_after;
use crate::error::{Error, Result};
use crate::json_mode::cut;

/// A model-server answer of any status.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpAnswer {
    /// HTTP status.
    pub status: u16,
    /// The body (at most the configured limit).
    pub body: Vec<u8>,
    /// `Retry-After`, when the server sent one in seconds.
    pub retry_after: Option<Duration>,
}

/// A call that produced no answer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CallError {
    /// No connection could be made (refused, unreachable, DNS, TLS).
    #[error("cannot connect to the model server: {0}")]
    Connect(String),
    /// The connection broke or the body ended early.
    #[error("model server transport error: {0}")]
    Transport(String),
    /// The body was larger than allowed.
    #[error("model server response exceeds {0} bytes")]
    TooLarge(usize),
}

/// Where the grounder sends its chat-completions bodies: the HTTP client in
/// the service, or a model in the same process (the simulator's lock-step
/// runner), so that both run the same prompt, JSON-mode, parse and repair
/// path.
pub trait ChatEndpoint: Send + Sync + std::fmt::Debug {
    /// Posts one JSON body and returns the whole answer. No timeout of its
    /// own: the caller abandons the future at the query's deadline.
    fn post(&self, body: Vec<u8>) -> ChatFuture<'_>;
    /// The endpoint, for logs and `/healthz`.
    fn url(&self) -> &str;
    /// `text` without any secret in it (the API key).
    fn scrub(&self, text: &str) -> String;
}

/// The future a [`ChatEndpoint`] answers with.
pub type ChatFuture<'a> =
    std::pin::Pin<Box<dyn std::future::Future<Output = Result<HttpAnswer, CallError>> + Send + 'a>>;

/// The model-server client. Cheap to clone (the connection pool is shared).
#[derive(Clone)]
pub struct MllmClient {
    http: reqwest::Client,
    url: reqwest::Url,
    auth: Option<HeaderValue>,
    key: Option<ApiKey>,
    max_response_bytes: usize,
}

impl std::fmt::Debug for MllmClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MllmClient")
            .field("url", &self.url.as_str())
            .field("auth", &self.auth.as_ref().map(|_| "***"))
            .finish()
    }
}

impl MllmClient {
    /// A client for the configured endpoint.
    pub fn new(config: &MllmConfig, key: Option<ApiKey>) -> Result<Self> {
        let url = reqwest::Url::parse(&config.endpoint()).map_err(|e| {
            ConfigError::invalid(
                "mllm.url",
                format!("{:?}", config.url),
                Rule::Other(e.to_string().into()),
            )
        })?;
        let mut builder = reqwest::Client::builder()
            .connect_timeout(Duration::from_millis(config.connect_timeout_ms))
            .redirect(reqwest::redirect::Policy::none())
            .pool_idle_timeout(Duration::from_secs(30))
            .tcp_nodelay(true)
            .user_agent(concat!("fly0-cloud/", env!("CARGO_PKG_VERSION")));
        if !config.use_env_proxy {
            builder = builder.no_proxy();
        }
        let http = builder
            .build()
            .map_err(|e| Error::Http(e.without_url().to_string()))?;
        let auth = match &key {
            Some(key) => {
                let mut value = HeaderValue::from_str(&format!("Bearer {}", key.expose()))
                    .map_err(|_| {
                        // The value is the secret itself: never printed.
                        ConfigError::invalid(
                            "mllm.api_key_env",
                            format!("${}", config.api_key_env),
                            Rule::Other("must hold a key that is a valid HTTP header value".into()),
                        )
                    })?;
                value.set_sensitive(true);
                Some(value)
            }
            None => None,
        };
        Ok(MllmClient {
            http,
            url,
            auth,
            key,
            max_response_bytes: config.max_response_bytes,
        })
    }

    /// The endpoint URL.
    pub fn url(&self) -> &str {
        self.url.as_str()
    }

    /// `text` without the API key in it.
    pub fn scrub(&self, text: &str) -> String {
        match &self.key {
            Some(key) => key.scrub(text),
            None => text.to_owned(),
        }
    }

    /// Posts one JSON body and reads the whole answer. No timeout of its
    /// own: the caller abandons the future at the query's deadline.
    pub async fn post(&self, body: Vec<u8>) -> Result<HttpAnswer, CallError> {
        let mut request = self
            .http
            .post(self.url.clone())
            .header(CONTENT_TYPE, "application/json")
            .body(body);
        if let Some(auth) = &self.auth {
            request = request.header(AUTHORIZATION, auth.clone());
        }
        let mut response = request.send().await.map_err(|e| self.call_error(e))?;
        let status = response.status().as_u16();
        let retry_after = response
            .headers()
            .get(RETRY_AFTER)
            .and_then(|v| v.to_str().ok())
            .and_then(parse_retry_after);
        let mut body = Vec::new();
        while let Some(chunk) = response.chunk().await.map_err(|e| self.call_error(e))? {
            if body.len() + chunk.len() > self.max_response_bytes {
                return Err(CallError::TooLarge(self.max_response_bytes));
            }
            body.extend_from_slice(&chunk);
        }
        Ok(HttpAnswer {
            status,
            body,
            retry_after,
        })
    }

    fn call_error(&self, error: reqwest::Error) -> CallError {
        let connect = error.is_connect();
        // The URL is configuration, not news (and a base URL with
        // user:password in it would leak), so it is left out; the causes
        // ("connection refused", "unexpected end of file") are kept.
        let error = error.without_url();
        let mut text = error.to_string();
        let mut source = std::error::Error::source(&error);
        while let Some(cause) = source {
            text.push_str(": ");
            text.push_str(&cause.to_string());
            source = std::error::Error::source(cause);
        }
        let text = self.scrub(&cut(&text, 300));
        if connect {
            CallError::Connect(text)
        } else {
            CallError::Transport(text)
        }
    }
}

impl ChatEndpoint for MllmClient {
    fn post(&self, body: Vec<u8>) -> ChatFuture<'_> {
        Box::pin(MllmClient::post(self, body))
    }

    fn url(&self) -> &str {
        MllmClient::url(self)
    }

    fn scrub(&self, text: &str) -> String {
        MllmClient::scrub(self, text)
    }
}

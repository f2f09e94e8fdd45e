//! The service's config: a TOML file (every field optional, unknown fields
//! refused; `deploy/cloud.example.toml` documents each one), then environment
//! overrides for what docker users set, then CLI flags (in `main.rs`).
//!
//! | variable | overrides |
//! |---|---|
//! | `FLY0_MLLM_URL` | `mllm.url` |
//! | `FLY0_MLLM_MODEL` | `mllm.model` |
//! | `FLY0_MLLM_API_KEY_ENV` | `mllm.api_key_env`: the *name* of the variable holding the key |
//! | `$(mllm.api_key_env)`, default `FLY0_MLLM_API_KEY` | the API key itself (only ever from the environment) |
//! | `FLY0_REPLICA` | `replica` |
//! | `FLY0_ZENOH_CONNECT`, `FLY0_ZENOH_LISTEN` | `zenoh.connect`, `zenoh.listen` (comma-separated endpoints) |
//! | `FLY0_ZENOH_MODE` | `zenoh.mode` |
//! | `FLY0_OPS_LISTEN` | `ops.listen` |
//!
//! The API key is held in an [`ApiKey`], whose `Debug` and `Display` print
//! `***`; it is sent only in the `Authorization` header and scrubbed from
//! every error detail.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fly0_proto::keys::KeyId;
use serde::Deserialize;

use crate::deadline::RetryPolicy;
use crate::error::{Error, Result};
use crate::json_mode::JsonModeSetting;
use crate::profile::{ProfileSetting, QwenResize};

/// Name of the variable that holds the API key, unless the config says otherwise.
pub const DEFAULT_API_KEY_ENV: &str = "FLY0_MLLM_API_KEY";

/// The whole config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// This replica's id: its liveliness token is `fly0/cloud/replica/{replica}`.
    pub replica: String,
    /// The model server.
    pub mllm: MllmConfig,
    /// Retries of transient model-server failures.
    pub retry: RetryConfig,
    /// Admission control.
    pub service: ServiceConfig,
    /// The zenoh session.
    pub zenoh: ZenohConfig,
    /// Health and metrics endpoint.
    pub ops: OpsConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            replica: "cloud-1".to_owned(),
            mllm: MllmConfig::default(),
            retry: RetryConfig::default(),
            service: ServiceConfig::default(),
            zenoh: ZenohConfig::default(),
            ops: OpsConfig::default(),
        }
    }
}

/// The OpenAI-compatible model server.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MllmConfig {
    /// Base URL; calls go to `{url}/chat/completions`.
    pub url: String,
    /// Model name as the server knows it.
    pub model: String,
    /// Name of the environment variable holding the API key (sent as
    /// `Authorization: Bearer …` when set and non-empty).
    pub api_key_env: String,
    /// Token budget of an answer.
    pub max_tokens: u32,
    /// `auto`, `json_schema`, `json_object` or `none`.
    pub json_mode: JsonModeSetting,
    /// `auto`, `pixels`, `qwen2.5-vl`, `norm1000`, `norm1000-yx` or `unit`.
    pub coordinates: ProfileSetting,
    /// Qwen2.5-VL processor: smallest image area after resizing.
    pub qwen_min_pixels: u64,
    /// Qwen2.5-VL processor: largest image area after resizing (vLLM's
    /// `--mm-processor-kwargs max_pixels` if set there).
    pub qwen_max_pixels: u64,
    /// TCP/TLS connect timeout.
    pub connect_timeout_ms: u64,
    /// Largest response body read.
    pub max_response_bytes: usize,
    /// Use `HTTP(S)_PROXY` from the environment (off: connect directly).
    pub use_env_proxy: bool,
}

impl Default for MllmConfig {
    fn default() -> Self {
        MllmConfig {
            url: "http://127.0.0.1:8000/v1".to_owned(),
            model: "Qwen/Qwen2.5-VL-7B-Instruct".to_owned(),
            api_key_env: DEFAULT_API_KEY_ENV.to_owned(),
            max_tokens: 128,
            json_mode: JsonModeSetting::Auto,
            coordinates: ProfileSetting::Auto,
            qwen_min_pixels: QwenResize::QWEN2_5_VL.min_pixels,
            qwen_max_pixels: QwenResize::QWEN2_5_VL.max_pixels,
            connect_timeout_ms: 2000,
            max_response_bytes: 1024 * 1024,
            use_env_proxy: false,
        }
    }
}

impl MllmConfig {
    /// The Qwen resize rule with the configured limits.
    pub fn qwen_resize(&self) -> QwenResize {
        QwenResize {
            min_pixels: self.qwen_min_pixels,
            max_pixels: self.qwen_max_pixels,
            ..QwenResize::QWEN2_5_VL
        }
    }

    /// `{url}/chat/completions`.
    pub fn endpoint(&self) -> String {
        format!("{}/chat/completions", self.url.trim_end_matches('/'))
    }
}

/// Retries of transient failures (429, 5xx, connection errors), always within
/// the query's deadline.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RetryConfig {
    /// Calls at most per prompt, the first included.
    pub max_attempts: u32,
    /// Wait before the first retry.
    pub initial_backoff_ms: u64,
    /// Longest wait.
    pub max_backoff_ms: u64,
    /// Growth factor of the wait.
    pub multiplier: f64,
}

impl Default for RetryConfig {
    fn default() -> Self {
        let p = RetryPolicy::default();
        RetryConfig {
            max_attempts: p.max_attempts,
            initial_backoff_ms: p.initial_backoff.as_millis() as u64,
            max_backoff_ms: p.max_backoff.as_millis() as u64,
            multiplier: p.multiplier,
        }
    }
}

impl RetryConfig {
    /// As a policy.
    pub fn policy(&self) -> RetryPolicy {
        RetryPolicy {
            max_attempts: self.max_attempts,
            initial_backoff: Duration::from_millis(self.initial_backoff_ms),
            max_backoff: Duration::from_millis(self.max_backoff_ms),
            multiplier: self.multiplier,
        }
    }
}

/// Admission control.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceConfig {
    /// Queries processed at once (model calls in flight).
    pub max_concurrency: usize,
    /// Queries waiting for a slot; beyond that a query is answered
    /// `overloaded` at once.
    pub queue_capacity: usize,
    /// Least time left worth a model call; with less, the query is answered
    /// `deadline_exceeded` without calling the model.
    pub min_model_budget_ms: u64,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            max_concurrency: 16,
            queue_capacity: 64,
            min_model_budget_ms: 20,
        }
    }
}

/// The zenoh session.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to connect to, e.g. `tcp/zenohd:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Multicast scouting (off: only the endpoints above).
    pub multicast_scouting: bool,
    /// A zenoh JSON5 config file to start from (the fields above are then
    /// applied on top of it).
    pub config_file: Option<PathBuf>,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            mode: "peer".to_owned(),
            connect: Vec::new(),
            listen: vec!["tcp/127.0.0.1:7447".to_owned()],
            multicast_scouting: false,
            config_file: None,
        }
    }
}

impl ZenohConfig {
    /// The zenoh config.
    pub fn to_zenoh(&self) -> Result<zenoh::Config> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| Error::Config(format!("zenoh config {}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".to_owned());
        let mode = serde_json::to_string(&self.mode).unwrap_or_default();
        // A client opens sessions and accepts none, so the default listen
        // endpoint (for peers) would only block the port for other replicas.
        let listen: &[String] = if self.mode == "client" {
            &[]
        } else {
            &self.listen
        };
        for (key, value) in [
            ("mode", mode),
            ("connect/endpoints", json(self.connect.as_slice())),
            ("listen/endpoints", json(listen)),
            (
                "scouting/multicast/enabled",
                self.multicast_scouting.to_string(),
            ),
        ] {
            config
                .insert_json5(key, &value)
                .map_err(|e| Error::Config(format!("zenoh {key} = {value}: {e}")))?;
        }
        Ok(config)
    }
}

/// Health and metrics endpoint.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpsConfig {
    /// `GET /healthz` and `GET /metrics` listen here; empty string: off.
    pub listen: String,
}

impl Default for OpsConfig {
    fn default() -> Self {
        OpsConfig {
            listen: "127.0.0.1:9464".to_owned(),
        }
    }
}

impl Config {
    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        Self::from_toml(&text).map_err(|e| Error::Config(format!("{}: {e}", path.display())))
    }

    /// Parses TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::Config(e.to_string()))
    }

    /// Applies the environment overrides, reading variables through `var`
    /// (`std::env::var` in the binary, a map in tests).
    pub fn apply_env(&mut self, var: impl Fn(&str) -> Option<String>) {
        let list = |v: String| -> Vec<String> {
            v.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect()
        };
        if let Some(v) = var("FLY0_MLLM_URL") {
            self.mllm.url = v;
        }
        if let Some(v) = var("FLY0_MLLM_MODEL") {
            self.mllm.model = v;
        }
        if let Some(v) = var("FLY0_MLLM_API_KEY_ENV") {
            self.mllm.api_key_env = v;
        }
        if let Some(v) = var("FLY0_REPLICA") {
            self.replica = v;
        }
        if let Some(v) = var("FLY0_ZENOH_MODE") {
            self.zenoh.mode = v;
        }
        if let Some(v) = var("FLY0_ZENOH_CONNECT") {
            self.zenoh.connect = list(v);
        }
        if let Some(v) = var("FLY0_ZENOH_LISTEN") {
            self.zenoh.listen = list(v);
        }
        if let Some(v) = var("FLY0_OPS_LISTEN") {
            self.ops.listen = v;
        }
    }

    /// The API key from the variable named by `mllm.api_key_env`.
    pub fn api_key(&self, var: impl Fn(&str) -> Option<String>) -> Option<ApiKey> {
        var(&self.mllm.api_key_env)
            .map(|k| k.trim().to_owned())
            .filter(|k| !k.is_empty())
            .map(ApiKey::new)
    }

    /// Checks what serde cannot: a usable URL, a valid replica id, sane limits.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        KeyId::new(self.replica.clone())
            .map_err(|e| Error::Config(format!("replica {:?}: {e}", self.replica)))?;
        let url = self.mllm.url.as_str();
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return bad(format!(
                "mllm.url {url:?} must start with http:// or https://"
            ));
        }
        if url.contains('?') || url.contains('#') {
            return bad(format!(
                "mllm.url {url:?} must not have a query or fragment"
            ));
        }
        reqwest::Url::parse(&self.mllm.endpoint())
            .map_err(|e| Error::Config(format!("mllm.url {url:?}: {e}")))?;
        if self.mllm.model.trim().is_empty() {
            return bad("mllm.model is empty".to_owned());
        }
        if self.mllm.max_tokens == 0 {
            return bad("mllm.max_tokens must be at least 1".to_owned());
        }
        if self.mllm.qwen_min_pixels > self.mllm.qwen_max_pixels || self.mllm.qwen_max_pixels == 0 {
            return bad("mllm.qwen_min_pixels must not exceed mllm.qwen_max_pixels".to_owned());
        }
        if self.retry.max_attempts == 0 {
            return bad("retry.max_attempts must be at least 1".to_owned());
        }
        if !(self.retry.multiplier.is_finite() && self.retry.multiplier >= 1.0) {
            return bad("retry.multiplier must be at least 1".to_owned());
        }
        if self.service.max_concurrency == 0 {
            return bad("service.max_concurrency must be at least 1".to_owned());
        }
        if !matches!(self.zenoh.mode.as_str(), "peer" | "client" | "router") {
            return bad(format!(
                "zenoh.mode {:?} must be peer, client or router",
                self.zenoh.mode
            ));
        }
        Ok(())
    }
}

/// A secret API key. Its `Debug` and `Display` never show it.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// Wraps a key.
    pub fn new(key: impl Into<String>) -> Self {
        ApiKey(key.into())
    }

    /// The key itself, for the `Authorization` header only.
    pub(crate) fn expose(&self) -> &str {
        &self.0
    }

    /// `text` with every occurrence of the key replaced by `***`, for error
    /// details that quote a server (which may echo what it was sent).
    pub fn scrub(&self, text: &str) -> String {
        if self.0.is_empty() {
            text.to_owned()
        } else {
            text.replace(&self.0, "***")
        }
    }
}

impl fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ApiKey(***)")
    }
}

impl fmt::Display for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("***")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
            .collect();
        move |k: &str| map.get(k).cloned()
    }

    #[test]
    fn defaults_are_valid_and_match_the_example_file() {
        let c = Config::default();
        c.validate().unwrap();
        assert_eq!(c.mllm.max_tokens, 128);
        assert_eq!(
            c.mllm.endpoint(),
            "http://127.0.0.1:8000/v1/chat/completions"
        );
        let example = include_str!("../../deploy/cloud.example.toml");
        let parsed = Config::from_toml(example).unwrap();
        parsed.validate().unwrap();
        assert_eq!(
            parsed,
            Config::default(),
            "the example file states the defaults"
        );
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused() {
        assert!(Config::from_toml("[mllm]\nurll = \"x\"").is_err());
        assert!(Config::from_toml("[mllm]\njson_mode = \"json\"").is_err());
        assert!(Config::from_toml("[mllm]\ncoordinates = \"pixel\"").is_err());
        assert!(
            Config::from_toml("api_key = \"sk\"").is_err(),
            "no key in files"
        );
        let mut c = Config::default();
        c.mllm.url = "ftp://x".into();
        assert!(c.validate().is_err());
        let mut c = Config::default();
        c.mllm.url = "http://x/v1?redirect=http://evil".into();
        assert!(c.validate().is_err());
        let c = Config {
            replica: "a/b".into(),
            ..Config::default()
        };
        assert!(c.validate().is_err());
        let mut c = Config::default();
        c.service.max_concurrency = 0;
        assert!(c.validate().is_err());
    }

    #[test]
    fn environment_overrides_the_file() {
        let mut c = Config::from_toml("[mllm]\nurl = \"http://a:1/v1\"\nmodel = \"m\"").unwrap();
        c.apply_env(env(&[
            ("FLY0_MLLM_URL", "http://vllm:8000/v1/"),
            ("FLY0_MLLM_MODEL", "Qwen/Qwen3-VL-8B-Instruct"),
            ("FLY0_ZENOH_CONNECT", "tcp/zenohd:7447, tcp/backup:7447"),
            ("FLY0_REPLICA", "cloud-b"),
        ]));
        assert_eq!(c.mllm.endpoint(), "http://vllm:8000/v1/chat/completions");
        assert_eq!(c.mllm.model, "Qwen/Qwen3-VL-8B-Instruct");
        assert_eq!(c.zenoh.connect, ["tcp/zenohd:7447", "tcp/backup:7447"]);
        assert_eq!(c.replica, "cloud-b");
        c.validate().unwrap();
    }

    #[test]
    fn the_key_comes_from_the_named_variable_and_never_shows() {
        let mut c = Config::default();
        assert_eq!(c.api_key(env(&[])), None);
        assert_eq!(c.api_key(env(&[("FLY0_MLLM_API_KEY", "  ")])), None);
        let key = c
            .api_key(env(&[("FLY0_MLLM_API_KEY", "sk-secret")]))
            .unwrap();
        assert_eq!(format!("{key:?} {key}"), "ApiKey(***) ***");
        assert_eq!(key.scrub("bad key sk-secret!"), "bad key ***!");
        c.apply_env(env(&[("FLY0_MLLM_API_KEY_ENV", "OPENAI_API_KEY")]));
        let key = c.api_key(env(&[("OPENAI_API_KEY", "sk-other")])).unwrap();
        assert_eq!(key.expose(), "sk-other");
        assert!(!format!("{c:?}").contains("sk-"));
    }

    #[test]
    fn zenoh_config_is_built() {
        let z = ZenohConfig {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: Vec::new(),
            mode: "client".into(),
            ..ZenohConfig::default()
        };
        z.to_zenoh().unwrap();
    }
}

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
//! | `FLY0_ZENOH_MULTICAST_SCOUTING`, `FLY0_ZENOH_CONFIG_FILE`, `FLY0_ZENOH_LEASE_MS`, `FLY0_ZENOH_KEEP_ALIVE`, `FLY0_ZENOH_CONNECT_TIMEOUT_MS` | the same `zenoh.*` field ([`ZenohSettings::apply_env`]) |
//! | `FLY0_OPS_LISTEN` | `ops.listen` |
//!
//! The API key is held in an [`ApiKey`], whose `Debug` and `Display` print
//! `***`; it is sent only in the `Authorization` header and scrubbed from
//! every error detail.

use std::fmt;
use std::path::Path;
use std::time::Duration;

use fly0_proto::keys::KeyId;
use serde::Deserialize;

use crate::deadline::RetryPolicy;
use fly0_proto::config_error::{at_least, check, finite, non_empty, Rule};
pub use fly0_proto::zenoh_settings::{ZenohMode, ZenohSettings};
use fly0_proto::ConfigError;

use crate::error::Result;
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
    /// The zenoh session: the settings every Fly0 process shares, with the
    /// cloud's defaults ([`ZenohSettings::cloud_default`]: it listens on
    /// loopback, so that an edge on the same host finds it).
    pub zenoh: ZenohSettings,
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
            zenoh: ZenohSettings::cloud_default(),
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
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::read(path, &e))?;
        Ok(Self::parse(&text, &path.display().to_string())?)
    }

    /// Parses TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        Ok(Self::parse(text, "config file")?)
    }

    fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut config: Config = toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))?;
        // A `[zenoh]` table fills what it omits from the shared defaults,
        // which do not listen (the edge's); the cloud's default listen
        // endpoint must survive a table that sets only, say, `connect`.
        let table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::parse(origin, e))?;
        let listen_given = table
            .get("zenoh")
            .and_then(|zenoh| zenoh.get("listen"))
            .is_some();
        if !listen_given {
            config.zenoh.listen = ZenohSettings::cloud_default().listen;
        }
        Ok(config)
    }

    /// Applies the environment overrides, reading variables through `var`
    /// (`std::env::var` in the binary, a map in tests). A `FLY0_ZENOH_*`
    /// variable that does not parse is an error naming its field.
    pub fn apply_env(&mut self, var: impl Fn(&str) -> Option<String>) -> Result<(), ConfigError> {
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
        if let Some(v) = var("FLY0_OPS_LISTEN") {
            self.ops.listen = v;
        }
        self.zenoh.apply_env(var)
    }

    /// The API key from the variable named by `mllm.api_key_env`.
    pub fn api_key(&self, var: impl Fn(&str) -> Option<String>) -> Option<ApiKey> {
        var(&self.mllm.api_key_env)
            .map(|k| k.trim().to_owned())
            .filter(|k| !k.is_empty())
            .map(ApiKey::new)
    }

    /// This replica's id as a key segment.
    pub fn replica_id(&self) -> Result<KeyId, ConfigError> {
        KeyId::new(self.replica.clone()).map_err(|e| {
            ConfigError::invalid(
                "replica",
                format!("{:?}", self.replica),
                Rule::Other(e.to_string().into()),
            )
        })
    }

    /// Checks what serde cannot: a usable URL, a valid replica id, sane limits.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.replica_id()?;
        let url = self.mllm.url.as_str();
        let shown = format!("{url:?}");
        check(
            url.starts_with("http://") || url.starts_with("https://"),
            "mllm.url",
            &shown,
            || Rule::Other("must start with http:// or https://".into()),
        )?;
        // `{url}/chat/completions` is appended: a query or fragment would
        // swallow the path (and could redirect the call elsewhere).
        check(
            !(url.contains('?') || url.contains('#')),
            "mllm.url",
            &shown,
            || Rule::Other("must not have a query or fragment".into()),
        )?;
        reqwest::Url::parse(&self.mllm.endpoint()).map_err(|e| {
            ConfigError::invalid("mllm.url", &shown, Rule::Other(e.to_string().into()))
        })?;
        non_empty("mllm.model", &self.mllm.model)?;
        at_least("mllm.max_tokens", self.mllm.max_tokens, 1)?;
        at_least("mllm.qwen_max_pixels", self.mllm.qwen_max_pixels, 1)?;
        check(
            self.mllm.qwen_min_pixels <= self.mllm.qwen_max_pixels,
            "mllm.qwen_min_pixels",
            self.mllm.qwen_min_pixels,
            || {
                Rule::AtMost(format!(
                    "mllm.qwen_max_pixels ({})",
                    self.mllm.qwen_max_pixels
                ))
            },
        )?;
        at_least("retry.max_attempts", self.retry.max_attempts, 1)?;
        // A shrinking backoff would retry faster after each failure.
        finite("retry.multiplier", self.retry.multiplier)?;
        at_least("retry.multiplier", self.retry.multiplier, 1.0)?;
        at_least("service.max_concurrency", self.service.max_concurrency, 1)?;
        self.zenoh.validate()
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
    use fly0_tests::vars::lookup as env;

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
        let refused = |f: fn(&mut Config)| {
            let mut c = Config::default();
            f(&mut c);
            let err = c.validate().unwrap_err();
            (err.field().map(str::to_owned), err.rule().cloned())
        };
        let field = |f: fn(&mut Config)| refused(f).0;
        let named = |name: &str| Some(name.to_owned());
        assert_eq!(field(|c| c.mllm.url = "ftp://x".into()), named("mllm.url"));
        assert_eq!(
            field(|c| c.mllm.url = "http://x/v1?redirect=http://evil".into()),
            named("mllm.url")
        );
        assert_eq!(field(|c| c.replica = "a/b".into()), named("replica"));
        assert_eq!(
            refused(|c| c.service.max_concurrency = 0),
            (
                named("service.max_concurrency"),
                Some(Rule::AtLeast("1".into()))
            )
        );
        assert_eq!(
            refused(|c| c.mllm.model = " ".into()),
            (named("mllm.model"), Some(Rule::NonEmpty))
        );
        assert_eq!(
            field(|c| c.retry.multiplier = 0.5),
            named("retry.multiplier")
        );
        assert_eq!(
            field(|c| c.mllm.qwen_min_pixels = c.mllm.qwen_max_pixels + 1),
            named("mllm.qwen_min_pixels")
        );
        assert_eq!(
            field(|c| c.zenoh.lease_ms = Some(0)),
            named("zenoh.lease_ms")
        );
        assert_eq!(
            field(|c| {
                c.zenoh.mode = ZenohMode::Client;
                c.zenoh.connect.clear();
            }),
            named("zenoh.connect")
        );
        let mut c = Config::default();
        c.mllm.url = "ftp://x".into();
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "mllm.url = \"ftp://x\": must start with http:// or https://"
        );
    }

    #[test]
    fn environment_overrides_the_file() {
        let mut c = Config::from_toml("[mllm]\nurl = \"http://a:1/v1\"\nmodel = \"m\"").unwrap();
        c.apply_env(env(&[
            ("FLY0_MLLM_URL", "http://vllm:8000/v1/"),
            ("FLY0_MLLM_MODEL", "Qwen/Qwen3-VL-8B-Instruct"),
            ("FLY0_ZENOH_CONNECT", "tcp/zenohd:7447, tcp/backup:7447"),
            ("FLY0_ZENOH_MODE", "router"),
            ("FLY0_REPLICA", "cloud-b"),
        ]))
        .unwrap();
        assert_eq!(c.zenoh.mode, ZenohMode::Router);
        assert_eq!(c.mllm.endpoint(), "http://vllm:8000/v1/chat/completions");
        assert_eq!(c.mllm.model, "Qwen/Qwen3-VL-8B-Instruct");
        assert_eq!(c.zenoh.connect, ["tcp/zenohd:7447", "tcp/backup:7447"]);
        assert_eq!(c.replica, "cloud-b");
        c.validate().unwrap();
        let err = c.apply_env(env(&[("FLY0_ZENOH_MODE", "hub")])).unwrap_err();
        assert_eq!(err.field(), Some("zenoh.mode"));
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
        c.apply_env(env(&[("FLY0_MLLM_API_KEY_ENV", "OPENAI_API_KEY")]))
            .unwrap();
        let key = c.api_key(env(&[("OPENAI_API_KEY", "sk-other")])).unwrap();
        assert_eq!(key.expose(), "sk-other");
        assert!(!format!("{c:?}").contains("sk-"));
    }

    #[test]
    fn the_cloud_listens_by_default_even_under_a_partial_zenoh_table() {
        let default = Config::default();
        assert_eq!(default.zenoh, ZenohSettings::cloud_default());
        let c = Config::from_toml("[zenoh]\nconnect = [\"tcp/zenohd:7447\"]\n").unwrap();
        assert_eq!(
            c.zenoh.listen,
            [fly0_proto::zenoh_settings::CLOUD_DEFAULT_LISTEN]
        );
        let c =
            Config::from_toml("[zenoh]\nconnect = [\"tcp/zenohd:7447\"]\nlisten = []\n").unwrap();
        assert!(c.zenoh.listen.is_empty(), "an explicit empty list stays");
        let c =
            Config::from_toml("[zenoh]\nmode = \"client\"\nconnect = [\"tcp/r:7447\"]\n").unwrap();
        c.validate().unwrap();
        c.zenoh.to_zenoh().unwrap();
        let err = Config::from_toml("[zenoh]\nmode = \"hub\"\n").unwrap_err();
        assert!(err.to_string().contains("hub"), "{err}");
    }
}

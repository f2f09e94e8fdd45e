//! The server's config file (`fly0-chaos serve --config FILE`): TOML or JSON.
//!
//! ```toml
//! api = "127.0.0.1:8474"   # optional; --api overrides
//! seed = 1                 # default seed of every proxy
//!
//! [[proxies]]
//! name = "zenoh"
//! listen = "127.0.0.1:7448"
//! upstream = "127.0.0.1:7447"
//! protocol = "tcp"         # or "udp"
//! enabled = true
//! timeline = "scenarios/outage-10s.toml"   # optional, played at start-up;
//!                                          # relative to this file's folder
//! [[proxies.toxics]]
//! type = "latency"
//! stream = "downstream"
//! attributes = { latency = 50, jitter = 5 }
//! ```
//!
//! A Toxiproxy config file (a JSON array of `{"name","listen","upstream","enabled"}`)
//! is accepted too.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::server::{Chaos, ProxySpec};
use crate::timeline::Scenario;
use crate::toxic::{Protocol, ToxicSpec};

/// The whole file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// API listen address.
    #[serde(default)]
    pub api: Option<String>,
    /// Default seed.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Proxies to create at start-up.
    #[serde(default)]
    pub proxies: Vec<ProxyConfig>,
}

/// One proxy of the file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProxyConfig {
    /// Unique name.
    pub name: String,
    /// Listen address (default `127.0.0.1:0`).
    #[serde(default)]
    pub listen: Option<String>,
    /// Upstream `host:port`.
    pub upstream: String,
    /// Listen at once (default true).
    #[serde(default)]
    pub enabled: Option<bool>,
    /// `tcp` (default) or `udp`.
    #[serde(default)]
    pub protocol: Option<Protocol>,
    /// Seed of this proxy.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Toxics active from the start.
    #[serde(default)]
    pub toxics: Vec<ToxicSpec>,
    /// Scenario file to play from the start.
    #[serde(default)]
    pub timeline: Option<PathBuf>,
}

impl Config {
    /// Parse TOML, or JSON when the text is a JSON object or array (a TOML file
    /// may start with `[table]` or `[[array]]`, a JSON array starts with `[{` or `[]`).
    pub fn parse(text: &str) -> Result<Self> {
        let t = text.trim_start();
        let json_array = t
            .strip_prefix('[')
            .is_some_and(|rest| matches!(rest.trim_start().chars().next(), Some('{' | ']')));
        if json_array {
            let proxies: Vec<ProxyConfig> =
                serde_json::from_str(t).map_err(|e| Error::Config(format!("config JSON: {e}")))?;
            Ok(Self {
                proxies,
                ..Self::default()
            })
        } else if t.starts_with('{') {
            serde_json::from_str(t).map_err(|e| Error::Config(format!("config JSON: {e}")))
        } else {
            toml::from_str(text).map_err(|e| Error::Config(format!("config TOML: {e}")))
        }
    }

    /// Read and parse a file; relative timeline paths are made relative to its folder.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        let mut c = Self::parse(&text).map_err(|e| {
            Error::Config(format!("{}: {}", path.display(), crate::error::inner(e)))
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in &mut c.proxies {
            if let Some(t) = p.timeline.as_mut() {
                if t.is_relative() {
                    *t = base.join(&*t);
                }
            }
        }
        Ok(c)
    }

    /// Create every proxy, add its toxics, start its timeline.
    pub async fn apply(&self, chaos: &Chaos) -> Result<()> {
        for p in &self.proxies {
            // Read the scenario before creating anything, so a bad file fails early.
            let scenario = p.timeline.as_deref().map(Scenario::load).transpose()?;
            chaos
                .create_proxy(ProxySpec {
                    name: p.name.clone(),
                    listen: p.listen.clone(),
                    upstream: p.upstream.clone(),
                    enabled: p.enabled,
                    protocol: p.protocol,
                    seed: p.seed,
                    toxics: p.toxics.clone(),
                })
                .await?;
            if let Some(s) = scenario {
                chaos.start_timeline(&p.name, s).await?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_toml_and_toxiproxy_json() {
        let c = Config::parse(
            r#"
seed = 3
[[proxies]]
name = "z"
upstream = "127.0.0.1:7447"
protocol = "udp"
[[proxies.toxics]]
type = "loss"
attributes = { probability = 0.05 }
"#,
        )
        .unwrap();
        assert_eq!(c.seed, Some(3));
        assert_eq!(c.proxies[0].protocol, Some(Protocol::Udp));
        assert_eq!(c.proxies[0].toxics[0].kind, "loss");
        let c = Config::parse(
            r#"[{"name":"a","listen":"127.0.0.1:0","upstream":"x:1","enabled":true}]"#,
        )
        .unwrap();
        assert_eq!(c.proxies.len(), 1);
        let e =
            Config::parse("[[proxies]]\nname = 'a'\nupstream = 'x:1'\nbogus = 1\n").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        assert!(Config::parse("[[proxies]]\nname = 'a'\nupstream = 'x:1'\n").is_ok());
        assert!(Config::parse("[]").unwrap().proxies.is_empty());
    }

    #[test]
    fn example_config_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("chaos.example.toml");
        let c = Config::load(&path).unwrap();
        assert_eq!(c.proxies.len(), 2);
        let timeline = c.proxies[0].timeline.as_ref().unwrap();
        let s = Scenario::load(timeline).unwrap();
        assert_eq!(s.name, "example-flight");
        assert_eq!(c.proxies[1].protocol, Some(Protocol::Udp));
    }
}

//! The zenoh session settings of every Fly0 process (`fly0-edge`,
//! `fly0-cloud`, the simulator's publishers and observers): the `[zenoh]`
//! table of their config files.
//!
//! Pure data here; [`ZenohSettings::to_zenoh`] (feature `zenoh`) builds the
//! `zenoh::Config`, so that a crate that only reads the settings (the edge
//! without its service) does not pull zenoh in.
//!
//! ```toml
//! [zenoh]
//! mode = "client"                 # "peer" (default), "client" or "router"
//! connect = ["tcp/zenohd:7447"]
//! listen = []
//! multicast_scouting = false
//! # config_file = "/etc/fly0/zenoh.json5"
//! # Reconnection and lease; unset: zenoh's defaults (or the file's).
//! # connect_timeout_ms = -1
//! # connect_exit_on_failure = false
//! # retry_period_init_ms = 1000
//! # retry_period_max_ms = 4000
//! # retry_period_increase_factor = 2.0
//! # lease_ms = 10000
//! # keep_alive = 4
//!
//! # Mutual TLS (`connect` then takes tls/ endpoints, and tcp/ on loopback only).
//! # [zenoh.tls]
//! # ca = "/etc/fly0/pki/ca.pem"
//! # certificate = "/etc/fly0/pki/uav-1.pem"
//! # private_key = "/etc/fly0/pki/uav-1.key"
//! ```
//!
//! With `config_file`, the file is the base: `mode`, `connect`, `listen` and
//! `multicast_scouting` are always applied over it, and the reconnection and
//! lease settings only when set, so that the file can hold them (and
//! everything these settings do not name: TLS, QoS, access control).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::config_error::{at_least, check, finite, non_empty, ConfigError, Rule};

/// The zenoh session's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// Meets other peers directly (and routers); zenoh's default.
    #[default]
    Peer,
    /// Talks only through a router or peer it connects to; accepts no
    /// sessions.
    Client,
    /// Routes for others (only the cloud offers it: a drone routing for
    /// others would carry their traffic over its radio link).
    Router,
}

impl ZenohMode {
    /// The names in files, flags and variables, in declaration order.
    pub const NAMES: &'static [&'static str] = &["peer", "client", "router"];

    /// The name in files and in zenoh's `mode` key.
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

impl fmt::Display for ZenohMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ZenohMode {
    type Err = ConfigError;

    /// Parses a flag or variable; the error names `zenoh.mode`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "peer" => Ok(ZenohMode::Peer),
            "client" => Ok(ZenohMode::Client),
            "router" => Ok(ZenohMode::Router),
            _ => Err(ConfigError::invalid(
                "zenoh.mode",
                format!("{s:?}"),
                Rule::OneOf(ZenohMode::NAMES),
            )),
        }
    }
}

/// zenoh's defaults of the settings left unset (zenoh-config 1.10,
/// `defaults.rs`), for documentation and for the test that checks them
/// against zenoh's own `Config::default()`.
pub mod zenoh_defaults {
    /// `transport/link/tx/lease`: a link silent this long is closed (ms).
    pub const LEASE_MS: u64 = 10_000;
    /// `transport/link/tx/keep_alive`: keep-alive messages per lease.
    pub const KEEP_ALIVE: u32 = 4;
    /// `connect/retry/period_init_ms`: first wait before reconnecting.
    pub const RETRY_PERIOD_INIT_MS: u64 = 1_000;
    /// `connect/retry/period_max_ms`: longest wait between attempts.
    pub const RETRY_PERIOD_MAX_MS: u64 = 4_000;
    /// `connect/retry/period_increase_factor`: growth of the wait.
    pub const RETRY_PERIOD_INCREASE_FACTOR: f64 = 2.0;
    /// `connect/timeout_ms` of peers and routers: keep trying for ever
    /// (clients: 0, give up at once).
    pub const CONNECT_TIMEOUT_MS_PEER: i64 = -1;
}

/// The PEM files of a session's mutual TLS: the deployment's certificate
/// authority, and this process's certificate (its common name is the
/// identity the router's access control knows it by) and private key.
/// Paths only: a key never sits inline in a config file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The CA that signed the router's certificate (and every other one of
    /// the deployment): the only root the session trusts.
    pub ca: PathBuf,
    /// This process's certificate, presented to the router.
    pub certificate: PathBuf,
    /// Its private key.
    pub private_key: PathBuf,
}

/// One zenoh session: its mode, endpoints, scouting, a base file, the
/// reconnection and lease settings, and mutual TLS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer`, `client` or `router`.
    pub mode: ZenohMode,
    /// Endpoints to connect to (`tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on. Not applied in client mode: a client accepts
    /// no sessions, and a default listen endpoint would only take the port
    /// from another process on the host.
    pub listen: Vec<String>,
    /// Multicast scouting. Off by default: only the endpoints above, so that
    /// a proxy (the chaos proxy in tests) can sit in the path.
    pub multicast_scouting: bool,
    /// A zenoh JSON5 file to start from; see the module docs for what is
    /// applied over it.
    pub config_file: Option<PathBuf>,
    /// `connect/timeout_ms`: how long opening the session waits for the
    /// connect endpoints; -1 for ever, 0 not at all. Unset: zenoh's (-1 for
    /// peers and routers, 0 for clients).
    pub connect_timeout_ms: Option<i64>,
    /// `connect/exit_on_failure`: fail to open when an endpoint cannot be
    /// reached in time. Unset: zenoh's (false for peers and routers, true
    /// for clients).
    pub connect_exit_on_failure: Option<bool>,
    /// `connect/retry/period_init_ms`: first wait before reconnecting to a
    /// lost endpoint. Unset: zenoh's 1000.
    pub retry_period_init_ms: Option<u64>,
    /// `connect/retry/period_max_ms`: longest wait between attempts. Unset:
    /// zenoh's 4000.
    pub retry_period_max_ms: Option<u64>,
    /// `connect/retry/period_increase_factor`: growth of the wait. Unset:
    /// zenoh's 2.
    pub retry_period_increase_factor: Option<f64>,
    /// `transport/link/tx/lease`: a link silent this long is closed, which
    /// is how a lost peer is noticed (ms). Unset: zenoh's 10000.
    pub lease_ms: Option<u64>,
    /// `transport/link/tx/keep_alive`: keep-alive messages per lease period.
    /// Unset: zenoh's 4.
    pub keep_alive: Option<u32>,
    /// Mutual TLS to the router: every `connect` endpoint must then be a
    /// `tls/` one or a loopback `tcp/` one (the drone's own sensors), and
    /// multicast scouting must be off; a `tcp/` endpoint off the host, or a
    /// scouted one, would carry the fleet's traffic in the clear beside it.
    /// `listen` endpoints are not checked.
    pub tls: Option<TlsFiles>,
}

impl Default for ZenohSettings {
    /// The edge's defaults: a peer with no endpoint and no scouting, so the
    /// operator must say where the cloud is (the edge refuses to start
    /// otherwise).
    fn default() -> Self {
        ZenohSettings {
            mode: ZenohMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            config_file: None,
            connect_timeout_ms: None,
            connect_exit_on_failure: None,
            retry_period_init_ms: None,
            retry_period_max_ms: None,
            retry_period_increase_factor: None,
            lease_ms: None,
            keep_alive: None,
            tls: None,
        }
    }
}

/// The cloud's listen endpoint unless its file says otherwise.
pub const CLOUD_DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

impl ZenohSettings {
    /// `fly0-edge`'s defaults ([`Default`]).
    pub fn edge_default() -> Self {
        ZenohSettings::default()
    }

    /// `fly0-cloud`'s defaults: a peer listening on
    /// [`CLOUD_DEFAULT_LISTEN`]. The cloud is the fixed point edges connect
    /// to, so it listens out of the box; loopback only, so that nothing is
    /// exposed until the operator says so.
    pub fn cloud_default() -> Self {
        ZenohSettings {
            listen: vec![CLOUD_DEFAULT_LISTEN.to_owned()],
            ..ZenohSettings::default()
        }
    }

    /// A peer that connects to `endpoint` and nothing else (the simulator's
    /// observers and tests).
    pub fn peer_connecting_to(endpoint: impl Into<String>) -> Self {
        ZenohSettings {
            connect: vec![endpoint.into()],
            ..ZenohSettings::default()
        }
    }

    /// Lays the `FLY0_ZENOH_*` variables over the settings, read through
    /// `var` (`std::env::var` in a binary, a map in tests). Lists are
    /// comma-separated; a variable that does not parse is an error naming
    /// its field.
    ///
    /// | variable | field |
    /// |---|---|
    /// | `FLY0_ZENOH_MODE` | `mode` |
    /// | `FLY0_ZENOH_CONNECT`, `FLY0_ZENOH_LISTEN` | `connect`, `listen` |
    /// | `FLY0_ZENOH_MULTICAST_SCOUTING` | `multicast_scouting` (`true`/`false`) |
    /// | `FLY0_ZENOH_CONFIG_FILE` | `config_file` |
    /// | `FLY0_ZENOH_LEASE_MS`, `FLY0_ZENOH_KEEP_ALIVE` | `lease_ms`, `keep_alive` |
    /// | `FLY0_ZENOH_CONNECT_TIMEOUT_MS` | `connect_timeout_ms` |
    /// | `FLY0_ZENOH_TLS_CA`, `FLY0_ZENOH_TLS_CERTIFICATE`, `FLY0_ZENOH_TLS_PRIVATE_KEY` | `tls` (all three, or none) |
    pub fn apply_env(&mut self, var: impl Fn(&str) -> Option<String>) -> Result<(), ConfigError> {
        let list = |v: String| -> Vec<String> {
            v.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect()
        };
        if let Some(v) = var("FLY0_ZENOH_MODE") {
            self.mode = v.parse()?;
        }
        if let Some(v) = var("FLY0_ZENOH_CONNECT") {
            self.connect = list(v);
        }
        if let Some(v) = var("FLY0_ZENOH_LISTEN") {
            self.listen = list(v);
        }
        if let Some(v) = var("FLY0_ZENOH_MULTICAST_SCOUTING") {
            self.multicast_scouting = parse_var("zenoh.multicast_scouting", &v)?;
        }
        if let Some(v) = var("FLY0_ZENOH_CONFIG_FILE") {
            self.config_file = Some(PathBuf::from(v));
        }
        if let Some(v) = var("FLY0_ZENOH_LEASE_MS") {
            self.lease_ms = Some(parse_var("zenoh.lease_ms", &v)?);
        }
        if let Some(v) = var("FLY0_ZENOH_KEEP_ALIVE") {
            self.keep_alive = Some(parse_var("zenoh.keep_alive", &v)?);
        }
        if let Some(v) = var("FLY0_ZENOH_CONNECT_TIMEOUT_MS") {
            self.connect_timeout_ms = Some(parse_var("zenoh.connect_timeout_ms", &v)?);
        }
        let tls = [
            "FLY0_ZENOH_TLS_CA",
            "FLY0_ZENOH_TLS_CERTIFICATE",
            "FLY0_ZENOH_TLS_PRIVATE_KEY",
        ]
        .map(|name| var(name).filter(|v| !v.trim().is_empty()));
        match tls {
            [None, None, None] => {}
            [Some(ca), Some(certificate), Some(private_key)] => {
                self.tls = Some(TlsFiles {
                    ca: ca.into(),
                    certificate: certificate.into(),
                    private_key: private_key.into(),
                });
            }
            _ => {
                return Err(ConfigError::invalid(
                    "zenoh.tls",
                    "FLY0_ZENOH_TLS_*",
                    Rule::Other(
                        "set FLY0_ZENOH_TLS_CA, FLY0_ZENOH_TLS_CERTIFICATE and \
                         FLY0_ZENOH_TLS_PRIVATE_KEY together"
                            .into(),
                    ),
                ))
            }
        }
        Ok(())
    }

    /// Refuses what cannot work, naming the field (`zenoh.…`): an empty
    /// endpoint, a client with nothing to connect to, a session that could
    /// never meet anyone, and reconnection or lease values zenoh would
    /// reject or that would never reconnect.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for endpoint in &self.connect {
            non_empty("zenoh.connect", endpoint)?;
        }
        for endpoint in &self.listen {
            non_empty("zenoh.listen", endpoint)?;
        }
        // Without an endpoint a client can still find a router by
        // scouting, or through the base file.
        let found_otherwise = self.multicast_scouting || self.config_file.is_some();
        check(
            self.mode != ZenohMode::Client || !self.connect.is_empty() || found_otherwise,
            "zenoh.connect",
            "[]",
            || Rule::Other("a client needs at least one endpoint to connect to".into()),
        )?;
        check(
            !(self.connect.is_empty() && self.listen.is_empty()) || found_otherwise,
            "zenoh.connect",
            "[]",
            || {
                Rule::Other(
                    "no endpoint to connect to or listen on, and scouting is off \
                     (give a connect or listen endpoint)"
                        .into(),
                )
            },
        )?;
        if let Some(ms) = self.connect_timeout_ms {
            at_least("zenoh.connect_timeout_ms", ms, -1)?;
        }
        if let Some(ms) = self.retry_period_init_ms {
            at_least("zenoh.retry_period_init_ms", ms, 1)?;
        }
        if let Some(max) = self.retry_period_max_ms {
            let init = self
                .retry_period_init_ms
                .unwrap_or(zenoh_defaults::RETRY_PERIOD_INIT_MS);
            check(max >= init, "zenoh.retry_period_max_ms", max, || {
                Rule::AtLeast(format!("zenoh.retry_period_init_ms ({init})"))
            })?;
        }
        if let Some(factor) = self.retry_period_increase_factor {
            // Below 1 the waits would shrink towards a busy loop.
            finite("zenoh.retry_period_increase_factor", factor)?;
            at_least("zenoh.retry_period_increase_factor", factor, 1.0)?;
        }
        if let Some(ms) = self.lease_ms {
            at_least("zenoh.lease_ms", ms, 1)?;
        }
        if let Some(n) = self.keep_alive {
            at_least("zenoh.keep_alive", n, 1)?;
        }
        if let Some(tls) = &self.tls {
            for (field, path) in [
                ("zenoh.tls.ca", &tls.ca),
                ("zenoh.tls.certificate", &tls.certificate),
                ("zenoh.tls.private_key", &tls.private_key),
            ] {
                non_empty(field, &path.display().to_string())?;
            }
            // Scouting would connect to whatever plain locators it finds.
            check(
                !self.multicast_scouting,
                "zenoh.multicast_scouting",
                true,
                || {
                    Rule::Other(
                        "with [zenoh.tls] scouting is off: it would connect to plain \
                         locators beside the TLS link"
                            .into(),
                    )
                },
            )?;
            if let Some(plain) = self
                .connect
                .iter()
                .find(|e| !(e.starts_with("tls/") || is_loopback_tcp(e)))
            {
                return Err(ConfigError::invalid(
                    "zenoh.connect",
                    format!("{plain:?}"),
                    Rule::Other(
                        "with [zenoh.tls] an endpoint to connect to must be a tls/ one, \
                         or tcp/ on loopback (the drone's own sensors)"
                            .into(),
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The zenoh keys these settings set, as (our field, zenoh key, JSON
    /// value): the whole mapping in one place. The `connect/retry/…` keys
    /// are written as one `connect/retry` table (zenoh takes it whole).
    pub fn zenoh_entries(&self) -> Vec<(&'static str, &'static str, String)> {
        let json_list = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|e| json_string(e)).collect();
            format!("[{}]", quoted.join(","))
        };
        let listen: &[String] = if self.mode == ZenohMode::Client {
            &[]
        } else {
            &self.listen
        };
        let mut entries = vec![
            ("zenoh.mode", "mode", json_string(self.mode.as_str())),
            (
                "zenoh.connect",
                "connect/endpoints",
                json_list(&self.connect),
            ),
            ("zenoh.listen", "listen/endpoints", json_list(listen)),
            (
                "zenoh.multicast_scouting",
                "scouting/multicast/enabled",
                self.multicast_scouting.to_string(),
            ),
        ];
        let optional = [
            (
                "zenoh.connect_timeout_ms",
                "connect/timeout_ms",
                self.connect_timeout_ms.map(|v| v.to_string()),
            ),
            (
                "zenoh.connect_exit_on_failure",
                "connect/exit_on_failure",
                self.connect_exit_on_failure.map(|v| v.to_string()),
            ),
            (
                "zenoh.retry_period_init_ms",
                "connect/retry/period_init_ms",
                self.retry_period_init_ms.map(|v| v.to_string()),
            ),
            (
                "zenoh.retry_period_max_ms",
                "connect/retry/period_max_ms",
                self.retry_period_max_ms.map(|v| v.to_string()),
            ),
            (
                "zenoh.retry_period_increase_factor",
                "connect/retry/period_increase_factor",
                // `{:?}` keeps the decimal point: 2.0, not 2.
                self.retry_period_increase_factor.map(|v| format!("{v:?}")),
            ),
            (
                "zenoh.lease_ms",
                "transport/link/tx/lease",
                self.lease_ms.map(|v| v.to_string()),
            ),
            (
                "zenoh.keep_alive",
                "transport/link/tx/keep_alive",
                self.keep_alive.map(|v| v.to_string()),
            ),
        ];
        entries.extend(
            optional
                .into_iter()
                .filter_map(|(field, key, value)| value.map(|v| (field, key, v))),
        );
        if let Some(tls) = &self.tls {
            let path = |p: &PathBuf| json_string(&p.display().to_string());
            entries.extend([
                (
                    "zenoh.tls.ca",
                    "transport/link/tls/root_ca_certificate",
                    path(&tls.ca),
                ),
                (
                    "zenoh.tls.certificate",
                    "transport/link/tls/connect_certificate",
                    path(&tls.certificate),
                ),
                (
                    "zenoh.tls.private_key",
                    "transport/link/tls/connect_private_key",
                    path(&tls.private_key),
                ),
                // Present our certificate (the router asks for it) and
                // check the router's name against its certificate.
                ("zenoh.tls", "transport/link/tls/enable_mtls", "true".into()),
                (
                    "zenoh.tls",
                    "transport/link/tls/verify_name_on_connect",
                    "true".into(),
                ),
                // A link whose certificate expires is closed rather than
                // kept: expiry is how a lost drone's identity ends.
                (
                    "zenoh.tls",
                    "transport/link/tls/close_link_on_expiration",
                    "true".into(),
                ),
            ]);
        }
        entries
    }

    /// The zenoh configuration: the base file (or zenoh's defaults) with
    /// [`ZenohSettings::zenoh_entries`] applied. A key zenoh refuses (a bad
    /// endpoint) is an error naming our field.
    #[cfg(feature = "zenoh")]
    pub fn to_zenoh(&self) -> Result<zenoh::Config, ConfigError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                ConfigError::invalid(
                    "zenoh.config_file",
                    path.display(),
                    Rule::Other(e.to_string().into()),
                )
            })?,
            None => zenoh::Config::default(),
        };
        let invalid = |field: &'static str, value: &str, e: &dyn fmt::Display| {
            ConfigError::invalid(field, value, Rule::Other(e.to_string().into()))
        };
        // zenoh's `connect/retry` table is absent by default and its keys
        // cannot be set one by one: the set fields are merged into the base
        // file's table (or an empty one, each missing field meaning zenoh's
        // default) and the table is written whole.
        let mut retry: serde_json::Map<String, serde_json::Value> = config
            .get_json("connect/retry")
            .ok()
            .and_then(|text| serde_json::from_str(&text).ok())
            .unwrap_or_default();
        let mut retry_field = None;
        for (field, key, value) in self.zenoh_entries() {
            if let Some(name) = key.strip_prefix("connect/retry/") {
                let parsed =
                    serde_json::from_str(&value).map_err(|e| invalid(field, &value, &e))?;
                retry.insert(name.to_owned(), parsed);
                retry_field = Some(field);
                continue;
            }
            config
                .insert_json5(key, &value)
                .map_err(|e| invalid(field, &value, &e))?;
        }
        if let Some(field) = retry_field {
            let table = serde_json::Value::Object(retry).to_string();
            config
                .insert_json5("connect/retry", &table)
                .map_err(|e| invalid(field, &table, &e))?;
        }
        // zenoh reads the PEM files only when it connects, and then says
        // little more than "handshake failed": check them here, by field.
        if let Some(tls) = &self.tls {
            for (field, path) in [
                ("zenoh.tls.ca", &tls.ca),
                ("zenoh.tls.certificate", &tls.certificate),
                ("zenoh.tls.private_key", &tls.private_key),
            ] {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| invalid(field, &path.display().to_string(), &e))?;
                if !text.contains("-----BEGIN ") {
                    return Err(invalid(
                        field,
                        &path.display().to_string(),
                        &"not a PEM file",
                    ));
                }
            }
        }
        Ok(config)
    }
}

/// `tcp/127.x.x.x:port`, `tcp/[::1]:port` or `tcp/localhost:port`: a link
/// that never leaves the host.
fn is_loopback_tcp(endpoint: &str) -> bool {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        return false;
    };
    // zenoh endpoints may carry `?config` or `#metadata` after the address.
    let address = address.split(['?', '#']).next().unwrap_or_default();
    let Some((host, _port)) = address.rsplit_once(':') else {
        return false;
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

fn parse_var<T: FromStr>(field: &str, text: &str) -> Result<T, ConfigError>
where
    T::Err: fmt::Display,
{
    text.trim().parse().map_err(|e: T::Err| {
        ConfigError::invalid(
            field,
            format!("{text:?}"),
            Rule::Other(e.to_string().into()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use fly0_tests::vars::lookup as env;

    fn toml(text: &str) -> Result<ZenohSettings, String> {
        ::toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn every_field_reads_from_toml() {
        let s = toml(
            r#"
            mode = "client"
            connect = ["tcp/zenohd:7447", "tcp/backup:7447"]
            listen = ["tcp/0.0.0.0:7448"]
            multicast_scouting = true
            config_file = "/etc/fly0/zenoh.json5"
            connect_timeout_ms = 5000
            connect_exit_on_failure = false
            retry_period_init_ms = 500
            retry_period_max_ms = 8000
            retry_period_increase_factor = 1.5
            lease_ms = 3000
            keep_alive = 3
            "#,
        )
        .unwrap();
        let expected = ZenohSettings {
            mode: ZenohMode::Client,
            connect: vec!["tcp/zenohd:7447".into(), "tcp/backup:7447".into()],
            listen: vec!["tcp/0.0.0.0:7448".into()],
            multicast_scouting: true,
            config_file: Some(PathBuf::from("/etc/fly0/zenoh.json5")),
            connect_timeout_ms: Some(5000),
            connect_exit_on_failure: Some(false),
            retry_period_init_ms: Some(500),
            retry_period_max_ms: Some(8000),
            retry_period_increase_factor: Some(1.5),
            lease_ms: Some(3000),
            keep_alive: Some(3),
            tls: None,
        };
        assert_eq!(s, expected);
        s.validate().unwrap();
        assert_eq!(toml("").unwrap(), ZenohSettings::edge_default());
        assert_eq!(toml("mode = \"router\"").unwrap().mode, ZenohMode::Router);
        assert_eq!(toml("mode = \"peer\"").unwrap().mode, ZenohMode::Peer);
    }

    #[test]
    fn a_bad_mode_or_an_unknown_key_is_refused_by_name() {
        let err = toml("mode = \"hub\"").unwrap_err();
        assert!(err.contains("mode") && err.contains("hub"), "{err}");
        let err = toml("lease = 3000").unwrap_err();
        assert!(err.contains("lease"), "{err}");
        let err = "hub".parse::<ZenohMode>().unwrap_err();
        assert_eq!(err.field(), Some("zenoh.mode"));
        assert_eq!(err.rule(), Some(&Rule::OneOf(ZenohMode::NAMES)));
        assert_eq!(
            err.to_string(),
            "zenoh.mode = \"hub\": must be one of peer, client, router"
        );
    }

    #[test]
    fn every_variable_overrides_its_field() {
        let mut s = ZenohSettings::cloud_default();
        s.apply_env(env(&[
            ("FLY0_ZENOH_MODE", "client"),
            ("FLY0_ZENOH_CONNECT", "tcp/zenohd:7447, tcp/backup:7447,"),
            ("FLY0_ZENOH_LISTEN", ""),
            ("FLY0_ZENOH_MULTICAST_SCOUTING", "true"),
            ("FLY0_ZENOH_CONFIG_FILE", "/etc/z.json5"),
            ("FLY0_ZENOH_LEASE_MS", "2500"),
            ("FLY0_ZENOH_KEEP_ALIVE", "5"),
            ("FLY0_ZENOH_CONNECT_TIMEOUT_MS", "-1"),
        ]))
        .unwrap();
        assert_eq!(s.mode, ZenohMode::Client);
        assert_eq!(s.connect, ["tcp/zenohd:7447", "tcp/backup:7447"]);
        assert!(s.listen.is_empty());
        assert!(s.multicast_scouting);
        assert_eq!(s.config_file, Some(PathBuf::from("/etc/z.json5")));
        assert_eq!(s.lease_ms, Some(2500));
        assert_eq!(s.keep_alive, Some(5));
        assert_eq!(s.connect_timeout_ms, Some(-1));
        // Nothing set: nothing changes.
        let mut same = ZenohSettings::cloud_default();
        same.apply_env(env(&[])).unwrap();
        assert_eq!(same, ZenohSettings::cloud_default());
    }

    #[test]
    fn tls_reads_from_toml_and_from_three_variables_together() {
        let s = toml(
            r#"
            mode = "client"
            connect = ["tls/zenohd:7447"]
            [tls]
            ca = "/etc/fly0/pki/ca.pem"
            certificate = "/etc/fly0/pki/uav-1.pem"
            private_key = "/etc/fly0/pki/uav-1.key"
            "#,
        )
        .unwrap();
        let files = TlsFiles {
            ca: "/etc/fly0/pki/ca.pem".into(),
            certificate: "/etc/fly0/pki/uav-1.pem".into(),
            private_key: "/etc/fly0/pki/uav-1.key".into(),
        };
        assert_eq!(s.tls.as_ref(), Some(&files));
        s.validate().unwrap();
        let err = toml("[tls]\nca = \"/ca.pem\"\nkey = \"/k\"\n").unwrap_err();
        assert!(err.contains("key"), "{err}");
        let mut from_env = ZenohSettings::default();
        from_env
            .apply_env(env(&[
                ("FLY0_ZENOH_TLS_CA", "/etc/fly0/pki/ca.pem"),
                ("FLY0_ZENOH_TLS_CERTIFICATE", "/etc/fly0/pki/uav-1.pem"),
                ("FLY0_ZENOH_TLS_PRIVATE_KEY", "/etc/fly0/pki/uav-1.key"),
            ]))
            .unwrap();
        assert_eq!(from_env.tls, Some(files));
        let mut partial = ZenohSettings::default();
        let err = partial
            .apply_env(env(&[("FLY0_ZENOH_TLS_CA", "/etc/fly0/pki/ca.pem")]))
            .unwrap_err();
        assert_eq!(err.field(), Some("zenoh.tls"));
    }

    #[test]
    fn a_bad_variable_names_its_field() {
        let field = |name: &str, value: &str| {
            let mut s = ZenohSettings::default();
            let err = s.apply_env(env(&[(name, value)])).unwrap_err();
            err.field().map(str::to_owned)
        };
        assert_eq!(
            field("FLY0_ZENOH_MODE", "hub").as_deref(),
            Some("zenoh.mode")
        );
        assert_eq!(
            field("FLY0_ZENOH_LEASE_MS", "ten").as_deref(),
            Some("zenoh.lease_ms")
        );
        assert_eq!(
            field("FLY0_ZENOH_MULTICAST_SCOUTING", "yes").as_deref(),
            Some("zenoh.multicast_scouting")
        );
        assert_eq!(
            field("FLY0_ZENOH_KEEP_ALIVE", "-1").as_deref(),
            Some("zenoh.keep_alive")
        );
    }

    #[test]
    fn validation_names_the_field() {
        let field = |s: ZenohSettings| s.validate().unwrap_err().field().map(str::to_owned);
        let named = |n: &str| Some(n.to_owned());
        assert_eq!(field(ZenohSettings::default()), named("zenoh.connect"));
        let client = ZenohSettings {
            mode: ZenohMode::Client,
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..ZenohSettings::default()
        };
        assert_eq!(field(client.clone()), named("zenoh.connect"));
        ZenohSettings {
            multicast_scouting: true,
            ..client
        }
        .validate()
        .unwrap();
        let peer = ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447");
        peer.validate().unwrap();
        ZenohSettings::cloud_default().validate().unwrap();
        let with = |f: fn(&mut ZenohSettings)| {
            let mut s = peer.clone();
            f(&mut s);
            field(s)
        };
        assert_eq!(
            with(|s| s.connect = vec![" ".into()]),
            named("zenoh.connect")
        );
        assert_eq!(
            with(|s| s.connect_timeout_ms = Some(-2)),
            named("zenoh.connect_timeout_ms")
        );
        assert_eq!(
            with(|s| s.retry_period_init_ms = Some(0)),
            named("zenoh.retry_period_init_ms")
        );
        assert_eq!(
            with(|s| s.retry_period_max_ms = Some(500)),
            named("zenoh.retry_period_max_ms")
        );
        assert_eq!(
            with(|s| s.retry_period_increase_factor = Some(0.5)),
            named("zenoh.retry_period_increase_factor")
        );
        assert_eq!(
            with(|s| s.retry_period_increase_factor = Some(f64::NAN)),
            named("zenoh.retry_period_increase_factor")
        );
        assert_eq!(with(|s| s.lease_ms = Some(0)), named("zenoh.lease_ms"));
        assert_eq!(with(|s| s.keep_alive = Some(0)), named("zenoh.keep_alive"));
    }

    #[test]
    fn the_entries_are_zenohs_keys_and_only_set_options_appear() {
        let keys = |s: &ZenohSettings| -> Vec<&'static str> {
            s.zenoh_entries().into_iter().map(|(_, k, _)| k).collect()
        };
        let peer = ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447");
        assert_eq!(
            keys(&peer),
            [
                "mode",
                "connect/endpoints",
                "listen/endpoints",
                "scouting/multicast/enabled"
            ]
        );
        let tuned = ZenohSettings {
            retry_period_increase_factor: Some(2.0),
            lease_ms: Some(3000),
            ..peer
        };
        let entries = tuned.zenoh_entries();
        assert!(entries.contains(&(
            "zenoh.retry_period_increase_factor",
            "connect/retry/period_increase_factor",
            "2.0".to_owned()
        )));
        assert!(entries.contains(&(
            "zenoh.lease_ms",
            "transport/link/tx/lease",
            "3000".to_owned()
        )));
        // A client's listen list is not applied.
        let client = ZenohSettings {
            mode: ZenohMode::Client,
            ..ZenohSettings::cloud_default()
        };
        assert!(client.zenoh_entries().contains(&(
            "zenoh.listen",
            "listen/endpoints",
            "[]".to_owned()
        )));
    }

    #[cfg(feature = "zenoh")]
    mod to_zenoh {
        use super::*;

        fn json(config: &zenoh::Config, key: &str) -> String {
            config
                .get_json(key)
                .unwrap_or_else(|e| panic!("{key}: {e}"))
        }

        #[test]
        fn builds_for_each_mode() {
            for mode in [ZenohMode::Peer, ZenohMode::Client, ZenohMode::Router] {
                let s = ZenohSettings {
                    mode,
                    listen: vec!["tcp/127.0.0.1:0".into()],
                    ..ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447")
                };
                s.validate().unwrap();
                let config = s.to_zenoh().unwrap();
                assert_eq!(json(&config, "mode"), format!("\"{mode}\""));
                assert!(json(&config, "connect/endpoints").contains("127.0.0.1:7447"));
                let listen = json(&config, "listen/endpoints");
                assert_eq!(
                    listen.contains("127.0.0.1:0"),
                    mode != ZenohMode::Client,
                    "{mode}: {listen}"
                );
                assert_eq!(json(&config, "scouting/multicast/enabled"), "false");
            }
        }

        #[test]
        fn unset_options_keep_zenohs_defaults() {
            let ours = ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447")
                .to_zenoh()
                .unwrap();
            let zenohs = zenoh::Config::default();
            for key in [
                "transport/link/tx/lease",
                "transport/link/tx/keep_alive",
                "connect/timeout_ms",
                "connect/exit_on_failure",
                "connect/retry",
            ] {
                assert_eq!(json(&ours, key), json(&zenohs, key), "{key}");
            }
            assert_eq!(
                json(&zenohs, "transport/link/tx/lease"),
                zenoh_defaults::LEASE_MS.to_string()
            );
            assert_eq!(
                json(&zenohs, "transport/link/tx/keep_alive"),
                zenoh_defaults::KEEP_ALIVE.to_string()
            );
        }

        #[test]
        fn reconnect_and_lease_settings_reach_their_keys() {
            let s = ZenohSettings {
                connect_timeout_ms: Some(2500),
                connect_exit_on_failure: Some(true),
                retry_period_init_ms: Some(250),
                retry_period_max_ms: Some(2000),
                retry_period_increase_factor: Some(1.5),
                lease_ms: Some(3000),
                keep_alive: Some(3),
                ..ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447")
            };
            let config = s.to_zenoh().unwrap();
            assert_eq!(json(&config, "connect/timeout_ms"), "2500");
            assert_eq!(json(&config, "connect/exit_on_failure"), "true");
            let retry: serde_json::Value =
                serde_json::from_str(&json(&config, "connect/retry")).unwrap();
            assert_eq!(
                retry,
                serde_json::json!({
                    "period_init_ms": 250,
                    "period_max_ms": 2000,
                    "period_increase_factor": 1.5
                })
            );
            // One field set: the others stay unset, i.e. zenoh's defaults.
            let one = ZenohSettings {
                retry_period_max_ms: Some(8000),
                ..ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447")
            };
            let retry: serde_json::Value =
                serde_json::from_str(&json(&one.to_zenoh().unwrap(), "connect/retry")).unwrap();
            assert_eq!(retry["period_max_ms"], 8000);
            assert!(retry["period_init_ms"].is_null(), "{retry}");
            assert_eq!(json(&config, "transport/link/tx/lease"), "3000");
            assert_eq!(json(&config, "transport/link/tx/keep_alive"), "3");
        }

        #[test]
        fn a_config_file_is_the_base_and_the_settings_apply_over_it() {
            let dir = std::env::temp_dir().join(format!("fly0-zenoh-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("base.json5");
            std::fs::write(
                &path,
                r#"{
                    mode: "client",
                    connect: { endpoints: ["tcp/10.0.0.9:7447"] },
                    transport: { link: { tx: { lease: 20000 } }, unicast: { max_sessions: 7 } },
                }"#,
            )
            .unwrap();
            let s = ZenohSettings {
                config_file: Some(path.clone()),
                keep_alive: Some(5),
                ..ZenohSettings::peer_connecting_to("tcp/127.0.0.1:7447")
            };
            let config = s.to_zenoh().unwrap();
            // The file's keys the settings do not name stay...
            assert_eq!(json(&config, "transport/unicast/max_sessions"), "7");
            assert_eq!(json(&config, "transport/link/tx/lease"), "20000");
            // ...the settings' keys replace the file's.
            assert_eq!(json(&config, "mode"), "\"peer\"");
            let connect = json(&config, "connect/endpoints");
            assert!(
                connect.contains("127.0.0.1:7447") && !connect.contains("10.0.0.9"),
                "{connect}"
            );
            assert_eq!(json(&config, "transport/link/tx/keep_alive"), "5");
            let missing = ZenohSettings {
                config_file: Some(dir.join("missing.json5")),
                ..s
            };
            let err = missing.to_zenoh().unwrap_err();
            assert_eq!(err.field(), Some("zenoh.config_file"));
            std::fs::remove_dir_all(&dir).ok();
        }

        #[test]
        fn tls_files_reach_zenohs_tls_keys_and_are_checked_first() {
            let dir = std::env::temp_dir().join(format!("fly0-zenoh-tls-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let pem = "-----BEGIN CERTIFICATE-----\nAA==\n-----END CERTIFICATE-----\n";
            for name in ["ca.pem", "uav-1.pem", "uav-1.key"] {
                std::fs::write(dir.join(name), pem).unwrap();
            }
            std::fs::write(dir.join("empty.key"), "").unwrap();
            let files = TlsFiles {
                ca: dir.join("ca.pem"),
                certificate: dir.join("uav-1.pem"),
                private_key: dir.join("uav-1.key"),
            };
            let s = ZenohSettings {
                tls: Some(files.clone()),
                ..ZenohSettings::peer_connecting_to("tls/zenohd:7447")
            };
            s.validate().unwrap();
            let config = s.to_zenoh().unwrap();
            let quoted = |p: &PathBuf| format!("{:?}", p.display().to_string());
            let tls = |key: &str| json(&config, &format!("transport/link/tls/{key}"));
            assert_eq!(tls("root_ca_certificate"), quoted(&files.ca));
            assert_eq!(tls("connect_certificate"), quoted(&files.certificate));
            assert_eq!(tls("connect_private_key"), quoted(&files.private_key));
            assert_eq!(tls("enable_mtls"), "true");
            assert_eq!(tls("verify_name_on_connect"), "true");
            assert_eq!(tls("close_link_on_expiration"), "true");
            // A plain TCP endpoint beside TLS is refused, but for loopback.
            for plain in ["tcp/zenohd:7448", "tcp/10.0.0.2:7447", "udp/127.0.0.1:7447"] {
                let mixed = ZenohSettings {
                    connect: vec!["tls/zenohd:7447".into(), plain.into()],
                    ..s.clone()
                };
                let err = mixed.validate().unwrap_err();
                assert_eq!(err.field(), Some("zenoh.connect"), "{plain}");
            }
            let scouting = ZenohSettings {
                multicast_scouting: true,
                ..s.clone()
            };
            let err = scouting.validate().unwrap_err();
            assert_eq!(err.field(), Some("zenoh.multicast_scouting"));
            for local in ["tcp/127.0.0.1:7448", "tcp/[::1]:7448", "tcp/localhost:7448"] {
                let sensors = ZenohSettings {
                    connect: vec!["tls/zenohd:7447".into(), local.into()],
                    ..s.clone()
                };
                sensors.validate().unwrap();
            }
            // A missing or non-PEM file is named before zenoh tries it.
            let missing = ZenohSettings {
                tls: Some(TlsFiles {
                    ca: dir.join("missing.pem"),
                    ..files.clone()
                }),
                ..s.clone()
            };
            assert_eq!(
                missing.to_zenoh().unwrap_err().field(),
                Some("zenoh.tls.ca")
            );
            let empty = ZenohSettings {
                tls: Some(TlsFiles {
                    private_key: dir.join("empty.key"),
                    ..files
                }),
                ..s
            };
            assert_eq!(
                empty.to_zenoh().unwrap_err().field(),
                Some("zenoh.tls.private_key")
            );
            std::fs::remove_dir_all(&dir).ok();
        }

        #[test]
        fn a_bad_endpoint_names_its_field() {
            let err = ZenohSettings::peer_connecting_to("not an endpoint")
                .to_zenoh()
                .unwrap_err();
            assert_eq!(err.field(), Some("zenoh.connect"));
        }
    }
}

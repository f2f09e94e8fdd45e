//! The live flight over the fleet's secure link (`demo --live --secure`):
//! a real `zenohd` in the configuration `fly0-cloud router-config` writes
//! (TLS listener only, mutual TLS, access control by certificate common
//! name, default deny), certificates from `fly0-cloud certs`' code, and
//! every zenoh session of the flight but the drone's own sensors through it:
//!
//! ```text
//!   fly0-sim world ──tcp loopback──▶ fly0-edge ──tls (uav-1)──▶ zenohd ◀──tls (cloud-1)── fly0-cloud
//!                                                                  ▲
//!                                  this process ──tls (operator)───┘ status
//! ```
//!
//! The edge trusts only `cloud-1` (`[cloud] replicas`), and the status this
//! process follows comes through the router's operator rules, so the
//! flight succeeds only if the access control lets the fleet's traffic
//! through (that it lets nothing more through is
//! `cloud/tests/secure_router.rs`'s part).

use std::path::{Path, PathBuf};

use fly0_cloud::pki::{Authority, Role, Validity};
use fly0_cloud::router_config::{render, router_config, Fleet, RouterSetup};
use fly0_proto::keys::KeyId;
use fly0_proto::zenoh_settings::TlsFiles;
use fly0_proto::{ZenohMode, ZenohSettings};

use super::LiveError;

/// The drone's, the replica's and the operator's names.
pub const UAV: &str = super::UAV;
/// The replica of the secure flight.
pub const REPLICA: &str = "cloud-1";
/// The operator identity this process follows the status as.
pub const OPERATOR: &str = "operator";
/// A second drone of the fleet, which flies nothing: its certificate is
/// there for a test to play an intruder holding a stolen drone's key.
pub const OTHER_UAV: &str = "uav-2";

/// Where the router comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SecureOptions {
    /// The `zenohd` executable (1.10, built with TLS).
    pub zenohd: PathBuf,
}

impl SecureOptions {
    /// `FLY0_ZENOHD`, else where `./ci.sh` installs it, else `zenohd` on
    /// the `PATH`.
    pub fn find_zenohd() -> PathBuf {
        if let Some(path) = std::env::var_os("FLY0_ZENOHD") {
            return PathBuf::from(path);
        }
        let installed = std::env::var_os("HOME")
            .map(|home| PathBuf::from(home).join(".cache/fly0-tools/bin/zenohd"));
        match installed {
            Some(path) if path.is_file() => path,
            _ => PathBuf::from("zenohd"),
        }
    }
}

/// The files of one secure flight, under `out/pki/`.
#[derive(Debug, Clone)]
pub struct SecureFiles {
    /// The PKI folder.
    pub dir: PathBuf,
    /// The router's configuration.
    pub router_config: PathBuf,
    /// The router's TLS endpoint.
    pub endpoint: String,
}

fn key_id(name: &str) -> Result<KeyId, LiveError> {
    KeyId::new(name).map_err(|e| LiveError::Zenoh(format!("{name}: {e}")))
}

impl SecureFiles {
    /// Creates the authority, the five certificates (router, two drones,
    /// replica, operator) and the router file for a router on
    /// `127.0.0.1:port`.
    pub fn create(out: &Path, port: u16) -> Result<SecureFiles, LiveError> {
        let dir = out.join("pki");
        let pki = |e: fly0_cloud::pki::PkiError| LiveError::File {
            path: dir.clone(),
            detail: e.to_string(),
        };
        // A fresh deployment per flight: an old folder would be refused.
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| super::file_err(&dir, e))?;
        }
        let ca = Authority::create(&dir, "Fly0 live demo CA", Validity::days_from_now(2))
            .map_err(pki)?;
        let day = Validity::days_from_now(1);
        ca.issue(Role::Router, "zenohd", &["127.0.0.1".into()], day)
            .map_err(pki)?;
        ca.issue(Role::Uav, UAV, &[], day).map_err(pki)?;
        ca.issue(Role::Uav, OTHER_UAV, &[], day).map_err(pki)?;
        ca.issue(Role::Replica, REPLICA, &[], day).map_err(pki)?;
        ca.issue(Role::Operator, OPERATOR, &[], day).map_err(pki)?;
        let endpoint = format!("tls/127.0.0.1:{port}");
        let fleet = Fleet {
            uavs: vec![key_id(UAV)?, key_id(OTHER_UAV)?],
            replicas: vec![key_id(REPLICA)?],
            operators: vec![key_id(OPERATOR)?],
        };
        let setup = RouterSetup {
            listen: vec![endpoint.clone()],
            pki_dir: dir.display().to_string(),
            router_name: "zenohd".into(),
        };
        let config = router_config(&fleet, &setup).map_err(|e| LiveError::Zenoh(e.to_string()))?;
        let router_config = dir.join("zenohd.json5");
        let text = render(&config, "fly0-sim demo --live --secure");
        std::fs::write(&router_config, text).map_err(|e| super::file_err(&router_config, e))?;
        Ok(SecureFiles {
            dir,
            router_config,
            endpoint,
        })
    }

    /// The files of a flight already set up under `out` (its router's
    /// endpoint read back from its router file), for a test to join it.
    pub fn of_flight(out: &Path) -> Option<SecureFiles> {
        let dir = out.join("pki");
        let router_config = dir.join("zenohd.json5");
        let text = std::fs::read_to_string(&router_config).ok()?;
        // The file is JSON after its `//` header.
        let json: String = text
            .lines()
            .filter(|l| !l.starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let config: serde_json::Value = serde_json::from_str(&json).ok()?;
        let endpoint = config["listen"]["endpoints"][0].as_str()?.to_owned();
        Some(SecureFiles {
            dir,
            router_config,
            endpoint,
        })
    }

    /// The TLS files of `name`.
    pub fn tls(&self, name: &str) -> TlsFiles {
        TlsFiles {
            ca: self.dir.join(fly0_cloud::pki::CA_CERT),
            certificate: self.dir.join(format!("{name}.pem")),
            private_key: self.dir.join(format!("{name}.key")),
        }
    }

    /// A client session's settings as `name`, through the router.
    pub fn client(&self, name: &str) -> ZenohSettings {
        ZenohSettings {
            mode: ZenohMode::Client,
            connect: vec![self.endpoint.clone()],
            tls: Some(self.tls(name)),
            ..ZenohSettings::default()
        }
    }

    /// `name`'s `[zenoh.tls]` table, written by the TOML serialiser (so that
    /// any path is quoted as TOML wants it).
    fn tls_table(&self, name: &str) -> Result<String, LiveError> {
        let table = toml::to_string(&self.tls(name))
            .map_err(|e| LiveError::Zenoh(format!("{name}'s TLS files: {e}")))?;
        Ok(format!("[zenoh.tls]\n{table}"))
    }

    /// The `[zenoh.tls]` and `[cloud]` tables the edge's file gains.
    pub fn edge_tables(&self) -> Result<String, LiveError> {
        Ok(format!(
            "\n# fly0-sim demo --live --secure: the link through zenohd, as uav-1.\n\
             {}\n[cloud]\nreplicas = [\"{REPLICA}\"]\n",
            self.tls_table(UAV)?
        ))
    }

    /// The cloud's `[zenoh]` table: a client of the router, as the replica.
    pub fn cloud_zenoh_table(&self) -> Result<String, LiveError> {
        Ok(format!(
            "[zenoh]\nmode = \"client\"\nconnect = [\"{}\"]\nlisten = []\nmulticast_scouting = false\n\n{}",
            self.endpoint,
            self.tls_table(REPLICA)?
        ))
    }
}

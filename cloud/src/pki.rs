//! A deployment's certificates (`fly0-cloud certs`): one certificate
//! authority, and a certificate per router, drone, cloud replica and
//! operator, all as PEM files in one folder.
//!
//! ```text
//! DIR/ca.pem  DIR/ca.key            the authority (keep ca.key offline)
//! DIR/{name}.pem  DIR/{name}.key    one identity: zenohd, uav-1, cloud-a, operator…
//! ```
//!
//! The common name of a certificate is the identity the router's access
//! control knows its holder by (zenoh matches `cert_common_names`), so a
//! drone's is its UAV id and a replica's its replica id; both must be valid
//! key chunks ([`KeyId`]). Keys are ECDSA P-256, written mode 0600. Nothing
//! is ever overwritten: a second `init` in the same folder, or a second
//! certificate of one name, is refused ([`PkiError::Exists`]); rotation
//! writes into a new folder or under a new name (see `deploy/SECURITY.md`).

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use fly0_proto::keys::KeyId;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose,
};

/// The authority's certificate file in a PKI folder.
pub const CA_CERT: &str = "ca.pem";
/// The authority's private key file.
pub const CA_KEY: &str = "ca.key";

/// Default lifetime of the authority (ten years).
pub const CA_DAYS_DEFAULT: u32 = 3650;
/// Longest lifetime `fly0-cloud certs` accepts (100 years; the dates must
/// stay within X.509's four-digit years).
pub const MAX_DAYS: u32 = 36_500;
/// Default lifetime of a leaf certificate (one year): a lost drone's
/// identity ends by itself within a year, and sooner when it is removed
/// from the router's access control.
pub const LEAF_DAYS_DEFAULT: u32 = 365;

/// What a certificate is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// The zenoh router: a TLS server, its names in the certificate.
    Router,
    /// A drone (`fly0-edge`); common name = its UAV id.
    Uav,
    /// A cloud grounding replica (`fly0-cloud serve`); common name = its replica id.
    Replica,
    /// An operator's client (puts missions, reads status).
    Operator,
}

/// When a certificate is valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Validity {
    /// First instant of validity.
    pub not_before: SystemTime,
    /// Last instant of validity.
    pub not_after: SystemTime,
}

impl Validity {
    /// From an hour ago (clock skew between hosts) for `days` days.
    pub fn days_from_now(days: u32) -> Self {
        let now = SystemTime::now();
        Validity {
            not_before: now - Duration::from_secs(3600),
            not_after: now + Duration::from_secs(u64::from(days) * 86_400),
        }
    }
}

/// Why a certificate could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PkiError {
    /// A file of the folder exists already; nothing was written.
    #[error("{} exists; certificates and keys are never overwritten (use a new folder or name)", .0.display())]
    Exists(PathBuf),
    /// A file could not be read or written.
    #[error("{}: {detail}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        detail: String,
    },
    /// The name cannot be a common name of this role.
    #[error("{0}")]
    Name(String),
    /// rcgen refused the parameters or a PEM file.
    #[error("certificate: {0}")]
    Certificate(#[from] rcgen::Error),
}

/// An authority loaded from (or just written to) a PKI folder.
pub struct Authority {
    issuer: Issuer<'static, KeyPair>,
    dir: PathBuf,
}

impl std::fmt::Debug for Authority {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Authority")
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> PkiError {
    PkiError::File {
        path: path.to_owned(),
        detail: e.to_string(),
    }
}

/// Writes `text` to a new file, refusing an existing one; `secret` files
/// are created mode 0600 (before any byte is written).
fn write_new(path: &Path, text: &str, secret: bool) -> Result<(), PkiError> {
    let mut options = OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(if secret { 0o600 } else { 0o644 });
    }
    let mut file = options.open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => PkiError::Exists(path.to_owned()),
        _ => file_error(path, e),
    })?;
    file.write_all(text.as_bytes())
        .map_err(|e| file_error(path, e))
}

/// The key, then the certificate, each refused if it exists already; if the
/// certificate cannot be written the key is removed again, so that nothing
/// is left of a pair that was not made.
fn write_pair(key_path: &Path, key: &str, cert_path: &Path, cert: &str) -> Result<(), PkiError> {
    write_new(key_path, key, true)?;
    write_new(cert_path, cert, false).inspect_err(|_| {
        let _ = std::fs::remove_file(key_path);
    })
}

fn distinguished(common_name: &str) -> DistinguishedName {
    let mut name = DistinguishedName::new();
    name.push(DnType::OrganizationName, "Fly0");
    name.push(DnType::CommonName, common_name);
    name
}

impl Authority {
    /// Creates the authority of a new deployment in `dir` (created if
    /// missing): `ca.pem` and `ca.key`.
    pub fn create(dir: &Path, name: &str, validity: Validity) -> Result<Authority, PkiError> {
        std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
        let (cert_path, key_path) = (dir.join(CA_CERT), dir.join(CA_KEY));
        let mut params = CertificateParams::default();
        params.distinguished_name = distinguished(name);
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        params.not_before = validity.not_before.into();
        params.not_after = validity.not_after.into();
        let key = KeyPair::generate()?;
        let cert = params.self_signed(&key)?;
        write_pair(&key_path, &key.serialize_pem(), &cert_path, &cert.pem())?;
        Ok(Authority {
            issuer: Issuer::new(params, key),
            dir: dir.to_owned(),
        })
    }

    /// Loads the authority of `dir`.
    pub fn load(dir: &Path) -> Result<Authority, PkiError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|e| file_error(&path, e))
        };
        let key = KeyPair::from_pem(&read(CA_KEY)?)?;
        let issuer = Issuer::from_ca_cert_pem(&read(CA_CERT)?, key)?;
        Ok(Authority {
            issuer,
            dir: dir.to_owned(),
        })
    }

    /// The folder it lives in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Issues `{name}.pem` and `{name}.key` in the authority's folder.
    /// `alt_names` (DNS names or IP addresses) are what clients dial the
    /// router by; other roles take none.
    pub fn issue(
        &self,
        role: Role,
        name: &str,
        alt_names: &[String],
        validity: Validity,
    ) -> Result<Issued, PkiError> {
        self.issue_in(&self.dir, role, name, alt_names, validity)
    }

    /// As [`Authority::issue`], into another folder (a test's stranger, a
    /// rotation's new folder).
    pub fn issue_in(
        &self,
        dir: &Path,
        role: Role,
        name: &str,
        alt_names: &[String],
        validity: Validity,
    ) -> Result<Issued, PkiError> {
        // Every name is a file name here and a common name at the router:
        // a key chunk's characters keep both plain.
        KeyId::new(name)
            .map_err(|e| PkiError::Name(format!("{name:?} cannot be a {role:?} identity: {e}")))?;
        if name == "ca" {
            return Err(PkiError::Name(
                "\"ca\" is the authority's file name; choose another".into(),
            ));
        }
        match role {
            Role::Router if alt_names.is_empty() => {
                return Err(PkiError::Name(format!(
                    "the router's certificate needs the names clients dial it by \
                     (--san zenohd --san 127.0.0.1); {name:?} has none"
                )))
            }
            Role::Uav | Role::Replica | Role::Operator if !alt_names.is_empty() => {
                return Err(PkiError::Name(format!(
                    "only the router's certificate takes names to dial (--san); {name:?} is a {role:?}"
                )))
            }
            _ => {}
        }
        std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
        let cert_path = dir.join(format!("{name}.pem"));
        let key_path = dir.join(format!("{name}.key"));
        let mut params = CertificateParams::new(alt_names.to_vec())?;
        params.distinguished_name = distinguished(name);
        params.is_ca = IsCa::ExplicitNoCa;
        params.use_authority_key_identifier_extension = true;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Least use: the router serves TLS, everyone else only dials it.
        params.extended_key_usages = match role {
            Role::Router => vec![ExtendedKeyUsagePurpose::ServerAuth],
            Role::Uav | Role::Replica | Role::Operator => {
                vec![ExtendedKeyUsagePurpose::ClientAuth]
            }
        };
        params.not_before = validity.not_before.into();
        params.not_after = validity.not_after.into();
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &self.issuer)?;
        write_pair(&key_path, &key.serialize_pem(), &cert_path, &cert.pem())?;
        Ok(Issued {
            certificate: cert_path,
            private_key: key_path,
        })
    }
}

/// The two files of an issued identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Issued {
    /// `{name}.pem`.
    pub certificate: PathBuf,
    /// `{name}.key` (mode 0600).
    pub private_key: PathBuf,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("fly0-pki-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        dir
    }

    #[test]
    fn an_authority_issues_identities_and_never_overwrites() {
        let dir = temp("issue");
        let ca = Authority::create(&dir, "fly0 test CA", Validity::days_from_now(30)).unwrap();
        let uav = ca
            .issue(Role::Uav, "uav-1", &[], Validity::days_from_now(1))
            .unwrap();
        let pem = std::fs::read_to_string(&uav.certificate).unwrap();
        assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"), "{pem}");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&uav.private_key)
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600);
            let mode = std::fs::metadata(dir.join(CA_KEY))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        // A second of the same name, or a second authority: refused, and
        // the first files are untouched.
        let again = ca.issue(Role::Uav, "uav-1", &[], Validity::days_from_now(1));
        assert!(matches!(again, Err(PkiError::Exists(_))), "{again:?}");
        assert_eq!(std::fs::read_to_string(&uav.certificate).unwrap(), pem);
        let second = Authority::create(&dir, "another", Validity::days_from_now(1));
        assert!(matches!(second, Err(PkiError::Exists(_))), "{second:?}");
        // The loaded authority issues too.
        let loaded = Authority::load(&dir).unwrap();
        loaded
            .issue(
                Role::Router,
                "zenohd",
                &["zenohd".into(), "127.0.0.1".into()],
                Validity::days_from_now(1),
            )
            .unwrap();
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn names_that_cannot_be_identities_are_refused() {
        let dir = temp("names");
        let ca = Authority::create(&dir, "fly0 test CA", Validity::days_from_now(1)).unwrap();
        let v = Validity::days_from_now(1);
        for (role, name, sans) in [
            (Role::Uav, "uav/1", vec![]),
            (Role::Replica, "*", vec![]),
            (Role::Operator, "", vec![]),
            (Role::Uav, "uav-1", vec!["uav-1.local".to_owned()]),
            (Role::Router, "zenohd", vec![]),
            (Role::Operator, "ca", vec![]),
        ] {
            let result = ca.issue(role, name, &sans, v);
            assert!(
                matches!(result, Err(PkiError::Name(_))),
                "{role:?} {name:?}: {result:?}"
            );
        }
        assert!(!dir.join("uav-1.pem").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}

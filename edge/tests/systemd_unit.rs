//! `deploy/fly0-edge.service` as systemd reads it: `systemd-analyze verify`
//! must accept it without a single warning (systemd only warns about an
//! unknown key or an unparsable value, and still exits 0, so the output is
//! what is checked), with `ExecStart` pointed at the binary under test.
//! A unit with a bad value is the control: its warning must be seen.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

const UNIT: &str = include_str!("../../deploy/fly0-edge.service");

fn systemd_analyze() -> &'static str {
    let found = Command::new("systemd-analyze").arg("--version").output();
    assert!(
        found.is_ok_and(|o| o.status.success()),
        "systemd-analyze not found: ./ci.sh installs it (apt-get install systemd)"
    );
    "systemd-analyze"
}

/// Verifies `text` as `name` in a scratch folder; the output lines.
fn verify(dir: &Path, name: &str, text: &str) -> (bool, String) {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = Command::new(systemd_analyze())
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), said.trim().to_owned())
}

#[test]
fn the_unit_verifies_without_a_warning() {
    let dir = std::env::temp_dir().join(format!("fly0-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let binary = PathBuf::from(env!("CARGO_BIN_EXE_fly0-edge"));
    assert!(UNIT.contains("ExecStart=/usr/local/bin/fly0-edge run --config /etc/fly0/edge.toml"));
    let unit = UNIT.replace("/usr/local/bin/fly0-edge", &binary.display().to_string());
    let (ok, said) = verify(&dir, "fly0-edge.service", &unit);
    assert!(
        ok && said.is_empty(),
        "systemd-analyze verify said:\n{said}"
    );
    for key in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "DeviceAllow=",
    ] {
        assert!(UNIT.contains(key), "the unit lacks {key}");
    }

    // The control: a misspelt key and a bad value are reported.
    let broken = unit
        .replace("WatchdogSec=2s", "WatchdogSec=two seconds")
        .replace("NoNewPrivileges=yes", "NoNewPrivilege=yes");
    let (_, said) = verify(&dir, "fly0-edge-broken.service", &broken);
    assert!(
        said.contains("WatchdogSec") || said.contains("sec value"),
        "{said}"
    );
    assert!(said.contains("NoNewPrivilege"), "{said}");
    std::fs::remove_dir_all(&dir).ok();
}

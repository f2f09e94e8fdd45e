//! The `fly0-chaos` binary: `serve --config` and the `ctl` client subcommands.
// Test helpers outside #[test] functions unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::*;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_fly0-chaos");

async fn ctl(api: &str, args: &[&str]) -> (bool, String, String) {
    let out = within!(
        T,
        Command::new(BIN)
            .arg("--api")
            .arg(api)
            .arg("ctl")
            .args(args)
            .kill_on_drop(true)
            .output()
    )
    .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

async fn ctl_json(api: &str, args: &[&str]) -> Value {
    let (ok, out, err) = ctl(api, args).await;
    assert!(ok, "ctl {args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("ctl {args:?}: {e}: {out}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_with_config_and_drive_with_ctl() {
    let (echo, _) = tcp_echo().await;
    let dir = std::env::temp_dir().join(format!("fly0-chaos-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/delay-100ms.toml");
    let config = dir.join("chaos.toml");
    std::fs::write(
        &config,
        format!(
            "seed = 9\n[[proxies]]\nname = \"edge-cloud\"\nupstream = \"{echo}\"\n\
             timeline = \"{scenario}\"\n\n[[proxies]]\nname = \"radio\"\nprotocol = \"udp\"\n\
             upstream = \"127.0.0.1:9\"\n[[proxies.toxics]]\ntype = \"loss\"\n\
             attributes = {{ probability = 0.05 }}\n"
        ),
    )
    .unwrap();
    let mut child = Command::new(BIN)
        .args(["--api", "127.0.0.1:0", "serve", "--config"])
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let line = within!(T, lines.next_line()).unwrap().unwrap();
    let api = line.rsplit(' ').next().unwrap().to_owned();
    assert!(line.starts_with("fly0-chaos API listening on"), "{line}");

    let list = ctl_json(&api, &["list"]).await;
    assert_eq!(list["radio"]["protocol"], "udp");
    assert_eq!(list["radio"]["toxics"][0]["type"], "loss");
    let listen: std::net::SocketAddr = list["edge-cloud"]["listen"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let st = ctl_json(&api, &["timeline", "status", "edge-cloud"]).await;
    assert_eq!(st["name"], "delay-100ms");
    assert_eq!(st["state"], "running");

    let t = ctl_json(
        &api,
        &[
            "toxic",
            "add",
            "edge-cloud",
            "-t",
            "latency",
            "-n",
            "extra",
            "-s",
            "upstream",
            "-a",
            "latency=120",
        ],
    )
    .await;
    assert_eq!(t["attributes"]["latency"], 120);
    let mut p = Pinger::connect(listen).await;
    let rtt = ms(within!(T, p.ping(T)).unwrap());
    assert!(rtt >= 119.0, "rtt {rtt:.0} ms with a 120 ms toxic");
    ctl_json(
        &api,
        &["toxic", "update", "edge-cloud", "extra", "-a", "latency=10"],
    )
    .await;
    let (ok, _, _) = ctl(&api, &["toxic", "remove", "edge-cloud", "extra"]).await;
    assert!(ok);
    let toxics = ctl_json(&api, &["toxic", "list", "edge-cloud"]).await;
    assert!(toxics
        .as_array()
        .unwrap()
        .iter()
        .all(|t| t["name"] != "extra"));

    let (ok, _, err) = ctl(&api, &["toxic", "add", "edge-cloud", "-t", "teleport"]).await;
    assert!(!ok);
    assert!(err.contains("400") && err.contains("teleport"), "{err}");
    let (ok, _, err) = ctl(&api, &["show", "nope"]).await;
    assert!(!ok && err.contains("404"), "{err}");

    let (ok, _, _) = ctl(&api, &["timeline", "stop", "edge-cloud"]).await;
    assert!(ok);
    let (ok, _, _) = ctl(&api, &["timeline", "run", "edge-cloud", scenario]).await;
    assert!(ok);
    let ev = ctl_json(&api, &["events", "--proxy", "edge-cloud"]).await;
    let kinds: Vec<&str> = ev["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(
        kinds.contains(&"timeline_started") && kinds.contains(&"timeline_stopped"),
        "{kinds:?}"
    );
    let (ok, metrics, _) = ctl(&api, &["metrics"]).await;
    assert!(ok && metrics.contains("fly0_chaos_bytes_in_total{proxy=\"edge-cloud\""));
    let (ok, version, _) = ctl(&api, &["version"]).await;
    assert!(ok && version.starts_with("fly0-chaos"));
    let (ok, _, _) = ctl(&api, &["disable", "radio"]).await;
    assert!(ok);
    let (ok, _, _) = ctl(&api, &["reset"]).await;
    assert!(ok);
    let list = ctl_json(&api, &["list"]).await;
    assert_eq!(list["radio"]["enabled"], true);
    assert_eq!(list["edge-cloud"]["toxics"], serde_json::json!([]));

    child.start_kill().unwrap();
    let _ = within!(Duration::from_secs(10), child.wait());
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_rejects_a_bad_config() {
    let dir = std::env::temp_dir().join(format!("fly0-chaos-badcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("bad.toml");
    std::fs::write(
        &config,
        "[[proxies]]\nname = \"x\"\nupstream = \"h:1\"\ncolour = \"red\"\n",
    )
    .unwrap();
    let out = within!(
        T,
        Command::new(BIN)
            .args(["--api", "127.0.0.1:0", "serve", "--config"])
            .arg(&config)
            .kill_on_drop(true)
            .output()
    )
    .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("colour"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

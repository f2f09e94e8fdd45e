//! What the fleet's secure link costs: the same zenohd 1.10 in two
//! configurations, side by side in one run on one machine —
//!
//! * **plain**: a TCP listener, no access control (the laptop demo);
//! * **secure**: the configuration `fly0-cloud router-config` writes (TLS
//!   listener only, mutual TLS, access control by common name, default
//!   deny) for 20 drones and two replicas;
//!
//! and two figures for each:
//!
//! * **round trip** of one 88 KB grounding query (the 896×896 JPEG's size)
//!   from a drone through the router to a replica and back, P50 and P95,
//!   queries alternating between the two routers so that both see the same
//!   machine load. The replica answers at once with a 400-byte reply: this
//!   is the link, not the model;
//! * **router CPU at fleet load**: 20 drones, each its own session (and
//!   certificate), each asking at 1 Hz, two replicas answering — the
//!   network suite's fleet load — as the router's user + system CPU time
//!   over wall time (% of one core, from `/proc/PID/stat`).
//!
//! `cargo bench -p fly0-cloud --bench tls_link` (zenohd from `FLY0_ZENOHD`
//! or `~/.cache/fly0-tools/bin/zenohd`, as `./ci.sh` installs it). Without
//! `--bench` it is a short smoke run.
#![allow(missing_docs, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fly0_cloud::pki::{Authority, Role, Validity};
use fly0_cloud::router_config::{render, router_config, Fleet, RouterSetup};
use fly0_proto::keys::{self, KeyId};
use fly0_proto::zenoh_settings::TlsFiles;
use fly0_proto::{ZenohMode, ZenohSettings};
use fly0_tests::free_tcp_port;

const QUERY_BYTES: usize = 88 * 1024;
const REPLY_BYTES: usize = 400;
const FLEET: usize = 20;

fn zenohd() -> PathBuf {
    std::env::var_os("FLY0_ZENOHD").map_or_else(
        || {
            let home = std::env::var_os("HOME").unwrap_or_default();
            PathBuf::from(home).join(".cache/fly0-tools/bin/zenohd")
        },
        PathBuf::from,
    )
}

fn id(s: &str) -> KeyId {
    KeyId::new(s).unwrap()
}

fn uav(i: usize) -> String {
    format!("uav-{i}")
}

/// One router under test and how to reach it as any identity.
struct Link {
    name: &'static str,
    endpoint: String,
    pki: Option<PathBuf>,
    router: Child,
}

impl Link {
    fn settings(&self, identity: &str) -> ZenohSettings {
        ZenohSettings {
            mode: ZenohMode::Client,
            connect: vec![self.endpoint.clone()],
            tls: self.pki.as_ref().map(|dir| TlsFiles {
                ca: dir.join("ca.pem"),
                certificate: dir.join(format!("{identity}.pem")),
                private_key: dir.join(format!("{identity}.key")),
            }),
            ..ZenohSettings::default()
        }
    }

    async fn session(&self, identity: &str) -> zenoh::Session {
        zenoh::open(self.settings(identity).to_zenoh().unwrap())
            .await
            .unwrap()
    }

    /// The router's user + system CPU seconds so far.
    fn cpu_s(&self) -> f64 {
        let stat =
            std::fs::read_to_string(format!("/proc/{}/stat", self.router.id())).unwrap_or_default();
        // Fields after the command's closing parenthesis: utime is the
        // 12th, stime the 13th (proc(5): fields 14 and 15).
        let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
        let fields: Vec<&str> = after.split_whitespace().collect();
        let ticks = |i: usize| {
            fields
                .get(i)
                .and_then(|f| f.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        (ticks(11) + ticks(12)) / clock_ticks_per_s()
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = self.router.kill();
        let _ = self.router.wait();
    }
}

fn clock_ticks_per_s() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .unwrap_or(100.0)
}

/// zenohd with `args`, once it listens on `port`.
fn spawn_router(args: &[&str], port: u16) -> Child {
    let router = Command::new(zenohd())
        .args(args)
        .env("RUST_LOG", "error")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "zenohd did not listen on {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
    router
}

fn plain_link() -> Link {
    let port = free_tcp_port().unwrap();
    let listen = format!("tcp/127.0.0.1:{port}");
    let router = spawn_router(&["--listen", &listen, "--no-multicast-scouting"], port);
    Link {
        name: "plain TCP, no ACL",
        endpoint: format!("tcp/127.0.0.1:{port}"),
        pki: None,
        router,
    }
}

fn secure_link(dir: &Path) -> Link {
    std::fs::remove_dir_all(dir).ok();
    let ca = Authority::create(dir, "bench CA", Validity::days_from_now(1)).unwrap();
    let day = Validity::days_from_now(1);
    ca.issue(Role::Router, "zenohd", &["127.0.0.1".into()], day)
        .unwrap();
    for i in 1..=FLEET {
        ca.issue(Role::Uav, &uav(i), &[], day).unwrap();
    }
    for replica in ["cloud-a", "cloud-b"] {
        ca.issue(Role::Replica, replica, &[], day).unwrap();
    }
    let port = free_tcp_port().unwrap();
    let fleet = Fleet {
        uavs: (1..=FLEET).map(|i| id(&uav(i))).collect(),
        replicas: vec![id("cloud-a"), id("cloud-b")],
        operators: vec![],
    };
    let setup = RouterSetup {
        listen: vec![format!("tls/127.0.0.1:{port}")],
        pki_dir: dir.display().to_string(),
        router_name: "zenohd".into(),
    };
    let file = dir.join("zenohd.json5");
    std::fs::write(
        &file,
        render(&router_config(&fleet, &setup).unwrap(), "bench"),
    )
    .unwrap();
    let router = spawn_router(&["-c", &file.display().to_string()], port);
    Link {
        name: "mutual TLS + ACL",
        endpoint: format!("tls/127.0.0.1:{port}"),
        pki: Some(dir.to_owned()),
        router,
    }
}

/// The two replicas of a link: queryables that answer at once.
async fn replicas(link: &Link) -> Vec<(zenoh::Session, zenoh::query::Queryable<()>)> {
    let mut out = Vec::new();
    for replica in ["cloud-a", "cloud-b"] {
        let session = link.session(replica).await;
        let key = keys::grounding_at_replica_all_uavs(&id(replica));
        let queryable = session
            .declare_queryable(key)
            .callback(|query| {
                tokio::spawn(async move {
                    let _ = query
                        .reply(query.key_expr().clone(), vec![b'r'; REPLY_BYTES])
                        .await;
                });
            })
            .await
            .unwrap();
        out.push((session, queryable));
    }
    out
}

/// One query of `drone` to `replica`; its round trip.
async fn ask(session: &zenoh::Session, drone: &str, replica: &str, payload: &[u8]) -> Duration {
    let key = keys::grounding_at_replica(&id(drone), &id(replica));
    let t = Instant::now();
    let replies = session
        .get(key)
        .payload(payload.to_vec())
        .timeout(Duration::from_secs(5))
        .await
        .unwrap();
    let mut answered = false;
    while let Ok(reply) = replies.recv_async().await {
        answered |= reply.result().is_ok();
    }
    assert!(answered, "no reply through the router");
    t.elapsed()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

async fn fleet_cpu(link: &Link, seconds: f64, payload: &[u8]) -> (f64, usize) {
    let mut drones = Vec::new();
    for i in 1..=FLEET {
        drones.push((uav(i), link.session(&uav(i)).await));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (cpu0, t0) = (link.cpu_s(), Instant::now());
    let mut tasks = Vec::new();
    for (i, (name, session)) in drones.into_iter().enumerate() {
        let payload = payload.to_vec();
        tasks.push(tokio::spawn(async move {
            // Spread the drones over the second, as independent clocks are.
            tokio::time::sleep(Duration::from_secs_f64(i as f64 / FLEET as f64)).await;
            let mut ticker = tokio::time::interval(Duration::from_secs(1));
            let end = Instant::now() + Duration::from_secs_f64(seconds);
            let mut asked = 0usize;
            while Instant::now() < end {
                ticker.tick().await;
                let replica = if asked % 2 == 0 { "cloud-a" } else { "cloud-b" };
                ask(&session, &name, replica, &payload).await;
                asked += 1;
            }
            let _ = session.close().await;
            asked
        }));
    }
    let mut asked = 0;
    for task in tasks {
        asked += task.await.unwrap();
    }
    let cpu = 100.0 * (link.cpu_s() - cpu0) / t0.elapsed().as_secs_f64();
    (cpu, asked)
}

async fn report(full: bool) -> String {
    let (round_trips, fleet_s) = if full { (400, 30.0) } else { (20, 3.0) };
    let dir = std::env::temp_dir().join(format!("fly0-bench-tls-{}", std::process::id()));
    let links = [plain_link(), secure_link(&dir)];
    let payload = vec![0x5a_u8; QUERY_BYTES];
    let mut served = Vec::new();
    let mut drones = Vec::new();
    for link in &links {
        served.push(replicas(link).await);
        drones.push(link.session("uav-1").await);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    // Warm-up, then alternate the two routers query by query.
    for (drone, _) in drones.iter().zip(&links) {
        for _ in 0..10 {
            ask(drone, "uav-1", "cloud-a", &payload).await;
        }
    }
    let mut rtt_ms: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for i in 0..round_trips {
        let replica = if i % 2 == 0 { "cloud-a" } else { "cloud-b" };
        for (k, drone) in drones.iter().enumerate() {
            rtt_ms[k].push(ask(drone, "uav-1", replica, &payload).await.as_secs_f64() * 1e3);
        }
    }
    for d in drones {
        let _ = d.close().await;
    }
    let mut lines = vec![format!(
        "fleet's link, zenohd 1.10: {QUERY_BYTES}-byte query, {REPLY_BYTES}-byte reply, \
         {round_trips} round trips each (alternating); fleet: {FLEET} drones at 1 Hz for {fleet_s:.0} s"
    )];
    lines.push(format!(
        "{:<20} {:>10} {:>10} {:>22}",
        "link", "RTT P50", "RTT P95", "router CPU at fleet load"
    ));
    for (k, link) in links.iter().enumerate() {
        rtt_ms[k].sort_by(f64::total_cmp);
        let (cpu, asked) = fleet_cpu(link, fleet_s, &payload).await;
        lines.push(format!(
            "{:<20} {:>7.2} ms {:>7.2} ms {:>10.1} % of a core ({asked} queries)",
            link.name,
            percentile(&rtt_ms[k], 0.5),
            percentile(&rtt_ms[k], 0.95),
            cpu
        ));
    }
    drop(served);
    drop(links);
    std::fs::remove_dir_all(&dir).ok();
    lines.join("\n")
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    assert!(
        zenohd().is_file(),
        "no zenohd at {}: ./ci.sh installs it (or set FLY0_ZENOHD)",
        zenohd().display()
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    println!("\n{}\n", runtime.block_on(report(full)));
}

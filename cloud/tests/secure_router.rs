//! The fleet's link behind a real `zenohd` in its secure configuration:
//! certificates from `fly0_cloud::pki`, the router file from
//! `fly0_cloud::router_config` (TLS listener only, mutual TLS, access
//! control by certificate common name, default deny), and sessions that
//! this test controls, each holding one identity.
//!
//! Checked, every attempt bounded in time:
//! 1. without a certificate, with one of another authority, with an expired
//!    one, or over plain TCP, no session opens;
//! 2. `uav-2` cannot ask `uav-1`'s mission queryable, read `uav-1`'s camera,
//!    fake `uav-1`'s status, or make its own grounding queryable or replica
//!    token seen;
//! 3. a rogue queryable (a drone's, an operator's) never answers `uav-1`'s
//!    groundings, while the replica always does;
//! 4. the operator's mission query reaches `uav-1` and is answered, and it
//!    reads `uav-1`'s status;
//! 5. the router logs each refusal.
//!
//! Every negative has a positive control on the same path and at the same
//! time, so that "nothing arrived" cannot mean "nothing was working".
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};

use common::routed::{answering, stand_in_replica, wait_for_router};
use common::*;
use fly0_cloud::pki::{Authority, Role, Validity};
use fly0_cloud::router_config::{render, router_config, Fleet, RouterSetup};
use fly0_edge::service::replicas::LiveReplicas;
use fly0_proto::keys::{self, KeyId, Sensor};
use fly0_proto::zenoh_settings::TlsFiles;
use fly0_proto::{ZenohMode, ZenohSettings};
use fly0_tests::{free_tcp_port, wait_until_async};
use tokio::process::{Child, Command};

fn id(s: &str) -> KeyId {
    KeyId::new(s).unwrap()
}

/// A PKI, a router file and a running router on a free loopback port.
struct SecureRouter {
    dir: PathBuf,
    /// Whether the folder is this router's to remove.
    owns_dir: bool,
    port: u16,
    log: PathBuf,
    _router: Child,
}

/// The test deployment's authority and identities in `dir` (made anew).
fn make_pki(dir: &Path) {
    std::fs::remove_dir_all(dir).ok();
    let ca = Authority::create(dir, "fly0 test CA", Validity::days_from_now(2)).unwrap();
    let day = Validity::days_from_now(1);
    ca.issue(Role::Router, "zenohd", &["127.0.0.1".into()], day)
        .unwrap();
    for uav in ["uav-1", "uav-2"] {
        ca.issue(Role::Uav, uav, &[], day).unwrap();
    }
    ca.issue(Role::Replica, "cloud-a", &[], day).unwrap();
    ca.issue(Role::Operator, "operator", &[], day).unwrap();
}

impl SecureRouter {
    async fn start(name: &str) -> SecureRouter {
        let dir = std::env::temp_dir().join(format!("fly0-secure-{name}-{}", std::process::id()));
        make_pki(&dir);
        let mut router = SecureRouter::start_on(&dir, |_| {}).await;
        router.owns_dir = true;
        router
    }

    /// A router on the PKI of `dir`, its generated configuration changed by
    /// `edit` first.
    async fn start_on(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) -> SecureRouter {
        let port = free_tcp_port().unwrap();
        let fleet = Fleet {
            uavs: vec![id("uav-1"), id("uav-2")],
            replicas: vec![id("cloud-a")],
            operators: vec![id("operator")],
        };
        let setup = RouterSetup {
            listen: vec![format!("tls/127.0.0.1:{port}")],
            pki_dir: dir.display().to_string(),
            router_name: "zenohd".into(),
        };
        let mut config = router_config(&fleet, &setup).unwrap();
        edit(&mut config);
        let file = dir.join(format!("zenohd-{port}.json5"));
        std::fs::write(&file, render(&config, "test")).unwrap();
        let log = dir.join(format!("zenohd-{port}.log"));
        let out = std::fs::File::create(&log).unwrap();
        let router = Command::new(zenohd())
            .arg("-c")
            .arg(&file)
            // Refusals are logged at trace level by the ACL interceptor.
            .env(
                "RUST_LOG",
                "warn,zenoh::net::routing::interceptor::access_control=trace",
            )
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .kill_on_drop(true)
            .spawn()
            .unwrap();
        wait_for_router(port).await;
        SecureRouter {
            dir: dir.to_owned(),
            owns_dir: false,
            port,
            log,
            _router: router,
        }
    }

    fn endpoint(&self) -> String {
        format!("tls/127.0.0.1:{}", self.port)
    }

    fn files(&self, name: &str) -> TlsFiles {
        files_in(&self.dir, name)
    }

    fn settings(&self, tls: TlsFiles) -> ZenohSettings {
        ZenohSettings {
            mode: ZenohMode::Client,
            connect: vec![self.endpoint()],
            tls: Some(tls),
            ..ZenohSettings::default()
        }
    }

    /// A session as `name` (a certificate of the deployment).
    async fn session(&self, name: &str) -> zenoh::Session {
        let config = self.settings(self.files(name)).to_zenoh().unwrap();
        within!(T, zenoh::open(config))
            .unwrap_or_else(|e| panic!("{name} cannot open a session: {e}"))
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

fn files_in(dir: &Path, name: &str) -> TlsFiles {
    TlsFiles {
        ca: dir.join("ca.pem"),
        certificate: dir.join(format!("{name}.pem")),
        private_key: dir.join(format!("{name}.key")),
    }
}

impl Drop for SecureRouter {
    fn drop(&mut self) {
        if self.owns_dir {
            std::fs::remove_dir_all(&self.dir).ok();
        }
    }
}

/// Opening must fail, and within the bound (a client gives up at once
/// when its endpoint refuses it).
async fn refused(what: &str, config: zenoh::Config) {
    match within!(T, zenoh::open(config)) {
        Ok(session) => {
            let _ = session.close().await;
            panic!("{what}: a session opened");
        }
        Err(e) => eprintln!("{what}: refused ({e})"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_session_opens_without_a_valid_certificate_of_the_deployment() {
    let router = SecureRouter::start("certs").await;
    // The control: a valid drone certificate opens a session.
    let good = router.session("uav-1").await;
    within!(T, good.close()).unwrap();

    // No client certificate: only the CA.
    let mut bare = zenoh::Config::default();
    bare.insert_json5("mode", "\"client\"").unwrap();
    bare.insert_json5("connect/endpoints", &format!("[\"{}\"]", router.endpoint()))
        .unwrap();
    let ca = router.dir.join("ca.pem").display().to_string();
    bare.insert_json5("transport/link/tls/root_ca_certificate", &format!("{ca:?}"))
        .unwrap();
    refused("no client certificate", bare).await;

    // Plain TCP to the TLS port.
    let plain = ZenohSettings {
        mode: ZenohMode::Client,
        connect: vec![format!("tcp/127.0.0.1:{}", router.port)],
        ..ZenohSettings::default()
    };
    refused("plain TCP", plain.to_zenoh().unwrap()).await;

    // A certificate named uav-1 from another authority.
    let stranger = router.dir.join("stranger");
    let other = Authority::create(&stranger, "not ours", Validity::days_from_now(1)).unwrap();
    other
        .issue(Role::Uav, "uav-1", &[], Validity::days_from_now(1))
        .unwrap();
    let forged = TlsFiles {
        ca: router.dir.join("ca.pem"),
        ..files_in(&stranger, "uav-1")
    };
    refused(
        "another authority",
        router.settings(forged).to_zenoh().unwrap(),
    )
    .await;

    // Our authority, but expired an hour ago.
    let lapsed = router.dir.join("lapsed");
    let now = SystemTime::now();
    Authority::load(&router.dir)
        .unwrap()
        .issue_in(
            &lapsed,
            Role::Uav,
            "uav-1",
            &[],
            Validity {
                not_before: now - Duration::from_secs(7200),
                not_after: now - Duration::from_secs(3600),
            },
        )
        .unwrap();
    let expired = TlsFiles {
        ca: router.dir.join("ca.pem"),
        ..files_in(&lapsed, "uav-1")
    };
    refused("expired", router.settings(expired).to_zenoh().unwrap()).await;
}

/// Samples received on one subscriber: key and payload.
#[derive(Clone, Default)]
struct Inbox(Arc<Mutex<Vec<(String, String)>>>);

impl Inbox {
    fn keys(&self) -> Vec<String> {
        self.0
            .lock()
            .unwrap()
            .iter()
            .map(|(k, _)| k.clone())
            .collect()
    }
    fn payloads(&self) -> Vec<String> {
        self.0
            .lock()
            .unwrap()
            .iter()
            .map(|(_, p)| p.clone())
            .collect()
    }
    fn push(&self, key: &str, payload: String) {
        self.0.lock().unwrap().push((key.to_owned(), payload));
    }
}

async fn subscribe(session: &zenoh::Session, key: &str) -> (Inbox, zenoh::pubsub::Subscriber<()>) {
    let inbox = Inbox::default();
    let into = inbox.clone();
    let subscriber = session
        .declare_subscriber(key.to_owned())
        .callback(move |s| {
            let payload = s
                .payload()
                .try_to_string()
                .map_or_else(|_| "?".into(), |p| p.into_owned());
            into.push(s.key_expr().as_str(), payload);
        })
        .await
        .unwrap();
    (inbox, subscriber)
}

/// Who answered one get on `key` (payloads), within a short timeout. No
/// consolidation: zenoh's default keeps one reply per key, which would hide
/// a rogue's answer behind the replica's.
async fn answers(session: &zenoh::Session, key: &str) -> Vec<String> {
    let get = session
        .get(key)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(2));
    let replies = within!(T, get).unwrap();
    let mut who = Vec::new();
    while let Ok(reply) = within!(T, replies.recv_async()) {
        if let Ok(sample) = reply.result() {
            who.push(sample.payload().try_to_string().unwrap().into_owned());
        }
    }
    who
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_identity_reaches_only_its_own_keys() {
    let router = SecureRouter::start("acl").await;
    let uav1 = id("uav-1");
    // uav-1 twice: its sensors (the world) and its edge.
    let world = router.session("uav-1").await;
    let edge = router.session("uav-1").await;
    let hostile = router.session("uav-2").await;
    let operator = router.session("operator").await;
    let replica = router.session("cloud-a").await;
    let cloud_a = id("cloud-a");

    // The edge's side: camera subscriber, mission queryable, replica watch.
    let camera = keys::sensor(&uav1, Sensor::Camera);
    let (edge_camera, _s1) = subscribe(&edge, &camera).await;
    let missions = Inbox::default();
    let seen = missions.clone();
    let _mission = edge
        .declare_queryable(keys::mission(&uav1))
        .callback(move |query| {
            seen.push(query.key_expr().as_str(), String::new());
            tokio::spawn(async move {
                let _ = query.reply(query.key_expr().clone(), "accepted").await;
            });
        })
        .await
        .unwrap();
    let (live, _watch) = LiveReplicas::watch(&edge).unwrap();

    // The replica's side: the two grounding queryables and its token.
    let _replica = stand_in_replica(&replica, &cloud_a).await;

    // The hostile drone and a rogue operator: every trick at once.
    let (stolen_camera, _s2) = subscribe(&hostile, &camera).await;
    let (stolen_all, _s3) = subscribe(&hostile, "fly0/**").await;
    let _rogue_plain = answering(&hostile, keys::GROUNDING_ALL_UAVS, "uav-2").await;
    let _rogue_addressed = answering(
        &hostile,
        &keys::grounding_at_replica_all_uavs(&cloud_a),
        "uav-2",
    )
    .await;
    let _rogue_operator = answering(&operator, keys::GROUNDING_ALL_UAVS, "operator").await;
    let _rogue_token = hostile
        .liveliness()
        .declare_token(keys::cloud_replica(&id("rogue")))
        .await
        .unwrap();
    let _rogue_token_2 = operator
        .liveliness()
        .declare_token(keys::cloud_replica(&id("rogue-operator")))
        .await
        .unwrap();

    // The operator reads uav-1's status.
    let (statuses, _s4) = subscribe(&operator, &keys::status(&uav1)).await;

    // Positive controls, bounded: the replica is seen alive, its
    // groundings answered, the camera delivered, the operator's mission
    // answered, the status read.
    let what = "the edge to see cloud-a alive";
    wait_until_async(what, T, Duration::from_millis(20), || {
        let ids = live.ids();
        let up = ids.contains(&cloud_a);
        async move { up.then_some(()).ok_or(format!("{ids:?}")) }
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let addressed_key = keys::grounding_at_replica(&uav1, &cloud_a);
    let what = "the replica to answer uav-1's grounding";
    wait_until_async(what, T, Duration::from_millis(50), || async {
        let who = answers(&edge, &addressed_key).await;
        (!who.is_empty()).then_some(()).ok_or(format!("{who:?}"))
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let camera_pub = world.declare_publisher(camera.clone()).await.unwrap();
    let status_pub = edge.declare_publisher(keys::status(&uav1)).await.unwrap();
    let what = "uav-1's camera to reach its edge and its status the operator";
    wait_until_async(what, T, Duration::from_millis(50), || async {
        camera_pub.put("frame").await.unwrap();
        status_pub.put("status").await.unwrap();
        let (got_camera, got_status) = (edge_camera.keys().len(), statuses.keys().len());
        (got_camera >= 3 && got_status >= 3)
            .then_some(())
            .ok_or(format!("camera {got_camera}, status {got_status}"))
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let answered = answers(&operator, &keys::mission(&uav1)).await;
    assert_eq!(
        answered,
        ["accepted"],
        "the operator's mission reaches uav-1"
    );
    assert_eq!(missions.keys().len(), 1);

    // Now the hostile side, with every path shown to work.
    for _ in 0..10 {
        for key in [keys::grounding(&uav1), addressed_key.clone()] {
            let who = answers(&edge, &key).await;
            assert_eq!(who, ["cloud-a"], "only the replica answers {key}");
        }
    }
    let mission_by_uav2 = answers(&hostile, &keys::mission(&uav1)).await;
    assert!(mission_by_uav2.is_empty(), "{mission_by_uav2:?}");
    assert_eq!(
        missions.keys().len(),
        1,
        "uav-2's mission never reached uav-1"
    );
    // uav-2 fakes uav-1's status and puts under uav-1's keys.
    for _ in 0..10 {
        hostile.put(keys::status(&uav1), "fake").await.unwrap();
        hostile.put(camera.clone(), "fake frame").await.unwrap();
        camera_pub.put("frame").await.unwrap();
        status_pub.put("status").await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let camera_count = edge_camera.keys().len();
    let status_count = statuses.keys().len();
    assert!(
        edge_camera.payloads().iter().all(|p| p == "frame"),
        "uav-2's fake frames reached uav-1's edge"
    );
    assert!(
        statuses.payloads().iter().all(|p| p == "status"),
        "uav-2's fake status reached the operator"
    );
    // uav-2's own subscribers see its own fakes (zenoh delivers a
    // session's puts to its own subscribers without the router), never
    // what uav-1 put.
    for (what, inbox) in [("camera", &stolen_camera), ("fly0/**", &stolen_all)] {
        let real: Vec<String> = inbox
            .payloads()
            .into_iter()
            .filter(|p| p == "frame" || p == "status")
            .collect();
        assert!(real.is_empty(), "uav-2 read uav-1's {what}: {real:?}");
        assert!(
            !inbox.keys().is_empty(),
            "uav-2's {what} subscriber saw not even its own puts"
        );
    }
    // The real ones kept arriving beside the fakes.
    assert!(camera_count >= 13, "camera {camera_count}");
    assert!(status_count >= 13, "status {status_count}");
    let ids = live.ids();
    assert_eq!(ids, [cloud_a], "only the replica's token is seen");

    // The router said so.
    let log = router.log_text();
    for refusal in ["Declare Queryable", "Liveliness Token", "Query", "Put"] {
        assert!(
            log.lines()
                .any(|l| l.contains("is unauthorized to") && l.contains(refusal)),
            "no refusal of {refusal:?} in the router's log"
        );
    }

    for s in [world, edge, hostile, operator, replica] {
        within!(T, s.close()).unwrap();
    }
}

/// The PyPI client as a hostile drone: `python/hostile_client.py` with
/// uav-2's certificate, then with none, while the fleet works beside it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hostile_python_client_gets_nothing_of_another_drone() {
    use tokio::io::{AsyncBufReadExt, BufReader};
    let python = python();
    let router = SecureRouter::start("python").await;
    let uav1 = id("uav-1");
    let cloud_a = id("cloud-a");
    let world1 = router.session("uav-1").await;
    let world2 = router.session("uav-2").await;
    let edge = router.session("uav-1").await;
    let replica = router.session("cloud-a").await;
    let _replica = stand_in_replica(&replica, &cloud_a).await;
    let missions = Inbox::default();
    let seen = missions.clone();
    let _mission = edge
        .declare_queryable(keys::mission(&uav1))
        .callback(move |query| seen.push(query.key_expr().as_str(), String::new()))
        .await
        .unwrap();
    let (live, _watch) = LiveReplicas::watch(&edge).unwrap();

    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/hostile_client.py"
    );
    let run = |files: Option<TlsFiles>| {
        let mut command = Command::new(&python);
        command.arg(script).arg(router.endpoint());
        command.arg(router.dir.join("ca.pem"));
        match &files {
            Some(f) => command.arg(&f.certificate).arg(&f.private_key),
            None => command.args(["-", "-"]),
        };
        command
            .arg("4")
            .stdout(std::process::Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .unwrap()
    };

    // Without a certificate: no session.
    let bare = within!(T, run(None).wait_with_output()).unwrap();
    let said: serde_json::Value =
        serde_json::from_slice(&bare.stdout).unwrap_or_else(|e| panic!("{e}: {bare:?}"));
    assert_eq!(said["opened"], false, "{said}");

    // With uav-2's: it runs its tricks while the fleet works.
    let mut hostile = run(Some(router.files("uav-2")));
    let mut lines = BufReader::new(hostile.stdout.take().unwrap()).lines();
    let ready = within!(T, lines.next_line()).unwrap();
    assert_eq!(ready.as_deref(), Some("READY"), "{ready:?}");
    let camera1 = keys::sensor(&uav1, Sensor::Camera);
    let camera2 = keys::sensor(&id("uav-2"), Sensor::Camera);
    let last = loop {
        world1.put(camera1.clone(), "frame").await.unwrap();
        world2.put(camera2.clone(), "frame").await.unwrap();
        let who = answers(&edge, &keys::grounding(&uav1)).await;
        assert!(who.iter().all(|w| w == "cloud-a"), "{who:?}");
        if let Ok(Ok(Some(line))) =
            tokio::time::timeout(Duration::from_millis(50), lines.next_line()).await
        {
            break line;
        }
    };
    let said: serde_json::Value = serde_json::from_str(&last).unwrap();
    assert_eq!(said["opened"], true, "{said}");
    assert!(said["own_camera"].as_u64() > Some(0), "the control: {said}");
    assert_eq!(said["uav1_camera"], 0, "{said}");
    assert_eq!(said["mission_replies"], 0, "{said}");
    assert_eq!(said["queries_reached_rogue"], 0, "{said}");
    assert!(missions.keys().is_empty(), "uav-2's mission reached uav-1");
    assert!(
        !live.ids().contains(&id("python-rogue")),
        "the rogue token was seen: {:?}",
        live.ids()
    );
    for s in [world1, world2, edge, replica] {
        within!(T, s.close()).unwrap();
    }
}

/// Which of the fleet's paths fail on `router` within `patience`: each
/// one retried until it works or the time is up.
async fn broken_paths(router: &SecureRouter, patience: Duration) -> Vec<&'static str> {
    let uav1 = id("uav-1");
    let cloud_a = id("cloud-a");
    let world = router.session("uav-1").await;
    let edge = router.session("uav-1").await;
    let operator = router.session("operator").await;
    let replica = router.session("cloud-a").await;
    let (camera, _s1) = subscribe(&edge, &keys::sensor(&uav1, Sensor::Camera)).await;
    let (status, _s2) = subscribe(&operator, &keys::status(&uav1)).await;
    let _mission = answering(&edge, &keys::mission(&uav1), "accepted").await;
    let _replica = stand_in_replica(&replica, &cloud_a).await;
    let (edge_live, _w1) = LiveReplicas::watch(&edge).unwrap();
    let (operator_live, _w2) = LiveReplicas::watch(&operator).unwrap();
    let mut open: Vec<&'static str> = vec![
        "plain grounding",
        "addressed grounding",
        "mission",
        "camera",
        "status",
        "edge sees the replica",
        "operator sees the replica",
    ];
    // Declared publishers, as the world and the edge use: they send only
    // while they know of a subscriber.
    let camera_pub = world
        .declare_publisher(keys::sensor(&uav1, Sensor::Camera))
        .await
        .unwrap();
    let status_pub = edge.declare_publisher(keys::status(&uav1)).await.unwrap();
    let deadline = tokio::time::Instant::now() + patience;
    while !open.is_empty() && tokio::time::Instant::now() < deadline {
        camera_pub.put("frame").await.unwrap();
        status_pub.put("status").await.unwrap();
        let mut works = Vec::new();
        for path in open.iter().copied() {
            let ok = match path {
                "plain grounding" => !answers(&edge, &keys::grounding(&uav1)).await.is_empty(),
                "addressed grounding" => {
                    let key = keys::grounding_at_replica(&uav1, &cloud_a);
                    !answers(&edge, &key).await.is_empty()
                }
                "mission" => !answers(&operator, &keys::mission(&uav1)).await.is_empty(),
                // Three samples, not one: a declared publisher that is
                // told of no subscriber may still send its first sample
                // before the router's answer arrives.
                "camera" => camera.keys().len() >= 3,
                "status" => status.keys().len() >= 3,
                "edge sees the replica" => !edge_live.ids().is_empty(),
                _ => !operator_live.ids().is_empty(),
            };
            if ok {
                works.push(path);
            }
        }
        open.retain(|p| !works.contains(p));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drop((camera_pub, status_pub));
    for s in [world, edge, operator, replica] {
        within!(T, s.close()).unwrap();
    }
    open
}

/// Least privilege, measured: with every rule the fleet's seven paths
/// work; with any one allowed message of any one rule of uav-1, the
/// replica or the operator taken out, at least one path breaks. So the
/// router allows nothing the fleet does not use (and zenoh's filtering of
/// queries, replies and liveliness is what this file's rules assume).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_allowed_message_is_used() {
    let dir = std::env::temp_dir().join(format!("fly0-secure-ablation-{}", std::process::id()));
    make_pki(&dir);
    let all = SecureRouter::start_on(&dir, |_| {}).await;
    let broken = broken_paths(&all, T).await;
    assert!(broken.is_empty(), "with every rule: {broken:?} broken");
    drop(all);
    let fleet = Fleet {
        uavs: vec![id("uav-1")],
        replicas: vec![id("cloud-a")],
        operators: vec![id("operator")],
    };
    let setup = RouterSetup {
        listen: vec!["tls/127.0.0.1:7447".into()],
        pki_dir: "-".into(),
        router_name: "zenohd".into(),
    };
    let rules = router_config(&fleet, &setup).unwrap()["access_control"]["rules"].clone();
    let mut tried = 0;
    for rule in rules.as_array().unwrap() {
        let rule_id = rule["id"].as_str().unwrap().to_owned();
        for message in rule["messages"].as_array().unwrap() {
            let message = message.as_str().unwrap().to_owned();
            let (r, m) = (rule_id.clone(), message.clone());
            let router = SecureRouter::start_on(&dir, move |config| without(config, &r, &m)).await;
            let broken = broken_paths(&router, Duration::from_secs(2)).await;
            eprintln!("without {rule_id} {message}: {broken:?} broken");
            assert!(
                !broken.is_empty(),
                "{rule_id} allows {message} but the fleet works without it"
            );
            tried += 1;
        }
    }
    assert_eq!(
        tried, 21,
        "every allowed message of uav-1, cloud-a and the operator"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `config` without `message` in rule `rule_id` (and without the rule,
/// and its mention in a policy, once it allows nothing).
fn without(config: &mut serde_json::Value, rule_id: &str, message: &str) {
    let acl = &mut config["access_control"];
    for rule in acl["rules"].as_array_mut().unwrap() {
        if rule["id"] == rule_id {
            rule["messages"]
                .as_array_mut()
                .unwrap()
                .retain(|m| m != message);
        }
    }
    let empty = |r: &serde_json::Value| r["messages"].as_array().is_some_and(Vec::is_empty);
    let emptied: Vec<serde_json::Value> = acl["rules"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| empty(r))
        .map(|r| r["id"].clone())
        .collect();
    acl["rules"].as_array_mut().unwrap().retain(|r| !empty(r));
    for policy in acl["policies"].as_array_mut().unwrap() {
        policy["rules"]
            .as_array_mut()
            .unwrap()
            .retain(|r| !emptied.contains(r));
    }
}

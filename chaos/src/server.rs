//! The proxy registry: named proxies, their toxics and timelines. Every API call and
//! config entry goes through [`Chaos`]; the socket pumps only see what it publishes.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Weak};

use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::error::{Error, Result};
use crate::events::{Clock, EventKind, EventLog, EventPage, NewEvent};
use crate::link::{Nanos, Published};
use crate::metrics::{render_prometheus, ProxyMetrics, ProxySnapshot};
use crate::proxy::{Listener, Runtime};
use crate::timeline::{Position, Scenario, Timeline, TIMELINE_TOXIC_PREFIX};
use crate::toxic::{validate_name, Protocol, Toxic, ToxicPatch, ToxicSpec};

/// Default listen address of a proxy when none is given.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:0";
/// Most proxies one server holds.
pub const MAX_PROXIES: usize = 1024;
/// Most toxics one proxy holds.
pub const MAX_TOXICS: usize = 64;

/// A proxy to create (`POST /proxies`, `POST /populate`, config files).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProxySpec {
    /// Unique name.
    pub name: String,
    /// `ip:port` or `host:port` to listen on; port 0 picks a free port.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listen: Option<String>,
    /// `host:port` to forward to (resolved at each dial).
    pub upstream: String,
    /// Listen at once (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
    /// `tcp` (default) or `udp` (our extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol: Option<Protocol>,
    /// Seed of this proxy's jitter/loss/toxicity rolls (default: the server's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Toxics to add at once (our extension; Toxiproxy's populate ignores them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub toxics: Vec<ToxicSpec>,
}

/// A partial update of a proxy (`POST /proxies/{name}`).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProxyPatch {
    /// Must equal the current name if given.
    #[serde(default)]
    pub name: Option<String>,
    /// New listen address (rebinds).
    #[serde(default)]
    pub listen: Option<String>,
    /// New upstream (new connections use it; existing ones are closed).
    #[serde(default)]
    pub upstream: Option<String>,
    /// Enable or disable.
    #[serde(default)]
    pub enabled: Option<bool>,
    /// Must equal the current protocol if given.
    #[serde(default)]
    pub protocol: Option<Protocol>,
    /// Ignored (clients that post back a whole proxy object send it).
    #[serde(default)]
    pub toxics: Option<Value>,
}

/// A proxy as the API shows it (Toxiproxy's shape plus `protocol`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProxyView {
    /// Name.
    pub name: String,
    /// The bound address (the real port when 0 was asked).
    pub listen: String,
    /// Upstream.
    pub upstream: String,
    /// Whether it is listening.
    pub enabled: bool,
    /// Transport.
    pub protocol: Protocol,
    /// Its toxics, in application order.
    pub toxics: Vec<Value>,
}

/// State of a proxy's timeline (`GET /proxies/{name}/timeline`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimelineStatus {
    /// Scenario name.
    pub name: String,
    /// Clock time of its start, ms since the server started (as event `t_ms`).
    pub started_at_ms: f64,
    /// Time since its start, ms.
    pub elapsed_ms: f64,
    /// Current step index (absent when finished or stopped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<usize>,
    /// Current step name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_name: Option<String>,
    /// Current pass (repeating scenarios).
    pub pass: u64,
    /// `running`, `finished` or `stopped`.
    pub state: String,
    /// Step names and start offsets (ms).
    pub steps: Vec<(String, f64)>,
    /// One pass, ms.
    pub total_ms: f64,
}

struct Running {
    task: JoinHandle<()>,
    stop: watch::Sender<bool>,
}

struct TimelineRun {
    timeline: Arc<Timeline>,
    started_at: Nanos,
    task: JoinHandle<()>,
    stopped: bool,
}

struct Entry {
    protocol: Protocol,
    listen: String,
    upstream: String,
    toxics: Vec<Published>,
    publish: watch::Sender<Arc<Vec<Published>>>,
    metrics: Arc<ProxyMetrics>,
    seed: Arc<AtomicU64>,
    conn_counter: Arc<AtomicU64>,
    running: Option<Running>,
    timeline: Option<TimelineRun>,
}

impl Entry {
    fn view(&self, name: &str) -> ProxyView {
        ProxyView {
            name: name.to_owned(),
            listen: self.listen.clone(),
            upstream: self.upstream.clone(),
            enabled: self.running.is_some(),
            protocol: self.protocol,
            toxics: self.toxics.iter().map(|p| p.toxic.to_json()).collect(),
        }
    }

    fn publish(&self) {
        self.publish.send_replace(Arc::new(self.toxics.clone()));
    }
}

struct Inner {
    clock: Clock,
    events: Arc<EventLog>,
    registry: tokio::sync::Mutex<BTreeMap<String, Entry>>,
    seed: u64,
    revision: AtomicU64,
}

/// The fault-injecting proxy server: cheap to clone, all clones share state.
#[derive(Clone)]
pub struct Chaos {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Chaos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Chaos")
            .field("seed", &self.inner.seed)
            .finish()
    }
}

fn validate_upstream(upstream: &str) -> Result<()> {
    let ok = upstream
        .rsplit_once(':')
        .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0));
    if ok {
        Ok(())
    } else {
        Err(Error::BadRequest(format!(
            "upstream `{upstream}` is not host:port with a port in 1..=65535"
        )))
    }
}

async fn resolve_listen(listen: &str) -> Result<SocketAddr> {
    if let Ok(a) = listen.parse::<SocketAddr>() {
        return Ok(a);
    }
    let bad = || Error::BadRequest(format!("listen `{listen}` is not a bindable host:port"));
    if listen
        .rsplit_once(':')
        .is_none_or(|(_, p)| p.parse::<u16>().is_err())
    {
        return Err(bad());
    }
    tokio::net::lookup_host(listen)
        .await
        .map_err(|_| bad())?
        .next()
        .ok_or_else(bad)
}

fn event(proxy: &str, toxic: &Toxic) -> NewEvent {
    NewEvent {
        proxy: Some(proxy.to_owned()),
        toxic: Some(toxic.name.clone()),
        toxic_type: Some(toxic.kind.type_name().to_owned()),
        stream: Some(toxic.stream.as_str().to_owned()),
        detail: Some(toxic.to_json()["attributes"].to_string()),
        ..NewEvent::default()
    }
}

impl Chaos {
    /// An empty server whose proxies default to `seed`.
    pub fn new(seed: u64) -> Self {
        let clock = Clock::new();
        Self {
            inner: Arc::new(Inner {
                clock,
                events: Arc::new(EventLog::new(clock, EventLog::DEFAULT_CAPACITY)),
                registry: tokio::sync::Mutex::new(BTreeMap::new()),
                seed,
                revision: AtomicU64::new(1),
            }),
        }
    }

    /// The server's monotonic clock (event times are on it).
    pub fn clock(&self) -> Clock {
        self.inner.clock
    }

    /// The event log.
    pub fn events(&self) -> &EventLog {
        &self.inner.events
    }

    /// A page of the event log.
    pub fn event_page(&self, since: u64, proxy: Option<&str>, limit: usize) -> EventPage {
        self.inner.events.page(since, proxy, limit)
    }

    fn next_revision(&self) -> u64 {
        self.inner.revision.fetch_add(1, Relaxed)
    }

    async fn start(&self, name: &str, e: &mut Entry) -> Result<()> {
        if e.running.is_some() {
            return Ok(());
        }
        let addr = resolve_listen(&e.listen).await?;
        let listener = Listener::bind(e.protocol, addr).await?;
        let local = listener.local_addr()?;
        // Like Toxiproxy: keep the real address, so a disable/enable keeps the port.
        e.listen = local.to_string();
        let (stop, stop_rx) = watch::channel(false);
        let rt = Arc::new(Runtime {
            name: name.to_owned(),
            upstream: e.upstream.clone(),
            toxics: e.publish.subscribe(),
            stop: stop_rx,
            metrics: Arc::clone(&e.metrics),
            events: Arc::clone(&self.inner.events),
            clock: self.inner.clock,
            seed: Arc::clone(&e.seed),
            conn_counter: Arc::clone(&e.conn_counter),
            dialing: AtomicU64::new(0),
        });
        let task = listener.spawn(rt);
        e.running = Some(Running { task, stop });
        tracing::info!(proxy = name, listen = %local, upstream = %e.upstream, protocol = e.protocol.as_str(), "proxy listening");
        self.inner.events.record(
            EventKind::ProxyEnabled,
            NewEvent::proxy(name).detail(format!(
                "{} {} -> {}",
                e.protocol.as_str(),
                local,
                e.upstream
            )),
        );
        Ok(())
    }

    async fn stop(&self, name: &str, e: &mut Entry) {
        if let Some(r) = e.running.take() {
            r.stop.send_replace(true);
            r.task.abort();
            // Wait until the listening socket is closed, so its address can be
            // bound again at once.
            let _ = r.task.await;
            tracing::info!(proxy = name, "proxy disabled");
            self.inner
                .events
                .record(EventKind::ProxyDisabled, NewEvent::proxy(name));
        }
    }

    fn add_toxic_locked(
        &self,
        name: &str,
        e: &mut Entry,
        toxic: Toxic,
        extra: NewEvent,
    ) -> Result<()> {
        if !toxic.kind.supports(e.protocol) {
            return Err(Error::InvalidToxic(format!(
                "toxic type `{}` is not supported on {} proxies",
                toxic.kind.type_name(),
                e.protocol.as_str()
            )));
        }
        if e.toxics.iter().any(|p| p.toxic.name == toxic.name) {
            return Err(Error::ToxicExists(toxic.name));
        }
        if e.toxics.len() >= MAX_TOXICS {
            return Err(Error::InvalidToxic(format!(
                "a proxy holds at most {MAX_TOXICS} toxics"
            )));
        }
        let mut ev = event(name, &toxic);
        ev.timeline = extra.timeline;
        ev.step = extra.step;
        ev.step_name = extra.step_name;
        e.toxics.push(Published {
            revision: self.next_revision(),
            toxic: Arc::new(toxic),
        });
        self.inner.events.record(EventKind::ToxicAdded, ev);
        Ok(())
    }

    /// Create a proxy (and its toxics); it listens at once unless disabled.
    pub async fn create_proxy(&self, spec: ProxySpec) -> Result<ProxyView> {
        validate_name("proxy", &spec.name)?;
        validate_upstream(&spec.upstream)?;
        let protocol = spec.protocol.unwrap_or_default();
        let toxics = spec
            .toxics
            .iter()
            .map(Toxic::from_spec)
            .collect::<Result<Vec<_>>>()?;
        let mut reg = self.inner.registry.lock().await;
        if reg.contains_key(&spec.name) {
            return Err(Error::ProxyExists(spec.name));
        }
        if reg.len() >= MAX_PROXIES {
            return Err(Error::BadRequest(format!(
                "a server holds at most {MAX_PROXIES} proxies"
            )));
        }
        let listen = spec
            .listen
            .clone()
            .unwrap_or_else(|| DEFAULT_LISTEN.to_owned());
        resolve_listen(&listen).await?;
        let (publish, _) = watch::channel(Arc::new(Vec::new()));
        let mut e = Entry {
            protocol,
            listen,
            upstream: spec.upstream.clone(),
            toxics: Vec::new(),
            publish,
            metrics: Arc::default(),
            seed: Arc::new(AtomicU64::new(spec.seed.unwrap_or(self.inner.seed))),
            conn_counter: Arc::default(),
            running: None,
            timeline: None,
        };
        for t in toxics {
            self.add_toxic_locked(&spec.name, &mut e, t, NewEvent::default())?;
        }
        e.publish();
        if spec.enabled.unwrap_or(true) {
            self.start(&spec.name, &mut e).await?;
        }
        self.inner.events.record(
            EventKind::ProxyCreated,
            NewEvent::proxy(&spec.name).detail(format!(
                "{} {} -> {}",
                protocol.as_str(),
                e.listen,
                e.upstream
            )),
        );
        let view = e.view(&spec.name);
        reg.insert(spec.name, e);
        Ok(view)
    }

    /// All proxies, by name.
    pub async fn proxies(&self) -> Vec<ProxyView> {
        let reg = self.inner.registry.lock().await;
        reg.iter().map(|(n, e)| e.view(n)).collect()
    }

    /// One proxy.
    pub async fn proxy(&self, name: &str) -> Result<ProxyView> {
        let reg = self.inner.registry.lock().await;
        reg.get(name)
            .map(|e| e.view(name))
            .ok_or_else(|| Error::ProxyNotFound(name.to_owned()))
    }

    /// Change listen, upstream or enabled.
    pub async fn update_proxy(&self, name: &str, patch: ProxyPatch) -> Result<ProxyView> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(name)
            .ok_or_else(|| Error::ProxyNotFound(name.to_owned()))?;
        if patch.name.as_deref().is_some_and(|n| n != name) {
            return Err(Error::BadRequest("a proxy cannot be renamed".into()));
        }
        if patch.protocol.is_some_and(|p| p != e.protocol) {
            return Err(Error::BadRequest("a proxy's protocol cannot change".into()));
        }
        if let Some(u) = &patch.upstream {
            validate_upstream(u)?;
        }
        if let Some(l) = &patch.listen {
            resolve_listen(l).await?;
        }
        let was = e.running.is_some();
        let rebind = patch.listen.as_ref().is_some_and(|l| *l != e.listen)
            || patch.upstream.as_ref().is_some_and(|u| *u != e.upstream);
        let want = patch.enabled.unwrap_or(was);
        if rebind || !want {
            self.stop(name, e).await;
        }
        let old = (e.listen.clone(), e.upstream.clone());
        if let Some(l) = patch.listen {
            e.listen = l;
        }
        if let Some(u) = patch.upstream {
            e.upstream = u;
        }
        if want {
            if let Err(err) = self.start(name, e).await {
                // Keep the proxy as it was if the new address cannot be bound.
                (e.listen, e.upstream) = old;
                if was {
                    let _ = self.start(name, e).await;
                }
                return Err(err);
            }
        }
        if rebind {
            self.inner.events.record(
                EventKind::ProxyUpdated,
                NewEvent::proxy(name).detail(format!("{} -> {}", e.listen, e.upstream)),
            );
        }
        Ok(e.view(name))
    }

    /// Delete a proxy: stop listening, close its connections, stop its timeline.
    pub async fn delete_proxy(&self, name: &str) -> Result<()> {
        let mut reg = self.inner.registry.lock().await;
        let mut e = reg
            .remove(name)
            .ok_or_else(|| Error::ProxyNotFound(name.to_owned()))?;
        if let Some(t) = e.timeline.take() {
            t.task.abort();
        }
        self.stop(name, &mut e).await;
        self.inner
            .events
            .record(EventKind::ProxyDeleted, NewEvent::proxy(name));
        Ok(())
    }

    /// A proxy's toxics in application order.
    pub async fn toxics(&self, proxy: &str) -> Result<Vec<Toxic>> {
        let reg = self.inner.registry.lock().await;
        let e = reg
            .get(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        Ok(e.toxics.iter().map(|p| (*p.toxic).clone()).collect())
    }

    /// One toxic.
    pub async fn toxic(&self, proxy: &str, name: &str) -> Result<Toxic> {
        self.toxics(proxy)
            .await?
            .into_iter()
            .find(|t| t.name == name)
            .ok_or_else(|| Error::ToxicNotFound(name.to_owned()))
    }

    /// Add a toxic; it acts on existing and new connections at once.
    pub async fn add_toxic(&self, proxy: &str, toxic: Toxic) -> Result<Toxic> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        self.add_toxic_locked(proxy, e, toxic.clone(), NewEvent::default())?;
        e.publish();
        Ok(toxic)
    }

    /// Update a toxic's toxicity or attributes (connections roll its toxicity again).
    pub async fn update_toxic(&self, proxy: &str, name: &str, patch: &ToxicPatch) -> Result<Toxic> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        let revision = self.next_revision();
        let p = e
            .toxics
            .iter_mut()
            .find(|p| p.toxic.name == name)
            .ok_or_else(|| Error::ToxicNotFound(name.to_owned()))?;
        let new = p.toxic.patched(patch)?;
        *p = Published {
            revision,
            toxic: Arc::new(new.clone()),
        };
        e.publish();
        self.inner
            .events
            .record(EventKind::ToxicUpdated, event(proxy, &new));
        Ok(new)
    }

    /// Remove a toxic.
    pub async fn remove_toxic(&self, proxy: &str, name: &str) -> Result<()> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        let i = e
            .toxics
            .iter()
            .position(|p| p.toxic.name == name)
            .ok_or_else(|| Error::ToxicNotFound(name.to_owned()))?;
        let p = e.toxics.remove(i);
        e.publish();
        self.inner
            .events
            .record(EventKind::ToxicRemoved, event(proxy, &p.toxic));
        Ok(())
    }

    /// Toxiproxy's populate: create each proxy; one that exists with the same listen
    /// and upstream is kept (and enabled as asked), one that differs is replaced.
    pub async fn populate(&self, specs: Vec<ProxySpec>) -> Result<Vec<ProxyView>> {
        let mut out = Vec::with_capacity(specs.len());
        for spec in specs {
            let existing = self.proxy(&spec.name).await.ok();
            if let Some(view) = existing {
                let same_listen = spec.listen.as_ref().is_none_or(|l| *l == view.listen);
                if same_listen
                    && spec.upstream == view.upstream
                    && spec.protocol.unwrap_or_default() == view.protocol
                {
                    let patch = ProxyPatch {
                        enabled: Some(spec.enabled.unwrap_or(true)),
                        ..ProxyPatch::default()
                    };
                    out.push(self.update_proxy(&spec.name, patch).await?);
                    continue;
                }
                self.delete_proxy(&spec.name).await?;
            }
            out.push(self.create_proxy(spec).await?);
        }
        Ok(out)
    }

    /// Toxiproxy's reset: stop every timeline, remove every toxic, enable every proxy.
    pub async fn reset(&self) -> Result<()> {
        let mut reg = self.inner.registry.lock().await;
        let mut first_err = None;
        for (name, e) in reg.iter_mut() {
            if let Some(t) = e.timeline.as_mut() {
                if !t.task.is_finished() {
                    t.task.abort();
                    t.stopped = true;
                }
            }
            e.toxics.clear();
            e.publish();
            if let Err(err) = self.start(name, e).await {
                first_err.get_or_insert(err);
            }
        }
        self.inner
            .events
            .record(EventKind::ResetAll, NewEvent::default());
        first_err.map_or(Ok(()), Err)
    }

    /// Stop everything (used at shutdown).
    pub async fn shutdown(&self) {
        let mut reg = self.inner.registry.lock().await;
        for (name, e) in reg.iter_mut() {
            if let Some(t) = e.timeline.as_ref() {
                t.task.abort();
            }
            self.stop(name, e).await;
        }
    }

    /// Counters of one proxy.
    pub async fn metrics(&self, proxy: &str) -> Result<ProxySnapshot> {
        let reg = self.inner.registry.lock().await;
        reg.get(proxy)
            .map(|e| e.metrics.snapshot())
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))
    }

    /// Prometheus text of every proxy's counters.
    pub async fn prometheus(&self) -> String {
        let reg = self.inner.registry.lock().await;
        let snaps: Vec<_> = reg
            .iter()
            .map(|(n, e)| (n.clone(), e.protocol.as_str(), e.metrics.snapshot()))
            .collect();
        render_prometheus(&snaps)
    }

    /// Start playing a scenario on a proxy (replacing a timeline already playing).
    pub async fn start_timeline(&self, proxy: &str, scenario: Scenario) -> Result<TimelineStatus> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        let timeline = Arc::new(Timeline::new(scenario, e.protocol)?);
        if let Some(old) = e.timeline.take() {
            if !old.task.is_finished() {
                old.task.abort();
                self.record_timeline(EventKind::TimelineStopped, proxy, &old.timeline, None);
            }
        }
        if let Some(seed) = timeline.scenario.seed {
            e.seed.store(seed, Relaxed);
            e.conn_counter.store(0, Relaxed);
        }
        let started_at = self.inner.clock.now();
        self.record_timeline(EventKind::TimelineStarted, proxy, &timeline, None);
        let task = tokio::spawn(play(
            Arc::downgrade(&self.inner),
            proxy.to_owned(),
            Arc::clone(&timeline),
            started_at,
        ));
        e.timeline = Some(TimelineRun {
            timeline,
            started_at,
            task,
            stopped: false,
        });
        Ok(self.status_locked(e))
    }

    /// Where a proxy's timeline is.
    pub async fn timeline_status(&self, proxy: &str) -> Result<TimelineStatus> {
        let reg = self.inner.registry.lock().await;
        let e = reg
            .get(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        if e.timeline.is_none() {
            return Err(Error::TimelineNotFound(proxy.to_owned()));
        }
        Ok(self.status_locked(e))
    }

    /// Stop a proxy's timeline and remove its toxics.
    pub async fn stop_timeline(&self, proxy: &str) -> Result<()> {
        let mut reg = self.inner.registry.lock().await;
        let e = reg
            .get_mut(proxy)
            .ok_or_else(|| Error::ProxyNotFound(proxy.to_owned()))?;
        let t = e
            .timeline
            .as_mut()
            .ok_or_else(|| Error::TimelineNotFound(proxy.to_owned()))?;
        if !t.task.is_finished() && !t.stopped {
            t.task.abort();
            t.stopped = true;
            let tl = Arc::clone(&t.timeline);
            self.replace_timeline_toxics(proxy, e, &[], &NewEvent::default());
            self.record_timeline(EventKind::TimelineStopped, proxy, &tl, None);
        }
        Ok(())
    }

    fn status_locked(&self, e: &Entry) -> TimelineStatus {
        // Callers check that the timeline exists; an empty status is the fallback.
        let Some(t) = e.timeline.as_ref() else {
            return TimelineStatus {
                name: String::new(),
                started_at_ms: 0.0,
                elapsed_ms: 0.0,
                step: None,
                step_name: None,
                pass: 0,
                state: "none".into(),
                steps: Vec::new(),
                total_ms: 0.0,
            };
        };
        let elapsed = self.inner.clock.now() - t.started_at;
        let (step, pass, state) = if t.stopped {
            (None, 0, "stopped")
        } else {
            match t.timeline.position(elapsed) {
                Position::Finished => (None, 0, "finished"),
                Position::Step { index, pass, .. } => (Some(index), pass, "running"),
            }
        };
        TimelineStatus {
            name: t.timeline.scenario.name.clone(),
            started_at_ms: t.started_at as f64 / 1e6,
            elapsed_ms: elapsed as f64 / 1e6,
            step,
            step_name: step.map(|i| t.timeline.steps[i].0.clone()),
            pass,
            state: state.into(),
            steps: t
                .timeline
                .steps
                .iter()
                .zip(&t.timeline.starts)
                .map(|((n, _), s)| (n.clone(), *s as f64 / 1e6))
                .collect(),
            total_ms: t.timeline.total as f64 / 1e6,
        }
    }

    fn record_timeline(
        &self,
        kind: EventKind,
        proxy: &str,
        tl: &Timeline,
        step: Option<(usize, u64)>,
    ) {
        let mut ev = NewEvent::proxy(proxy);
        ev.timeline = Some(tl.scenario.name.clone());
        if let Some((i, pass)) = step {
            ev.step = Some(i);
            ev.step_name = Some(tl.steps[i].0.clone());
            ev.detail = Some(format!("pass {pass}, {} toxics", tl.steps[i].1.len()));
        }
        self.inner.events.record(kind, ev);
    }

    fn replace_timeline_toxics(
        &self,
        proxy: &str,
        e: &mut Entry,
        toxics: &[Toxic],
        tag: &NewEvent,
    ) {
        let (old, keep): (Vec<_>, Vec<_>) = e
            .toxics
            .drain(..)
            .partition(|p| p.toxic.name.starts_with(TIMELINE_TOXIC_PREFIX));
        e.toxics = keep;
        for p in &old {
            let mut ev = event(proxy, &p.toxic);
            ev.timeline = tag.timeline.clone();
            self.inner.events.record(EventKind::ToxicRemoved, ev);
        }
        for t in toxics {
            if let Err(err) = self.add_toxic_locked(proxy, e, t.clone(), tag.clone()) {
                tracing::warn!(proxy, toxic = %t.name, error = %err, "timeline toxic not applied");
            }
        }
        e.publish();
    }
}

/// Play a timeline: at each step's start, swap the timeline's toxics.
async fn play(inner: Weak<Inner>, proxy: String, tl: Arc<Timeline>, started_at: Nanos) {
    let mut pass: u64 = 0;
    loop {
        for i in 0..tl.steps.len() {
            let Some(strong) = inner.upgrade() else {
                return;
            };
            let chaos = Chaos { inner: strong };
            {
                let mut reg = chaos.inner.registry.lock().await;
                let Some(e) = reg.get_mut(&proxy) else { return };
                let tag = NewEvent {
                    timeline: Some(tl.scenario.name.clone()),
                    step: Some(i),
                    step_name: Some(tl.steps[i].0.clone()),
                    ..NewEvent::default()
                };
                chaos.record_timeline(EventKind::TimelineStep, &proxy, &tl, Some((i, pass)));
                chaos.replace_timeline_toxics(&proxy, e, &tl.steps[i].1, &tag);
            }
            let end = started_at
                .saturating_add((pass as i64).saturating_mul(tl.total))
                .saturating_add(tl.starts.get(i + 1).copied().unwrap_or(tl.total));
            let clock = chaos.inner.clock;
            drop(chaos);
            tokio::time::sleep_until(clock.instant(end).into()).await;
        }
        if !tl.scenario.repeat {
            break;
        }
        pass += 1;
    }
    let Some(strong) = inner.upgrade() else {
        return;
    };
    let chaos = Chaos { inner: strong };
    let mut reg = chaos.inner.registry.lock().await;
    if let Some(e) = reg.get_mut(&proxy) {
        let tag = NewEvent {
            timeline: Some(tl.scenario.name.clone()),
            ..NewEvent::default()
        };
        chaos.replace_timeline_toxics(&proxy, e, &[], &tag);
        chaos.record_timeline(EventKind::TimelineFinished, &proxy, &tl, None);
    }
}

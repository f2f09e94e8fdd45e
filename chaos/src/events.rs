//! The proxy's monotonic clock and its event log: every applied fault, proxy change
//! and timeline step, stamped with the time since the proxy started, so a test can
//! correlate what it observed with what was injected.

use std::collections::VecDeque;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::link::Nanos;

/// Monotonic clock: nanoseconds since the proxy process (or [`crate::Chaos`]) started.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: Instant,
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock {
    /// A clock that reads 0 now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }

    /// Nanoseconds since start.
    pub fn now(&self) -> Nanos {
        i64::try_from(self.start.elapsed().as_nanos()).unwrap_or(i64::MAX)
    }

    /// The wall instant of clock time `at` (for timers).
    pub fn instant(&self, at: Nanos) -> Instant {
        self.start + Duration::from_nanos(u64::try_from(at).unwrap_or(0))
    }
}

/// What happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A proxy was created.
    ProxyCreated,
    /// A proxy was changed (listen, upstream or enabled).
    ProxyUpdated,
    /// A proxy was deleted.
    ProxyDeleted,
    /// A proxy started listening.
    ProxyEnabled,
    /// A proxy stopped listening and closed its connections.
    ProxyDisabled,
    /// A toxic was added.
    ToxicAdded,
    /// A toxic's attributes or toxicity changed.
    ToxicUpdated,
    /// A toxic was removed.
    ToxicRemoved,
    /// A timeline started.
    TimelineStarted,
    /// A timeline entered a step (its toxics are now active).
    TimelineStep,
    /// A timeline ran to its end (its toxics are removed).
    TimelineFinished,
    /// A timeline was stopped before its end.
    TimelineStopped,
    /// A client connection was accepted and the upstream dialled (UDP: a new session).
    ConnectionOpened,
    /// A connection (UDP: a session) ended.
    ConnectionClosed,
    /// A toxic closed a connection (timeout, limit_data: FIN).
    ConnectionClosedByToxic,
    /// A toxic reset a connection (reset, reset_peer: RST; UDP: session discarded).
    ConnectionReset,
    /// A new connection was refused by an active `reset` toxic.
    ConnectionRefused,
    /// The upstream refused or did not answer.
    UpstreamError,
    /// `POST /reset`: all toxics removed, all proxies enabled.
    ResetAll,
}

/// One entry of the event log.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    /// Sequence number, from 0, without gaps.
    pub seq: u64,
    /// Clock time, ns since the proxy started.
    pub t_nanos: Nanos,
    /// The same in milliseconds.
    pub t_ms: f64,
    /// What happened.
    pub kind: EventKind,
    /// Proxy concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub proxy: Option<String>,
    /// Toxic concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub toxic: Option<String>,
    /// Toxic type concerned.
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    pub toxic_type: Option<String>,
    /// Stream concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stream: Option<String>,
    /// Timeline (scenario) concerned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timeline: Option<String>,
    /// Index of the timeline step, from 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<usize>,
    /// Name of the timeline step.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_name: Option<String>,
    /// Free text: peer address, error, reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// The fields of an event to record (seq and time are filled in).
#[derive(Clone, Debug, Default)]
pub struct NewEvent {
    /// Proxy concerned.
    pub proxy: Option<String>,
    /// Toxic concerned.
    pub toxic: Option<String>,
    /// Toxic type.
    pub toxic_type: Option<String>,
    /// Stream.
    pub stream: Option<String>,
    /// Timeline.
    pub timeline: Option<String>,
    /// Step index.
    pub step: Option<usize>,
    /// Step name.
    pub step_name: Option<String>,
    /// Free text.
    pub detail: Option<String>,
}

impl NewEvent {
    /// An event about `proxy`.
    pub fn proxy(proxy: &str) -> Self {
        Self {
            proxy: Some(proxy.to_owned()),
            ..Self::default()
        }
    }

    /// Add a detail text.
    pub fn detail(mut self, detail: impl Into<String>) -> Self {
        self.detail = Some(detail.into());
        self
    }
}

/// A bounded log: the oldest events are dropped past its capacity.
#[derive(Debug)]
pub struct EventLog {
    clock: Clock,
    inner: Mutex<LogInner>,
}

#[derive(Debug)]
struct LogInner {
    next_seq: u64,
    capacity: usize,
    events: VecDeque<Event>,
}

/// A slice of the log (`GET /events`).
#[derive(Clone, Debug, Serialize)]
pub struct EventPage {
    /// Events with `seq >= since`, oldest first.
    pub events: Vec<Event>,
    /// The `since` to ask next time.
    pub next: u64,
    /// Events with `seq >= since` that were already dropped from the log.
    pub missed: u64,
}

impl EventLog {
    /// Default capacity.
    pub const DEFAULT_CAPACITY: usize = 100_000;

    /// An empty log on `clock`.
    pub fn new(clock: Clock, capacity: usize) -> Self {
        Self {
            clock,
            inner: Mutex::new(LogInner {
                next_seq: 0,
                capacity: capacity.max(1),
                events: VecDeque::new(),
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, LogInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Record an event now; returns its sequence number.
    pub fn record(&self, kind: EventKind, e: NewEvent) -> u64 {
        let t_nanos = self.clock.now();
        let mut inner = self.lock();
        let seq = inner.next_seq;
        inner.next_seq += 1;
        if inner.events.len() >= inner.capacity {
            inner.events.pop_front();
        }
        tracing::debug!(seq, ?kind, proxy = ?e.proxy, toxic = ?e.toxic, step = ?e.step, detail = ?e.detail, "event");
        inner.events.push_back(Event {
            seq,
            t_nanos,
            t_ms: t_nanos as f64 / 1e6,
            kind,
            proxy: e.proxy,
            toxic: e.toxic,
            toxic_type: e.toxic_type,
            stream: e.stream,
            timeline: e.timeline,
            step: e.step,
            step_name: e.step_name,
            detail: e.detail,
        });
        seq
    }

    /// Events with `seq >= since`, optionally of one proxy, at most `limit`.
    pub fn page(&self, since: u64, proxy: Option<&str>, limit: usize) -> EventPage {
        let inner = self.lock();
        let oldest = inner.events.front().map_or(inner.next_seq, |e| e.seq);
        let missed = oldest.saturating_sub(since);
        let mut events = Vec::new();
        let mut next = since.max(oldest);
        for e in inner.events.iter().filter(|e| e.seq >= since) {
            if events.len() >= limit {
                break;
            }
            next = e.seq + 1;
            if proxy.is_none_or(|p| e.proxy.as_deref() == Some(p)) {
                events.push(e.clone());
            }
        }
        if events.len() < limit {
            next = next.max(inner.next_seq);
        }
        EventPage {
            events,
            next,
            missed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_and_paged() {
        let log = EventLog::new(Clock::new(), 3);
        for i in 0..5 {
            log.record(
                EventKind::ToxicAdded,
                NewEvent::proxy(if i % 2 == 0 { "a" } else { "b" }),
            );
        }
        let p = log.page(0, None, 100);
        assert_eq!(p.missed, 2);
        assert_eq!(
            p.events.iter().map(|e| e.seq).collect::<Vec<_>>(),
            vec![2, 3, 4]
        );
        assert_eq!(p.next, 5);
        let p = log.page(0, Some("a"), 100);
        assert_eq!(
            p.events.iter().map(|e| e.seq).collect::<Vec<_>>(),
            vec![2, 4]
        );
        let p = log.page(2, None, 1);
        assert_eq!(p.events.len(), 1);
        assert_eq!(p.next, 3);
        assert!(log.page(5, None, 10).events.is_empty());
        let times: Vec<_> = log
            .page(0, None, 10)
            .events
            .iter()
            .map(|e| e.t_nanos)
            .collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
    }
}

//! UDP proxying: one client-facing socket, one upstream socket per client (a session).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::AtomicI64;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use super::{earliest, sleep_until, stopping, Runtime};
use crate::events::{EventKind, NewEvent};
use crate::link::{Close, Link, Nanos, Piece};
use crate::metrics::DirectionCounters;
use crate::rng::Rng;
use crate::toxic::{Protocol, Stream};

/// Largest datagram forwarded.
pub const MAX_DATAGRAM: usize = 65_536;
/// Most client sessions per proxy; datagrams of further clients are dropped.
pub const MAX_SESSIONS: usize = 1024;
/// A session with no traffic for this long is closed.
pub const SESSION_IDLE: Duration = Duration::from_secs(60);
/// Datagrams queued from the listener to one session; overflow is dropped.
pub const SESSION_QUEUE: usize = 1024;
/// Datagrams waiting for their delivery time per session and direction.
pub const MAX_DELAYED: usize = 8192;

struct Arrival {
    at: Nanos,
    data: Vec<u8>,
}

/// What the listener knows of a session.
#[derive(Clone)]
struct Handle {
    id: u64,
    tx: mpsc::Sender<Arrival>,
    /// The session's upstream socket, once open (for the listener's fast path).
    upstream: Arc<OnceLock<Arc<UdpSocket>>>,
    /// Last datagram the listener forwarded itself (clock time), for idleness.
    last_active: Arc<AtomicI64>,
}

type Sessions = Arc<Mutex<HashMap<SocketAddr, Handle>>>;

fn lock(s: &Sessions) -> std::sync::MutexGuard<'_, HashMap<SocketAddr, Handle>> {
    s.lock().unwrap_or_else(|e| e.into_inner())
}

/// Fast path: no upstream toxic and nothing queued for the session, so the
/// listener sends the datagram itself instead of handing it to the session task.
fn try_fast_path(rt: &Runtime, h: &Handle, data: &[u8], now: Nanos) -> bool {
    let Some(sock) = h.upstream.get() else {
        return false;
    };
    if h.tx.capacity() != h.tx.max_capacity() {
        return false;
    }
    if rt
        .toxics
        .borrow()
        .iter()
        .any(|p| p.toxic.stream == Stream::Upstream)
    {
        return false;
    }
    match sock.try_send(data) {
        Ok(_) => {
            rt.metrics.upstream.wrote(data.len());
            h.last_active.store(now, Relaxed);
            true
        }
        Err(_) => false,
    }
}

pub(crate) async fn serve(socket: UdpSocket, rt: Arc<Runtime>) {
    let socket = Arc::new(socket);
    let sessions: Sessions = Arc::default();
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let mut stop = rt.stop.clone();
    loop {
        let (n, from) = tokio::select! {
            _ = stopping(&mut stop) => return,
            r = socket.recv_from(&mut buf) => match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!(proxy = %rt.name, error = %e, "udp recv failed");
                    tokio::time::sleep(Duration::from_millis(1)).await;
                    continue;
                }
            }
        };
        let now = rt.clock.now();
        rt.metrics.upstream.read(n);
        let handle = {
            let mut map = lock(&sessions);
            match map.get(&from) {
                Some(h) if !h.tx.is_closed() => Some(h.clone()),
                _ => {
                    if map.len() >= MAX_SESSIONS {
                        map.retain(|_, h| !h.tx.is_closed());
                    }
                    if map.len() >= MAX_SESSIONS {
                        None
                    } else {
                        let id = rt.conn_counter.fetch_add(1, Relaxed);
                        let (tx, rx) = mpsc::channel(SESSION_QUEUE);
                        let h = Handle {
                            id,
                            tx,
                            upstream: Arc::default(),
                            last_active: Arc::new(AtomicI64::new(now)),
                        };
                        map.insert(from, h.clone());
                        tokio::spawn(session(
                            h.clone(),
                            from,
                            rx,
                            Arc::clone(&socket),
                            Arc::clone(&rt),
                            Arc::clone(&sessions),
                        ));
                        Some(h)
                    }
                }
            }
        };
        let sent = handle.is_some_and(|h| {
            try_fast_path(&rt, &h, &buf[..n], now)
                || h.tx
                    .try_send(Arrival {
                        at: now,
                        data: buf[..n].to_vec(),
                    })
                    .is_ok()
        });
        if !sent {
            rt.metrics.upstream.dropped_whole(n);
        }
    }
}

#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct Delayed {
    at: Nanos,
    seq: u64,
    data: Vec<u8>,
}

/// Bounded delay queue of one direction.
#[derive(Default)]
struct DelayQueue {
    heap: BinaryHeap<Reverse<Delayed>>,
    seq: u64,
}

impl DelayQueue {
    fn next_at(&self) -> Option<Nanos> {
        self.heap.peek().map(|Reverse(d)| d.at)
    }

    fn push(&mut self, at: Nanos, data: Vec<u8>, counters: &DirectionCounters) {
        if self.heap.len() >= MAX_DELAYED {
            counters.dropped_whole(data.len());
            return;
        }
        self.seq += 1;
        self.heap.push(Reverse(Delayed {
            at,
            seq: self.seq,
            data,
        }));
    }

    fn pop_due(&mut self, now: Nanos) -> Option<Vec<u8>> {
        if self.next_at()? <= now {
            self.heap.pop().map(|Reverse(d)| d.data)
        } else {
            None
        }
    }
}

enum Verdict {
    /// Send now (from the caller's buffer).
    Now,
    /// Queued or dropped: nothing to send now.
    Later,
    /// A `reset` toxic: discard the session.
    Reset,
}

fn decide(
    link: &mut Link,
    now: Nanos,
    arrived: Nanos,
    data: &[u8],
    queue: &mut DelayQueue,
    counters: &DirectionCounters,
    pieces: &mut Vec<Piece>,
) -> Verdict {
    if link.is_passthrough() {
        return Verdict::Now;
    }
    let o = link.on_data(arrived, data.len(), pieces);
    counters.outcome(&o);
    if o.close == Some(Close::Rst) {
        return Verdict::Reset;
    }
    match pieces.first() {
        Some(p) if p.at <= now => Verdict::Now,
        Some(p) => {
            queue.push(p.at, data.to_vec(), counters);
            Verdict::Later
        }
        None => Verdict::Later,
    }
}

async fn session(
    handle: Handle,
    client: SocketAddr,
    mut rx: mpsc::Receiver<Arrival>,
    listener: Arc<UdpSocket>,
    rt: Arc<Runtime>,
    sessions: Sessions,
) {
    let ev = |kind, detail: String, toxic: Option<&str>| {
        let mut e = NewEvent::proxy(&rt.name).detail(detail);
        e.toxic = toxic.map(str::to_owned);
        rt.events.record(kind, e);
    };
    let id = handle.id;
    let why = match open_upstream(&rt.upstream).await {
        Ok(upstream) => {
            let upstream = Arc::new(upstream);
            let _ = handle.upstream.set(Arc::clone(&upstream));
            rt.metrics.connections_total.fetch_add(1, Relaxed);
            rt.metrics.connections_active.fetch_add(1, Relaxed);
            let local = upstream
                .local_addr()
                .map_or_else(|_| "?".to_owned(), |a| a.to_string());
            ev(
                EventKind::ConnectionOpened,
                format!(
                    "udp session {id} from {client} to {} via {local}",
                    rt.upstream
                ),
                None,
            );
            let why = pump(&handle, client, &mut rx, &listener, &upstream, &rt).await;
            rt.metrics.connections_active.fetch_sub(1, Relaxed);
            why
        }
        Err(e) => {
            rt.metrics.upstream_errors.fetch_add(1, Relaxed);
            ev(
                EventKind::UpstreamError,
                format!("udp session {id}: {}: {e}", rt.upstream),
                None,
            );
            SessionEnd::Closed("upstream unreachable")
        }
    };
    {
        let mut map = lock(&sessions);
        if map.get(&client).is_some_and(|h| h.id == id) {
            map.remove(&client);
        }
    }
    match why {
        SessionEnd::Reset(by) => {
            rt.metrics.connections_reset.fetch_add(1, Relaxed);
            ev(
                EventKind::ConnectionReset,
                format!("udp session {id}"),
                by.as_deref(),
            );
        }
        SessionEnd::TimedOut(by) => {
            rt.metrics.connections_closed_by_toxic.fetch_add(1, Relaxed);
            ev(
                EventKind::ConnectionClosedByToxic,
                format!("udp session {id}"),
                by.as_deref(),
            );
        }
        SessionEnd::Closed(why) => ev(
            EventKind::ConnectionClosed,
            format!("udp session {id}: {why}"),
            None,
        ),
    }
}

async fn open_upstream(upstream: &str) -> std::io::Result<UdpSocket> {
    let addr = tokio::net::lookup_host(upstream)
        .await?
        .next()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no address"))?;
    let bind: SocketAddr = if addr.is_ipv4() {
        ([0, 0, 0, 0], 0).into()
    } else {
        ([0u16; 8], 0).into()
    };
    let sock = super::bind_udp(bind)?;
    sock.connect(addr).await?;
    Ok(sock)
}

enum SessionEnd {
    Reset(Option<String>),
    TimedOut(Option<String>),
    Closed(&'static str),
}

async fn pump(
    handle: &Handle,
    client: SocketAddr,
    rx: &mut mpsc::Receiver<Arrival>,
    listener: &UdpSocket,
    upstream: &UdpSocket,
    rt: &Runtime,
) -> SessionEnd {
    let id = handle.id;
    let clock = rt.clock;
    let seed = rt.seed.load(Relaxed);
    let mut up = Link::new(Protocol::Udp, Stream::Upstream, Rng::derive(seed, id * 2));
    let mut down = Link::new(
        Protocol::Udp,
        Stream::Downstream,
        Rng::derive(seed, id * 2 + 1),
    );
    let mut toxics = rt.toxics.clone();
    let mut stop = rt.stop.clone();
    {
        let set = toxics.borrow_and_update().clone();
        let now = clock.now();
        up.configure(&set, now);
        down.configure(&set, now);
    }
    let (mut up_q, mut down_q) = (DelayQueue::default(), DelayQueue::default());
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let mut pieces = Vec::new();
    let mut last_active = clock.now();
    let idle = SESSION_IDLE.as_nanos() as Nanos;
    let (upc, downc) = (&rt.metrics.upstream, &rt.metrics.downstream);
    loop {
        let now = clock.now();
        while let Some(d) = up_q.pop_due(now) {
            if upstream.send(&d).await.is_ok() {
                upc.wrote(d.len());
            }
        }
        while let Some(d) = down_q.pop_due(now) {
            if listener.send_to(&d, client).await.is_ok() {
                downc.wrote(d.len());
            }
        }
        for link in [&mut up, &mut down] {
            if link.deadline().is_some_and(|t| t <= now) && link.on_deadline(now).is_some() {
                return SessionEnd::TimedOut(link.closed_by().map(str::to_owned));
            }
        }
        last_active = last_active.max(handle.last_active.load(Relaxed));
        if now - last_active >= idle {
            return SessionEnd::Closed("idle");
        }
        let wake = [
            up_q.next_at(),
            down_q.next_at(),
            up.deadline(),
            down.deadline(),
            Some(last_active + idle),
        ]
        .into_iter()
        .fold(None, earliest);
        tokio::select! {
            biased;
            _ = stopping(&mut stop) => return SessionEnd::Closed("proxy stopped"),
            r = toxics.changed() => {
                if r.is_err() {
                    return SessionEnd::Closed("proxy stopped");
                }
                let set = toxics.borrow_and_update().clone();
                let now = clock.now();
                up.configure(&set, now);
                down.configure(&set, now);
            }
            m = rx.recv() => {
                let Some(a) = m else { return SessionEnd::Closed("closed") };
                last_active = clock.now();
                match decide(&mut up, last_active, a.at, &a.data, &mut up_q, upc, &mut pieces) {
                    Verdict::Now => {
                        if upstream.send(&a.data).await.is_ok() {
                            upc.wrote(a.data.len());
                        }
                    }
                    Verdict::Later => {}
                    Verdict::Reset => return SessionEnd::Reset(up.closed_by().map(str::to_owned)),
                }
            }
            r = upstream.recv(&mut buf) => match r {
                Ok(n) => {
                    downc.read(n);
                    last_active = clock.now();
                    match decide(&mut down, last_active, last_active, &buf[..n], &mut down_q, downc, &mut pieces) {
                        Verdict::Now => {
                            if listener.send_to(&buf[..n], client).await.is_ok() {
                                downc.wrote(n);
                            }
                        }
                        Verdict::Later => {}
                        Verdict::Reset => return SessionEnd::Reset(down.closed_by().map(str::to_owned)),
                    }
                }
                // ICMP port unreachable surfaces here on a connected socket: the
                // upstream is down; keep the session (it may come back).
                Err(e) => {
                    tracing::debug!(proxy = %rt.name, session = id, error = %e, "udp upstream recv");
                    rt.metrics.upstream_errors.fetch_add(1, Relaxed);
                }
            },
            _ = sleep_until(clock, wake), if wake.is_some() => {}
        }
    }
}

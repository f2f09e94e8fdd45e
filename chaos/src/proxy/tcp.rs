//! TCP proxying: accept, dial the upstream, pump both directions through links.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

use super::{earliest, sleep_until, stopping, Runtime};
use crate::events::{Clock, EventKind, NewEvent};
use crate::link::{Close, Link, Nanos, Published};
use crate::metrics::DirectionCounters;
use crate::rng::Rng;
use crate::toxic::{Protocol, Stream};

/// Bytes read from a socket at once (one chunk).
pub const READ_CHUNK: usize = 16 * 1024;
/// Most bytes a direction queues before it stops reading its socket.
pub const MAX_QUEUED_BYTES: usize = 256 * 1024;
/// Upstream dial timeout.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest a toxic's orderly close waits for the peers to close too.
pub const LINGER: Duration = Duration::from_secs(1);
/// Most open connections per proxy; more are refused.
pub const MAX_CONNECTIONS: u64 = 4096;

pub(crate) async fn serve(listener: TcpListener, rt: Arc<Runtime>) {
    let mut stop = rt.stop.clone();
    loop {
        tokio::select! {
            _ = stopping(&mut stop) => return,
            r = listener.accept() => match r {
                Ok((client, peer)) => {
                    tokio::spawn(connection(client, peer, Arc::clone(&rt)));
                }
                Err(e) => {
                    // EMFILE and friends: back off instead of spinning.
                    tracing::warn!(proxy = %rt.name, error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        }
    }
}

/// How one direction ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum End {
    /// The source closed; the close was forwarded.
    Eof,
    /// A toxic closed the connection.
    Close(Close),
    /// The proxy is being disabled or deleted.
    Stopped,
    /// The other direction ended the connection.
    Killed,
    /// A socket error (forwarded as a reset).
    Error,
}

/// One slot of the [`MAX_CONNECTIONS`] cap, held while dialling; released
/// on drop (the connection then counts in `connections_active`).
struct CapSlot<'a>(&'a Runtime);

impl<'a> CapSlot<'a> {
    fn take(rt: &'a Runtime) -> Option<Self> {
        let dialing = rt.dialing.fetch_add(1, Relaxed);
        if dialing + rt.metrics.connections_active.load(Relaxed) >= MAX_CONNECTIONS {
            rt.dialing.fetch_sub(1, Relaxed);
            return None;
        }
        Some(CapSlot(rt))
    }
}

impl Drop for CapSlot<'_> {
    fn drop(&mut self) {
        self.0.dialing.fetch_sub(1, Relaxed);
    }
}

fn reset_both(a: &TcpStream, b: &TcpStream) {
    let _ = a.set_zero_linger();
    let _ = b.set_zero_linger();
}

async fn connection(client: TcpStream, peer: SocketAddr, rt: Arc<Runtime>) {
    let id = rt.conn_counter.fetch_add(1, Relaxed);
    let seed = rt.seed.load(Relaxed);
    let now = rt.clock.now();
    let toxics = rt.toxics.borrow().clone();
    let mut up = Link::new(Protocol::Tcp, Stream::Upstream, Rng::derive(seed, id * 2));
    let mut down = Link::new(
        Protocol::Tcp,
        Stream::Downstream,
        Rng::derive(seed, id * 2 + 1),
    );
    up.configure(&toxics, now);
    down.configure(&toxics, now);
    let ev = |kind, detail: String, toxic: Option<&str>| {
        let mut e = NewEvent::proxy(&rt.name).detail(detail);
        e.toxic = toxic.map(str::to_owned);
        rt.events.record(kind, e);
    };
    let refused_by = if up.reset_requested() {
        up.closed_by().map(str::to_owned)
    } else if down.reset_requested() {
        down.closed_by().map(str::to_owned)
    } else {
        None
    };
    if let Some(by) = refused_by {
        let _ = client.set_zero_linger();
        rt.metrics.connections_refused.fetch_add(1, Relaxed);
        ev(
            EventKind::ConnectionRefused,
            format!("conn {id} from {peer}"),
            Some(&by),
        );
        return;
    }
    // The slot is held from here until the connection ends (dial included),
    // so an upstream that never answers cannot pile up dialling sockets.
    let slot = CapSlot::take(&rt);
    if slot.is_none() {
        let _ = client.set_zero_linger();
        rt.metrics.connections_refused.fetch_add(1, Relaxed);
        ev(
            EventKind::ConnectionRefused,
            format!("conn {id} from {peer}: too many connections"),
            None,
        );
        return;
    }
    let server = match tokio::time::timeout(
        CONNECT_TIMEOUT,
        TcpStream::connect(rt.upstream.as_str()),
    )
    .await
    {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => {
            rt.metrics.upstream_errors.fetch_add(1, Relaxed);
            tracing::info!(proxy = %rt.name, upstream = %rt.upstream, error = %e, "upstream dial failed");
            ev(
                EventKind::UpstreamError,
                format!("conn {id}: dial {}: {e}", rt.upstream),
                None,
            );
            let _ = client.set_zero_linger();
            return;
        }
        Err(_) => {
            rt.metrics.upstream_errors.fetch_add(1, Relaxed);
            ev(
                EventKind::UpstreamError,
                format!("conn {id}: dial {}: timed out", rt.upstream),
                None,
            );
            let _ = client.set_zero_linger();
            return;
        }
    };
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    rt.metrics.connections_total.fetch_add(1, Relaxed);
    rt.metrics.connections_active.fetch_add(1, Relaxed);
    drop(slot);
    ev(
        EventKind::ConnectionOpened,
        format!("conn {id} from {peer} to {}", rt.upstream),
        None,
    );

    let mut client = client;
    let mut server = server;
    let (kill, _) = watch::channel(false);
    let ((end_up, up), (end_down, down)) = {
        let (cr, cw) = client.split();
        let (sr, sw) = server.split();
        let ctx = |s: Stream| Ctx {
            counters: rt.metrics.direction(s),
            clock: rt.clock,
            toxics: rt.toxics.clone(),
            stop: rt.stop.clone(),
            kill: &kill,
        };
        tokio::join!(
            pump(cr, sw, up, ctx(Stream::Upstream)),
            pump(sr, cw, down, ctx(Stream::Downstream))
        )
    };
    rt.metrics.connections_active.fetch_sub(1, Relaxed);
    let blame = up.closed_by().or(down.closed_by()).map(str::to_owned);
    let ends = [end_up, end_down];
    if ends.contains(&End::Close(Close::Rst)) {
        reset_both(&client, &server);
        rt.metrics.connections_reset.fetch_add(1, Relaxed);
        ev(
            EventKind::ConnectionReset,
            format!("conn {id}"),
            blame.as_deref(),
        );
    } else if ends.contains(&End::Close(Close::Fin)) {
        rt.metrics.connections_closed_by_toxic.fetch_add(1, Relaxed);
        ev(
            EventKind::ConnectionClosedByToxic,
            format!("conn {id}"),
            blame.as_deref(),
        );
        graceful_close(&mut client, &mut server).await;
    } else if ends.contains(&End::Error) {
        reset_both(&client, &server);
        ev(
            EventKind::ConnectionClosed,
            format!("conn {id}: socket error, reset"),
            None,
        );
    } else {
        let why = if ends.contains(&End::Stopped) {
            "proxy stopped"
        } else {
            "closed"
        };
        ev(
            EventKind::ConnectionClosed,
            format!("conn {id}: {why}"),
            None,
        );
    }
}

/// Send FIN both ways, then drain what the peers still send (bounded in time), so the
/// kernel does not turn the close into a reset because of unread bytes.
async fn graceful_close(client: &mut TcpStream, server: &mut TcpStream) {
    async fn drain(s: &mut TcpStream) {
        let _ = s.shutdown().await;
        let mut buf = [0u8; 4096];
        while let Ok(n) = s.read(&mut buf).await {
            if n == 0 {
                break;
            }
        }
    }
    let _ =
        tokio::time::timeout(LINGER, async { tokio::join!(drain(client), drain(server)) }).await;
}

struct Ctx<'a> {
    counters: &'a DirectionCounters,
    clock: Clock,
    toxics: watch::Receiver<Arc<Vec<Published>>>,
    stop: watch::Receiver<bool>,
    kill: &'a watch::Sender<bool>,
}

/// Pump one direction; returns how it ended and the link (for its close reason).
async fn pump<R, W>(mut src: R, mut dst: W, mut link: Link, ctx: Ctx<'_>) -> (End, Link)
where
    R: AsyncRead + Unpin,
    W: AsyncWrite + Unpin,
{
    let Ctx {
        counters,
        clock,
        mut toxics,
        mut stop,
        kill,
    } = ctx;
    let mut killed = kill.subscribe();
    let end = run(
        &mut src,
        &mut dst,
        &mut link,
        counters,
        clock,
        &mut toxics,
        &mut stop,
        &mut killed,
    )
    .await;
    if !matches!(end, End::Eof | End::Killed) {
        let _ = kill.send(true);
    }
    (end, link)
}

#[allow(clippy::too_many_arguments)]
async fn run<R, W>(
    src: &mut R,
    dst: &mut W,
    link: &mut Link,
    counters: &DirectionCounters,
    clock: Clock,
    toxics: &mut watch::Receiver<Arc<Vec<Published>>>,
    stop: &mut watch::Receiver<bool>,
    killed: &mut watch::Receiver<bool>,
) -> End
where
    R: AsyncRead + Unpin,
    W: AsyncWrite + Unpin,
{
    // Toxics may have changed between the connection's start and now.
    toxics.borrow_and_update();
    let mut buf = vec![0u8; READ_CHUNK];
    let mut queue: VecDeque<(Nanos, Vec<u8>)> = VecDeque::new();
    let mut queued = 0usize;
    let mut pieces = Vec::new();
    let mut eof = false;
    let mut close_after: Option<Close> = None;

    macro_rules! write_or_end {
        ($data:expr) => {
            tokio::select! {
                biased;
                _ = killed.changed() => return End::Killed,
                _ = stopping(stop) => return End::Stopped,
                r = dst.write_all($data) => if r.is_err() { return End::Error },
            }
        };
    }

    loop {
        if !link.is_held() {
            let now = clock.now();
            while queue.front().is_some_and(|(at, _)| *at <= now) {
                let Some((_, data)) = queue.pop_front() else {
                    break;
                };
                queued -= data.len();
                write_or_end!(&data);
                counters.wrote(data.len());
            }
        }
        if queue.is_empty() {
            if let Some(c) = close_after {
                return End::Close(c);
            }
        }
        let now = clock.now();
        if link.deadline().is_some_and(|d| d <= now) {
            if let Some(c) = link.on_deadline(now) {
                return End::Close(c);
            }
        }
        if eof && queue.is_empty() {
            let delay = link.close_delay();
            if delay > 0 {
                tokio::select! {
                    biased;
                    _ = killed.changed() => return End::Killed,
                    _ = stopping(stop) => return End::Stopped,
                    _ = tokio::time::sleep(Duration::from_nanos(delay as u64)) => {}
                }
            }
            let _ = dst.shutdown().await;
            return End::Eof;
        }
        let held = link.is_held();
        let next = if held {
            None
        } else {
            queue.front().map(|(at, _)| *at)
        };
        let wake = earliest(next, link.deadline());
        let can_read = !eof && close_after.is_none() && !held && queued < MAX_QUEUED_BYTES;
        tokio::select! {
            biased;
            _ = killed.changed() => return End::Killed,
            _ = stopping(stop) => return End::Stopped,
            r = toxics.changed() => {
                if r.is_err() {
                    return End::Stopped;
                }
                let set = toxics.borrow_and_update().clone();
                link.configure(&set, clock.now());
                if link.reset_requested() {
                    return End::Close(Close::Rst);
                }
            }
            r = src.read(&mut buf), if can_read => match r {
                Ok(0) => eof = true,
                Ok(n) => {
                    counters.read(n);
                    if queue.is_empty() && link.is_passthrough() {
                        write_or_end!(&buf[..n]);
                        counters.wrote(n);
                    } else {
                        let o = link.on_data(clock.now(), n, &mut pieces);
                        counters.outcome(&o);
                        for p in &pieces {
                            queue.push_back((p.at, buf[p.start..p.end].to_vec()));
                            queued += p.len();
                        }
                        match o.close {
                            Some(Close::Rst) => return End::Close(Close::Rst),
                            Some(Close::Fin) => close_after = Some(Close::Fin),
                            None => {}
                        }
                    }
                }
                Err(_) => return End::Error,
            },
            _ = sleep_until(clock, wake), if wake.is_some() => {}
        }
    }
}

//! The socket pumps: thin tokio adapters around [`crate::link::Link`].
//!
//! * TCP ([`tcp`]): one task per connection; each direction is a pump that reads a
//!   chunk (≤ 16 KiB), asks its link, queues the pieces (at most 256 KiB per
//!   direction), and writes them when due. A held (blackholed) or full direction
//!   stops reading its socket, so the sender is back-pressured by TCP itself and
//!   nothing is buffered without bound.
//! * UDP ([`udp`]): one socket per proxy facing the clients and, like a NAT, one
//!   upstream socket and one task per client address (a session). Datagrams wait in
//!   bounded delay queues; overflow is dropped and counted, as a router would.

use std::net::SocketAddr;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::error::{Error, Result};
use crate::events::{Clock, EventLog};
use crate::link::{Nanos, Published};
use crate::metrics::ProxyMetrics;
use crate::toxic::Protocol;

pub(crate) mod tcp;
pub(crate) mod udp;

/// What the pumps of one listening proxy share.
pub(crate) struct Runtime {
    pub name: String,
    pub upstream: String,
    pub toxics: watch::Receiver<Arc<Vec<Published>>>,
    /// Becomes `true` (or its sender is dropped) when the proxy is disabled/deleted.
    pub stop: watch::Receiver<bool>,
    pub metrics: Arc<ProxyMetrics>,
    pub events: Arc<EventLog>,
    pub clock: Clock,
    pub seed: Arc<AtomicU64>,
    pub conn_counter: Arc<AtomicU64>,
    /// TCP connections accepted whose upstream dial is still in progress:
    /// they hold a slot of the connection cap like open ones.
    pub dialing: AtomicU64,
}

/// A bound listening socket.
pub(crate) enum Listener {
    Tcp(tokio::net::TcpListener),
    Udp(tokio::net::UdpSocket),
}

impl Listener {
    /// Bind `addr` for `protocol`.
    pub async fn bind(protocol: Protocol, addr: SocketAddr) -> Result<Self> {
        let map = |e: std::io::Error| {
            if e.kind() == std::io::ErrorKind::AddrInUse {
                Error::AddrInUse {
                    addr: addr.to_string(),
                }
            } else {
                Error::Io(e)
            }
        };
        Ok(match protocol {
            Protocol::Tcp => Listener::Tcp(tokio::net::TcpListener::bind(addr).await.map_err(map)?),
            Protocol::Udp => Listener::Udp(bind_udp(addr).map_err(map)?),
        })
    }

    /// The bound address (with the real port when 0 was asked).
    pub fn local_addr(&self) -> Result<SocketAddr> {
        Ok(match self {
            Listener::Tcp(l) => l.local_addr()?,
            Listener::Udp(s) => s.local_addr()?,
        })
    }

    /// Start serving.
    pub fn spawn(self, rt: Arc<Runtime>) -> JoinHandle<()> {
        match self {
            Listener::Tcp(l) => tokio::spawn(tcp::serve(l, rt)),
            Listener::Udp(s) => tokio::spawn(udp::serve(s, rt)),
        }
    }
}

/// Socket buffer asked for UDP sockets (the kernel caps it at `net.core.rmem_max` /
/// `wmem_max`), so bursts queue in the proxy's fault model rather than being dropped
/// by the kernel.
pub const UDP_SOCKET_BUFFER: usize = 4 << 20;

/// Bind a non-blocking UDP socket with large buffers.
pub(crate) fn bind_udp(addr: SocketAddr) -> std::io::Result<tokio::net::UdpSocket> {
    use socket2::{Domain, Socket, Type};
    let s = Socket::new(
        Domain::for_address(addr),
        Type::DGRAM,
        Some(socket2::Protocol::UDP),
    )?;
    // Best effort: a smaller buffer only means earlier kernel drops.
    let _ = s.set_recv_buffer_size(UDP_SOCKET_BUFFER);
    let _ = s.set_send_buffer_size(UDP_SOCKET_BUFFER);
    s.set_nonblocking(true)?;
    s.bind(&addr.into())?;
    tokio::net::UdpSocket::from_std(s.into())
}

/// The earlier of two optional times.
pub(crate) fn earliest(a: Option<Nanos>, b: Option<Nanos>) -> Option<Nanos> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// Sleep until clock time `at`; pending forever for `None`.
pub(crate) async fn sleep_until(clock: Clock, at: Option<Nanos>) {
    match at {
        Some(at) => tokio::time::sleep_until(clock.instant(at).into()).await,
        None => std::future::pending().await,
    }
}

/// Resolves when the proxy is stopping: the value turned true or the sender is gone.
pub(crate) async fn stopping(stop: &mut watch::Receiver<bool>) {
    // `wait_for` also returns at once if the value is already true.
    let _ = stop.wait_for(|s| *s).await;
}

//! The autopilot's UDP transport, as PX4 SITL's onboard link: bind a local
//! port (default 127.0.0.1:14580), send to a remote (default
//! 127.0.0.1:14540, where `fly0-edge` listens with `udpin:0.0.0.0:14540`),
//! and from the first datagram on reply to whoever sent last. Non-blocking:
//! the caller drains it once per simulation step.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

/// Largest datagram.
const RECV_BUFFER: usize = 65_536;

/// Socket-level counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UdpCounters {
    /// Datagrams received.
    pub received: u64,
    /// Datagrams sent.
    pub sent: u64,
    /// Datagrams dropped for want of a peer.
    pub no_peer: u64,
    /// Send or receive errors (other than "would block").
    pub errors: u64,
}

/// A non-blocking UDP endpoint with a learned peer.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    counters: UdpCounters,
    buffer: Vec<u8>,
}

impl UdpLink {
    /// Binds `local`; sends to `remote` until someone else speaks first.
    pub fn bind(local: SocketAddr, remote: Option<SocketAddr>) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(local)?;
        socket.set_nonblocking(true)?;
        Ok(UdpLink {
            socket,
            peer: remote,
            counters: UdpCounters::default(),
            buffer: vec![0; RECV_BUFFER],
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Where replies go now.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Counters.
    pub fn counters(&self) -> UdpCounters {
        self.counters
    }

    /// Every datagram waiting on the socket.
    pub fn receive(&mut self) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        loop {
            match self.socket.recv_from(&mut self.buffer) {
                Ok((n, from)) => {
                    self.counters.received += 1;
                    self.peer = Some(from);
                    out.push(self.buffer[..n].to_vec());
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => {
                    // e.g. ICMP port unreachable from a peer that went away.
                    self.counters.errors += 1;
                    break;
                }
            }
        }
        out
    }

    /// Sends each datagram to the peer (dropped while there is none).
    pub fn send(&mut self, datagrams: &[Vec<u8>]) {
        let Some(peer) = self.peer else {
            self.counters.no_peer += datagrams.len() as u64;
            return;
        };
        for d in datagrams {
            match self.socket.send_to(d, peer) {
                Ok(_) => self.counters.sent += 1,
                Err(_) => self.counters.errors += 1,
            }
        }
    }
}

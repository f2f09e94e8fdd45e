//! The MAVLink transports: a UDP socket (`udpin`, `udpout`) or a serial
//! line, opened from a [`ConnectionAddress`] and split into a
//! [`TransportReader`] (blocking reads with a timeout, for a reader thread)
//! and a [`TransportWriter`] (for whoever sends: the flight loop's shell, or
//! [`super::Px4Link`]'s pump). The only I/O of the PX4 side; the protocol
//! lives in the sans-I/O [`super::OffboardSession`].
//!
//! `udpin` replies to the sender of the last datagram; until one arrives
//! the writer has nobody to send to (`Ok(false)`). A serial line is a byte
//! stream: a [`StreamDecoder`] reassembles frames split across reads.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use thiserror::Error;

use super::address::{AddressError, ConnectionAddress};
use super::wire::{Decoded, StreamDecoder};
use fly0_proto::ConfigError;

/// Longest a reader blocks in one receive.
pub const MAX_WAIT: Duration = Duration::from_millis(5);

/// Why the link could not be opened.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The connection string does not parse.
    #[error(transparent)]
    Address(#[from] AddressError),
    /// The serial device cannot be opened or configured.
    #[error("cannot open serial {device} at {baud} baud: {source}")]
    Serial {
        /// Device path.
        device: String,
        /// Baud rate.
        baud: u32,
        /// The driver's error.
        source: serialport::Error,
    },
    /// The host does not resolve.
    #[error("cannot resolve {address}: {source}")]
    Resolve {
        /// `host:port`.
        address: String,
        /// The resolver's error.
        source: std::io::Error,
    },
    /// The socket cannot be bound or configured.
    #[error("cannot bind {address}: {source}")]
    Bind {
        /// What was bound.
        address: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The pump thread cannot be started.
    #[error("cannot start the MAVLink I/O thread: {0}")]
    Spawn(std::io::Error),
}

fn resolve(host: &str, port: u16) -> Result<SocketAddr, LinkError> {
    let address = format!("{host}:{port}");
    let mut addrs = (host, port)
        .to_socket_addrs()
        .map_err(|source| LinkError::Resolve {
            address: address.clone(),
            source,
        })?;
    addrs.next().ok_or_else(|| LinkError::Resolve {
        address,
        source: std::io::Error::new(ErrorKind::NotFound, "no address"),
    })
}

fn bind(addr: SocketAddr) -> Result<UdpSocket, LinkError> {
    UdpSocket::bind(addr).map_err(|source| LinkError::Bind {
        address: addr.to_string(),
        source,
    })
}

fn is_timeout(kind: ErrorKind) -> bool {
    matches!(
        kind,
        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
    )
}

/// The peer of a UDP transport: fixed for `udpout`, learnt by the reader
/// for `udpin`.
#[derive(Debug, Clone)]
struct Peer {
    address: Arc<Mutex<Option<SocketAddr>>>,
    fixed: bool,
}

impl Peer {
    fn get(&self) -> Option<SocketAddr> {
        *self.address.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn learn(&self, from: SocketAddr) {
        if !self.fixed {
            *self.address.lock().unwrap_or_else(PoisonError::into_inner) = Some(from);
        }
    }
}

/// The reading half.
pub enum TransportReader {
    /// A UDP socket.
    Udp {
        /// The socket.
        socket: UdpSocket,
        /// Shared with the writer.
        peer: PeerHandle,
    },
    /// A serial line.
    Serial {
        /// The port.
        port: Box<dyn serialport::SerialPort>,
        /// Reassembles frames across reads.
        decoder: StreamDecoder,
    },
}

/// The peer as the halves share it (opaque).
#[derive(Debug, Clone)]
pub struct PeerHandle(Peer);

/// The writing half.
pub enum TransportWriter {
    /// A UDP socket (a clone of the reader's).
    Udp {
        /// The socket.
        socket: UdpSocket,
        /// Shared with the reader.
        peer: PeerHandle,
    },
    /// A serial line (a clone of the reader's port).
    Serial {
        /// The port.
        port: Box<dyn serialport::SerialPort>,
    },
}

impl std::fmt::Debug for TransportReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TransportReader::Udp { socket, .. } => f
                .debug_struct("TransportReader::Udp")
                .field("local", &socket.local_addr().ok())
                .finish(),
            TransportReader::Serial { port, .. } => f
                .debug_struct("TransportReader::Serial")
                .field("port", &port.name())
                .finish(),
        }
    }
}

impl std::fmt::Debug for TransportWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TransportWriter::Udp { peer, .. } => f
                .debug_struct("TransportWriter::Udp")
                .field("peer", &peer.0.get())
                .finish(),
            TransportWriter::Serial { port } => f
                .debug_struct("TransportWriter::Serial")
                .field("port", &port.name())
                .finish(),
        }
    }
}

/// What one receive produced.
#[derive(Debug)]
pub enum Received {
    /// A whole datagram of this many bytes (in the caller's buffer).
    Datagram(usize),
    /// Bytes of a stream, decoded.
    Stream(Decoded),
    /// Nothing within the wait.
    Nothing,
}

/// An open transport: its halves and, for UDP, the local address (the
/// actual port of `udpin:…:0`).
#[derive(Debug)]
pub struct Transport {
    /// The reading half.
    pub reader: TransportReader,
    /// The writing half.
    pub writer: TransportWriter,
    /// The local socket address (`None` for a serial line).
    pub local_addr: Option<SocketAddr>,
}

impl Transport {
    /// Opens the connection named by `address`.
    pub fn open(address: &ConnectionAddress) -> Result<Self, LinkError> {
        let udp = |socket: UdpSocket, peer: Option<SocketAddr>| -> Result<Transport, LinkError> {
            let local_addr = socket.local_addr().map_err(|source| LinkError::Bind {
                address: address.to_string(),
                source,
            })?;
            let writer_socket = socket.try_clone().map_err(|source| LinkError::Bind {
                address: address.to_string(),
                source,
            })?;
            let peer = PeerHandle(Peer {
                fixed: peer.is_some(),
                address: Arc::new(Mutex::new(peer)),
            });
            Ok(Transport {
                reader: TransportReader::Udp {
                    socket,
                    peer: peer.clone(),
                },
                writer: TransportWriter::Udp {
                    socket: writer_socket,
                    peer,
                },
                local_addr: Some(local_addr),
            })
        };
        match address {
            ConnectionAddress::Serial { device, baud } => {
                let serial_error = |source| LinkError::Serial {
                    device: device.clone(),
                    baud: *baud,
                    source,
                };
                let port = serialport::new(device.as_str(), *baud)
                    .timeout(MAX_WAIT)
                    .open()
                    .map_err(serial_error)?;
                let writer = port.try_clone().map_err(serial_error)?;
                Ok(Transport {
                    reader: TransportReader::Serial {
                        port,
                        decoder: StreamDecoder::new(),
                    },
                    writer: TransportWriter::Serial { port: writer },
                    local_addr: None,
                })
            }
            ConnectionAddress::UdpIn { host, port } => udp(bind(resolve(host, *port)?)?, None),
            ConnectionAddress::UdpOut { host, port } => {
                let target = resolve(host, *port)?;
                let any: IpAddr = match (target.ip().is_loopback(), target.is_ipv4()) {
                    (true, true) => Ipv4Addr::LOCALHOST.into(),
                    (true, false) => Ipv6Addr::LOCALHOST.into(),
                    (false, true) => Ipv4Addr::UNSPECIFIED.into(),
                    (false, false) => Ipv6Addr::UNSPECIFIED.into(),
                };
                udp(bind(SocketAddr::new(any, 0))?, Some(target))
            }
        }
    }
}

impl TransportReader {
    /// Waits up to `wait` (at least 1 µs) for input.
    pub fn receive(&mut self, buffer: &mut [u8], wait: Duration) -> std::io::Result<Received> {
        let wait = wait.max(Duration::from_micros(1));
        match self {
            TransportReader::Udp { socket, peer } => {
                socket.set_read_timeout(Some(wait))?;
                match socket.recv_from(buffer) {
                    Ok((len, from)) => {
                        peer.0.learn(from);
                        Ok(Received::Datagram(len))
                    }
                    Err(e) if is_timeout(e.kind()) => Ok(Received::Nothing),
                    Err(e) => Err(e),
                }
            }
            TransportReader::Serial { port, decoder } => {
                port.set_timeout(wait)?;
                match port.read(buffer) {
                    Ok(0) => Ok(Received::Nothing),
                    Ok(len) => Ok(Received::Stream(decoder.push(&buffer[..len]))),
                    Err(e) if is_timeout(e.kind()) => Ok(Received::Nothing),
                    Err(e) => Err(e),
                }
            }
        }
    }
}

impl TransportWriter {
    /// Sends one frame; `Ok(false)` when there is nobody to send to yet.
    pub fn send(&mut self, bytes: &[u8]) -> std::io::Result<bool> {
        match self {
            TransportWriter::Udp { socket, peer } => match peer.0.get() {
                None => Ok(false),
                Some(to) => socket.send_to(bytes, to).map(|_| true),
            },
            TransportWriter::Serial { port } => port.write_all(bytes).map(|()| true),
        }
    }
}

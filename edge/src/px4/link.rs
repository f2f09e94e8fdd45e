//! The socket pump: one thread owns a blocking `UdpSocket` (with a read
//! timeout) and drives an [`OffboardSession`] with the wall clock.
//!
//! ```text
//!  caller thread ──lock──▶ Mutex<OffboardSession> ◀──lock── pump thread
//!   set_setpoint,                                    loop {
//!   send_command,                                      recv_from (timeout ≤ 5 ms,
//!   vehicle_state …                                      until the session's next deadline)
//!                                                      → handle_datagram(now)
//!  next_event(timeout) ◀── Condvar ── events ◀──       poll(now) → encode → send_to(peer)
//!                                                    }
//! ```
//!
//! The pump never blocks on the caller: the session lock is held only to
//! feed or poll, never across socket I/O. `udpin` replies to the sender of
//! the last datagram; until one arrives, outgoing messages are counted as
//! `unsent_no_peer` and dropped. Dropping the [`Px4Link`] stops and joins
//! the thread.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use glam::DVec3;
use thiserror::Error;

use super::address::{AddressError, ConnectionAddress};
use super::command::Command;
use super::config::{Px4Config, Px4ConfigError};
use super::session::{
    CommandTicket, Event, LinkCounters, LinkStatus, OffboardSession, Sequence, SequenceError,
};
use super::setpoint::{Setpoint, SetpointError};
use super::state::VehicleState;
use super::wire::Encoder;
use crate::time::Nanos;

/// Longest the pump sleeps in `recv_from` before polling the session.
const MAX_WAIT: Duration = Duration::from_millis(5);
/// Shortest read timeout (0 would mean "block forever").
const MIN_WAIT: Duration = Duration::from_micros(200);
/// Events kept for a caller that does not read them; older ones are dropped.
const EVENT_QUEUE_LIMIT: usize = 1024;
/// Largest UDP datagram.
const RECV_BUFFER: usize = 65_536;

/// Why the link could not be opened.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] Px4ConfigError),
    /// The connection string does not parse.
    #[error(transparent)]
    Address(#[from] AddressError),
    /// Serial connection strings parse, but this build has no serial
    /// transport (bridge with mavlink-router or MAVProxy to UDP).
    #[error(
        "serial {device} at {baud} baud: serial is not supported in this build, use udpin/udpout"
    )]
    SerialUnsupported {
        /// Device path.
        device: String,
        /// Baud rate.
        baud: u32,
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
    #[error("cannot start the MAVLink pump thread: {0}")]
    Spawn(std::io::Error),
}

/// Socket-level counters (the session counts protocol-level ones).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IoCounters {
    /// Datagrams received.
    pub datagrams_in: u64,
    /// Datagrams sent.
    pub datagrams_out: u64,
    /// Messages dropped because no peer is known yet (`udpin`).
    pub unsent_no_peer: u64,
    /// `send_to` failures.
    pub send_errors: u64,
    /// `recv_from` failures other than timeouts (e.g. ICMP port unreachable).
    pub recv_errors: u64,
    /// Events dropped because nobody read them.
    pub events_dropped: u64,
}

/// The process-wide monotonic clock this adapter stamps with (ns since the
/// first call in the process).
pub fn monotonic_now() -> Nanos {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    let epoch = *EPOCH.get_or_init(Instant::now);
    Nanos::try_from(epoch.elapsed().as_nanos()).unwrap_or(Nanos::MAX)
}

struct Shared {
    session: Mutex<OffboardSession>,
    events: Mutex<VecDeque<Event>>,
    events_ready: Condvar,
    io: Mutex<IoCounters>,
    stop: AtomicBool,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere must not take the link down with it: the data is
    // plain state, still consistent between calls.
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A running PX4 offboard link over UDP.
pub struct Px4Link {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    local_addr: SocketAddr,
    address: ConnectionAddress,
}

impl std::fmt::Debug for Px4Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Px4Link")
            .field("address", &self.address)
            .field("local_addr", &self.local_addr)
            .finish_non_exhaustive()
    }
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

impl Px4Link {
    /// Opens the connection named by `config.connection` and starts the
    /// pump.
    pub fn open(config: Px4Config) -> Result<Self, LinkError> {
        let address: ConnectionAddress = config.connection.parse()?;
        let session = OffboardSession::new(config.clone())?;
        let (socket, fixed_peer) = match &address {
            ConnectionAddress::Serial { device, baud } => {
                return Err(LinkError::SerialUnsupported {
                    device: device.clone(),
                    baud: *baud,
                });
            }
            ConnectionAddress::UdpIn { host, port } => (bind(resolve(host, *port)?)?, None),
            ConnectionAddress::UdpOut { host, port } => {
                let target = resolve(host, *port)?;
                let any: IpAddr = match (target.ip().is_loopback(), target.is_ipv4()) {
                    (true, true) => Ipv4Addr::LOCALHOST.into(),
                    (true, false) => Ipv6Addr::LOCALHOST.into(),
                    (false, true) => Ipv4Addr::UNSPECIFIED.into(),
                    (false, false) => Ipv6Addr::UNSPECIFIED.into(),
                };
                (bind(SocketAddr::new(any, 0))?, Some(target))
            }
        };
        let local_addr = socket.local_addr().map_err(|source| LinkError::Bind {
            address: address.to_string(),
            source,
        })?;
        let shared = Arc::new(Shared {
            session: Mutex::new(session),
            events: Mutex::new(VecDeque::new()),
            events_ready: Condvar::new(),
            io: Mutex::new(IoCounters::default()),
            stop: AtomicBool::new(false),
        });
        let encoder = Encoder::new(config.system_id, config.component_id);
        let pump_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("fly0-px4-link".to_owned())
            .spawn(move || pump(&pump_shared, &socket, fixed_peer, encoder))
            .map_err(LinkError::Spawn)?;
        Ok(Px4Link {
            shared,
            thread: Some(thread),
            local_addr,
            address,
        })
    }

    /// The local socket address (the actual port for `udpin:…:0`).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The parsed connection string.
    pub fn address(&self) -> &ConnectionAddress {
        &self.address
    }

    /// Runs `f` on the session under its lock, with the link's `now`.
    /// For queries and controls; `poll` and `handle_*` belong to the pump
    /// (calling them here would take messages the pump should send).
    pub fn with_session<R>(&self, f: impl FnOnce(&mut OffboardSession, Nanos) -> R) -> R {
        let mut session = lock(&self.shared.session);
        f(&mut session, monotonic_now())
    }

    /// Streams this setpoint from now on.
    pub fn set_setpoint(&self, setpoint: Setpoint) {
        self.with_session(|s, now| s.set_setpoint(now, setpoint));
    }

    /// Validates and streams a setpoint; on error the last valid one stays.
    pub fn update_setpoint(
        &self,
        position_enu: DVec3,
        velocity_enu: DVec3,
        acceleration_enu: DVec3,
        yaw_rad: f64,
    ) -> Result<(), SetpointError> {
        self.with_session(|s, now| {
            s.update_setpoint(now, position_enu, velocity_enu, acceleration_enu, yaw_rad)
        })
    }

    /// Stops the setpoint stream.
    pub fn stop_setpoints(&self) {
        self.with_session(|s, _| s.stop_setpoints());
    }

    /// Queues a command.
    pub fn send_command(&self, command: Command) -> CommandTicket {
        self.with_session(|s, now| s.send_command(now, command))
    }

    /// Starts a sequence.
    pub fn start_sequence(&self, sequence: Sequence) -> Result<(), SequenceError> {
        self.with_session(|s, now| s.start_sequence(now, sequence))
    }

    /// The vehicle state, once complete.
    pub fn vehicle_state(&self) -> Option<VehicleState> {
        self.with_session(|s, _| s.vehicle_state())
    }

    /// Whether the autopilot is heard.
    pub fn link_status(&self) -> LinkStatus {
        self.with_session(|s, _| s.link_status())
    }

    /// Protocol counters.
    pub fn counters(&self) -> LinkCounters {
        self.with_session(|s, _| s.counters())
    }

    /// Socket counters.
    pub fn io_counters(&self) -> IoCounters {
        *lock(&self.shared.io)
    }

    /// The oldest unread event, waiting up to `timeout` for one.
    pub fn next_event(&self, timeout: Duration) -> Option<Event> {
        let events = lock(&self.shared.events);
        let (mut events, _) = self
            .shared
            .events_ready
            .wait_timeout_while(events, timeout, |queue| queue.is_empty())
            .unwrap_or_else(PoisonError::into_inner);
        events.pop_front()
    }

    /// Stops the pump and closes the socket.
    pub fn close(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // The pump wakes within MAX_WAIT; a panic in it has already been
            // reported by the runtime, nothing more to do here.
            let _ = thread.join();
        }
    }
}

impl Drop for Px4Link {
    fn drop(&mut self) {
        self.stop();
    }
}

fn is_timeout(kind: ErrorKind) -> bool {
    matches!(
        kind,
        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
    )
}

fn pump(shared: &Shared, socket: &UdpSocket, fixed_peer: Option<SocketAddr>, mut encoder: Encoder) {
    let mut buffer = vec![0u8; RECV_BUFFER];
    let mut peer = fixed_peer;
    while !shared.stop.load(Ordering::Relaxed) {
        let now = monotonic_now();
        let deadline = lock(&shared.session).next_deadline();
        let wait = u64::try_from(deadline.saturating_sub(now))
            .map(Duration::from_nanos)
            .unwrap_or(Duration::ZERO)
            .clamp(MIN_WAIT, MAX_WAIT);
        let received = match socket.set_read_timeout(Some(wait)) {
            Ok(()) => socket.recv_from(&mut buffer),
            Err(error) => Err(error),
        };
        match received {
            Ok((len, from)) => {
                if fixed_peer.is_none() {
                    peer = Some(from);
                }
                lock(&shared.io).datagrams_in += 1;
                let mut session = lock(&shared.session);
                session.handle_datagram(monotonic_now(), &buffer[..len]);
            }
            Err(error) if is_timeout(error.kind()) => {}
            Err(_) => {
                lock(&shared.io).recv_errors += 1;
                // Errors such as ICMP port-unreachable come one per packet;
                // a short pause keeps a persistent error from spinning.
                std::thread::sleep(MIN_WAIT);
            }
        }
        let (outgoing, events) = {
            let mut session = lock(&shared.session);
            let outgoing = session.poll(monotonic_now());
            (outgoing, session.take_events())
        };
        for message in &outgoing {
            let bytes = encoder.encode(message);
            let mut io = lock(&shared.io);
            match peer {
                None => io.unsent_no_peer += 1,
                Some(to) => match socket.send_to(&bytes, to) {
                    Ok(_) => io.datagrams_out += 1,
                    Err(_) => io.send_errors += 1,
                },
            }
        }
        if !events.is_empty() {
            let mut queue = lock(&shared.events);
            queue.extend(events);
            let excess = queue.len().saturating_sub(EVENT_QUEUE_LIMIT);
            if excess > 0 {
                queue.drain(..excess);
                lock(&shared.io).events_dropped += excess as u64;
            }
            shared.events_ready.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serial_is_a_typed_unsupported_error() {
        let config = Px4Config {
            connection: "serial:/dev/ttyACM0:921600".to_owned(),
            ..Default::default()
        };
        match Px4Link::open(config) {
            Err(LinkError::SerialUnsupported { device, baud }) => {
                assert_eq!((device.as_str(), baud), ("/dev/ttyACM0", 921_600));
            }
            other => panic!("expected SerialUnsupported, got {other:?}"),
        }
    }

    #[test]
    fn bad_strings_and_configs_are_typed() {
        let config = Px4Config {
            connection: "tcp:127.0.0.1:5760".to_owned(),
            ..Default::default()
        };
        assert!(matches!(Px4Link::open(config), Err(LinkError::Address(_))));
        let config = Px4Config {
            connection: "udpin:127.0.0.1:0".to_owned(),
            setpoint_rate_hz: 0.0,
            ..Default::default()
        };
        assert!(matches!(Px4Link::open(config), Err(LinkError::Config(_))));
    }

    #[test]
    fn udpin_binds_an_ephemeral_port_and_stops_on_drop() {
        let config = Px4Config {
            connection: "udpin:127.0.0.1:0".to_owned(),
            ..Default::default()
        };
        let link = Px4Link::open(config).unwrap();
        assert!(link.local_addr().ip().is_loopback());
        assert_ne!(link.local_addr().port(), 0);
        assert_eq!(link.link_status(), LinkStatus::Waiting);
        // Nothing to answer yet: the heartbeat has no peer.
        assert_eq!(link.next_event(Duration::from_millis(50)), None);
        drop(link);
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = monotonic_now();
        let b = monotonic_now();
        assert!(b >= a);
    }
}

//! The I/O pump: one thread owns the transport — a blocking `UdpSocket`
//! or a serial port, each with a read timeout — and drives an
//! [`OffboardSession`] with the wall clock.
//!
//! ```text
//!  caller thread ──lock──▶ Mutex<OffboardSession> ◀──lock── pump thread
//!   set_setpoint,                                    loop {
//!   send_command,                                      receive (timeout ≤ 5 ms,
//!   vehicle_state …                                      until the session's next deadline)
//!                                                      → handle_datagram / handle_decoded(now)
//!  next_event(timeout) ◀── Condvar ── events ◀──       poll(now) → encode → send
//!                                                    }
//! ```
//!
//! The pump never blocks on the caller: the session lock is held only to
//! feed or poll, never across I/O. The transport is [`super::transport`]'s;
//! messages with no peer yet (`udpin`) are counted as `unsent_no_peer` and
//! dropped. Dropping the [`Px4Link`] stops and joins the thread.
//!
//! This is the session alone over a transport, for tools and tests that
//! talk to PX4 without flying a mission. The `fly0-edge` service does not
//! use it: its [`crate::flight_loop::FlightLoop`] owns the session, and the
//! service's shell moves the bytes.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use nalgebra::Vector3;

use super::address::ConnectionAddress;
use super::command::Command;
use super::config::Px4Config;
use super::session::{
    CommandTicket, Event, LinkCounters, LinkStatus, OffboardSession, Sequence, SequenceError,
};
use super::setpoint::{Setpoint, SetpointError};
use super::state::VehicleState;
use super::transport::{
    LinkError, Received, Transport, TransportReader, TransportWriter, MAX_WAIT,
};
use super::wire::Encoder;
use crate::clock::monotonic_now;
use crate::time::Nanos;
/// Shortest read timeout (0 would mean "block forever").
const MIN_WAIT: Duration = Duration::from_micros(200);
/// Events kept for a caller that does not read them; older ones are dropped.
const EVENT_QUEUE_LIMIT: usize = 1024;
/// Largest UDP datagram.
const RECV_BUFFER: usize = 65_536;

/// Transport-level counters (the session counts protocol-level ones).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IoCounters {
    /// Datagrams received (serial: reads that returned bytes).
    pub datagrams_in: u64,
    /// Datagrams sent (serial: frames written).
    pub datagrams_out: u64,
    /// Messages dropped because no peer is known yet (`udpin`).
    pub unsent_no_peer: u64,
    /// Send failures.
    pub send_errors: u64,
    /// Receive failures other than timeouts (e.g. ICMP port unreachable, a
    /// serial device unplugged).
    pub recv_errors: u64,
    /// Events dropped because nobody read them.
    pub events_dropped: u64,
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

/// A running PX4 offboard link over UDP or a serial line.
pub struct Px4Link {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    local_addr: Option<SocketAddr>,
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

impl Px4Link {
    /// Opens the connection named by `config.connection` and starts the
    /// pump.
    pub fn open(config: Px4Config) -> Result<Self, LinkError> {
        let address: ConnectionAddress = config.connection.parse()?;
        let session = OffboardSession::new(config.clone())?;
        let Transport {
            reader,
            writer,
            local_addr,
        } = Transport::open(&address)?;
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
            .spawn(move || pump(&pump_shared, reader, writer, encoder))
            .map_err(LinkError::Spawn)?;
        Ok(Px4Link {
            shared,
            thread: Some(thread),
            local_addr,
            address,
        })
    }

    /// The local socket address (the actual port for `udpin:…:0`); `None`
    /// on a serial line.
    pub fn local_addr(&self) -> Option<SocketAddr> {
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
        position_enu: Vector3<f64>,
        velocity_enu: Vector3<f64>,
        acceleration_enu: Vector3<f64>,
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

fn pump(
    shared: &Shared,
    mut reader: TransportReader,
    mut writer: TransportWriter,
    mut encoder: Encoder,
) {
    let mut buffer = vec![0u8; RECV_BUFFER];
    while !shared.stop.load(Ordering::Relaxed) {
        let now = monotonic_now();
        let deadline = lock(&shared.session).next_deadline();
        let wait = u64::try_from(deadline.saturating_sub(now))
            .map(Duration::from_nanos)
            .unwrap_or(Duration::ZERO)
            .clamp(MIN_WAIT, MAX_WAIT);
        match reader.receive(&mut buffer, wait) {
            Ok(Received::Datagram(len)) => {
                lock(&shared.io).datagrams_in += 1;
                let mut session = lock(&shared.session);
                session.handle_datagram(monotonic_now(), &buffer[..len]);
            }
            Ok(Received::Stream(decoded)) => {
                lock(&shared.io).datagrams_in += 1;
                let mut session = lock(&shared.session);
                session.handle_decoded(monotonic_now(), decoded);
            }
            Ok(Received::Nothing) => {}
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
            let sent = writer.send(&bytes);
            let mut io = lock(&shared.io);
            match sent {
                Ok(true) => io.datagrams_out += 1,
                Ok(false) => io.unsent_no_peer += 1,
                Err(_) => io.send_errors += 1,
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
    use std::io::{Read, Write};

    #[test]
    fn a_serial_device_that_does_not_exist_is_a_typed_error() {
        let config = Px4Config {
            connection: "serial:/dev/fly0-no-such-tty:921600".to_owned(),
            ..Default::default()
        };
        match Px4Link::open(config) {
            Err(LinkError::Serial { device, baud, .. }) => {
                assert_eq!((device.as_str(), baud), ("/dev/fly0-no-such-tty", 921_600));
            }
            other => panic!("expected a serial error, got {other:?}"),
        }
    }

    #[test]
    fn a_serial_line_carries_frames_split_across_reads() {
        use super::super::wire::decode;
        use mavlink::dialects::common::{
            MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
        };
        use serialport::{SerialPort, TTYPort};
        // A pseudo-terminal pair: the link opens the slave by path, the test
        // plays the autopilot on the master.
        let (mut autopilot, slave) = TTYPort::pair().expect("a pty pair");
        let device = slave.name().expect("the slave has a path");
        let config = Px4Config {
            connection: format!("serial:{device}:57600"),
            ..Default::default()
        };
        let link = Px4Link::open(config).expect("opens the pty");
        assert_eq!(link.local_addr(), None);
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        });
        let bytes = Encoder::new(1, 1).encode(&heartbeat);
        // The vehicle's heartbeat in three writes, 20 ms apart.
        for part in [&bytes[..3], &bytes[3..9], &bytes[9..]] {
            autopilot.write_all(part).expect("write");
            std::thread::sleep(Duration::from_millis(20));
        }
        let heard = (0..100).any(|_| {
            std::thread::sleep(Duration::from_millis(10));
            link.link_status() == LinkStatus::Up
        });
        assert!(
            heard,
            "status {:?}, counters {:?}",
            link.link_status(),
            link.counters()
        );
        // Our own heartbeat (1 Hz) comes back over the line.
        autopilot
            .set_timeout(Duration::from_millis(100))
            .expect("timeout");
        let mut received = Vec::new();
        let mut chunk = [0u8; 512];
        let ours = (0..30).any(|_| {
            if let Ok(n) = autopilot.read(&mut chunk) {
                received.extend_from_slice(&chunk[..n]);
            }
            decode(&received).frames.iter().any(|f| {
                f.header.component_id == 191 && matches!(f.message, MavMessage::HEARTBEAT(_))
            })
        });
        assert!(
            ours,
            "no heartbeat from the link in {} bytes",
            received.len()
        );
        assert_eq!(link.counters().dropped(), 0);
        drop(slave);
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
        let local = link.local_addr().expect("a UDP socket");
        assert!(local.ip().is_loopback());
        assert_ne!(local.port(), 0);
        assert_eq!(link.link_status(), LinkStatus::Waiting);
        // Nothing to answer yet: the heartbeat has no peer.
        assert_eq!(link.next_event(Duration::from_millis(50)), None);
        drop(link);
    }
}

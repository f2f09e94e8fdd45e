//! systemd's service notifications (the `sd_notify` protocol), for
//! `deploy/fly0-edge.service` (`Type=notify`, `WatchdogSec=`).
//!
//! * `READY=1` once the zenoh session is declared, the PX4 transport is
//!   open and the flight loop starts (PX4 itself may not have spoken yet on
//!   a `udpin` link), so that units ordered after the edge wait for it;
//! * `WATCHDOG=1` from the flight loop's own thread, every half of
//!   `WATCHDOG_USEC` (the interval systemd asks for): a loop that stalls
//!   stops notifying and systemd restarts the edge, while PX4's
//!   offboard-loss failsafe (`COM_OF_LOSS_T`) holds the vehicle meanwhile;
//! * `STOPPING=1` when the exit action begins.
//!
//! The protocol is one datagram per message to the Unix socket named by
//! `NOTIFY_SOCKET` (a path, or `@name` in the abstract namespace). Without
//! `NOTIFY_SOCKET` (not run by systemd) nothing is sent. A failed send is
//! logged once and counted; it never stops the flight.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::flight_loop::status::{bump, LoopCounters};

/// Where and how often to notify, from the environment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NotifySettings {
    /// The socket.
    pub socket: NotifySocket,
    /// The watchdog interval systemd expects (`WATCHDOG_USEC`), when the
    /// watchdog is on and meant for this process (`WATCHDOG_PID`).
    pub watchdog: Option<Duration>,
}

/// `NOTIFY_SOCKET`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotifySocket {
    /// A socket file.
    Path(PathBuf),
    /// An abstract socket (`@name`), without the `@`.
    Abstract(Vec<u8>),
}

/// Why the environment's notification settings are unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NotifyError {
    /// `NOTIFY_SOCKET` is neither a path nor `@name`.
    #[error("NOTIFY_SOCKET={0:?} is neither an absolute path nor @name")]
    Socket(String),
    /// `WATCHDOG_USEC` is not a positive integer.
    #[error("WATCHDOG_USEC={0:?} is not a positive number of microseconds")]
    Watchdog(String),
}

impl NotifySettings {
    /// Reads `NOTIFY_SOCKET`, `WATCHDOG_USEC` and `WATCHDOG_PID` through
    /// `var`; `None` when there is no socket. `pid` is this process's.
    pub fn from_env(
        var: impl Fn(&str) -> Option<String>,
        pid: u32,
    ) -> Result<Option<NotifySettings>, NotifyError> {
        let Some(socket) = var("NOTIFY_SOCKET").filter(|s| !s.is_empty()) else {
            return Ok(None);
        };
        let socket = if let Some(name) = socket.strip_prefix('@') {
            NotifySocket::Abstract(name.as_bytes().to_vec())
        } else if socket.starts_with('/') {
            NotifySocket::Path(PathBuf::from(socket))
        } else {
            return Err(NotifyError::Socket(socket));
        };
        // WATCHDOG_PID, when set, names the process the watchdog is for (a
        // child started by the service must not take it over).
        let ours = var("WATCHDOG_PID").is_none_or(|p| p.trim().parse::<u32>() == Ok(pid));
        let watchdog = match var("WATCHDOG_USEC") {
            Some(usec) if ours => match usec.trim().parse::<u64>() {
                Ok(us) if us > 0 => Some(Duration::from_micros(us)),
                _ => return Err(NotifyError::Watchdog(usec)),
            },
            _ => None,
        };
        Ok(Some(NotifySettings { socket, watchdog }))
    }
}

/// Sends the notifications; a no-op without settings.
#[derive(Debug)]
pub struct Notifier {
    link: Option<(UnixDatagram, NotifySocket)>,
    every: Option<Duration>,
    next: Option<Instant>,
    counters: Arc<LoopCounters>,
}

impl Notifier {
    /// A notifier for `settings` (`None`: one that sends nothing); failed
    /// sends are counted in `counters.systemd_notify_failed`.
    pub fn new(settings: Option<NotifySettings>, counters: Arc<LoopCounters>) -> Notifier {
        let mut notifier = Notifier {
            link: None,
            every: None,
            next: None,
            counters,
        };
        let Some(settings) = settings else {
            return notifier;
        };
        match UnixDatagram::unbound() {
            Ok(socket) => {
                notifier.link = Some((socket, settings.socket));
                notifier.every = settings.watchdog.map(|w| w / 2);
            }
            Err(error) => {
                bump(&notifier.counters.systemd_notify_failed);
                tracing::warn!(%error, "cannot open a socket for systemd's notifications");
            }
        }
        notifier
    }

    /// Notifications that could not be sent.
    pub fn failed(&self) -> u64 {
        self.counters.snapshot().systemd_notify_failed
    }

    /// Whether the watchdog is on.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.every
    }

    fn send(&mut self, message: &str) {
        let Some((socket, target)) = &self.link else {
            return;
        };
        let sent = match target {
            NotifySocket::Path(path) => socket.send_to(message.as_bytes(), path),
            NotifySocket::Abstract(name) => send_abstract(socket, name, message.as_bytes()),
        };
        if let Err(error) = sent {
            if bump(&self.counters.systemd_notify_failed) == 0 {
                tracing::warn!(%error, message, "systemd notification not sent (later failures are counted)");
            }
        }
    }

    /// `READY=1`, and the watchdog's first beat is due one interval later.
    pub fn ready(&mut self, now: Instant) {
        self.send("READY=1\nSTATUS=flight loop running");
        self.next = self.every.map(|every| now + every);
    }

    /// `WATCHDOG=1` if a beat is due at `now`.
    pub fn tick(&mut self, now: Instant) {
        let (Some(every), Some(next)) = (self.every, self.next) else {
            return;
        };
        if now >= next {
            self.send("WATCHDOG=1");
            self.next = Some(now + every);
        }
    }

    /// `STOPPING=1`.
    pub fn stopping(&mut self) {
        self.send("STOPPING=1\nSTATUS=exit action under way");
        self.next = None;
    }
}

#[cfg(target_os = "linux")]
fn send_abstract(socket: &UnixDatagram, name: &[u8], message: &[u8]) -> std::io::Result<usize> {
    use std::os::linux::net::SocketAddrExt;
    let address = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
    socket.send_to_addr(message, &address)
}

#[cfg(not(target_os = "linux"))]
fn send_abstract(_: &UnixDatagram, _: &[u8], _: &[u8]) -> std::io::Result<usize> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "abstract sockets are Linux's",
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    use fly0_tests::vars::lookup as env;

    #[test]
    fn the_environment_says_where_and_how_often() {
        assert_eq!(NotifySettings::from_env(env(&[]), 7), Ok(None));
        let s = NotifySettings::from_env(
            env(&[
                ("NOTIFY_SOCKET", "/run/systemd/notify"),
                ("WATCHDOG_USEC", "2000000"),
            ]),
            7,
        )
        .unwrap()
        .unwrap();
        assert_eq!(s.socket, NotifySocket::Path("/run/systemd/notify".into()));
        assert_eq!(s.watchdog, Some(Duration::from_secs(2)));
        let s = NotifySettings::from_env(
            env(&[
                ("NOTIFY_SOCKET", "@fly0"),
                ("WATCHDOG_USEC", "2000000"),
                ("WATCHDOG_PID", "8"),
            ]),
            7,
        )
        .unwrap()
        .unwrap();
        assert_eq!(s.socket, NotifySocket::Abstract(b"fly0".to_vec()));
        assert_eq!(s.watchdog, None, "the watchdog is another process's");
        assert!(NotifySettings::from_env(env(&[("NOTIFY_SOCKET", "relative")]), 7).is_err());
        let bad = env(&[("NOTIFY_SOCKET", "/n"), ("WATCHDOG_USEC", "0")]);
        assert!(matches!(
            NotifySettings::from_env(bad, 7),
            Err(NotifyError::Watchdog(_))
        ));
    }

    #[test]
    fn ready_beats_at_half_the_interval_and_stopping_reach_the_socket() {
        let dir = std::env::temp_dir().join(format!("fly0-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        std::fs::remove_file(&path).ok();
        let systemd = UnixDatagram::bind(&path).unwrap();
        systemd.set_nonblocking(true).unwrap();
        let counters = Arc::new(LoopCounters::default());
        let settings = NotifySettings {
            socket: NotifySocket::Path(path.clone()),
            watchdog: Some(Duration::from_secs(2)),
        };
        let mut n = Notifier::new(Some(settings), counters.clone());
        assert_eq!(n.watchdog_interval(), Some(Duration::from_secs(1)));
        let t0 = Instant::now();
        n.tick(t0 + Duration::from_secs(5)); // not ready yet: no beat
        n.ready(t0);
        n.tick(t0 + Duration::from_millis(999));
        n.tick(t0 + Duration::from_millis(1000));
        n.tick(t0 + Duration::from_millis(1500));
        n.tick(t0 + Duration::from_millis(2000));
        n.stopping();
        n.tick(t0 + Duration::from_secs(9));
        let mut got = Vec::new();
        let mut buffer = [0u8; 256];
        while let Ok(len) = systemd.recv(&mut buffer) {
            got.push(String::from_utf8_lossy(&buffer[..len]).into_owned());
        }
        assert_eq!(
            got,
            [
                "READY=1\nSTATUS=flight loop running",
                "WATCHDOG=1",
                "WATCHDOG=1",
                "STOPPING=1\nSTATUS=exit action under way"
            ]
        );
        assert_eq!(n.failed(), 0);
        // The socket gone: counted, never a panic.
        drop(systemd);
        std::fs::remove_file(&path).ok();
        n.ready(t0);
        assert_eq!(n.failed(), 1);
        assert_eq!(counters.snapshot().systemd_notify_failed, 1);
        std::fs::remove_dir_all(&dir).ok();
    }
}

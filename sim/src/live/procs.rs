//! Child processes of the live demo: spawned with their output in a log
//! file, stopped with SIGTERM then SIGKILL, and killed on drop so that no
//! error path leaves one behind. Also free loopback ports, the readiness
//! waits, a signal flag and the edge's CPU and memory from `/proc`.

use std::fs::File;
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use thiserror::Error;

/// Why a child could not be started or did not become ready.
#[derive(Debug, Error)]
pub enum ProcError {
    /// A port the demo needs is in use.
    #[error("port 127.0.0.1:{port} is taken ({detail}); free it or pick other ports")]
    PortTaken {
        /// The port.
        port: u16,
        /// The bind error.
        detail: String,
    },
    /// The executable could not be started.
    #[error("starting {name} ({exe}): {source}")]
    Spawn {
        /// Which child.
        name: String,
        /// Its executable.
        exe: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The log file could not be created.
    #[error("{path}: {source}")]
    Log {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The child exited while it should be running.
    #[error("{name} exited ({status}); last lines of {log}:\n{tail}")]
    Exited {
        /// Which child.
        name: String,
        /// How it exited.
        status: String,
        /// Its log file.
        log: PathBuf,
        /// The end of its log.
        tail: String,
    },
    /// The child did not become ready in time.
    #[error("{name} not ready after {waited:?} (waiting for {what}); see {log}")]
    NotReady {
        /// Which child.
        name: String,
        /// What was awaited.
        what: String,
        /// How long.
        waited: Duration,
        /// Its log file.
        log: PathBuf,
    },
}

/// A loopback port free for both TCP and UDP right now. The kernel picks
/// it; the child binds it a moment later (a race another program could
/// win: the child then fails and [`Proc::check_running`] names its log).
pub fn free_port() -> Result<u16, ProcError> {
    let listener =
        TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).map_err(|e| ProcError::PortTaken {
            port: 0,
            detail: e.to_string(),
        })?;
    let port = listener
        .local_addr()
        .map_err(|e| ProcError::PortTaken {
            port: 0,
            detail: e.to_string(),
        })?
        .port();
    // Released before the check (and for the child to bind).
    drop(listener);
    check_port(port)?;
    Ok(port)
}

/// Fails with [`ProcError::PortTaken`] naming `port` if TCP or UDP on
/// 127.0.0.1 cannot bind it.
pub fn check_port(port: u16) -> Result<(), ProcError> {
    let taken = |e: std::io::Error| ProcError::PortTaken {
        port,
        detail: e.to_string(),
    };
    drop(TcpListener::bind((Ipv4Addr::LOCALHOST, port)).map_err(taken)?);
    drop(UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).map_err(taken)?);
    Ok(())
}

/// A running child, killed (SIGKILL) and reaped on drop if still running.
#[derive(Debug)]
pub struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
    exited: Option<ExitStatus>,
}

impl Proc {
    /// Starts `exe args…` with stdin closed and stdout and stderr appended
    /// to `log`.
    pub fn spawn(
        name: &str,
        exe: &Path,
        args: &[String],
        envs: &[(&str, String)],
        log: &Path,
    ) -> Result<Proc, ProcError> {
        let log_err = |source| ProcError::Log {
            path: log.to_owned(),
            source,
        };
        let out = File::create(log).map_err(log_err)?;
        let err = out.try_clone().map_err(log_err)?;
        let child = Command::new(exe)
            .args(args)
            .envs(envs.iter().map(|(k, v)| (*k, v.as_str())))
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .map_err(|source| ProcError::Spawn {
                name: name.to_owned(),
                exe: exe.to_owned(),
                source,
            })?;
        Ok(Proc {
            name: name.to_owned(),
            child,
            log: log.to_owned(),
            exited: None,
        })
    }

    /// The child's process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Its log file.
    pub fn log(&self) -> &Path {
        &self.log
    }

    /// The exit status if it has exited.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        if self.exited.is_none() {
            self.exited = self.child.try_wait().ok().flatten();
        }
        self.exited
    }

    /// An error naming the child and its log's tail if it has exited.
    pub fn check_running(&mut self) -> Result<(), ProcError> {
        match self.try_wait() {
            None => Ok(()),
            Some(status) => Err(ProcError::Exited {
                name: self.name.clone(),
                status: status.to_string(),
                log: self.log.clone(),
                tail: tail(&self.log, 15),
            }),
        }
    }

    /// Waits until its log contains `needle` (the child's own "ready"
    /// line), failing early if it exits.
    pub fn wait_for_log(&mut self, needle: &str, timeout: Duration) -> Result<String, ProcError> {
        let start = Instant::now();
        loop {
            let text = std::fs::read_to_string(&self.log).unwrap_or_default();
            if let Some(line) = text.lines().find(|l| l.contains(needle)) {
                return Ok(line.to_owned());
            }
            self.check_running()?;
            if start.elapsed() > timeout {
                return Err(self.not_ready(needle, timeout));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until something accepts TCP connections on `port`.
    pub fn wait_for_tcp(&mut self, port: u16, timeout: Duration) -> Result<(), ProcError> {
        let start = Instant::now();
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
        loop {
            if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
                return Ok(());
            }
            self.check_running()?;
            if start.elapsed() > timeout {
                return Err(self.not_ready(&format!("tcp/127.0.0.1:{port}"), timeout));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn not_ready(&self, what: &str, waited: Duration) -> ProcError {
        ProcError::NotReady {
            name: self.name.clone(),
            what: what.to_owned(),
            waited,
            log: self.log.clone(),
        }
    }

    /// Sends SIGTERM. Through `kill(1)`: the workspace denies `unsafe`, and
    /// std has no portable way to send anything but SIGKILL.
    pub fn sigterm(&mut self) {
        if self.try_wait().is_some() {
            return;
        }
        let sent = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if !sent.is_ok_and(|s| s.success()) {
            tracing::warn!("could not SIGTERM {}; killing it", self.name);
            let _ = self.child.kill();
        }
    }

    /// Waits up to `timeout` for the child to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Some(status) = self.try_wait() {
                return Some(status);
            }
            if start.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM, wait up to `grace`, then SIGKILL. Returns the exit status
    /// and whether it had to be killed.
    pub fn stop(&mut self, grace: Duration) -> (Option<ExitStatus>, bool) {
        self.sigterm();
        if let Some(status) = self.wait_timeout(grace) {
            return (Some(status), false);
        }
        tracing::warn!("{} ignored SIGTERM for {grace:?}; killing it", self.name);
        let _ = self.child.kill();
        (self.wait_timeout(Duration::from_secs(5)), true)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_wait().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The last `n` lines of a log file.
pub fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// A flag set on SIGINT or SIGTERM, from a small runtime on its own thread
/// (the callers' loops are synchronous and poll it).
pub fn stop_on_signal() -> std::io::Result<Arc<AtomicBool>> {
    use tokio::signal::unix::{signal, SignalKind};
    let flag = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    // Registered here, not on the thread, so that a signal arriving right
    // after this returns is already caught.
    let (mut int, mut term) = runtime.block_on(async {
        Ok::<_, std::io::Error>((
            signal(SignalKind::interrupt())?,
            signal(SignalKind::terminate())?,
        ))
    })?;
    let set = flag.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            runtime.block_on(async {
                tokio::select! {
                    _ = int.recv() => {}
                    _ = term.recv() => {}
                }
            });
            set.store(true, Ordering::SeqCst);
        })?;
    Ok(flag)
}

/// CPU time and memory of a process, from `/proc` (Linux).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcSample {
    /// When it was taken.
    pub at: Instant,
    /// User + system CPU time (s).
    pub cpu_s: f64,
    /// Resident set (bytes).
    pub rss_bytes: u64,
}

/// Clock ticks per second of `/proc/PID/stat`: `sysconf(_SC_CLK_TCK)` is
/// 100 on every Linux architecture we run on, and reading it needs libc.
const CLK_TCK: f64 = 100.0;

/// Samples `pid`, or `None` off Linux or once it has exited.
pub fn sample(pid: u32) -> Option<ProcSample> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may contain spaces: fields after it are
    // counted from its closing parenthesis.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the whole line, i.e. 11 and
    // 12 after the state (field 3, index 0 here).
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some(ProcSample {
        at: Instant::now(),
        cpu_s: (utime + stime) / CLK_TCK,
        rss_bytes: rss_kb * 1024,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_taken_port_is_named() {
        let held = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        let port = held.local_addr().unwrap().port();
        let e = check_port(port).unwrap_err();
        assert!(e.to_string().contains(&format!("127.0.0.1:{port}")), "{e}");
        assert!(free_port().is_ok());
    }

    #[test]
    fn this_process_can_be_sampled() {
        if cfg!(target_os = "linux") {
            let s = sample(std::process::id()).unwrap();
            assert!(s.rss_bytes > 0);
            assert!(s.cpu_s >= 0.0);
        }
    }
}

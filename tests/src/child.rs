//! A child process for a test: killed and reaped when the guard drops, so
//! that a failing assertion (a panic) never leaves a binary running and
//! holding its ports into the next test; and its stderr kept, because a
//! child that fails usually says why there, and the test's failure message
//! should carry it.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use crate::wait::{wait_until, TimedOut};

/// How many of the child's last stderr lines are kept.
const KEPT_LINES: usize = 200;

/// A child process could not be started or did not behave.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    /// The executable could not be started.
    #[error("starting {name}: {source}")]
    Spawn {
        /// Which child.
        name: String,
        /// The error.
        source: std::io::Error,
    },
    /// Its state could not be read, or a signal not sent.
    #[error("{name}: {what}: {source}")]
    Io {
        /// Which child.
        name: String,
        /// What was being done.
        what: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// It exited while it should be running.
    #[error("{name} exited ({status}); its stderr ended with:\n{stderr}")]
    Exited {
        /// Which child.
        name: String,
        /// How it exited.
        status: ExitStatus,
        /// The last lines of its stderr.
        stderr: String,
    },
    /// It did not exit in time.
    #[error("{name}: {timed_out}; its stderr ended with:\n{stderr}")]
    StillRunning {
        /// Which child.
        name: String,
        /// The wait that ran out.
        timed_out: TimedOut,
        /// The last lines of its stderr.
        stderr: String,
    },
}

/// A running child, killed (SIGKILL) and reaped on drop if still running.
///
/// Its stderr is read on a thread of its own: each line is passed on to the
/// test's stderr (the test runner shows it with a failing test) and the
/// last ones are kept for [`ChildGuard::stderr`] and the errors.
#[derive(Debug)]
pub struct ChildGuard {
    name: String,
    child: Child,
    stderr: Arc<Mutex<VecDeque<String>>>,
    exited: Option<ExitStatus>,
}

impl ChildGuard {
    /// Starts `command` with its stderr piped to this guard (whatever the
    /// command said about stderr); `name` names the child in messages.
    pub fn spawn(name: &str, command: &mut Command) -> Result<ChildGuard, ChildError> {
        let mut child =
            command
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|source| ChildError::Spawn {
                    name: name.to_owned(),
                    source,
                })?;
        let kept = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(pipe) = child.stderr.take() {
            let (kept, prefix) = (kept.clone(), name.to_owned());
            let reader = std::thread::Builder::new()
                .name(format!("{name}-stderr"))
                .spawn(move || {
                    for line in BufReader::new(pipe).lines() {
                        let Ok(line) = line else { break };
                        eprintln!("[{prefix}] {line}");
                        let mut kept = kept.lock().unwrap_or_else(PoisonError::into_inner);
                        if kept.len() == KEPT_LINES {
                            kept.pop_front();
                        }
                        kept.push_back(line);
                    }
                });
            if let Err(source) = reader {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ChildError::Io {
                    name: name.to_owned(),
                    what: "starting the stderr reader",
                    source,
                });
            }
        }
        Ok(ChildGuard {
            name: name.to_owned(),
            child,
            stderr: kept,
            exited: None,
        })
    }

    /// The name given at spawn.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The child's process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// The child itself, for its stdin and stdout (stderr is the guard's).
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }

    /// The last lines the child wrote to stderr so far (at most 200).
    pub fn stderr(&self) -> String {
        let kept = self.stderr.lock().unwrap_or_else(PoisonError::into_inner);
        kept.iter()
            .map(String::as_str)
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The exit status if it has exited.
    pub fn try_wait(&mut self) -> Result<Option<ExitStatus>, ChildError> {
        if self.exited.is_none() {
            self.exited = self
                .child
                .try_wait()
                .map_err(|source| self.io("try_wait", source))?;
        }
        Ok(self.exited)
    }

    /// An error naming the child, its exit status and its stderr if it has
    /// exited.
    pub fn check_running(&mut self) -> Result<(), ChildError> {
        match self.try_wait()? {
            None => Ok(()),
            Some(status) => Err(ChildError::Exited {
                name: self.name.clone(),
                status,
                stderr: self.stderr(),
            }),
        }
    }

    /// Sends SIGTERM (the graceful stop the services handle). Through
    /// `kill(1)`: the workspace denies `unsafe`, and std sends only SIGKILL.
    pub fn sigterm(&mut self) -> Result<(), ChildError> {
        if self.try_wait()?.is_some() {
            return Ok(());
        }
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .map_err(|source| self.io("running kill -TERM", source))?;
        if status.success() {
            Ok(())
        } else {
            Err(self.io(
                "kill -TERM",
                std::io::Error::other(format!("kill exited with {status}")),
            ))
        }
    }

    /// Waits up to `timeout` for the child to exit, and returns how it did.
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<ExitStatus, ChildError> {
        let what = format!("{} to exit", self.name);
        // `Some` once exited or once its state cannot be read: both end the wait.
        let answer = wait_until(&what, timeout, Duration::from_millis(20), || {
            self.try_wait().transpose()
        });
        answer.unwrap_or_else(|timed_out| {
            Err(ChildError::StillRunning {
                name: self.name.clone(),
                timed_out,
                stderr: self.stderr(),
            })
        })
    }

    fn io(&self, what: &'static str, source: std::io::Error) -> ChildError {
        ChildError::Io {
            name: self.name.clone(),
            what,
            source,
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.exited.is_none() {
            // Errors are ignored: the child may have exited on its own
            // meanwhile, and a drop has no one to report to.
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Command {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        c
    }

    #[test]
    fn an_exited_child_is_reported_with_its_stderr() {
        let mut child = ChildGuard::spawn(
            "failing",
            &mut sh("echo 'bind: address in use' >&2; exit 3"),
        )
        .unwrap();
        let status = child.wait_exit(Duration::from_secs(10)).unwrap();
        assert_eq!(status.code(), Some(3));
        // The reader thread may still be on the last line.
        wait_until(
            "the stderr line",
            Duration::from_secs(10),
            Duration::from_millis(5),
            || !child.stderr().is_empty(),
        )
        .unwrap();
        let e = child.check_running().unwrap_err().to_string();
        assert!(e.contains("failing exited"), "{e}");
        assert!(e.contains("bind: address in use"), "{e}");
    }

    #[test]
    fn a_child_that_does_not_exit_is_named_and_killed_on_drop() {
        let mut child = ChildGuard::spawn("sleeper", &mut sh("exec sleep 30")).unwrap();
        let pid = child.id();
        child.check_running().unwrap();
        let e = child
            .wait_exit(Duration::from_millis(50))
            .unwrap_err()
            .to_string();
        assert!(e.contains("waiting for sleeper to exit"), "{e}");
        drop(child);
        // Reaped: no process with that id is left (not even a zombie).
        if cfg!(target_os = "linux") {
            assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists());
        }
    }

    #[test]
    fn sigterm_stops_a_child() {
        let mut child = ChildGuard::spawn("sleeper", &mut sh("exec sleep 30")).unwrap();
        child.sigterm().unwrap();
        let status = child.wait_exit(Duration::from_secs(10)).unwrap();
        assert!(!status.success());
    }
}

//! The service's shell around the [`FlightLoop`]: one thread that owns the
//! loop, stamps every input with the monotonic clock, polls the loop when
//! its next deadline passes, and carries out what the loop asks: MAVLink
//! bytes to the transport, grounding queries and the status to zenoh,
//! records to the recorder. Everything the drone decides is in the loop;
//! this file moves bytes and reads the clock.
//!
//! **Why a dedicated thread and not a tokio interval.** A tick is
//! CPU-bound and occasionally long: the planner's L-BFGS solve, a LiDAR
//! insert with its ray casts, and the JPEG encoding of the grounding image
//! when a query goes out. On an async executor these would stall every
//! task sharing the worker; on their own thread they delay only the next
//! tick, which the loop counts (`tick_overruns`). One owner also means the
//! loop needs no lock, and inputs and ticks are handled in one order. The
//! wait between polls is `recv_timeout` on the input channel up to the
//! loop's next deadline, so an input is handled as soon as it arrives.
//!
//! The MAVLink reader is a second thread that blocks on the transport and
//! hands each datagram (or each batch of reassembled serial frames) to the
//! same channel; the shell writes to the transport's other half itself.

use std::fs::File;
use std::io::BufWriter;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::config::{OnExit, Settings};
use super::systemd::{Notifier, NotifySettings};
use super::zenoh_io::{Inbox, Input, ZenohIo};
use crate::clock::monotonic_now;
use crate::flight_loop::status::LatencyWindow;
use crate::flight_loop::{
    bump, ExitAction, FlightLoop, LoopCounters, LoopInput, LoopOutput, MissionAccepted,
    MissionRefusal, ReplyFailure,
};
use crate::pilot::ReplyHandling;
use crate::px4::{Received, TransportReader, TransportWriter};
use crate::recorder::{Recorder, RecorderError};
use crate::ros2::outputs::{OutputTopic, Ros2Outputs};
use crate::time::Nanos;

/// Shortest wait on the channel (0 would spin while the loop is due).
const MIN_WAIT: Duration = Duration::from_micros(200);
/// Largest UDP datagram.
const RECV_BUFFER: usize = 65_536;

/// The running service.
pub struct Service {
    flight_loop: FlightLoop,
    on_exit: OnExit,
    query_timeout: Duration,
    writer: TransportWriter,
    reader: Option<JoinHandle<()>>,
    reader_stop: Arc<AtomicBool>,
    io: ZenohIo,
    rx: Receiver<Input>,
    counters: Arc<LoopCounters>,
    recorder: Option<Recorder<BufWriter<File>>>,
    ros2_outputs: Option<Ros2Outputs>,
    reply_to_decision: LatencyWindow,
    systemd: Notifier,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("uav", &self.flight_loop.config().uav)
            .field("mission", &self.flight_loop.mission_id())
            .finish_non_exhaustive()
    }
}

impl Service {
    /// Assembles a service from its open parts and starts the MAVLink
    /// reader thread.
    pub fn new(
        settings: &Settings,
        flight_loop: FlightLoop,
        (reader, writer): (TransportReader, TransportWriter),
        io: ZenohIo,
        rx: Receiver<Input>,
        recorder: Option<Recorder<BufWriter<File>>>,
    ) -> std::io::Result<Self> {
        let counters = flight_loop.counters().clone();
        let notify_counters = counters.clone();
        let reader_stop = Arc::new(AtomicBool::new(false));
        let stop = reader_stop.clone();
        let inbox = io.inbox().clone();
        let reader_counters = counters.clone();
        let reader = std::thread::Builder::new()
            .name("fly0-mavlink-in".to_owned())
            .spawn(move || read_mavlink(reader, &inbox, &stop, &reader_counters))?;
        let wait_ms =
            u64::from(settings.pilot.query_budget_ms) + u64::from(settings.pilot.link_allowance_ms);
        Ok(Service {
            flight_loop,
            on_exit: settings.config.on_exit,
            query_timeout: Duration::from_millis(wait_ms),
            writer,
            reader: Some(reader),
            reader_stop,
            io,
            rx,
            counters,
            recorder,
            ros2_outputs: super::ros2_outputs(settings),
            reply_to_decision: LatencyWindow::default(),
            systemd: Notifier::new(notify_settings(), notify_counters),
        })
    }

    /// Starts a mission for `instruction` (the launch instruction).
    pub fn start_mission(&mut self, instruction: &str) -> Result<MissionAccepted, MissionRefusal> {
        let result = self.flight_loop.start_mission(monotonic_now(), instruction);
        let out = self.flight_loop.take_output();
        self.carry_out(out);
        result
    }

    /// Runs until [`Input::Shutdown`], then performs the exit action.
    pub fn run(mut self) -> ExitAction {
        self.systemd.ready(Instant::now());
        while self.turn() {}
        self.shutdown()
    }

    /// One wait-and-work turn; false once told to stop.
    fn turn(&mut self) -> bool {
        let now = monotonic_now();
        if now >= self.flight_loop.next_deadline() {
            self.flight_loop.poll(now);
            let out = self.flight_loop.take_output();
            self.carry_out(out);
        }
        // From this thread only: a stalled loop stops the beats.
        self.systemd.tick(Instant::now());
        let wait = wait_until(self.flight_loop.next_deadline(), monotonic_now());
        match self.rx.recv_timeout(wait) {
            Ok(Input::Shutdown) => false,
            Ok(input) => {
                self.io.inbox().taken(&input);
                self.handle(input);
                true
            }
            Err(RecvTimeoutError::Timeout) => true,
            // The inbox holds a sender as long as the service lives; this
            // only happens if every sender is gone: stop cleanly.
            Err(RecvTimeoutError::Disconnected) => false,
        }
    }

    fn handle(&mut self, input: Input) {
        match input {
            Input::Loop(input, received) => {
                self.flight_loop.handle(received, input);
                let out = self.flight_loop.take_output();
                let applied = out
                    .decisions
                    .iter()
                    .any(|d| matches!(d.handling, ReplyHandling::Applied(_)));
                if applied {
                    self.reply_to_decision.push(monotonic_now() - received);
                }
                self.carry_out(out);
            }
            Input::Mission(query) => self.on_mission(&query),
            Input::Shutdown => {}
        }
    }

    fn on_mission(&mut self, query: &zenoh::query::Query) {
        let payload = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let result = self.flight_loop.mission_request(monotonic_now(), &payload);
        let out = self.flight_loop.take_output();
        self.carry_out(out);
        let sent = match &result {
            Ok(accepted) => query
                .reply(query.key_expr().clone(), accepted.to_json())
                .wait(),
            Err(refusal) => query.reply_err(refusal.to_json()).wait(),
        };
        if let Err(error) = sent {
            tracing::warn!(%error, "cannot answer the mission request");
        }
    }

    /// Does what the loop asked, then whatever that in turn produced (a
    /// query that could not be sent goes back to the loop).
    fn carry_out(&mut self, mut out: LoopOutput) {
        loop {
            for bytes in &out.mavlink {
                match self.writer.send(bytes) {
                    Ok(true) => {}
                    Ok(false) => {
                        bump(&self.counters.mavlink_no_peer);
                    }
                    Err(error) => {
                        if bump(&self.counters.mavlink_send_failed) == 0 {
                            tracing::warn!(%error, "MAVLink send failed (later ones are counted)");
                        }
                    }
                }
            }
            for record in &out.records {
                self.record(record);
                if let Some(outputs) = &self.ros2_outputs {
                    for (topic, bytes) in outputs.from_record(record) {
                        self.publish_ros2(topic, bytes);
                    }
                }
            }
            if let Some(mut status) = out.status.take() {
                status.reply_to_decision = self.reply_to_decision.summary();
                self.publish_status(&status);
                if let Some((topic, bytes)) = self
                    .ros2_outputs
                    .as_ref()
                    .and_then(|o| o.from_status(&status))
                {
                    self.publish_ros2(topic, bytes);
                }
            }
            let mut unsent = Vec::new();
            for query in &out.queries {
                match self.io.ask(query, self.query_timeout) {
                    Ok(()) => {
                        bump(&self.counters.queries_sent);
                        tracing::debug!(
                            request_id = query.request_id(),
                            clause = query.clause(),
                            jpeg_bytes = query.jpeg().len(),
                            "grounding query sent"
                        );
                    }
                    Err(error) => {
                        if bump(&self.counters.query_send_failed) == 0 {
                            tracing::warn!(%error, "grounding query not sent");
                        } else {
                            tracing::debug!(%error, "grounding query not sent");
                        }
                        unsent.push((query.request_id(), error.to_string()));
                    }
                }
            }
            if unsent.is_empty() {
                return;
            }
            let now = monotonic_now();
            for (request_id, error) in unsent {
                let result = Err(ReplyFailure::NotSent(error));
                self.flight_loop
                    .handle(now, LoopInput::Reply { request_id, result });
            }
            out = self.flight_loop.take_output();
        }
    }

    fn publish_status(&self, status: &crate::flight_loop::ServiceStatus) {
        let json = match serde_json::to_vec(status) {
            Ok(json) => json,
            Err(error) => {
                tracing::warn!(%error, "status not serialisable");
                return;
            }
        };
        if let Err(error) = self.io.publish_status(json) {
            if bump(&self.counters.status_failed) == 0 {
                tracing::warn!(%error, "status not published");
            }
        }
    }

    fn publish_ros2(&self, topic: OutputTopic, bytes: Vec<u8>) {
        let Some(publishers) = self.io.ros2_outputs() else {
            return;
        };
        if let Err(error) = publishers.publish(topic, bytes) {
            if bump(&self.counters.ros2_output_failed) == 0 {
                tracing::warn!(%error, ?topic, "ROS 2 output not published (later ones are counted)");
            }
        }
    }

    /// Writes one record; the first failure closes the recorder (logged
    /// once), the flight goes on without it.
    fn record(&mut self, record: &crate::flight_loop::Record) {
        let Some(recorder) = self.recorder.as_mut() else {
            return;
        };
        if let Err(error) = record.write_to(recorder) {
            bump(&self.counters.recorder_failed);
            if matches!(error, RecorderError::NegativeStamp(_)) {
                tracing::debug!(%error, "record refused");
                return;
            }
            tracing::error!(%error, "flight recorder failed; flying on without it");
            self.recorder = None;
        }
    }

    /// The exit action, then everything closed.
    fn shutdown(mut self) -> ExitAction {
        tracing::info!(on_exit = ?self.on_exit, "shutting down");
        self.systemd.stopping();
        self.flight_loop.begin_exit(monotonic_now(), self.on_exit);
        while self.flight_loop.exit_action().is_none() {
            // Inputs still flow (PX4's acknowledgement among them); a
            // mission request is refused by the loop, a second Ctrl-C is
            // ignored: the exit is under way and bounded by its timeout.
            self.turn();
        }
        let action = self
            .flight_loop
            .exit_action()
            .cloned()
            .unwrap_or(ExitAction::NotNeeded);
        match &action {
            ExitAction::NotConfirmed(what, why) => {
                tracing::error!(on_exit = ?what, %why, "exit action not confirmed by PX4");
            }
            other => tracing::info!(action = ?other, "exit action"),
        }
        let out = self.flight_loop.close(monotonic_now());
        self.carry_out(out);
        if let Some(recorder) = self.recorder.take() {
            match recorder.finish() {
                Ok(_) => tracing::info!("flight recorder closed"),
                Err(error) => tracing::error!(%error, "flight recorder not finished cleanly"),
            }
        }
        self.reader_stop.store(true, Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            // The reader wakes within its read timeout; a panic in it has
            // already been reported by the runtime.
            let _ = reader.join();
        }
        self.io.close();
        action
    }
}

/// systemd's notification settings from the environment; unusable ones
/// are logged and turn the notifications off (the flight does not depend
/// on them).
fn notify_settings() -> Option<NotifySettings> {
    match NotifySettings::from_env(|name| std::env::var(name).ok(), std::process::id()) {
        Ok(settings) => {
            if let Some(s) = &settings {
                tracing::info!(watchdog = ?s.watchdog, "notifying systemd");
            }
            settings
        }
        Err(error) => {
            tracing::warn!(%error, "systemd notifications off");
            None
        }
    }
}

/// The channel wait until `deadline`, seen at `now`.
fn wait_until(deadline: Nanos, now: Nanos) -> Duration {
    let nanos = u64::try_from(deadline.saturating_sub(now)).unwrap_or(0);
    Duration::from_nanos(nanos).max(MIN_WAIT)
}

/// The MAVLink reader thread: every datagram (or reassembled serial
/// frames) into the inbox, stamped on arrival.
fn read_mavlink(
    mut reader: TransportReader,
    inbox: &Inbox,
    stop: &AtomicBool,
    counters: &LoopCounters,
) {
    let mut buffer = vec![0u8; RECV_BUFFER];
    while !stop.load(Ordering::Relaxed) {
        let input = match reader.receive(&mut buffer, crate::px4::transport::MAX_WAIT) {
            Ok(Received::Datagram(len)) => LoopInput::Datagram(buffer[..len].to_vec()),
            Ok(Received::Stream(decoded)) => LoopInput::Frames(decoded),
            Ok(Received::Nothing) => continue,
            Err(error) => {
                if bump(&counters.mavlink_recv_failed) == 0 {
                    tracing::warn!(%error, "MAVLink receive failed (later ones are counted)");
                }
                // Errors such as ICMP port-unreachable come one per packet;
                // a short pause keeps a persistent error from spinning.
                std::thread::sleep(MIN_WAIT);
                continue;
            }
        };
        inbox.send(Input::Loop(input, monotonic_now()));
    }
}

//! Real time: the lock-step [`World`] paced by the wall clock, its MAVLink
//! on UDP. The world still advances in fixed physics periods; the loop
//! sleeps until wall time catches up with virtual time (times `speed`), so
//! the vehicle behaves exactly as in lock-step, only slower. When the host
//! falls behind, steps run back to back and `late_steps` counts them.
//!
//! A [`SensorSink`] (the zenoh [`crate::publish::SensorPublisher`]) sees
//! every step's sensor output as it is produced.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::autopilot::udp::UdpLink;
use crate::camera::{write_depth_png, write_rgb_png};
use crate::world::{StepOutput, World};

/// Receives each step's output in real time, right after the step, with
/// the world in the state the sensors captured.
pub trait SensorSink {
    /// Called once per physics step.
    fn on_step(&mut self, world: &World, out: &StepOutput);
}

/// How a real-time run is paced and what it writes.
#[derive(Debug, Clone)]
pub struct RealtimeOptions {
    /// Virtual seconds per wall second (1 = real time).
    pub speed: f64,
    /// Stop after this much virtual time (s); `None` runs until killed.
    pub duration_s: Option<f64>,
    /// Write each camera frame as PNG here.
    pub frames_dir: Option<PathBuf>,
    /// Set to stop the run from another thread.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RealtimeReport {
    /// Steps run.
    pub steps: u64,
    /// Steps that started after their wall-clock time by more than one period.
    pub late_steps: u64,
    /// Camera frames rendered.
    pub frames: u64,
    /// LiDAR scans.
    pub scans: u64,
}

/// Runs `world` against `link` until the duration is over.
pub fn run(
    world: &mut World,
    link: &mut UdpLink,
    options: &RealtimeOptions,
) -> std::io::Result<RealtimeReport> {
    run_with_sink(world, link, options, None)
}

/// [`run`], handing every step's output to `sink` as well.
pub fn run_with_sink(
    world: &mut World,
    link: &mut UdpLink,
    options: &RealtimeOptions,
    mut sink: Option<&mut dyn SensorSink>,
) -> std::io::Result<RealtimeReport> {
    let speed = if options.speed.is_finite() && options.speed > 0.0 {
        options.speed
    } else {
        1.0
    };
    let start = Instant::now();
    let start_virtual = world.now();
    let mut report = RealtimeReport::default();
    let end = options
        .duration_s
        .map(|d| start_virtual + fly0_edge::time::secs(d));
    if let Some(dir) = &options.frames_dir {
        std::fs::create_dir_all(dir)?;
    }
    loop {
        if end.is_some_and(|e| world.now() >= e)
            || options
                .stop
                .as_ref()
                .is_some_and(|s| s.load(Ordering::Relaxed))
        {
            break;
        }
        for datagram in link.receive() {
            world.receive(&datagram);
        }
        let out = world.step();
        link.send(&out.mavlink);
        if let Some(sink) = sink.as_deref_mut() {
            sink.on_step(world, &out);
        }
        report.steps += 1;
        if out.lidar.is_some() {
            report.scans += 1;
        }
        if let Some(frame) = out.camera {
            report.frames += 1;
            if let Some(dir) = &options.frames_dir {
                let stem = format!("frame_{:06}", report.frames);
                let rgb = dir.join(format!("{stem}_rgb.png"));
                let depth = dir.join(format!("{stem}_depth.png"));
                if let Err(e) =
                    write_rgb_png(&rgb, frame.width, frame.height, &frame.rgb).and_then(|()| {
                        write_depth_png(&depth, frame.width, frame.height, &frame.depth_m)
                    })
                {
                    tracing::warn!("cannot write frame: {e}");
                }
            }
        }
        let virtual_elapsed = (world.now() - start_virtual) as f64 * 1e-9 / speed;
        let due = start + Duration::from_secs_f64(virtual_elapsed.max(0.0));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > Duration::from_nanos(world.dt().max(0) as u64) {
            report.late_steps += 1;
        }
    }
    Ok(report)
}

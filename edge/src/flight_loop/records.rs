//! What the flight loop hands to the flight recorder: one [`Record`] per
//! MCAP message, written by whoever owns the file (the service's shell, or
//! a lock-step runner that keeps a log). The loop decides *what* is
//! recorded and *when*; the recorder only encodes.

use std::io::{Seek, Write};

use fly0_proto::Grounding;
use nalgebra::Vector3;

use crate::geometry::Pose;
use crate::interface::UpdateReport;
use crate::mission::Transition;
use crate::recorder::{LogLevel, Recorder, RecorderError};
use crate::replay::{CoreInput, CoreStart};
use crate::time::Nanos;

/// Log name of the flight loop's own records.
pub const LOG_NAME: &str = "fly0_edge::flight_loop";

/// One message for the flight recorder.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A mission started: what the replay needs to rebuild the core.
    CoreStart {
        /// Edge clock (ns).
        stamp: Nanos,
        /// The mission and the core's configuration.
        start: Box<CoreStart>,
    },
    /// The JPEG a grounding query carried, stamped with its capture.
    GroundingImage {
        /// Capture stamp (ns).
        stamp: Nanos,
        /// The image as sent.
        jpeg: Vec<u8>,
    },
    /// The grounding(s) a reply returned, over the image of `stamp`.
    Grounding {
        /// Capture stamp (ns).
        stamp: Nanos,
        /// The (first) referent.
        grounding: Grounding,
        /// The second referent of `between`.
        second: Option<Grounding>,
    },
    /// What the interface core decided on a reply.
    Outcome {
        /// Capture stamp (ns).
        stamp: Nanos,
        /// The decision.
        report: Box<UpdateReport>,
    },
    /// Everything the core read for that decision (for the replay).
    CoreInput {
        /// Edge clock (ns).
        stamp: Nanos,
        /// The taped input.
        input: Box<CoreInput>,
    },
    /// A mission mode change.
    Transition(Transition),
    /// A new trajectory, sampled every 0.1 s (world ENU, m).
    Trajectory {
        /// Edge clock (ns).
        stamp: Nanos,
        /// Sampled positions.
        points: Vec<Vector3<f64>>,
    },
    /// The occupied voxels' centres (world ENU, m).
    Map {
        /// Edge clock (ns).
        stamp: Nanos,
        /// Voxel centres.
        points: Vec<Vector3<f64>>,
    },
    /// The body pose PX4 reports.
    Pose {
        /// Edge clock (ns).
        stamp: Nanos,
        /// `world_from_body`.
        world_from_body: Pose,
    },
    /// A log line.
    Log {
        /// Edge clock (ns).
        stamp: Nanos,
        /// Severity.
        level: LogLevel,
        /// Text.
        message: String,
    },
}

impl Record {
    /// Writes this record to `recorder`.
    pub fn write_to<W: Write + Seek>(
        &self,
        recorder: &mut Recorder<W>,
    ) -> Result<(), RecorderError> {
        match self {
            Record::CoreStart { stamp, start } => recorder.core_start(*stamp, start),
            Record::GroundingImage { stamp, jpeg } => recorder.grounding_image(*stamp, jpeg),
            Record::Grounding {
                stamp,
                grounding,
                second,
            } => recorder.grounding(*stamp, grounding, second.as_ref()),
            Record::Outcome { stamp, report } => recorder.outcome(*stamp, report),
            Record::CoreInput { stamp, input } => recorder.core_input(*stamp, input),
            Record::Transition(transition) => recorder.transition(transition),
            Record::Trajectory { stamp, points } => recorder.trajectory(*stamp, points),
            Record::Map { stamp, points } => recorder.map(*stamp, points.iter().copied()),
            Record::Pose {
                stamp,
                world_from_body,
            } => recorder.pose(*stamp, world_from_body),
            Record::Log {
                stamp,
                level,
                message,
            } => recorder.log(*stamp, *level, LOG_NAME, message),
        }
    }
}

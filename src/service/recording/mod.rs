//! Recording live sessions to MCAP and replaying them: the audit trail of what the service
//! was told and what it answered.
//!
//! A session opened with `settings.record: true` on a server with a recording directory
//! (`--record-dir`, `[core.recording]`) writes one MCAP file (rotated by size into parts)
//! with these channels:
//!
//! | topic | encoding | one message per |
//! |---|---|---|
//! | `/rowguard/session` | JSON ([`SessionHeader`]) | part, first: context, settings, resolved defaults |
//! | `/rowguard/frame` | protobuf `rowguard.v1.Frame` | frame decided, in the junction frame |
//! | `/rowguard/decision` | protobuf `rowguard.v1.Decision` | answer sent |
//! | `/rowguard/step` | JSON ([`StepRecord`]) | frame decided: what the session kept, the belief |
//! | `/rowguard/event` | JSON ([`Event`]) | frame skipped, superseded, retried or refused; records dropped |
//!
//! `writer.rs` is the recorder (one thread, fed through a bounded queue that never blocks a
//! decision), `reader.rs` reads a recording back (a file cut short by a crash up to its
//! last whole chunk) and `replay.rs` re-runs it through the same pipeline. docs/RECORDING.md
//! is the user's guide.

mod picture;
mod reader;
mod replay;
mod schema;
mod writer;

pub use picture::{PictureError, draw_frame, draw_frames};
pub use reader::{Recording, RecordingReadError};
pub use replay::{Disagreement, FrameComparison, ReplayError, ReplayReport, replay};
pub use writer::{Recorder, RecorderMetrics, SessionRecording};

use super::api::{BeliefSummary, IntersectionContext, SessionSettings};
use crate::pipeline::{PlannerKind, SessionDefaults};
use crate::pomdp::right_of_way::RowAction;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The format name and version every recording's header carries. Version 2 keeps the
/// step records as protobuf (`rowguard.v1.RecordedStep`); version 1 kept them as JSON.
pub const FORMAT: &str = "rowguard-recording/2";

/// The formats this build reads: its own and version 1.
pub const FORMATS_READ: [&str; 2] = [FORMAT, "rowguard-recording/1"];

/// Topic of the session header.
pub const SESSION_TOPIC: &str = "/rowguard/session";
/// Topic of the frames.
pub const FRAME_TOPIC: &str = "/rowguard/frame";
/// Topic of the decisions.
pub const DECISION_TOPIC: &str = "/rowguard/decision";
/// Topic of what the session kept of each frame.
pub const STEP_TOPIC: &str = "/rowguard/step";
/// Topic of the events around frames.
pub const EVENT_TOPIC: &str = "/rowguard/event";
/// Topic of the scene, `foxglove.SceneUpdate` (one per decision; docs/RECORDING.md).
pub const SCENE_TOPIC: &str = "/rowguard/scene";

/// Where and how live sessions are recorded (`[core.recording]`; docs/RECORDING.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// The directory recordings go to (none: recording is off, and a session asking for
    /// it is refused).
    pub dir: Option<PathBuf>,
    /// A file is closed and the next part begun at the first flush past this size, MiB.
    pub max_file_mib: u64,
    /// The directory's cap, MiB: past it the oldest finished files are removed (0: no cap).
    pub max_dir_mib: u64,
    /// Records waiting for the writer, over all sessions; a record that finds the queue
    /// full is dropped, counted, and the session's recording marked incomplete.
    pub queue: usize,
    /// Seconds between flushes: a crash loses at most this much of a recording.
    pub flush_interval_s: f64,
    /// How chunks are compressed.
    pub compression: ChunkCompression,
}

/// How a recording's chunks are compressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChunkCompression {
    /// LZ4: a few times faster than zstd at a somewhat larger file (the default: the writer
    /// shares the cores with the planners).
    #[default]
    Lz4,
    /// Zstandard: smaller files for more CPU.
    Zstd,
    /// None.
    None,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            dir: None,
            max_file_mib: 64,
            max_dir_mib: 1024,
            queue: 4096,
            flush_interval_s: 1.0,
            compression: ChunkCompression::default(),
        }
    }
}

impl RecordingConfig {
    /// Checks the numbers a config file or flag could make unusable; the error names the
    /// field.
    pub fn check(&self) -> Result<(), String> {
        if self.max_file_mib == 0 || self.max_file_mib > 1 << 20 {
            return Err(format!(
                "core.recording.max_file_mib: {} is not in [1, 1048576]",
                self.max_file_mib
            ));
        }
        if self.queue == 0 || self.queue > 1_000_000 {
            return Err(format!(
                "core.recording.queue: {} is not in [1, 1000000]",
                self.queue
            ));
        }
        let f = self.flush_interval_s;
        if !(f.is_finite() && (0.01..=60.0).contains(&f)) {
            return Err(format!(
                "core.recording.flush_interval_s: {f} is not in [0.01, 60]"
            ));
        }
        Ok(())
    }
}

/// The first message of every part of a recording: everything replay needs to rebuild the
/// session as it was opened.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionHeader {
    /// [`FORMAT`].
    pub format: String,
    /// The part of the recording this file is, from 0.
    pub part: u32,
    /// The session's id.
    pub session_id: String,
    /// The client that opened it.
    pub client: String,
    /// The planner.
    pub planner: PlannerKind,
    /// The session's settings as asked for, completed.
    pub settings: SessionSettings,
    /// The intersection.
    pub context: IntersectionContext,
    /// What the session's pipeline was built from: the server's defaults with the
    /// session's settings applied.
    pub defaults: SessionDefaults,
    /// The version of rowguard that recorded it.
    pub rowguard_version: String,
    /// When the session opened, milliseconds since the Unix epoch.
    pub opened_unix_ms: u64,
}

/// What the session kept of one decided frame: replay commits what the live session
/// committed, and the belief after it is there to look at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// The frame's index in the session.
    pub frame_index: u64,
    /// The frame's timestamp, seconds.
    pub timestamp_s: f64,
    /// Whether the session kept the conservative fallback instead of the planner's
    /// answer (the deadline passed, or the caller went away before the answer).
    pub committed_fallback: bool,
    /// The fallback the frame had.
    pub fallback: RowAction,
    /// Whether the deadline cut the search short (a cut search cannot be replayed bit for
    /// bit: where it stopped is not recorded).
    pub search_cut: bool,
    /// The belief after the frame.
    pub belief: Option<BeliefSummary>,
}

/// Something that happened to a frame besides a decision, or to the recording itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Event {
    /// Frames a stream dropped unread because a newer one was waiting (backlog `latest`).
    Skipped {
        /// How many.
        count: u64,
    },
    /// A frame that waited for its turn and found a newer one behind it (backlog `latest`).
    Superseded {
        /// Its timestamp.
        timestamp_s: f64,
    },
    /// A retry of the last frame, answered as it was (the answer is on the decision topic).
    Retried {
        /// Its timestamp.
        timestamp_s: f64,
    },
    /// A frame refused before it reached the pipeline; it changed nothing.
    Refused {
        /// Its timestamp.
        timestamp_s: f64,
        /// The error code.
        code: String,
        /// The error.
        message: String,
    },
    /// Records the writer never got (the queue was full): the recording is incomplete
    /// from here on.
    Dropped {
        /// Records dropped so far.
        count: u64,
    },
}

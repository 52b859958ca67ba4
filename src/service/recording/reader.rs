//! Reading a recording back: every part of a session, in order, each up to its last whole
//! chunk when a crash cut it short.

use super::writer::part_path;
use super::{
    DECISION_TOPIC, EVENT_TOPIC, Event, FORMATS_READ, FRAME_TOPIC, SCENE_TOPIC, SESSION_TOPIC,
    STEP_TOPIC, SessionHeader, StepRecord,
};
use crate::sensors::Frame;
use crate::service::grpc::{frame_from, step_from};
use crate::service::proto as pb;
use foxglove::messages::SceneUpdate;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingReadError {
    /// The file could not be opened or read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The file is not a rowguard recording, or its first part is damaged.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A recorded session, as read from its files.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The session as it was opened (from part 0).
    pub header: Option<SessionHeader>,
    /// The frames decided, by index.
    pub frames: BTreeMap<u64, Frame>,
    /// The answers sent, in the order written (a retry's answer repeats its frame's).
    pub decisions: Vec<pb::Decision>,
    /// What the session kept of each frame, by index.
    pub steps: BTreeMap<u64, StepRecord>,
    /// Events, in the order written.
    pub events: Vec<Event>,
    /// The scene of each answer, `(frame index, update)`, in the order written.
    pub scenes: Vec<(u64, SceneUpdate)>,
    /// The files read, part 0 first.
    pub parts: Vec<PathBuf>,
    /// Parts that ended without their summary (a crash, or the server killed): read up to
    /// their last whole chunk.
    pub truncated: Vec<PathBuf>,
    /// Records the writer never got (the queue was full).
    pub dropped: u64,
}

impl Recording {
    /// The session's header.
    pub fn header(&self) -> &SessionHeader {
        self.header
            .as_ref()
            .expect("a read recording has a header (read refuses one without)")
    }

    /// Reads the recording whose part 0 is `path` (`<id>-<ms>.mcap`), with every later part
    /// beside it (`<id>-<ms>.1.mcap`, ...).
    pub fn read(path: &Path) -> Result<Recording, RecordingReadError> {
        let mut recording = Recording::default();
        let base = path.with_extension("");
        let mut part = 0;
        let mut next = path.to_path_buf();
        loop {
            recording.read_part(&next, part)?;
            part += 1;
            next = part_path(&base, part);
            if !next.exists() {
                break;
            }
        }
        if recording.header.is_none() {
            return Err(RecordingReadError::Format {
                path: path.to_path_buf(),
                reason: format!("no {SESSION_TOPIC} message: not a rowguard recording"),
            });
        }
        Ok(recording)
    }

    fn read_part(&mut self, path: &Path, part: u32) -> Result<(), RecordingReadError> {
        let format = |reason: String| RecordingReadError::Format {
            path: path.to_path_buf(),
            reason,
        };
        let buf = std::fs::read(path).map_err(|source| RecordingReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let options = mcap::read::Options::IgnoreEndMagic.into();
        let stream = mcap::MessageStream::new_with_options(&buf, options)
            .map_err(|e| format(format!("not an MCAP file: {e}")))?;
        let mut whole = true;
        for message in stream {
            let message = match message {
                Ok(m) => m,
                Err(_) => {
                    // A crash leaves a chunk half written: what came before it stands.
                    whole = false;
                    break;
                }
            };
            let data: &[u8] = &message.data;
            let bad = |what: &str, e: &dyn std::fmt::Display| {
                format(format!("{what} message {}: {e}", message.sequence))
            };
            match message.channel.topic.as_str() {
                SESSION_TOPIC => {
                    let header: SessionHeader =
                        serde_json::from_slice(data).map_err(|e| bad(SESSION_TOPIC, &e))?;
                    if !FORMATS_READ.contains(&header.format.as_str()) {
                        return Err(format(format!(
                            "format {:?}, this build reads {}",
                            header.format,
                            FORMATS_READ.join(" and ")
                        )));
                    }
                    if header.part != part {
                        return Err(format(format!(
                            "part {} where part {part} was expected",
                            header.part
                        )));
                    }
                    if self.header.is_none() {
                        self.header = Some(header);
                    }
                }
                FRAME_TOPIC => {
                    let frame = <pb::Frame as prost::Message>::decode(data)
                        .map_err(|e| bad(FRAME_TOPIC, &e))?;
                    let frame = frame_from(frame).map_err(|e| bad(FRAME_TOPIC, &e.message()))?;
                    self.frames.insert(u64::from(message.sequence), frame);
                }
                DECISION_TOPIC => {
                    let d = <pb::Decision as prost::Message>::decode(data)
                        .map_err(|e| bad(DECISION_TOPIC, &e))?;
                    self.decisions.push(d);
                }
                STEP_TOPIC => {
                    // JSON in the recordings made before the step had a protobuf schema.
                    let step: StepRecord = if message.channel.message_encoding == "json" {
                        serde_json::from_slice(data).map_err(|e| bad(STEP_TOPIC, &e))?
                    } else {
                        let step = <pb::RecordedStep as prost::Message>::decode(data)
                            .map_err(|e| bad(STEP_TOPIC, &e))?;
                        step_from(&step).map_err(|e| bad(STEP_TOPIC, &e.message()))?
                    };
                    self.steps.insert(step.frame_index, step);
                }
                SCENE_TOPIC => {
                    let update = <SceneUpdate as prost::Message>::decode(data)
                        .map_err(|e| bad(SCENE_TOPIC, &e))?;
                    self.scenes.push((u64::from(message.sequence), update));
                }
                EVENT_TOPIC => {
                    let event: Event =
                        serde_json::from_slice(data).map_err(|e| bad(EVENT_TOPIC, &e))?;
                    if let Event::Dropped { count } = event {
                        self.dropped = self.dropped.max(count);
                    }
                    self.events.push(event);
                }
                _ => {}
            }
        }
        if !whole || !matches!(mcap::Summary::read(&buf), Ok(Some(_))) {
            self.truncated.push(path.to_path_buf());
        }
        self.parts.push(path.to_path_buf());
        Ok(())
    }
}

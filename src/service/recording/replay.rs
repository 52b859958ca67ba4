//! Replaying a recording in-process through the pipeline the service runs.
//!
//! With the recorded planner and seed, every decision is compared with the recorded one as
//! protobuf bytes, timings aside (they are measurements of the machine, not of the
//! decision): the audit either reproduces all of them or names the first frame that
//! differs. With another planner the report lists the frames where the two disagree. In
//! both cases the driver is taken to have done what the live session told them, so the
//! belief conditions on the recorded answers.

use super::Recording;
use crate::pipeline::{PlannerKind, QmdpCache};
use crate::pomdp::right_of_way::RowAction;
use crate::service::api::DecisionOut;
use crate::service::core::{decide_frame, junction_of, session_pipeline};
use crate::service::grpc::{action_from, decision_to};
use crate::service::proto as pb;
use serde::Serialize;
use std::collections::BTreeMap;

/// One frame whose replayed decision differs from the recorded one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Disagreement {
    /// The frame's index.
    pub frame_index: u64,
    /// Its timestamp, seconds.
    pub timestamp_s: f64,
    /// What the live session answered (none if no answer was sent).
    pub recorded_action: Option<RowAction>,
    /// Its confidence.
    pub recorded_confidence: Option<f64>,
    /// Its reason.
    pub recorded_reason: Option<String>,
    /// What the replay decided.
    pub replayed_action: RowAction,
    /// Its confidence.
    pub replayed_confidence: f64,
    /// Its reason.
    pub replayed_reason: String,
    /// Why the two can differ without a fault, where the recording says (the live search
    /// was cut by its deadline).
    pub cause: Option<String>,
}

/// How one frame compared.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameComparison {
    /// The frame's index.
    pub frame_index: u64,
    /// Whether the replayed decision is the recorded one bit for bit (timings aside).
    pub identical: bool,
    /// Whether the two recommend the same action.
    pub same_action: bool,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayReport {
    /// The session.
    pub session_id: String,
    /// The planner that was recorded.
    pub recorded_planner: PlannerKind,
    /// The planner replayed.
    pub planner: PlannerKind,
    /// Frames replayed.
    pub frames: usize,
    /// Frames with a recorded answer to compare with.
    pub compared: usize,
    /// Frames whose replayed decision is the recorded one bit for bit.
    pub identical: usize,
    /// Frames where the two recommend the same action.
    pub same_action: usize,
    /// The first frame that differs, if any.
    pub first_difference: Option<Disagreement>,
    /// Every frame whose action differs.
    pub disagreements: Vec<Disagreement>,
    /// Each frame's comparison, in order.
    pub comparisons: Vec<FrameComparison>,
    /// Parts of the recording cut short (read up to their last whole chunk).
    pub truncated_parts: usize,
    /// Records the live writer never got.
    pub dropped: u64,
}

impl ReplayReport {
    /// Whether the audit passed: the recorded planner, every frame reproduced, nothing
    /// missing from the recording.
    pub fn reproduced(&self) -> bool {
        self.planner == self.recorded_planner
            && self.first_difference.is_none()
            && self.compared == self.frames
            && self.dropped == 0
    }
}

/// Why a recording could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The session as recorded cannot be rebuilt.
    #[error("rebuilding the session: {0}")]
    Session(String),
    /// A recorded frame did not go through the pipeline.
    #[error("frame {index}: {reason}")]
    Frame {
        /// The frame's index.
        index: u64,
        /// What went wrong.
        reason: String,
    },
}

/// A decision as protobuf bytes with its timings left out (they are measurements).
fn decision_bytes(mut d: pb::Decision) -> Vec<u8> {
    d.timings = None;
    prost::Message::encode_to_vec(&d)
}

/// Re-runs `recording` through the pipeline, under `planner` (default: the recorded one).
pub fn replay(
    recording: &Recording,
    planner: Option<PlannerKind>,
) -> Result<ReplayReport, ReplayError> {
    let header = recording.header();
    let kind = planner.unwrap_or(header.planner);
    let layout = junction_of(&header.context).map_err(ReplayError::Session)?;
    let mut pipeline = session_pipeline(
        kind,
        &header.context,
        &layout,
        &header.defaults,
        header.settings.seed,
        &QmdpCache::default(),
        None,
    )
    .map_err(|e| ReplayError::Session(e.to_string()))?;
    // A retry's answer repeats its frame's: the first answer of each frame is the one.
    let mut recorded: BTreeMap<u64, &pb::Decision> = BTreeMap::new();
    for d in &recording.decisions {
        recorded.entry(d.frame_index).or_insert(d);
    }
    let mut report = ReplayReport {
        session_id: header.session_id.clone(),
        recorded_planner: header.planner,
        planner: kind,
        frames: recording.frames.len(),
        compared: 0,
        identical: 0,
        same_action: 0,
        first_difference: None,
        disagreements: Vec::new(),
        comparisons: Vec::new(),
        truncated_parts: recording.truncated.len(),
        dropped: recording.dropped,
    };
    for (&index, frame) in &recording.frames {
        let mut d: DecisionOut =
            decide_frame(&mut pipeline, frame, index, 0.0).map_err(|e| ReplayError::Frame {
                index,
                reason: e.to_string(),
            })?;
        let step = recording.steps.get(&index);
        let live = recorded.get(&index).copied();
        // What the driver was told is what the next update conditions on.
        let told = match (live, step) {
            (Some(r), _) => action_from(r.action),
            (None, Some(s)) if s.committed_fallback => Some(s.fallback),
            _ => None,
        };
        if let Some(action) = told {
            pipeline.commit(action);
        }
        let Some(r) = live else { continue };
        report.compared += 1;
        d.frames_skipped = r.frames_skipped;
        let replayed = decision_to(&d);
        let identical = decision_bytes(r.clone()) == decision_bytes(replayed.clone());
        let same_action = action_from(r.action) == Some(d.action);
        report.identical += usize::from(identical);
        report.same_action += usize::from(same_action);
        report.comparisons.push(FrameComparison {
            frame_index: index,
            identical,
            same_action,
        });
        if identical && same_action {
            continue;
        }
        let disagreement = Disagreement {
            frame_index: index,
            timestamp_s: frame.timestamp_s,
            recorded_action: action_from(r.action),
            recorded_confidence: Some(r.confidence),
            recorded_reason: Some(r.reason.clone()),
            replayed_action: d.action,
            replayed_confidence: d.confidence,
            replayed_reason: d.reason.clone(),
            cause: step.filter(|s| s.search_cut).map(|_| {
                "the live search was cut by its deadline (where it stopped is not recorded)"
                    .to_string()
            }),
        };
        if report.first_difference.is_none() {
            report.first_difference = Some(disagreement.clone());
        }
        if !same_action {
            report.disagreements.push(disagreement);
        }
    }
    Ok(report)
}

//! Sensor fusion (the paper's RQ1): a frame's camera boxes and lidar batches to tracked
//! objects, the object list the perception stage reads.
//!
//! * [`FrustumFuser`] (`frustum.rs`): ground removal, frustum selection, range clustering,
//!   position with a covariance, the monocular fallback and lidar-only clusters;
//! * [`ConstantVelocityKalman`] (`kalman.rs`): the Kalman filter of one track;
//! * [`MultiObjectTracker`] (`tracker.rs`): gating, Hungarian assignment, confirmation,
//!   deletion and coasting;
//! * [`OcclusionReasoner`] (`visibility.rs`): which approaches and crosswalks the scan could
//!   not see.
//!
//! [`SensorFusion`] runs them per frame for one session. It reads only validated frames
//! and never changes its state on a frame it rejects.

mod frustum;
mod kalman;
mod tracker;
mod visibility;

pub use crate::intersection::Layout;
use crate::sensors::{
    Frame, FrameError, FrameLimits, ObjectClass, ObjectList, RoadSurface, TrackedObject, TurnSignal,
};
use crate::sensors::{LidarPoint, PinholeCamera, VehiclePose, decode_into};
pub use frustum::{CameraView, FrustumConfig, FrustumFuser};
pub use kalman::{ConstantVelocityKalman, Innovation};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
pub use tracker::{MultiObjectTracker, Track, TrackerConfig, TrackerStep};
pub use visibility::{OcclusionReasoner, VisibilityMap};

/// Where a detection's position came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectionSource {
    /// A camera box with lidar support.
    Fused,
    /// A camera box alone (monocular ground-plane estimate).
    Camera,
    /// A lidar cluster no box claimed.
    Lidar,
}

/// One object found in one frame, in the intersection frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Its class, if a camera or its footprint says.
    pub class: Option<ObjectClass>,
    /// Position, metres.
    pub position: Vector2<f64>,
    /// Position covariance, m².
    pub covariance: Matrix2<f64>,
    /// How it was found.
    pub source: DetectionSource,
    /// The turn signal its box carried.
    pub turn_signal: TurnSignal,
    /// Lidar points behind it.
    pub points: usize,
}

/// Settings of [`SensorFusion`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SensorFusionConfig {
    /// Frustum fusion.
    pub frustum: FrustumConfig,
    /// Tracking.
    pub tracker: TrackerConfig,
}

/// Fused track ids start here, so they never meet an upstream stack's.
pub const FUSED_ID_BASE: u64 = 1 << 48;

/// What one frame's fusion produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FusedFrame {
    /// The detections.
    pub detections: Vec<Detection>,
    /// Approaches the scan could not see.
    pub occluded_approaches: Vec<crate::intersection::Approach>,
    /// Crosswalks it could not see.
    pub occluded_crosswalks: Vec<crate::intersection::Approach>,
    /// Lidar points used.
    pub points: usize,
    /// Lidar points dropped as non-finite or out of range.
    pub dropped_points: usize,
}

/// A frame as fusion sees it ([`SensorFusion::scan`]).
pub struct Scan<'f> {
    /// The ego's pose.
    pub pose: VehiclePose,
    /// The decoded lidar points of every batch.
    pub points: Vec<LidarPoint>,
    /// Points dropped as non-finite or out of range.
    pub dropped_points: usize,
    /// Each camera's model and boxes.
    pub views: Vec<CameraView<'f>>,
    /// Whether the frame carried any lidar batch.
    pub has_lidar: bool,
}

/// One session's fusion: detections per frame, tracks across frames.
#[derive(Clone, Debug)]
pub struct SensorFusion {
    fuser: FrustumFuser,
    tracker: MultiObjectTracker,
    occlusion: OcclusionReasoner,
    /// Lidar points of the last frame dropped as non-finite or out of range.
    dropped_points: usize,
}

impl SensorFusion {
    /// The fusion of a session at an intersection of `layout`.
    pub fn new(layout: &Layout, config: SensorFusionConfig) -> Self {
        SensorFusion {
            fuser: FrustumFuser::new(config.frustum),
            tracker: MultiObjectTracker::new(config.tracker),
            occlusion: OcclusionReasoner::new(layout),
            dropped_points: 0,
        }
    }

    /// The tracker.
    pub fn tracker(&self) -> &MultiObjectTracker {
        &self.tracker
    }

    /// The frustum fuser.
    pub fn fuser(&self) -> &FrustumFuser {
        &self.fuser
    }

    /// Decodes every lidar batch of a validated frame.
    pub fn decode(&self, frame: &Frame, out: &mut Vec<LidarPoint>) -> usize {
        out.clear();
        let max_range = self.fuser.config().max_range as f32;
        frame
            .lidar
            .iter()
            .map(|b| {
                let s = decode_into(b, max_range, out);
                s.not_finite + s.out_of_range
            })
            .sum()
    }

    /// A validated frame as fusion sees it: the ego's pose, the decoded lidar points and
    /// each camera with its boxes. Decoded per frame, not kept: an idle session holds no
    /// scan.
    pub fn scan<'f>(&self, frame: &'f Frame) -> Scan<'f> {
        let mut points = Vec::new();
        let dropped_points = self.decode(frame, &mut points);
        Scan {
            pose: VehiclePose::of(&frame.ego),
            points,
            dropped_points,
            views: frame
                .cameras
                .iter()
                .map(|c| CameraView {
                    camera: PinholeCamera::from_frame(c),
                    boxes: &c.boxes,
                })
                .collect(),
            has_lidar: !frame.lidar.is_empty(),
        }
    }

    /// Detections of a validated frame, without touching the tracks.
    pub fn detect(&self, frame: &Frame) -> FusedFrame {
        self.detect_scan(&self.scan(frame))
    }

    /// Detections of a scan, and the approaches and crosswalks it could not see.
    pub fn detect_scan(&self, scan: &Scan<'_>) -> FusedFrame {
        let detections = self.fuser.fuse(&scan.pose, &scan.points, &scan.views);
        let (occluded_approaches, occluded_crosswalks) = if scan.has_lidar {
            let ground = self.fuser.config().ground_height;
            let view = VisibilityMap::new(scan.pose, &scan.points, ground);
            self.occlusion.occluded(&view)
        } else {
            (Vec::new(), Vec::new())
        };
        FusedFrame {
            detections,
            occluded_approaches,
            occluded_crosswalks,
            points: scan.points.len(),
            dropped_points: scan.dropped_points,
        }
    }

    /// Validates `frame`, fuses it and steps the tracks; on a rejected frame nothing
    /// changes.
    pub fn process(
        &mut self,
        frame: &Frame,
        limits: &FrameLimits,
    ) -> Result<Option<ObjectList>, FrameError> {
        frame.validate(limits)?;
        Ok(self.observe(frame))
    }

    /// The object list of a validated frame: fused tracks merged with any upstream list;
    /// `None` when the frame carries no data at all (a dropout), and the tracks coast.
    pub fn observe(&mut self, frame: &Frame) -> Option<ObjectList> {
        let t = frame.timestamp_s;
        if !frame.has_raw_sensors() {
            self.dropped_points = 0;
            self.tracker.coast(t);
            return frame.objects.clone().map(|mut list| {
                if frame.road_surface != RoadSurface::Unknown {
                    list.road_surface = frame.road_surface;
                }
                list
            });
        }
        let fused = self.detect(frame);
        self.track(frame, fused)
    }

    /// Lidar points of the last frame observed that were dropped as non-finite (NaN, ±∞)
    /// or out of range.
    pub fn last_dropped_points(&self) -> usize {
        self.dropped_points
    }

    /// [`SensorFusion::observe`] of a frame with raw sensors whose detections are already
    /// known (`fused` is [`SensorFusion::detect`] of `frame`).
    pub fn track(&mut self, frame: &Frame, fused: FusedFrame) -> Option<ObjectList> {
        let t = frame.timestamp_s;
        self.dropped_points = fused.dropped_points;
        self.tracker.step(t, &fused.detections);
        let mut list = ObjectList {
            objects: self.tracked_objects(),
            occluded_approaches: fused.occluded_approaches,
            occluded_crosswalks: fused.occluded_crosswalks,
            road_surface: frame.road_surface,
        };
        if let Some(up) = &frame.objects {
            // An upstream list joins after fusion: its objects are added, a view is
            // occluded only if neither source saw it, and its surface fills an unknown one.
            list.objects.extend(up.objects.iter().cloned());
            list.occluded_approaches
                .retain(|a| up.occluded_approaches.contains(a));
            list.occluded_crosswalks
                .retain(|a| up.occluded_crosswalks.contains(a));
            if list.road_surface == RoadSurface::Unknown {
                list.road_surface = up.road_surface;
            }
        }
        Some(list)
    }

    /// The confirmed tracks seen this frame, as tracked objects. Coasting tracks are kept
    /// for their identity but not reported: what was not seen is not invented.
    pub fn tracked_objects(&self) -> Vec<TrackedObject> {
        self.tracker
            .confirmed()
            .filter(|t| !t.coasting())
            .map(|t| {
                let (p, v, c) = (
                    t.filter.position(),
                    t.filter.velocity(),
                    t.filter.position_covariance(),
                );
                TrackedObject {
                    id: FUSED_ID_BASE + t.id,
                    class: t.class.unwrap_or(ObjectClass::Car),
                    x: p.x,
                    y: p.y,
                    vx: v.x,
                    vy: v.y,
                    heading: v.y.atan2(v.x),
                    covariance: vec![c[(0, 0)], c[(0, 1)], c[(1, 0)], c[(1, 1)]],
                    turn_signal: t.turn_signal.0,
                    length: None,
                    width: None,
                    existence_probability: None,
                }
            })
            .collect()
    }
}

//! Frustum fusion: camera boxes and lidar points to positioned detections.
//!
//! For each camera box, the lidar points that project inside it are selected (ground
//! returns dropped first: the ground is flat at z = 0 in the vehicle frame, and returns
//! below [`FrustumConfig::ground_height`] are ground), clustered along range, and the
//! dominant near cluster gives the object's position: its centroid pushed back along the
//! line of sight by the class's half-depth (the lidar sees the near face), with a
//! covariance from the cluster's spread and that offset's uncertainty. It is then fused
//! with the box's monocular ground-plane estimate (a product of Gaussians). A box with no
//! lidar support keeps the monocular estimate, whose covariance is wide along the ray. Lidar
//! points no box claims are clustered on a ground grid and become detections classified
//! by their footprint alone.
//!
//! The same pieces give the single-sensor estimates the fusion report compares against:
//! [`FrustumFuser::camera_only`] and [`FrustumFuser::lidar_only`].

use super::{Detection, DetectionSource};
use crate::sensors::{CameraBox, LidarPoint, ObjectClass, PinholeCamera, VehiclePose};
use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Settings of [`FrustumFuser`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrustumConfig {
    /// Returns lower than this above the ground are ground, metres.
    pub ground_height: f64,
    /// Boxes scoring less are ignored.
    pub min_score: f32,
    /// A gap along range wider than this splits a frustum's points, metres.
    pub range_gap: f64,
    /// Fewest points that make a lidar estimate.
    pub min_points: usize,
    /// Cell of the ground grid that clusters unclaimed points, metres.
    pub grid_cell: f64,
    /// Pixel noise of box edges assumed by the monocular estimate, pixels.
    pub box_sigma_px: f64,
    /// Unclaimed clusters with a footprint diagonal below this are pedestrians, metres.
    pub pedestrian_footprint: f64,
    /// Lidar returns farther than this are dropped, metres.
    pub max_range: f64,
}

impl Default for FrustumConfig {
    fn default() -> Self {
        FrustumConfig {
            ground_height: 0.25,
            min_score: 0.5,
            range_gap: 1.0,
            min_points: 3,
            grid_cell: 0.7,
            box_sigma_px: 4.0,
            pedestrian_footprint: 1.3,
            max_range: 120.0,
        }
    }
}

/// What a class says about where a monocular estimate's ground point (under the nearest
/// visible edge) lies from the object's centre along the line of sight, and the spread of
/// that offset over the orientations it may have.
fn depth_prior(class: Option<ObjectClass>) -> (f64, f64) {
    match class {
        Some(ObjectClass::Car | ObjectClass::Unknown) | None => (1.4, 0.7),
        Some(ObjectClass::Truck | ObjectClass::Bus) => (2.5, 1.2),
        Some(ObjectClass::Motorcycle | ObjectClass::Bicycle) => (0.5, 0.3),
        Some(ObjectClass::Pedestrian) => (0.25, 0.1),
    }
}

/// Length and width of an object of the class, metres (the renderer's road users; an
/// unclassified cluster is sized as a car).
fn size_prior(class: Option<ObjectClass>) -> (f64, f64) {
    class.unwrap_or(ObjectClass::Car).default_size()
}

/// A camera with its boxes.
#[derive(Clone, Debug)]
pub struct CameraView<'a> {
    /// The calibration.
    pub camera: PinholeCamera,
    /// The detections.
    pub boxes: &'a [CameraBox],
}

/// An estimate in the vehicle frame.
#[derive(Clone, Copy, Debug)]
struct Estimate {
    position: Vector2<f64>,
    covariance: Matrix2<f64>,
}

impl Estimate {
    /// The product of two Gaussians.
    fn fuse(&self, other: &Estimate) -> Option<Estimate> {
        let a = self.covariance.try_inverse()?;
        let b = other.covariance.try_inverse()?;
        let covariance = (a + b).try_inverse()?;
        Some(Estimate {
            position: covariance * (a * self.position + b * other.position),
            covariance,
        })
    }

    fn along_across(direction: Vector2<f64>, along: f64, across: f64) -> Matrix2<f64> {
        let u = direction.normalize();
        let n = Vector2::new(-u.y, u.x);
        u * u.transpose() * along.powi(2) + n * n.transpose() * across.powi(2)
    }
}

/// A box claiming lidar points: its camera, the box, and its near cluster's points.
type Claim<'a, 'c> = (&'a CameraView<'c>, &'a CameraBox, Vec<usize>);

/// What the boxes of one frame claimed: per lidar segment the boxes that see it, boxes
/// whose points lie on no segment, and monocular detections of boxes without lidar.
struct Claims<'a, 'c> {
    by_segment: Vec<Vec<Claim<'a, 'c>>>,
    unsegmented: Vec<Claim<'a, 'c>>,
    monocular: Vec<Detection>,
}

/// Turns camera boxes and lidar points into detections.
#[derive(Clone, Debug)]
pub struct FrustumFuser {
    config: FrustumConfig,
}

impl FrustumFuser {
    /// A fuser with `config`.
    pub fn new(config: FrustumConfig) -> Self {
        FrustumFuser { config }
    }

    /// Its settings.
    pub fn config(&self) -> &FrustumConfig {
        &self.config
    }

    /// Indices of the points that are not ground.
    pub fn obstacles(&self, points: &[LidarPoint]) -> Vec<usize> {
        let g = self.config.ground_height as f32;
        (0..points.len()).filter(|i| points[*i].z >= g).collect()
    }

    /// The monocular estimate of a box: where the ray through the middle of its bottom
    /// edge meets the ground, pushed back by the class's half-depth.
    fn monocular(&self, camera: &PinholeCamera, b: &CameraBox) -> Option<Estimate> {
        let u = (b.x_min as f64 + b.x_max as f64) / 2.0;
        let v = b.y_max as f64;
        let ray = camera.ray(u, v);
        if ray.z > -1e-3 {
            return None;
        }
        let t = -camera.translation.z / ray.z;
        let ground = camera.translation + ray * t;
        let horizontal = Vector2::new(ray.x, ray.y);
        if horizontal.norm() < 1e-6 {
            return None;
        }
        let dir = horizontal.normalize();
        let (offset, offset_sigma) = depth_prior(Some(b.class));
        let position = Vector2::new(ground.x, ground.y) + dir * offset;
        let range = (position - Vector2::new(camera.translation.x, camera.translation.y)).norm();
        let h = camera.translation.z.max(0.1);
        let f = camera.fy.max(1.0);
        let sigma_px = self.config.box_sigma_px;
        // Range error from the bottom edge's pixel error, plus a 5 % flat-ground error.
        let along = ((range * range / (f * h) * sigma_px).powi(2)
            + (0.05 * range).powi(2)
            + offset_sigma.powi(2))
        .sqrt();
        let across = ((range * sigma_px / camera.fx.max(1.0)).powi(2)
            + (0.25 * (b.x_max - b.x_min) as f64 / camera.fx.max(1.0) * range).powi(2))
        .sqrt()
        .max(0.05);
        Some(Estimate {
            position,
            covariance: Estimate::along_across(dir, along, across),
        })
    }

    /// The lidar estimate of a cluster of points of class `class`: a box of the class's
    /// size fitted to the visible surface. The orientation is the one whose bounding
    /// rectangle of the points is smallest (L-shape fitting); along each axis the box is
    /// centred on the points where they span the class's dimension, and otherwise placed
    /// against the edge nearest the sensor (the rest of the object lies behind it). A
    /// visible face no longer than a car is wide is taken for its front or back.
    fn fit_box(
        &self,
        points: &[LidarPoint],
        idx: &[usize],
        class: Option<ObjectClass>,
    ) -> Estimate {
        let xy: Vec<Vector2<f64>> = idx
            .iter()
            .map(|i| Vector2::new(points[*i].x as f64, points[*i].y as f64))
            .collect();
        let extents = |theta: f64| {
            let (c, s) = (theta.cos(), theta.sin());
            let mut e = [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &xy {
                let (a, b) = (c * p.x + s * p.y, -s * p.x + c * p.y);
                e = [e[0].min(a), e[1].max(a), e[2].min(b), e[3].max(b)];
            }
            e
        };
        let area = |e: &[f64; 4]| (e[1] - e[0]).max(0.05) * (e[3] - e[2]).max(0.05);
        let (theta, e) = (0..18)
            .map(|k| {
                let theta = (k as f64 * 5.0).to_radians();
                (theta, extents(theta))
            })
            .min_by(|a, b| area(&a.1).total_cmp(&area(&b.1)))
            .unwrap_or((0.0, extents(0.0)));
        let (span_a, span_b) = (e[1] - e[0], e[3] - e[2]);
        let (length, width) = size_prior(class);
        // Per axis: the centre coordinate and how far it may be off (the spread of the
        // size prior when placed against an edge, of the unseen part when the points
        // straddle the line of sight without spanning the object). Calibrated on the
        // fusion report's NEES (docs/FUSION.md).
        let place = |lo: f64, hi: f64, dim: f64| {
            let seen = hi - lo;
            let scale = dim / 4.5;
            if seen >= dim - 0.3 {
                ((lo + hi) / 2.0, 0.1 + 0.25 * scale)
            } else if lo < 0.0 && hi > 0.0 {
                ((lo + hi) / 2.0, 0.3 * (dim - seen) + 0.1 + 0.25 * scale)
            } else if lo >= 0.0 {
                (lo + dim / 2.0, 0.12 * dim + 0.3)
            } else {
                (hi - dim / 2.0, 0.12 * dim + 0.3)
            }
        };
        let (c, s) = (theta.cos(), theta.sin());
        let (axis_a, axis_b) = (Vector2::new(c, s), Vector2::new(-s, c));
        // Edge noise: range noise and the spacing of lidar columns at this range.
        let range = xy.iter().fold(Vector2::zeros(), |m, p| m + p).norm() / xy.len().max(1) as f64;
        let edge = (0.03f64.powi(2) + (range * 0.0061 / 2.0).powi(2)).sqrt();
        // The box with the length along axis a (`true`) or b.
        let hypothesis = |length_on_a: bool| {
            let (dim_a, dim_b) = if length_on_a {
                (length, width)
            } else {
                (width, length)
            };
            let (ca, prior_a) = place(e[0], e[1], dim_a);
            let (cb, prior_b) = place(e[2], e[3], dim_b);
            let var = |prior: f64| edge.powi(2) + prior.powi(2);
            Estimate {
                position: axis_a * ca + axis_b * cb,
                covariance: axis_a * axis_a.transpose() * var(prior_a)
                    + axis_b * axis_b.transpose() * var(prior_b),
            }
        };
        if span_a.max(span_b) > width + 0.6 || length - width < 0.3 {
            // The longer visible side is longer than the object is wide: it is the length.
            return hypothesis(span_a >= span_b);
        }
        // One short face: the object's front or back (more often, at an intersection where
        // most traffic comes head-on or goes ahead), or the seen part of a side. Both
        // hypotheses, moment-matched into one Gaussian that covers them; the weight was
        // chosen on the fusion report (0.5 to 0.9 tried).
        let (front, side) = (hypothesis(span_a < span_b), hypothesis(span_a >= span_b));
        let w = 0.8;
        let mean = front.position * w + side.position * (1.0 - w);
        let spread = |h: &Estimate| {
            let d = h.position - mean;
            h.covariance + d * d.transpose()
        };
        Estimate {
            position: mean,
            covariance: spread(&front) * w + spread(&side) * (1.0 - w),
        }
    }

    /// The points of `candidates` in the dominant near cluster along range.
    fn near_cluster(&self, points: &[LidarPoint], mut candidates: Vec<usize>) -> Vec<usize> {
        let range = |i: usize| (points[i].x as f64).hypot(points[i].y as f64);
        let mut ranged: Vec<(f64, usize)> = candidates.drain(..).map(|i| (range(i), i)).collect();
        ranged.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut clusters: Vec<Vec<usize>> = Vec::new();
        let mut last = f64::NEG_INFINITY;
        for (r, i) in ranged {
            if r - last > self.config.range_gap || clusters.is_empty() {
                clusters.push(Vec::new());
            }
            clusters.last_mut().expect("one pushed").push(i);
            last = r;
        }
        let largest = clusters.iter().map(Vec::len).max().unwrap_or(0);
        clusters
            .into_iter()
            .find(|c| c.len() >= self.config.min_points && 2 * c.len() >= largest)
            .unwrap_or_default()
    }

    /// For each camera, for each of its boxes, the obstacle points projecting inside it.
    fn frustums(
        &self,
        points: &[LidarPoint],
        obstacles: &[usize],
        cameras: &[CameraView<'_>],
    ) -> Vec<Vec<Vec<usize>>> {
        cameras
            .iter()
            .map(|view| {
                let mut inside: Vec<Vec<usize>> = vec![Vec::new(); view.boxes.len()];
                if view.boxes.is_empty() {
                    return inside;
                }
                let r_t = view.camera.rotation.transpose();
                for &i in obstacles {
                    let p = &points[i];
                    let q = r_t
                        * (Vector3::new(p.x as f64, p.y as f64, p.z as f64)
                            - view.camera.translation);
                    let Some((u, v)) = view.camera.pixel_of_camera_point(&q) else {
                        continue;
                    };
                    let (u, v) = (u as f32, v as f32);
                    for (k, b) in view.boxes.iter().enumerate() {
                        if u >= b.x_min && u <= b.x_max && v >= b.y_min && v <= b.y_max {
                            inside[k].push(i);
                        }
                    }
                }
                inside
            })
            .collect()
    }

    /// Fused detections of one frame, in the world frame.
    ///
    /// Each box's dominant near cluster of frustum points names the lidar segment (the
    /// ground-grid cluster holding most of those points) it sees; the whole segment is
    /// fitted, since noisy box edges cut objects. Boxes that name one segment and agree on
    /// vehicle-or-not (one object in two cameras) give one detection; boxes of
    /// incompatible classes on one segment (a pedestrian beside a car) each keep their own
    /// frustum points. A box without lidar support gives a monocular detection, dropped
    /// when it lands within 4 m of a lidar segment or another detection.
    pub fn fuse(
        &self,
        pose: &VehiclePose,
        points: &[LidarPoint],
        cameras: &[CameraView<'_>],
    ) -> Vec<Detection> {
        let obstacles = self.obstacles(points);
        let segments = self.grid_clusters(points, &obstacles);
        let claims = self.claim_segments(pose, points, &obstacles, &segments, cameras);
        let mut detections = self.resolve_claims(pose, points, &segments, &claims);
        // A monocular range is poor: where any lidar segment lies near, the box most likely
        // sees that object (or one hidden behind it) and adds nothing but a duplicate.
        let segment_positions: Vec<Vector2<f64>> = if claims.monocular.is_empty() {
            Vec::new()
        } else {
            segments
                .iter()
                .map(|seg| world_estimate(pose, &self.fit_box(points, seg, None)).0)
                .collect()
        };
        let lidar_near = |m: &Detection| {
            segment_positions
                .iter()
                .any(|p| (p - m.position).norm() < 4.0)
        };
        for m in claims.monocular {
            if !detections
                .iter()
                .any(|d| (d.position - m.position).norm() < 4.0)
                && !lidar_near(&m)
            {
                detections.push(m);
            }
        }
        detections
    }

    /// Which lidar segment each box sees: the segment holding most of the box's dominant
    /// near cluster, if it holds at least half of it; boxes without enough lidar points
    /// become monocular detections.
    fn claim_segments<'a, 'c>(
        &self,
        pose: &VehiclePose,
        points: &[LidarPoint],
        obstacles: &[usize],
        segments: &[Vec<usize>],
        cameras: &'a [CameraView<'c>],
    ) -> Claims<'a, 'c> {
        let mut owner: Vec<u32> = vec![u32::MAX; points.len()];
        for (c, members) in segments.iter().enumerate() {
            for &i in members {
                owner[i] = c as u32;
            }
        }
        let frustums = self.frustums(points, obstacles, cameras);
        let mut claims = Claims {
            by_segment: vec![Vec::new(); segments.len()],
            unsegmented: Vec::new(),
            monocular: Vec::new(),
        };
        for (view, inside) in cameras.iter().zip(frustums) {
            for (b, candidates) in view.boxes.iter().zip(inside) {
                if b.score < self.config.min_score {
                    continue;
                }
                let near = self.near_cluster(points, candidates);
                if near.len() < self.config.min_points {
                    if let Some(m) = self.monocular(&view.camera, b) {
                        let source = DetectionSource::Camera;
                        claims
                            .monocular
                            .push(to_world(pose, m, Some(b.class), source, b, 0));
                    }
                    continue;
                }
                let mut votes: HashMap<usize, usize> = HashMap::new();
                for i in &near {
                    if owner[*i] != u32::MAX {
                        *votes.entry(owner[*i] as usize).or_default() += 1;
                    }
                }
                match votes.into_iter().max_by_key(|(c, n)| (*n, usize::MAX - c)) {
                    Some((c, n)) if 2 * n >= near.len() => {
                        claims.by_segment[c].push((view, b, near))
                    }
                    _ => claims.unsegmented.push((view, b, near)),
                }
            }
        }
        claims
    }

    /// One detection per claimed segment whose boxes agree on the object (the whole
    /// segment fitted, the best box's class), one per box where they do not, one per box
    /// on no segment, and a lidar-only detection for each segment no box claims.
    fn resolve_claims(
        &self,
        pose: &VehiclePose,
        points: &[LidarPoint],
        segments: &[Vec<usize>],
        claims: &Claims<'_, '_>,
    ) -> Vec<Detection> {
        let mut detections = Vec::new();
        let fused_one = |view: &CameraView<'_>, b: &CameraBox, idx: &[usize]| {
            let lidar = self.fit_box(points, idx, Some(b.class));
            let estimate = self
                .monocular(&view.camera, b)
                .and_then(|m| lidar.fuse(&m))
                .unwrap_or(lidar);
            to_world(
                pose,
                estimate,
                Some(b.class),
                DetectionSource::Fused,
                b,
                idx.len(),
            )
        };
        for (c, boxes) in claims.by_segment.iter().enumerate() {
            if boxes.is_empty() {
                detections.push(self.lidar_detection(pose, points, &segments[c]));
                continue;
            }
            let one_object = boxes
                .iter()
                .all(|(_, b, _)| compatible(Some(b.class), Some(boxes[0].1.class)));
            if one_object {
                let (view, b, _) = boxes
                    .iter()
                    .max_by(|x, y| x.1.score.total_cmp(&y.1.score))
                    .expect("not empty");
                let mut d = fused_one(view, b, &segments[c]);
                if d.turn_signal == crate::sensors::TurnSignal::Unknown {
                    d.turn_signal = boxes
                        .iter()
                        .map(|(_, b, _)| b.turn_signal)
                        .find(|s| *s != crate::sensors::TurnSignal::Unknown)
                        .unwrap_or(d.turn_signal);
                }
                detections.push(d);
            } else {
                for (view, b, near) in boxes {
                    detections.push(fused_one(view, b, near));
                }
            }
        }
        for (view, b, near) in &claims.unsegmented {
            detections.push(fused_one(view, b, near));
        }
        detections
    }

    /// Detections from the boxes alone: each box's monocular estimate.
    pub fn camera_only(&self, pose: &VehiclePose, cameras: &[CameraView<'_>]) -> Vec<Detection> {
        let mut out = Vec::new();
        for view in cameras {
            for b in view.boxes {
                if b.score < self.config.min_score {
                    continue;
                }
                if let Some(m) = self.monocular(&view.camera, b) {
                    out.push(to_world(
                        pose,
                        m,
                        Some(b.class),
                        DetectionSource::Camera,
                        b,
                        0,
                    ));
                }
            }
        }
        out
    }

    /// Detections from the lidar alone: every obstacle point clustered on the ground grid.
    pub fn lidar_only(&self, pose: &VehiclePose, points: &[LidarPoint]) -> Vec<Detection> {
        let obstacles = self.obstacles(points);
        self.grid_clusters(points, &obstacles)
            .iter()
            .map(|c| self.lidar_detection(pose, points, c))
            .collect()
    }

    /// Clusters `idx` by 8-connected cells of the ground grid; clusters too small or too
    /// large (walls, hedges) to be a road user are left out.
    fn grid_clusters(&self, points: &[LidarPoint], idx: &[usize]) -> Vec<Vec<usize>> {
        let cell = self.config.grid_cell.max(0.05);
        let key = |p: &LidarPoint| {
            (
                (p.x as f64 / cell).floor() as i64,
                (p.y as f64 / cell).floor() as i64,
            )
        };
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for &i in idx {
            cells.entry(key(&points[i])).or_default().push(i);
        }
        let mut keys: Vec<(i64, i64)> = cells.keys().copied().collect();
        keys.sort_unstable();
        let mut seen: std::collections::HashSet<(i64, i64)> =
            std::collections::HashSet::with_capacity(keys.len());
        let mut out = Vec::new();
        for start in keys {
            if !seen.insert(start) {
                continue;
            }
            let mut stack = vec![start];
            let mut members = Vec::new();
            while let Some(c) = stack.pop() {
                members.extend_from_slice(&cells[&c]);
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        let n = (c.0 + dx, c.1 + dy);
                        if cells.contains_key(&n) && seen.insert(n) {
                            stack.push(n);
                        }
                    }
                }
            }
            if members.len() < self.config.min_points.max(4) || footprint(points, &members) > 12.0 {
                continue;
            }
            members.sort_unstable();
            out.push(members);
        }
        out
    }

    /// A lidar-only detection of a cluster, classified by its footprint.
    fn lidar_detection(
        &self,
        pose: &VehiclePose,
        points: &[LidarPoint],
        members: &[usize],
    ) -> Detection {
        let class = if footprint(points, members) < self.config.pedestrian_footprint {
            ObjectClass::Pedestrian
        } else {
            ObjectClass::Car
        };
        let estimate = self.fit_box(points, members, Some(class));
        let (position, covariance) = world_estimate(pose, &estimate);
        Detection {
            class: Some(class),
            position,
            covariance,
            source: DetectionSource::Lidar,
            turn_signal: crate::sensors::TurnSignal::Unknown,
            points: members.len(),
        }
    }
}

/// The diagonal of the axis-aligned footprint of `members`, metres.
fn footprint(points: &[LidarPoint], members: &[usize]) -> f64 {
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for i in members {
        let p = Vector2::new(points[*i].x as f64, points[*i].y as f64);
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    (hi - lo).norm()
}

fn compatible(a: Option<ObjectClass>, b: Option<ObjectClass>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a.is_vehicle() == b.is_vehicle(),
        _ => true,
    }
}

fn world_estimate(pose: &VehiclePose, e: &Estimate) -> (Vector2<f64>, Matrix2<f64>) {
    let (x, y) = pose.to_world((e.position.x, e.position.y));
    (Vector2::new(x, y), pose.covariance_to_world(&e.covariance))
}

fn to_world(
    pose: &VehiclePose,
    e: Estimate,
    class: Option<ObjectClass>,
    source: DetectionSource,
    b: &CameraBox,
    points: usize,
) -> Detection {
    let (position, covariance) = world_estimate(pose, &e);
    Detection {
        class,
        position,
        covariance,
        source,
        turn_signal: b.turn_signal,
        points,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::{RigConfig, TurnSignal};

    /// A car-shaped wall of points: the near face of a box at `x` ahead, 1.8 m wide.
    fn car_face(x: f32) -> Vec<LidarPoint> {
        let mut out = Vec::new();
        for i in 0..10 {
            for k in 0..5 {
                out.push(LidarPoint {
                    x,
                    y: -0.9 + 0.2 * i as f32,
                    z: 0.3 + 0.25 * k as f32,
                    intensity: 0.6,
                });
            }
        }
        out
    }

    fn ground() -> Vec<LidarPoint> {
        (0..200)
            .map(|i| LidarPoint {
                x: 3.0 + 0.2 * i as f32,
                y: (i % 7) as f32 - 3.0,
                z: 0.02,
                intensity: 0.1,
            })
            .collect()
    }

    fn front() -> PinholeCamera {
        PinholeCamera::mounted(&RigConfig::default().cameras[0])
    }

    /// The box a car centred at `x` ahead projects to in the front camera.
    fn box_of(camera: &PinholeCamera, x: f64) -> CameraBox {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for dx in [-2.25, 2.25] {
            for dy in [-0.9, 0.9] {
                for z in [0.0, 1.5] {
                    let (u, v) = camera.project(&Vector3::new(x + dx, dy, z)).unwrap();
                    lo = (lo.0.min(u), lo.1.min(v));
                    hi = (hi.0.max(u), hi.1.max(v));
                }
            }
        }
        CameraBox {
            class: ObjectClass::Car,
            score: 0.9,
            x_min: lo.0 as f32,
            y_min: lo.1 as f32,
            x_max: hi.0 as f32,
            y_max: hi.1 as f32,
            turn_signal: TurnSignal::Left,
        }
    }

    #[test]
    fn frustum_selection_takes_the_points_inside_the_box_and_drops_the_ground() {
        let fuser = FrustumFuser::new(FrustumConfig::default());
        let cam = front();
        let mut points = ground();
        points.extend(car_face(17.75));
        // A second object off to the side, outside the box.
        points.extend(
            car_face(17.75)
                .into_iter()
                .map(|p| LidarPoint { y: p.y + 8.0, ..p }),
        );
        let b = box_of(&cam, 20.0);
        let obstacles = fuser.obstacles(&points);
        assert_eq!(obstacles.len(), 100);
        let views = [CameraView {
            camera: cam,
            boxes: std::slice::from_ref(&b),
        }];
        let frustums = fuser.frustums(&points, &obstacles, &views);
        assert_eq!(frustums[0][0].len(), 50);
        assert!(frustums[0][0].iter().all(|i| points[*i].y.abs() < 1.0));
    }

    #[test]
    fn a_fused_car_is_placed_at_its_centre_and_beats_the_camera_alone() {
        let fuser = FrustumFuser::new(FrustumConfig::default());
        let cam = front();
        let mut points = ground();
        points.extend(car_face(17.75));
        let b = box_of(&cam, 20.0);
        let pose = VehiclePose {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
        };
        let views = [CameraView {
            camera: cam,
            boxes: std::slice::from_ref(&b),
        }];
        let fused = fuser.fuse(&pose, &points, &views);
        assert_eq!(fused.len(), 1, "{fused:?}");
        let d = &fused[0];
        assert_eq!(
            (d.source, d.class, d.turn_signal),
            (
                DetectionSource::Fused,
                Some(ObjectClass::Car),
                TurnSignal::Left
            )
        );
        let err = (d.position - Vector2::new(20.0, 0.0)).norm();
        assert!(err < 1.6, "{err}");
        let mono = &fuser.camera_only(&pose, &views)[0];
        assert!(
            mono.covariance[(0, 0)] > 4.0 * d.covariance[(0, 0)],
            "{} {}",
            mono.covariance,
            d.covariance
        );
        // With no lidar, the box falls back to the monocular estimate.
        let fallback = fuser.fuse(&pose, &ground(), &views);
        assert_eq!(fallback.len(), 1);
        assert_eq!(fallback[0].source, DetectionSource::Camera);
        assert!((fallback[0].position - Vector2::new(20.0, 0.0)).norm() < 3.0);
    }

    #[test]
    fn unclaimed_clusters_become_lidar_detections() {
        let fuser = FrustumFuser::new(FrustumConfig::default());
        let mut points = ground();
        points.extend(car_face(-12.0));
        let pose = VehiclePose {
            x: 5.0,
            y: 0.0,
            heading: std::f64::consts::PI,
        };
        let out = fuser.fuse(&pose, &points, &[]);
        assert_eq!(out.len(), 1);
        assert_eq!(
            (out[0].source, out[0].class),
            (DetectionSource::Lidar, Some(ObjectClass::Car))
        );
        // Facing west from x = 5, a face 12 m behind is at x = 17; a face as wide as a car
        // is its front, so its centre is half a car length farther, at x = 19.25.
        assert!(
            (out[0].position.x - 19.25).abs() < 0.3 && (out[0].position.y).abs() < 0.3,
            "{}",
            out[0].position
        );
    }
}

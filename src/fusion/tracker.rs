//! Multi-object tracking: one [`ConstantVelocityKalman`] per object, Mahalanobis gating,
//! optimal assignment (Hungarian, from the `pathfinding` crate), confirmation after
//! repeated hits, deletion after too long unseen, and coasting through occlusion with a
//! growing covariance. Confirmed tracks choose first; tentative ones take what is left.
//! A track born of a fused detection (camera and lidar agreeing) is confirmed at once.
//! Monocular (camera-only) detections are, by default, not tracked.

use super::kalman::ConstantVelocityKalman;
use super::{Detection, DetectionSource};
use crate::sensors::{ObjectClass, TurnSignal};
use nalgebra::Vector2;
use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;
use serde::{Deserialize, Serialize};

/// Settings of [`MultiObjectTracker`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Acceleration noise of vehicles, m/s² per axis.
    pub vehicle_accel_sigma: f64,
    /// Acceleration noise of pedestrians and unclassified objects, m/s² per axis.
    pub pedestrian_accel_sigma: f64,
    /// Gate on the squared Mahalanobis distance (χ², 2 degrees of freedom; 13.8 is
    /// 99.9 %).
    pub gate: f64,
    /// Hits before a track is confirmed.
    pub confirm_hits: u32,
    /// A confirmed track unseen for longer than this is deleted, seconds.
    pub max_coast_s: f64,
    /// A track whose position standard deviation grows beyond this is deleted, metres.
    pub max_position_sigma: f64,
    /// Velocity standard deviation of a new track, m/s.
    pub initial_velocity_sigma: f64,
    /// A turn signal not seen again for this long is forgotten, seconds.
    pub signal_memory_s: f64,
    /// Whether monocular (camera-only) detections are tracked at all (off: their range is
    /// too poor, and the fusion report measured that they make fused tracks worse; the
    /// camera-only baseline of the report turns it on).
    pub track_monocular: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            vehicle_accel_sigma: 2.0,
            pedestrian_accel_sigma: 1.0,
            gate: 13.8,
            confirm_hits: 2,
            max_coast_s: 3.0,
            max_position_sigma: 8.0,
            initial_velocity_sigma: 6.0,
            signal_memory_s: 2.5,
            track_monocular: false,
        }
    }
}

/// One tracked object.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Stable id, unique within the tracker.
    pub id: u64,
    /// The estimate.
    pub filter: ConstantVelocityKalman,
    /// Its class by majority of the classified detections (`None`: never classified).
    pub class: Option<ObjectClass>,
    votes: [u32; ObjectClass::ALL.len()],
    /// The last turn signal a camera reported, and when.
    pub turn_signal: (TurnSignal, f64),
    /// Detections folded in.
    pub hits: u32,
    /// Whether it has been confirmed.
    pub confirmed: bool,
    /// When it was last updated by a detection, seconds.
    pub last_update_s: f64,
    /// Whether the last step updated it (else it is coasting on its prediction).
    pub updated: bool,
}

impl Track {
    /// Whether it is coasting: predicted, not seen, at the last step.
    pub fn coasting(&self) -> bool {
        !self.updated
    }

    fn vote(&mut self, class: ObjectClass) {
        let n = ObjectClass::ALL.len();
        let k = ObjectClass::ALL
            .iter()
            .position(|c| *c == class)
            .unwrap_or(0);
        self.votes[k] += 1;
        // Ties go to the class listed first.
        let best = (0..n).max_by_key(|k| (self.votes[*k], n - k)).unwrap_or(0);
        self.class = Some(ObjectClass::ALL[best]);
    }
}

/// What one step did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrackerStep {
    /// Detections assigned to tracks.
    pub assigned: usize,
    /// New tracks started.
    pub started: usize,
    /// Tracks deleted.
    pub deleted: usize,
}

/// The tracks of one session.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiObjectTracker {
    config: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
    time: Option<f64>,
}

fn compatible(a: Option<ObjectClass>, b: Option<ObjectClass>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a.is_vehicle() == b.is_vehicle(),
        _ => true,
    }
}

/// Costs are squared Mahalanobis distances in thousandths.
const COST_SCALE: f64 = 1000.0;
const INFEASIBLE: i64 = 1_000_000_000;

impl MultiObjectTracker {
    /// An empty tracker.
    pub fn new(config: TrackerConfig) -> Self {
        MultiObjectTracker {
            config,
            tracks: Vec::new(),
            next_id: 1,
            time: None,
        }
    }

    /// Every track, confirmed or not.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The confirmed tracks.
    pub fn confirmed(&self) -> impl Iterator<Item = &Track> {
        self.tracks.iter().filter(|t| t.confirmed)
    }

    fn accel_sigma(&self, class: Option<ObjectClass>) -> f64 {
        match class {
            Some(c) if c.is_vehicle() => self.config.vehicle_accel_sigma,
            _ => self.config.pedestrian_accel_sigma,
        }
    }

    fn predict_to(&mut self, t: f64) {
        let dt = self.time.map_or(0.0, |last| (t - last).max(0.0));
        for k in 0..self.tracks.len() {
            let sigma = self.accel_sigma(self.tracks[k].class);
            self.tracks[k].filter.predict(dt, sigma);
            self.tracks[k].updated = false;
        }
        self.time = Some(self.time.map_or(t, |last| last.max(t)));
    }

    fn prune(&mut self, t: f64) -> usize {
        let c = &self.config;
        let before = self.tracks.len();
        self.tracks.retain(|tr| {
            let sigma = tr
                .filter
                .position_covariance()
                .symmetric_eigenvalues()
                .max()
                .max(0.0)
                .sqrt();
            if sigma > c.max_position_sigma {
                return false;
            }
            if tr.confirmed {
                t - tr.last_update_s <= c.max_coast_s
            } else {
                tr.updated
            }
        });
        before - self.tracks.len()
    }

    /// Moves every track to time `t` without data (a lost frame): tracks coast.
    pub fn coast(&mut self, t: f64) -> TrackerStep {
        self.predict_to(t);
        TrackerStep {
            deleted: self.prune(t),
            ..TrackerStep::default()
        }
    }

    /// The optimal assignment of the detections `dets` to the tracks `rows` within the gate
    /// (Hungarian on squared Mahalanobis distance; each track may stay unassigned at the
    /// cost of the gate).
    fn assign(
        &self,
        rows: &[usize],
        dets: &[usize],
        detections: &[Detection],
    ) -> Vec<(usize, usize)> {
        let (n, m) = (rows.len(), dets.len());
        if n == 0 || m == 0 {
            return Vec::new();
        }
        let mut costs = vec![INFEASIBLE; n * (m + n)];
        for (r, &i) in rows.iter().enumerate() {
            let tr = &self.tracks[i];
            for (c, &j) in dets.iter().enumerate() {
                let d = &detections[j];
                if !compatible(tr.class, d.class) {
                    continue;
                }
                if let Some(d2) = tr.filter.distance_squared(&d.position, &d.covariance)
                    && d2.is_finite()
                    && d2 <= self.config.gate
                {
                    costs[r * (m + n) + c] = (d2 * COST_SCALE).round() as i64;
                }
            }
            costs[r * (m + n) + m + r] = (self.config.gate * COST_SCALE).round() as i64;
        }
        let Ok(matrix) = Matrix::from_vec(n, m + n, costs.clone()) else {
            return Vec::new();
        };
        let (_, columns) = kuhn_munkres_min(&matrix);
        columns
            .into_iter()
            .enumerate()
            .filter(|(r, c)| *c < m && costs[r * (m + n) + c] < INFEASIBLE)
            .map(|(r, c)| (rows[r], dets[c]))
            .collect()
    }

    /// Predicts every track to `t`, assigns `detections` (confirmed tracks first, then
    /// tentative ones to what is left), updates, starts and deletes.
    pub fn step(&mut self, t: f64, detections: &[Detection]) -> TrackerStep {
        self.predict_to(t);
        let (n, m) = (self.tracks.len(), detections.len());
        let mut assignment: Vec<Option<usize>> = vec![None; n];
        let confirmed: Vec<usize> = (0..n).filter(|i| self.tracks[*i].confirmed).collect();
        let tentative: Vec<usize> = (0..n).filter(|i| !self.tracks[*i].confirmed).collect();
        let all: Vec<usize> = (0..m)
            .filter(|j| {
                self.config.track_monocular || detections[*j].source != DetectionSource::Camera
            })
            .collect();
        let first = self.assign(&confirmed, &all, detections);
        let taken: Vec<usize> = first.iter().map(|(_, j)| *j).collect();
        let rest: Vec<usize> = all.into_iter().filter(|j| !taken.contains(j)).collect();
        let second = self.assign(&tentative, &rest, detections);
        for (i, j) in first.into_iter().chain(second) {
            assignment[i] = Some(j);
        }
        let mut used = vec![false; m];
        let mut report = TrackerStep::default();
        for (i, a) in assignment.iter().enumerate() {
            let Some(j) = *a else { continue };
            let d = &detections[j];
            let tr = &mut self.tracks[i];
            if tr.filter.update(&d.position, &d.covariance).is_none() {
                continue;
            }
            used[j] = true;
            report.assigned += 1;
            tr.hits += 1;
            tr.updated = true;
            tr.last_update_s = t;
            if let Some(c) = d.class {
                tr.vote(c);
            }
            if d.turn_signal != TurnSignal::Unknown {
                tr.turn_signal = (d.turn_signal, t);
            }
            if tr.hits >= self.config.confirm_hits {
                tr.confirmed = true;
            }
        }
        for tr in &mut self.tracks {
            if tr.turn_signal.0 != TurnSignal::Unknown
                && t - tr.turn_signal.1 > self.config.signal_memory_s
            {
                tr.turn_signal = (TurnSignal::Unknown, t);
            }
        }
        report.deleted = self.prune(t);
        for (j, d) in detections.iter().enumerate() {
            if used[j] || (d.source == DetectionSource::Camera && !self.config.track_monocular) {
                continue;
            }
            let mut track = Track {
                id: self.next_id,
                filter: ConstantVelocityKalman::new(
                    d.position,
                    d.covariance,
                    match d.class {
                        None => self.config.initial_velocity_sigma,
                        Some(c) if c.is_vehicle() => self.config.initial_velocity_sigma,
                        Some(_) => self.config.initial_velocity_sigma / 3.0,
                    },
                ),
                class: None,
                votes: [0; ObjectClass::ALL.len()],
                turn_signal: (d.turn_signal, t),
                hits: 1,
                // Seen by camera and lidar at once: two sensors agree, no need to wait.
                confirmed: self.config.confirm_hits <= 1 || d.source == DetectionSource::Fused,
                last_update_s: t,
                updated: true,
            };
            if let Some(c) = d.class {
                track.vote(c);
            }
            self.next_id += 1;
            self.tracks.push(track);
            report.started += 1;
        }
        report
    }

    /// The confirmed track nearest `p`, for tests and reports.
    pub fn nearest(&self, p: Vector2<f64>) -> Option<&Track> {
        self.confirmed().min_by(|a, b| {
            (a.filter.position() - p)
                .norm()
                .total_cmp(&(b.filter.position() - p).norm())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;

    fn det(x: f64, y: f64) -> Detection {
        Detection {
            class: Some(ObjectClass::Car),
            position: Vector2::new(x, y),
            covariance: Matrix2::identity() * 0.04,
            source: DetectionSource::Fused,
            turn_signal: TurnSignal::Unknown,
            points: 20,
        }
    }

    #[test]
    fn one_car_gives_one_confirmed_track_at_its_place() {
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        for k in 0..6 {
            tracker.step(k as f64, &[det(-30.0 + 5.0 * k as f64, 1.75)]);
        }
        let confirmed: Vec<&Track> = tracker.confirmed().collect();
        assert_eq!(confirmed.len(), 1);
        let t = confirmed[0];
        assert!((t.filter.position() - Vector2::new(-5.0, 1.75)).norm() < 0.3);
        assert!(
            (t.filter.velocity().x - 5.0).abs() < 0.5,
            "{}",
            t.filter.velocity()
        );
        assert_eq!(t.class, Some(ObjectClass::Car));
    }

    #[test]
    fn two_crossing_cars_keep_their_identities() {
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        // One drives east along y = -1.75, the other north along x = 1.75; they pass the
        // same point a second apart.
        let (mut east, mut north) = (None, None);
        for k in 0..12 {
            let t = k as f64 * 0.5;
            let a = det(-15.0 + 5.0 * t, -1.75);
            let b = det(1.75, -20.0 + 5.0 * (t - 1.0));
            tracker.step(t, &[b.clone(), a.clone()]);
            if k == 3 {
                east = tracker.nearest(a.position).map(|t| t.id);
                north = tracker.nearest(b.position).map(|t| t.id);
            }
        }
        let (east, north) = (east.unwrap(), north.unwrap());
        assert_ne!(east, north);
        let find = |id| tracker.tracks().iter().find(|t| t.id == id).unwrap();
        assert!(find(east).filter.velocity().x > 4.0);
        assert!(find(north).filter.velocity().y > 4.0);
        assert!((find(east).filter.position().x - (-15.0 + 27.5)).abs() < 0.5);
    }

    #[test]
    fn a_track_coasts_through_an_occlusion_and_is_picked_up_again() {
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        for k in 0..4 {
            tracker.step(k as f64, &[det(-40.0 + 4.0 * k as f64, 1.75)]);
        }
        let id = tracker.confirmed().next().unwrap().id;
        // Two frames unseen: it coasts, predicted on, its covariance growing.
        let sigma0 = tracker.tracks()[0].filter.position_covariance().trace();
        tracker.step(4.0, &[]);
        tracker.step(5.0, &[]);
        let tr = &tracker.tracks()[0];
        assert!(tr.coasting() && tr.filter.position_covariance().trace() > sigma0);
        assert!((tr.filter.position().x - (-20.0)).abs() < 1.0);
        // It comes back where predicted and keeps its id.
        tracker.step(6.0, &[det(-16.0, 1.75)]);
        assert_eq!(tracker.confirmed().count(), 1);
        assert_eq!(tracker.confirmed().next().unwrap().id, id);
        // Unseen beyond the coasting limit, it is deleted.
        for k in 7..11 {
            tracker.step(k as f64, &[]);
        }
        assert_eq!(tracker.tracks().len(), 0);
    }

    #[test]
    fn false_positives_never_confirm_and_classes_do_not_mix() {
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        // Clutter farther apart between frames than anything drives in one.
        for (k, (x, y)) in [
            (0.0, 30.0),
            (35.0, -5.0),
            (-30.0, -20.0),
            (20.0, 40.0),
            (-40.0, 10.0),
        ]
        .into_iter()
        .enumerate()
        {
            // Lidar-only: a fused detection (two sensors agreeing) would confirm at once.
            let clutter = Detection {
                source: DetectionSource::Lidar,
                ..det(x, y)
            };
            tracker.step(k as f64, &[clutter]);
        }
        assert_eq!(tracker.confirmed().count(), 0);
        // A pedestrian next to a car's track does not update it.
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        tracker.step(0.0, &[det(0.0, 0.0)]);
        tracker.step(1.0, &[det(0.0, 0.0)]);
        let mut ped = det(0.2, 0.0);
        ped.class = Some(ObjectClass::Pedestrian);
        let step = tracker.step(2.0, &[ped]);
        assert_eq!((step.assigned, step.started), (0, 1));
    }
}

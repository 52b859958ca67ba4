//! What the lidar could see: the approaches and crosswalks whose view is blocked.
//!
//! The returns are binned by azimuth (360 bins of about 1°, vehicle frame). For a point of interest at
//! range r, its bin says whether the view reached it: no return in the bin at all means
//! the sensor saw nothing there (a blind or covered sector); a non-ground return nearer
//! than r − 1.5 m means something stands in the way, unless that something is itself on
//! the place being looked at (the first car queued on a lane is seen, not an occluder).
//! An approach is occluded when half or more of the points along its inbound lane, 2 to
//! 40 m before its line, are hidden; a crosswalk when half or more of its corners and
//! centre are.

use crate::intersection::{Approach, IntersectionMap, Layout, Location, Path, Route};
use crate::sensors::{LidarPoint, VehiclePose};

const BINS: usize = 360;
/// How much nearer than a target a return must be to block it, metres.
const BLOCK_MARGIN: f64 = 1.5;

/// The nearest obstacle and the farthest return of each azimuth bin.
#[derive(Clone, Debug)]
pub struct VisibilityMap {
    pose: VehiclePose,
    /// Per bin: the nearest non-ground return (squared range, vehicle-frame position).
    nearest: Vec<Option<(f64, (f64, f64))>>,
    /// Per bin: whether anything came back.
    any: Vec<bool>,
}

/// The bin of a direction, by its "diamond angle" (a monotonic stand-in for the angle
/// that needs no trigonometry: 0 to 4 around the circle, bins from 0.9° to 1.3° wide).
fn bin_of(x: f64, y: f64) -> usize {
    let s = x.abs() + y.abs();
    if s == 0.0 {
        return 0;
    }
    let d = if y >= 0.0 {
        if x >= 0.0 { y / s } else { 1.0 - x / s }
    } else if x < 0.0 {
        2.0 - y / s
    } else {
        3.0 + x / s
    };
    ((d / 4.0 * BINS as f64) as usize).min(BINS - 1)
}

impl VisibilityMap {
    /// The map of one scan; `ground_height` separates ground from obstacles.
    pub fn new(pose: VehiclePose, points: &[LidarPoint], ground_height: f64) -> Self {
        let mut nearest: Vec<Option<(f64, (f64, f64))>> = vec![None; BINS];
        let mut any = vec![false; BINS];
        for p in points {
            let (x, y) = (p.x as f64, p.y as f64);
            let b = bin_of(x, y);
            any[b] = true;
            if (p.z as f64) < ground_height {
                continue;
            }
            // Squared ranges: no square root per point.
            let r2 = x * x + y * y;
            if nearest[b].is_none_or(|(best, _)| r2 < best) {
                nearest[b] = Some((r2, (x, y)));
            }
        }
        VisibilityMap { pose, nearest, any }
    }

    /// Whether the world point `p` is hidden; `own` says whether a blocking return lies on
    /// the thing being looked at itself.
    pub fn hidden(&self, p: (f64, f64), own: &dyn Fn((f64, f64)) -> bool) -> bool {
        let (x, y) = self.pose.to_vehicle(p);
        let b = bin_of(x, y);
        if !self.any[b] {
            return true;
        }
        let reach = x.hypot(y) - BLOCK_MARGIN;
        match self.nearest[b] {
            Some((r2, at)) if reach > 0.0 && r2 < reach * reach => !own(self.pose.to_world(at)),
            _ => false,
        }
    }
}

/// Decides which approaches and crosswalks a scan could not see.
#[derive(Clone, Debug)]
pub struct OcclusionReasoner {
    map: IntersectionMap,
    lanes: Vec<(Approach, Vec<(f64, f64)>)>,
    crosswalks: Vec<(Approach, Vec<(f64, f64)>)>,
}

impl OcclusionReasoner {
    /// The reasoner for `layout`.
    pub fn new(layout: &Layout) -> Self {
        let lanes = Approach::ALL
            .iter()
            .filter(|a| layout.has(**a))
            .map(|a| {
                let path = Path::new(layout, *a, Route::Straight);
                (
                    *a,
                    (0..=19)
                        .map(|k| path.position(-2.0 - 2.0 * k as f64))
                        .collect(),
                )
            })
            .collect();
        let crosswalks = layout
            .arms()
            .filter_map(|arm| {
                let (near, far) = arm.crosswalk?;
                let (lo, hi) = arm.crossing_span();
                let mut pts = vec![arm.point((near + far) / 2.0, (lo + hi) / 2.0)];
                for along in [near, far] {
                    for across in [lo + 0.3, hi - 0.3] {
                        pts.push(arm.point(along, across));
                    }
                }
                Some((arm.approach, pts))
            })
            .collect();
        OcclusionReasoner {
            map: IntersectionMap::new(layout),
            lanes,
            crosswalks,
        }
    }

    /// The approaches whose inbound lane is hidden, and the crosswalks that are.
    pub fn occluded(&self, view: &VisibilityMap) -> (Vec<Approach>, Vec<Approach>) {
        let hidden_share = |pts: &[(f64, f64)], own: &dyn Fn((f64, f64)) -> bool| {
            pts.iter().filter(|p| view.hidden(**p, own)).count() as f64 / pts.len().max(1) as f64
        };
        let approaches = self
            .lanes
            .iter()
            .filter(|(a, pts)| {
                let own = |q| matches!(self.map.locate(q), Location::Inbound { approach, .. } if approach == *a);
                hidden_share(pts, &own) >= 0.5
            })
            .map(|(a, _)| *a)
            .collect();
        let crosswalks = self
            .crosswalks
            .iter()
            .filter(|(a, pts)| {
                let own = |q| self.map.on_crosswalk(q, *a);
                hidden_share(pts, &own) >= 0.5
            })
            .map(|(a, _)| *a)
            .collect();
        (approaches, crosswalks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ground returns all around, out to 60 m.
    fn open_ground() -> Vec<LidarPoint> {
        let mut out = Vec::new();
        for deg in 0..720 {
            let a = (deg as f64 / 2.0).to_radians();
            for r in [3.0, 10.0, 30.0, 60.0] {
                out.push(LidarPoint {
                    x: (r * a.cos()) as f32,
                    y: (r * a.sin()) as f32,
                    z: 0.0,
                    intensity: 0.1,
                });
            }
        }
        out
    }

    #[test]
    fn a_wall_hides_the_approach_behind_it_and_a_blind_sector_hides_its_own() {
        let layout = Layout::default();
        let reasoner = OcclusionReasoner::new(&layout);
        // The ego 10 m south of its line, facing north.
        let pose = VehiclePose {
            x: 1.75,
            y: -layout.arm(Approach::South).stop_line - 10.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        let points = open_ground();
        let (a, c) = reasoner.occluded(&VisibilityMap::new(pose, &points, 0.25));
        assert!(a.is_empty() && c.is_empty(), "{a:?} {c:?}");
        // A wall 4 m to the ego's left (west), from 2 m behind to 12 m ahead: the west lane
        // is behind it.
        let mut walled = points.clone();
        for i in 0..300 {
            let x = -2.0 + 14.0 * i as f32 / 300.0;
            for z in [0.5f32, 1.5] {
                walled.push(LidarPoint {
                    x,
                    y: 4.0,
                    z,
                    intensity: 0.5,
                });
            }
        }
        let (a, _) = reasoner.occluded(&VisibilityMap::new(pose, &walled, 0.25));
        assert_eq!(a, vec![Approach::West]);
        // No returns at all toward the east: the east approach is unobserved.
        let blind: Vec<LidarPoint> = points
            .into_iter()
            .filter(|p| !(p.y < 0.0 && p.x > -5.0))
            .collect();
        let (a, _) = reasoner.occluded(&VisibilityMap::new(pose, &blind, 0.25));
        assert!(a.contains(&Approach::East), "{a:?}");
    }
}

//! Synthetic camera boxes and lidar returns rendered from the simulated world
//! (`--perception sensors`): what the rig of [`RigConfig`] would send.
//!
//! * **Scene**: every road user but the ego is an upright box: vehicles 4.5 × 1.8 × 1.5 m,
//!   pedestrians 0.5 × 0.5 × 1.75 m, centred on their simulated position, aligned with
//!   their direction of travel. A pedestrian the scenario hides until they step out is not
//!   in the scene until then.
//! * **Lidar**: one ray per beam and column from the lidar's centre; the nearest of the
//!   ground plane and the boxes is the return, with Gaussian range noise (σ = 3 cm).
//!   Nearer boxes occlude farther ones by construction.
//! * **Cameras**: a box's eight corners projected through the pinhole; boxes partly
//!   outside the image are clipped to it (dropped when less than 30 % remains), boxes
//!   covered 60 % or more by nearer boxes are occluded, boxes under 10 px tall are too
//!   small to detect. A detection is missed with probability 5 %; its edges carry Gaussian
//!   noise of 2 px plus 3 % of its size; each camera reports a false positive with
//!   probability 10 % per frame. Vehicles within 40 m carry a turn-signal class, right
//!   with the paper's probabilities (0.8, a stop-runner's 0.5).
//! * **The paper's occlusion and dropouts**: each approach's inbound lane and each
//!   crosswalk is hidden with probability 15 % per frame. The sector of azimuth it covers
//!   returns nothing to the lidar and no boxes to the cameras, as a parked van, a hedge or
//!   spray on the window would; a sector wider than 100° (the ego is on top of it) is not
//!   hidden. With probability 2 % the frame carries no sensor data at all.
//! * **Road surface**: reported right with probability 0.8.

use super::objects::{drawn_signal, normal};
use crate::intersection::{Approach, Route};
use crate::pomdp::right_of_way::NoiseConfig;
use crate::rng::{SimRng, noisy_reading};
use crate::sensors::{
    CameraBox, EgoState, Frame, LidarPoint, ObjectClass, PinholeCamera, RigConfig, RoadSurface,
    TurnSignal, VehiclePose, encode,
};
use crate::sim::World;
use nalgebra::Vector3;
use rand::RngExt;
use rand_distr::Distribution;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Settings of [`SyntheticSensorRig`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorRigConfig {
    /// The rig.
    pub rig: RigConfig,
    /// Lidar range noise, metres.
    pub range_sigma: f64,
    /// Box edge noise, pixels.
    pub box_sigma_px: f64,
    /// Box edge noise relative to the box's size.
    pub box_sigma_relative: f64,
    /// A visible object is missed.
    pub box_miss: f64,
    /// A camera reports one false positive in a frame.
    pub box_false_positive: f64,
    /// Boxes shorter than this are not detected, pixels.
    pub min_box_height_px: f64,
    /// Turn signals are classified within this range, metres.
    pub signal_range: f64,
    /// Occlusion, dropout, signal and road-surface rates (shared with the model).
    pub noise: NoiseConfig,
}

impl Default for SensorRigConfig {
    fn default() -> Self {
        SensorRigConfig {
            rig: RigConfig::default(),
            range_sigma: 0.03,
            box_sigma_px: 2.0,
            box_sigma_relative: 0.03,
            box_miss: 0.05,
            box_false_positive: 0.1,
            min_box_height_px: 10.0,
            signal_range: 40.0,
            noise: NoiseConfig::default(),
        }
    }
}

/// One road user as the sensors see it: an upright box.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// Vehicle index in the world, or 1000 + pedestrian index.
    pub id: u64,
    /// What it is.
    pub class: ObjectClass,
    /// Centre, world frame.
    pub x: f64,
    /// Centre north.
    pub y: f64,
    /// Velocity east, m/s.
    pub vx: f64,
    /// Velocity north, m/s.
    pub vy: f64,
    /// Direction of its long side, radians.
    pub yaw: f64,
    /// Length, width and height, metres.
    pub size: [f64; 3],
    /// Its true turn signal (vehicles: what its route calls for).
    pub route: Option<Route>,
    /// Whether it ignores right of way.
    pub stop_runner: bool,
}

/// The scene of `world` (every road user but the ego, hidden pedestrians left out).
pub fn scene(world: &World) -> Vec<SceneObject> {
    let mut out = Vec::new();
    for (i, v) in world.vehicles.iter().enumerate().skip(1) {
        if v.cleared() && v.s > world.path(i).end + 20.0 {
            continue;
        }
        let ((x, y), (tx, ty)) = world.body_centre(i);
        out.push(SceneObject {
            id: i as u64,
            class: v.class(),
            x,
            y,
            vx: v.v * tx,
            vy: v.v * ty,
            yaw: ty.atan2(tx),
            size: [
                v.length,
                v.width(),
                match v.class() {
                    ObjectClass::Car => 1.5,
                    ObjectClass::Bicycle => 1.7,
                    _ => 3.2,
                },
            ],
            route: Some(v.route),
            stop_runner: v.stop_runner,
        });
    }
    for (p, person) in world.pedestrians.iter().enumerate() {
        let stepped_out = world.pedestrian_on_crosswalk(p) || person.walked > 0.0;
        if person.occluded_until_start && !stepped_out {
            continue;
        }
        let (x, y) = world.pedestrian_position(p);
        let side = world.layout.arm(person.road).inbound_side;
        let walking = world.pedestrian_on_crosswalk(p);
        let sign = if person.from_right { -1.0 } else { 1.0 };
        let (dx, dy) = (side.0 * sign, side.1 * sign);
        let speed = if walking { person.speed } else { 0.0 };
        out.push(SceneObject {
            id: 1000 + p as u64,
            class: ObjectClass::Pedestrian,
            x,
            y,
            vx: speed * dx,
            vy: speed * dy,
            yaw: dy.atan2(dx),
            size: [0.5, 0.5, 1.75],
            route: None,
            stop_runner: false,
        });
    }
    out
}

/// What the renderer knows and the sensors do not: for the fusion report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderTruth {
    /// The scene.
    pub objects: Vec<SceneObject>,
    /// Approaches whose sector was hidden.
    pub occluded_approaches: Vec<Approach>,
    /// Crosswalks whose sector was hidden.
    pub occluded_crosswalks: Vec<Approach>,
    /// Whether the frame was lost.
    pub dropout: bool,
}

/// An interval of azimuth in the vehicle frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sector {
    centre: f64,
    half_width: f64,
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl Sector {
    /// The sector spanned by `points` (vehicle frame), with a margin.
    fn spanning(points: &[(f64, f64)], margin: f64) -> Option<Sector> {
        let first = points.first()?;
        let base = first.1.atan2(first.0);
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for p in points {
            let d = wrap(p.1.atan2(p.0) - base);
            lo = lo.min(d);
            hi = hi.max(d);
        }
        let half_width = (hi - lo) / 2.0 + margin;
        (half_width < 50f64.to_radians()).then(|| Sector {
            centre: wrap(base + (lo + hi) / 2.0),
            half_width,
        })
    }

    fn contains(&self, a: f64) -> bool {
        wrap(a - self.centre).abs() <= self.half_width
    }
}

/// An upright box in the vehicle frame, for ray casting.
struct RayBox {
    centre: (f64, f64),
    cos: f64,
    sin: f64,
    half: (f64, f64),
    height: f64,
}

impl RayBox {
    /// The distance along the unit ray `d` from `o` to the box, if it hits.
    fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        // Into the box's frame.
        let (px, py) = (o.x - self.centre.0, o.y - self.centre.1);
        let lo = [
            self.cos * px + self.sin * py,
            -self.sin * px + self.cos * py,
            o.z,
        ];
        let ld = [
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
            d.z,
        ];
        let bounds = [
            (-self.half.0, self.half.0),
            (-self.half.1, self.half.1),
            (0.0, self.height),
        ];
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            if ld[k].abs() < 1e-12 {
                if lo[k] < bounds[k].0 || lo[k] > bounds[k].1 {
                    return None;
                }
                continue;
            }
            let (a, b) = ((bounds[k].0 - lo[k]) / ld[k], (bounds[k].1 - lo[k]) / ld[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
            if t0 > t1 {
                return None;
            }
        }
        (t0 > 1e-6).then_some(t0)
    }
}

/// Renders camera and lidar frames from the simulated world.
#[derive(Clone, Debug)]
pub struct SyntheticSensorRig {
    config: SensorRigConfig,
    cameras: Vec<PinholeCamera>,
}

impl SyntheticSensorRig {
    /// A rig with `config`.
    pub fn new(config: SensorRigConfig) -> Self {
        let cameras = config
            .rig
            .cameras
            .iter()
            .map(PinholeCamera::mounted)
            .collect();
        SyntheticSensorRig { config, cameras }
    }

    /// Its settings.
    pub fn config(&self) -> &SensorRigConfig {
        &self.config
    }

    /// The frame of `world` now, with vehicle 0 as the ego.
    pub fn render(&self, world: &World, rng: &mut SimRng) -> Frame {
        self.render_with_truth(world, rng).0
    }

    /// The frame of `world` now and what the renderer knows of it.
    pub fn render_with_truth(&self, world: &World, rng: &mut SimRng) -> (Frame, RenderTruth) {
        let noise = &self.config.noise;
        let ((ex, ey), (tx, ty)) = world.body_centre(0);
        let ego = EgoState {
            x: ex,
            y: ey,
            speed: world.vehicles[0].v,
            heading: ty.atan2(tx),
        };
        let pose = VehiclePose::of(&ego);
        let mut frame = Frame {
            timestamp_s: world.time,
            ego,
            ..Frame::default()
        };
        let mut truth = RenderTruth {
            objects: scene(world),
            ..RenderTruth::default()
        };
        if rng.random_bool(noise.dropout) {
            truth.dropout = true;
            return (frame, truth);
        }
        let mut sectors = Vec::new();
        for road in Approach::ALL {
            if rng.random_bool(noise.occlusion)
                && let Some(s) = Sector::spanning(&lane_samples(world, road, &pose), 0.03)
            {
                sectors.push(s);
                truth.occluded_approaches.push(road);
            }
        }
        for road in Approach::ALL {
            if rng.random_bool(noise.occlusion)
                && let Some(s) = Sector::spanning(&crosswalk_corners(world, road, &pose), 0.03)
            {
                sectors.push(s);
                truth.occluded_crosswalks.push(road);
            }
        }
        let boxes: Vec<(SceneObject, RayBox)> = truth
            .objects
            .iter()
            .map(|o| {
                let c = pose.to_vehicle((o.x, o.y));
                let yaw = o.yaw - pose.heading;
                (
                    o.clone(),
                    RayBox {
                        centre: c,
                        cos: yaw.cos(),
                        sin: yaw.sin(),
                        half: (o.size[0] / 2.0, o.size[1] / 2.0),
                        height: o.size[2],
                    },
                )
            })
            .collect();
        frame.lidar = vec![self.render_lidar(&boxes, &sectors, rng)];
        for (k, cam) in self.cameras.iter().enumerate() {
            let detections = self.render_camera(cam, &boxes, &sectors, rng);
            frame
                .cameras
                .push(cam.to_frame(&self.config.rig.cameras[k].id, detections));
        }
        let slippery = noisy_reading(world.slippery, noise.road_hint_correct, rng);
        frame.road_surface = if slippery {
            RoadSurface::Slippery
        } else {
            RoadSurface::Dry
        };
        (frame, truth)
    }

    fn render_lidar(
        &self,
        boxes: &[(SceneObject, RayBox)],
        sectors: &[Sector],
        rng: &mut SimRng,
    ) -> crate::sensors::LidarBatch {
        let lidar = &self.config.rig.lidar;
        let (beams, columns) = (lidar.beams, lidar.columns);
        let origin = Vector3::new(0.0, 0.0, lidar.height);
        let elevations: Vec<(f64, f64)> = (0..beams)
            .map(|k| {
                let e = lidar.elevation(k);
                (e.cos(), e.sin())
            })
            .collect();
        // The ground return of each beam (the same in every column).
        let ground: Vec<f64> = elevations
            .iter()
            .map(|(_, s)| {
                if *s < -1e-6 {
                    lidar.height / -s
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let mut best: Vec<(f64, bool)> = Vec::with_capacity(beams * columns);
        for _ in 0..columns {
            best.extend(ground.iter().map(|g| (*g, false)));
        }
        for (_, b) in boxes {
            let (cx, cy) = b.centre;
            let reach = b.half.0.hypot(b.half.1);
            let dist = cx.hypot(cy);
            if dist <= reach + 0.1 || dist - reach > lidar.max_range {
                continue;
            }
            let centre = cy.atan2(cx);
            let half = (reach / dist).asin();
            let step = std::f64::consts::TAU / columns as f64;
            let n = (half / step).ceil() as i64 + 1;
            let j0 = lidar.column_of(centre) as i64;
            for dj in -n..=n {
                let j = (j0 + dj).rem_euclid(columns as i64) as usize;
                let a = lidar.azimuth(j);
                let (ca, sa) = (a.cos(), a.sin());
                for (k, (ce, se)) in elevations.iter().enumerate() {
                    let d = Vector3::new(ce * ca, ce * sa, *se);
                    if let Some(t) = b.hit(&origin, &d) {
                        let cell = &mut best[j * beams + k];
                        if t < cell.0 {
                            *cell = (t, true);
                        }
                    }
                }
            }
        }
        let range_noise = normal(self.config.range_sigma);
        let mut points = Vec::new();
        for j in 0..columns {
            let a = lidar.azimuth(j);
            if sectors.iter().any(|s| s.contains(a)) {
                continue;
            }
            let (ca, sa) = (a.cos(), a.sin());
            for (k, (ce, se)) in elevations.iter().enumerate() {
                let (t, object) = best[j * beams + k];
                if t > lidar.max_range {
                    continue;
                }
                let r = t + range_noise.sample(rng);
                points.push(LidarPoint {
                    x: (r * ce * ca) as f32,
                    y: (r * ce * sa) as f32,
                    z: (lidar.height + r * se) as f32,
                    intensity: if object { 0.6 } else { 0.1 },
                });
            }
        }
        encode(&lidar.id, &points)
    }

    fn render_camera(
        &self,
        cam: &PinholeCamera,
        boxes: &[(SceneObject, RayBox)],
        sectors: &[Sector],
        rng: &mut SimRng,
    ) -> Vec<CameraBox> {
        let c = &self.config;
        // Candidates: (depth, full box, clipped box, object).
        let mut seen: Vec<(f64, [f64; 4], [f64; 4], &SceneObject)> = Vec::new();
        for (o, b) in boxes {
            let azimuth = b.centre.1.atan2(b.centre.0);
            if sectors.iter().any(|s| s.contains(azimuth)) {
                continue;
            }
            let mut corners = Vec::with_capacity(8);
            for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let (lx, ly) = (sx * b.half.0, sy * b.half.1);
                let (x, y) = (
                    b.centre.0 + b.cos * lx - b.sin * ly,
                    b.centre.1 + b.sin * lx + b.cos * ly,
                );
                for z in [0.0, b.height] {
                    corners.push(cam.project(&Vector3::new(x, y, z)));
                }
            }
            let Some(corners) = corners.into_iter().collect::<Option<Vec<_>>>() else {
                continue;
            };
            let full = corners.iter().fold(
                [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ],
                |r, (u, v)| [r[0].min(*u), r[1].min(*v), r[2].max(*u), r[3].max(*v)],
            );
            let clipped = [
                full[0].max(0.0),
                full[1].max(0.0),
                full[2].min(cam.width),
                full[3].min(cam.height),
            ];
            if area(&clipped) < 0.3 * area(&full) || clipped[3] - clipped[1] < c.min_box_height_px {
                continue;
            }
            let depth =
                (Vector3::new(b.centre.0, b.centre.1, b.height / 2.0) - cam.translation).norm();
            seen.push((depth, full, clipped, o));
        }
        seen.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = Vec::new();
        let cue = |o: &SceneObject, depth: f64, rng: &mut SimRng| match o.route {
            Some(route) if depth <= c.signal_range => {
                drawn_signal(route, o.stop_runner, &c.noise, rng)
            }
            _ => TurnSignal::Unknown,
        };
        for (i, (depth, full, clipped, o)) in seen.iter().enumerate() {
            let covered: f64 = seen[..i]
                .iter()
                .map(|(_, near, _, _)| overlap(full, near))
                .sum::<f64>()
                / area(full).max(1e-9);
            if covered >= 0.6 || rng.random_bool(c.box_miss) {
                continue;
            }
            let (w, h) = (clipped[2] - clipped[0], clipped[3] - clipped[1]);
            let sx = normal(c.box_sigma_px + c.box_sigma_relative * w);
            let sy = normal(c.box_sigma_px + c.box_sigma_relative * h);
            let edges = [
                clipped[0] + sx.sample(rng),
                clipped[1] + sy.sample(rng),
                clipped[2] + sx.sample(rng),
                clipped[3] + sy.sample(rng),
            ];
            let turn_signal = cue(o, *depth, rng);
            if let Some(b) = image_box(cam, edges, o.class, rng.random_range(0.6..0.99)) {
                out.push(CameraBox { turn_signal, ..b });
            }
        }
        if rng.random_bool(c.box_false_positive) {
            let (w, h) = (rng.random_range(30.0..150.0), rng.random_range(30.0..120.0));
            let (u, v) = (
                rng.random_range(0.0..cam.width - w),
                rng.random_range(cam.height / 3.0..cam.height - h),
            );
            let class = if rng.random_bool(0.7) {
                ObjectClass::Car
            } else {
                ObjectClass::Pedestrian
            };
            if let Some(b) = image_box(cam, [u, v, u + w, v + h], class, rng.random_range(0.5..0.7))
            {
                out.push(b);
            }
        }
        out
    }
}

fn area(b: &[f64; 4]) -> f64 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

fn overlap(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    area(&[
        a[0].max(b[0]),
        a[1].max(b[1]),
        a[2].min(b[2]),
        a[3].min(b[3]),
    ])
}

/// A detection clipped to the image, if anything of it is left.
fn image_box(
    cam: &PinholeCamera,
    e: [f64; 4],
    class: ObjectClass,
    score: f64,
) -> Option<CameraBox> {
    let x_min = e[0].clamp(0.0, cam.width);
    let x_max = e[2].clamp(0.0, cam.width);
    let y_min = e[1].clamp(0.0, cam.height);
    let y_max = e[3].clamp(0.0, cam.height);
    (x_max - x_min >= 2.0 && y_max - y_min >= 2.0).then_some(CameraBox {
        class,
        score: score as f32,
        x_min: x_min as f32,
        y_min: y_min as f32,
        x_max: x_max as f32,
        y_max: y_max as f32,
        turn_signal: TurnSignal::Unknown,
    })
}

/// Points along the inbound lane of `road`, 2 to 40 m before its line, vehicle frame.
pub fn lane_samples(world: &World, road: Approach, pose: &VehiclePose) -> Vec<(f64, f64)> {
    let path = world.conflicts.path(road, Route::Straight);
    (0..=19)
        .map(|k| pose.to_vehicle(path.position(-2.0 - 2.0 * k as f64)))
        .collect()
}

/// The corners and centre of the crosswalk across `road`, vehicle frame.
pub fn crosswalk_corners(world: &World, road: Approach, pose: &VehiclePose) -> Vec<(f64, f64)> {
    let arm = world.layout.arm(road);
    let (near, far) = arm.crosswalk_band();
    let (lo, hi) = arm.crossing_span();
    let mut out = vec![pose.to_vehicle(arm.point((near + far) / 2.0, (lo + hi) / 2.0))];
    for along in [near, far] {
        for across in [lo, hi] {
            out.push(pose.to_vehicle(arm.point(along, across)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_hits_the_near_face_of_a_box() {
        let b = RayBox {
            centre: (10.0, 0.0),
            cos: 1.0,
            sin: 0.0,
            half: (2.25, 0.9),
            height: 1.5,
        };
        let o = Vector3::new(0.0, 0.0, 1.0);
        let t = b.hit(&o, &Vector3::new(1.0, 0.0, 0.0)).unwrap();
        assert!((t - 7.75).abs() < 1e-9, "{t}");
        // Over the roof: no hit.
        assert!(
            b.hit(&Vector3::new(0.0, 0.0, 2.0), &Vector3::new(1.0, 0.0, 0.0))
                .is_none()
        );
        // To the side: no hit.
        assert!(b.hit(&o, &Vector3::new(0.0, 1.0, 0.0)).is_none());
    }

    #[test]
    fn sectors_wrap_around_behind() {
        let s = Sector::spanning(&[(-10.0, 1.0), (-10.0, -1.0)], 0.0).unwrap();
        assert!(s.contains(PI) && s.contains(-PI + 0.05) && !s.contains(0.0));
        // Too wide a span is not a sector.
        assert!(Sector::spanning(&[(1.0, 10.0), (1.0, -10.0)], 0.0).is_none());
    }
}

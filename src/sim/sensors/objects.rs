//! A synthetic upstream perception stack: the simulated world rendered as the object list
//! a production stack would send, with the paper's noise (`--perception objects`).
//!
//! * positions: Gaussian noise along each vehicle's path, σ = 1 m, and across it, σ =
//!   0.2 m; pedestrians σ = 0.1 m; the covariance reported is the one applied;
//! * velocities: Gaussian noise, σ = 0.2 m/s per axis;
//! * occlusion: each approach's inbound lane and each crosswalk is hidden with probability
//!   15 % per frame, and what is on it is not reported; pedestrians who step out from
//!   behind an occlusion are not reported until they do;
//! * dropouts: with probability 2 % the frame carries no object list at all;
//! * turn signals: a compliant driver's matches their route with probability 0.8, a
//!   stop-runner's with 0.5;
//! * the road surface is reported correctly with probability 0.8.
//!
//! The ego's odometry is exact. Arrival order is not rendered: the perception stage
//! derives it from the positions, so position noise is what makes it uncertain.

use crate::intersection::{Approach, Route};
use crate::pomdp::right_of_way::NoiseConfig;
use crate::rng::{SimRng, noisy_reading};
use crate::sensors::{
    EgoState, Frame, ObjectClass, ObjectList, RoadSurface, TrackedObject, TurnSignal,
};
use crate::sim::World;
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Settings of [`SyntheticObjectStack`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SyntheticStackConfig {
    /// Position noise along a vehicle's path, metres (paper: 1).
    pub along_sigma: f64,
    /// Position noise across it, metres.
    pub across_sigma: f64,
    /// Pedestrian position noise, metres.
    pub pedestrian_sigma: f64,
    /// Velocity noise per axis, m/s.
    pub velocity_sigma: f64,
    /// Vehicles farther than this from their line are not reported, metres.
    pub range: f64,
    /// Occlusion, dropout, signal and road-surface rates (shared with the model).
    pub noise: NoiseConfig,
}

impl Default for SyntheticStackConfig {
    fn default() -> Self {
        SyntheticStackConfig {
            along_sigma: 1.0,
            across_sigma: 0.2,
            pedestrian_sigma: 0.1,
            velocity_sigma: 0.2,
            range: 50.0,
            noise: NoiseConfig::default(),
        }
    }
}

/// Renders object-list frames from the simulated world.
#[derive(Clone, Debug)]
pub struct SyntheticObjectStack {
    config: SyntheticStackConfig,
}

/// A zero-mean normal of standard deviation `sigma` (0 if it is not finite and positive).
pub(crate) fn normal(sigma: f64) -> Normal<f64> {
    let sigma = if sigma.is_finite() {
        sigma.max(0.0)
    } else {
        0.0
    };
    Normal::new(0.0, sigma).expect("a finite non-negative sigma")
}

fn signal_of(route: Route) -> TurnSignal {
    match route {
        Route::Straight => TurnSignal::Off,
        Route::Left => TurnSignal::Left,
        Route::Right => TurnSignal::Right,
    }
}

/// The turn signal a sensor reports for a driver taking `route`: right with the paper's
/// probability (a stop-runner's lower), else one of the two wrong ones.
pub(crate) fn drawn_signal(
    route: Route,
    stop_runner: bool,
    noise: &NoiseConfig,
    rng: &mut SimRng,
) -> TurnSignal {
    let right = if stop_runner {
        noise.runner_cue_correct
    } else {
        noise.cue_correct
    };
    if rng.random_bool(right) {
        signal_of(route)
    } else {
        let wrong: Vec<Route> = Route::ALL.iter().copied().filter(|r| *r != route).collect();
        signal_of(wrong[rng.random_range(0..2)])
    }
}

impl SyntheticObjectStack {
    /// A stack with `config`.
    pub fn new(config: SyntheticStackConfig) -> Self {
        SyntheticObjectStack { config }
    }

    /// The frame of `world` now, with vehicle 0 as the ego.
    pub fn render(&self, world: &World, rng: &mut SimRng) -> Frame {
        let c = &self.config;
        let noise = &c.noise;
        let ego = &world.vehicles[0];
        let ((ex, ey), (tx, ty)) = world.body_centre(0);
        let mut frame = Frame {
            timestamp_s: world.time,
            ego: EgoState {
                x: ex,
                y: ey,
                speed: ego.v,
                heading: ty.atan2(tx),
            },
            objects: None,
            cameras: Vec::new(),
            lidar: Vec::new(),
            road_surface: RoadSurface::Unknown,
        };
        if rng.random_bool(noise.dropout) {
            return frame;
        }
        let mut list = ObjectList::default();
        for road in Approach::ALL {
            if rng.random_bool(noise.occlusion) {
                list.occluded_approaches.push(road);
            }
        }
        for road in Approach::ALL {
            if rng.random_bool(noise.occlusion) {
                list.occluded_crosswalks.push(road);
            }
        }
        let (along, across, vel) = (
            normal(c.along_sigma),
            normal(c.across_sigma),
            normal(c.velocity_sigma),
        );
        for (i, v) in world.vehicles.iter().enumerate().skip(1) {
            // A vehicle is hidden while its inbound lane is (before it enters the box).
            let hidden = v.entered_at.is_none() && list.occluded_approaches.contains(&v.approach);
            if v.cleared() || hidden || v.distance_to_line() > c.range {
                continue;
            }
            let ((x, y), (tx, ty)) = world.body_centre(i);
            let (a, b) = (along.sample(rng), across.sample(rng));
            let turn_signal = drawn_signal(v.route, v.stop_runner, noise, rng);
            let (vx, vy) = (v.v * tx + vel.sample(rng), v.v * ty + vel.sample(rng));
            let (sa, sc) = (c.along_sigma.powi(2), c.across_sigma.powi(2));
            list.objects.push(TrackedObject {
                id: i as u64,
                class: v.class(),
                x: x + a * tx - b * ty,
                y: y + a * ty + b * tx,
                vx,
                vy,
                heading: ty.atan2(tx),
                covariance: vec![
                    sa * tx * tx + sc * ty * ty,
                    (sa - sc) * tx * ty,
                    (sa - sc) * tx * ty,
                    sa * ty * ty + sc * tx * tx,
                ],
                turn_signal,
                length: Some(v.length),
                width: Some(v.width()),
                existence_probability: None,
            });
        }
        let ped = normal(c.pedestrian_sigma);
        for (p, person) in world.pedestrians.iter().enumerate() {
            let stepped_out = world.pedestrian_on_crosswalk(p) || person.walked > 0.0;
            if (person.occluded_until_start && !stepped_out)
                || list.occluded_crosswalks.contains(&person.road)
            {
                continue;
            }
            let (x, y) = world.pedestrian_position(p);
            let var = c.pedestrian_sigma.powi(2);
            list.objects.push(TrackedObject {
                id: 1000 + p as u64,
                class: ObjectClass::Pedestrian,
                x: x + ped.sample(rng),
                y: y + ped.sample(rng),
                vx: 0.0,
                vy: 0.0,
                heading: 0.0,
                covariance: vec![var, 0.0, 0.0, var],
                turn_signal: TurnSignal::Unknown,
                length: None,
                width: None,
                existence_probability: None,
            });
        }
        let slippery = noisy_reading(world.slippery, noise.road_hint_correct, rng);
        list.road_surface = if slippery {
            RoadSurface::Slippery
        } else {
            RoadSurface::Dry
        };
        frame.objects = Some(list);
        frame
    }
}

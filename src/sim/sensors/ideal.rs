//! The noise-model perception path (`--perception ideal`): the POMDP observation drawn
//! straight from the simulator's true state with the paper's noise, no sensors involved.
//!
//! * positions: Gaussian noise, σ = 1 m, on each vehicle's distance along its path, then
//!   binned into zones; vehicles beyond the sensing range are not seen;
//! * arrival order: each vehicle's arrival step is off by ±1 step with probability
//!   `1 − order_correct`;
//! * occlusion: each approach and crosswalk is hidden with probability 15 % per frame;
//!   pedestrians who step out from behind an occlusion are invisible until they do;
//! * dropouts: the whole frame is lost with probability 2 %;
//! * turn signals: a compliant driver's signal matches their route with probability 0.8,
//!   a stop-runner's with 0.5;
//! * the road-condition hint is right with probability 0.8.

use crate::intersection::zones::{approaching, zone_of};
use crate::pomdp::right_of_way::{
    Agent, CrosswalkView, Cue, NoiseConfig, Order, RowModel, RowObservation, VEHICLE_SLOTS,
    VehicleView,
};
use crate::rng::{SimRng, noisy_reading};
use crate::sim::World;
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Settings of [`IdealPerception`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdealPerceptionConfig {
    /// Standard deviation of the position noise, metres. Paper: 1.
    pub position_sigma: f64,
    /// Vehicles farther than this from their line are not seen, metres. Default 50.
    pub range: f64,
    /// The probabilities shared with the model's observation model.
    pub noise: NoiseConfig,
}

impl Default for IdealPerceptionConfig {
    fn default() -> Self {
        IdealPerceptionConfig {
            position_sigma: 1.0,
            range: 50.0,
            noise: NoiseConfig::default(),
        }
    }
}

/// Draws the POMDP observation from the true world.
#[derive(Clone, Debug)]
pub struct IdealPerception {
    config: IdealPerceptionConfig,
    position: Normal<f64>,
}

impl IdealPerception {
    /// A perception path with `config` (σ must be finite and non-negative).
    pub fn new(config: IdealPerceptionConfig) -> Self {
        let sigma = if config.position_sigma.is_finite() {
            config.position_sigma.max(0.0)
        } else {
            1.0
        };
        IdealPerception {
            position: Normal::new(0.0, sigma).expect("a finite non-negative sigma"),
            config,
        }
    }

    /// Time `t` in the model's steps (arrival steps).
    fn step_of(model: &RowModel, t: f64) -> u8 {
        (t / model.config.step_seconds).floor().clamp(0.0, 250.0) as u8
    }

    /// The observation of `world` for the session `model` describes.
    pub fn observe(&self, world: &World, model: &RowModel, rng: &mut SimRng) -> RowObservation {
        let noise = &self.config.noise;
        let ego = &world.vehicles[0];
        let mut obs = RowObservation {
            ego: Agent {
                zone: zone_of(ego.s, world.path(0)),
                moving: !ego.stopped(),
                stopped_once: ego.stopped_at_line,
                arrival: ego.arrived_at.map(|t| Self::step_of(model, t)),
            },
            vehicles: [VehicleView::Absent; VEHICLE_SLOTS],
            crosswalks: [CrosswalkView::Clear; 2],
            slippery_hint: false,
            dropout: rng.random_bool(noise.dropout),
        };
        if obs.dropout {
            obs.vehicles = [VehicleView::Occluded; VEHICLE_SLOTS];
            obs.crosswalks = [CrosswalkView::Occluded; 2];
            return obs;
        }
        let ego_arrival = ego.arrived_at.map(|t| Self::step_of(model, t));
        for (i, v) in world.vehicles.iter().enumerate().skip(1) {
            let Some(k) = model.slot_of(v.approach) else {
                continue;
            };
            if v.cleared() {
                continue;
            }
            if rng.random_bool(noise.occlusion) {
                obs.vehicles[k] = VehicleView::Occluded;
                continue;
            }
            if v.distance_to_line() > self.config.range {
                continue;
            }
            let s = v.s + self.position.sample(rng);
            let zone = zone_of(s, world.path(i));
            let moving = noisy_reading(!v.stopped(), noise.motion_correct, rng);
            let right = if v.stop_runner {
                noise.runner_cue_correct
            } else {
                noise.cue_correct
            };
            let cue = Cue::sampled(v.route, right, rng);
            let arrival = v.arrived_at.map(|t| {
                let step = Self::step_of(model, t) as i32;
                let u: f64 = rng.random::<f64>();
                let err = if u < noise.order_correct {
                    0
                } else if u < (1.0 + noise.order_correct) / 2.0 {
                    -1
                } else {
                    1
                };
                (step + err).clamp(0, 250) as u8
            });
            let order = Order::between(arrival, ego_arrival);
            let braking = v.accel < -0.5;
            let approaching = !v.stopped() && approaching(s);
            let decelerating = if approaching {
                noisy_reading(braking, noise.braking_correct, rng)
            } else {
                rng.random_bool(noise.braking_elsewhere)
            };
            // Arrivals are exact here: nobody's turn is misread, so none is waived.
            obs.vehicles[k] = VehicleView::Seen {
                zone,
                moving,
                decelerating,
                cue,
                order,
                yielding: false,
            };
        }
        let roads = [
            model.context.ego_approach,
            model.context.ego_route.exit(model.context.ego_approach),
        ];
        for (c, road) in roads.iter().enumerate() {
            if rng.random_bool(noise.occlusion) {
                obs.crosswalks[c] = CrosswalkView::Occluded;
                continue;
            }
            let occupied = world
                .pedestrians
                .iter()
                .enumerate()
                .any(|(p, ped)| ped.road == *road && world.pedestrian_on_crosswalk(p));
            obs.crosswalks[c] = if occupied {
                CrosswalkView::Occupied
            } else {
                CrosswalkView::Clear
            };
        }
        obs.slippery_hint = noisy_reading(world.slippery, noise.road_hint_correct, rng);
        obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::right_of_way::{RowConfig, RowContext};
    use crate::rng::rng_from_seed;
    use crate::sim::scenario::{GeneratorConfig, generate};
    use crate::sim::{SimConfig, Simulation};

    #[test]
    fn the_noise_rates_are_the_papers() {
        let sc = generate(&GeneratorConfig::default(), 5, 1, false);
        let sim = Simulation::new(&sc, SimConfig::default());
        let model = RowModel::new(
            RowContext {
                control: sc.control,
                ego_approach: sc.ego_approach,
                ego_route: sc.ego_route,
            },
            RowConfig::default(),
        );
        let p = IdealPerception::new(IdealPerceptionConfig::default());
        let mut rng = rng_from_seed(1);
        let n = 20_000;
        let obs: Vec<RowObservation> = (0..n)
            .map(|_| p.observe(&sim.world, &model, &mut rng))
            .collect();
        let dropouts = obs.iter().filter(|o| o.dropout).count() as f64 / n as f64;
        assert!((dropouts - 0.02).abs() < 0.005, "{dropouts}");
        let frames: Vec<&RowObservation> = obs.iter().filter(|o| !o.dropout).collect();
        let occluded = frames
            .iter()
            .filter(|o| o.crosswalks[0] == CrosswalkView::Occluded)
            .count() as f64
            / frames.len() as f64;
        assert!((occluded - 0.15).abs() < 0.01, "{occluded}");
        assert!(frames.iter().all(|o| o.ego == obs[0].ego));
    }
}

//! One scenario in closed loop: the world advanced in small time steps, the other agents
//! acting on their own, the ego driver acting on the recommendations it is given.

use super::agents::{DriverConfig, EgoDriver, free_to_go, other_driver_accel};
use super::scenario::Scenario;
use super::world::{CAR_LENGTH, Kinematics, Pedestrian, Vehicle, World};
use crate::intersection::{ConflictTable, Layout};
use crate::pomdp::right_of_way::RowAction;
use serde::{Deserialize, Serialize};

/// The time cap of the varied and stress suites, seconds: long enough to tell a deadlock
/// from a slow queue (whatever the oracle clears within 40 s is cleared within 60 s).
pub const DEADLOCK_TIME_CAP_S: f64 = 60.0;

/// Settings of the closed loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Simulation (and sensor frame) step, seconds. Default 0.1 (10 Hz).
    pub dt: f64,
    /// Seconds between decisions. Default 1.0.
    pub decision_interval: f64,
    /// Scored decision steps per scenario (the paper's horizon). Default 12.
    pub scored_steps: usize,
    /// The loop stops here even if someone has not cleared, seconds. Default 40.
    pub time_cap: f64,
    /// The ego driver.
    pub driver: DriverConfig,
    /// Dimensions.
    pub layout: Layout,
    /// Vehicle limits.
    pub kinematics: Kinematics,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.1,
            decision_interval: 1.0,
            scored_steps: 12,
            time_cap: 40.0,
            driver: DriverConfig::default(),
            layout: Layout::default(),
            kinematics: Kinematics::default(),
        }
    }
}

/// A whole-hertz frame rate the closed loop cannot run at: its 10 Hz step allows 1, 2, 5
/// or 10 frames a second.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("frame rate {0} Hz: the simulator's 10 Hz step allows 1, 2, 5 or 10")]
pub struct UnsupportedFrameRate(pub u64);

impl SimConfig {
    /// These settings deciding `hz` times a second (a frame every `10 / hz` steps); the
    /// one rule for the suite's and the load client's `--frame-rate`.
    pub fn at_frame_rate(mut self, hz: u64) -> Result<Self, UnsupportedFrameRate> {
        if hz == 0 || 10 % hz != 0 {
            return Err(UnsupportedFrameRate(hz));
        }
        self.decision_interval = 1.0 / hz as f64;
        Ok(self)
    }
}

/// A running scenario.
#[derive(Clone, Debug)]
pub struct Simulation {
    /// The world.
    pub world: World,
    /// The ego's driver.
    pub driver: EgoDriver,
    /// Settings.
    pub config: SimConfig,
}

impl Simulation {
    /// The world at time 0: every vehicle placed on its approach so that at cruise speed
    /// it reaches its line at its scenario arrival time.
    pub fn new(scenario: &Scenario, mut config: SimConfig) -> Self {
        config.layout = scenario.layout(&config.layout);
        if let Some(interval) = scenario.decision_interval.filter(|i| *i > 0.0) {
            config.decision_interval = interval;
        }
        let mut vehicles = vec![Vehicle {
            id: 0,
            approach: scenario.ego_approach,
            route: scenario.ego_route,
            s: -scenario.ego_arrival * scenario.ego_cruise,
            v: scenario.ego_cruise,
            cruise: scenario.ego_cruise,
            stop_runner: false,
            arrived_at: None,
            stopped_at_line: false,
            entered_at: None,
            cleared_at: None,
            free_arrival: scenario.ego_arrival,
            accel: 0.0,
            length: CAR_LENGTH,
            profile: Default::default(),
            free_since: None,
        }];
        for (k, o) in scenario.others.iter().enumerate() {
            vehicles.push(Vehicle {
                id: k + 1,
                approach: o.approach,
                route: o.route,
                s: -o.arrival * o.cruise,
                v: o.cruise,
                cruise: o.cruise,
                stop_runner: o.stop_runner,
                arrived_at: None,
                stopped_at_line: false,
                entered_at: None,
                cleared_at: None,
                free_arrival: o.arrival,
                accel: 0.0,
                length: o.length.unwrap_or(CAR_LENGTH),
                profile: o.profile,
                free_since: None,
            });
        }
        let pedestrians = scenario
            .pedestrians
            .iter()
            .map(|p| Pedestrian {
                road: p.road,
                start: p.start,
                speed: p.speed,
                from_right: p.from_right,
                occluded_until_start: p.occluded_until_start,
                walked: 0.0,
            })
            .collect();
        let world = World {
            time: 0.0,
            conflicts: ConflictTable::new(&config.layout),
            layout: config.layout.clone(),
            control: scenario.control,
            slippery: scenario.slippery,
            kinematics: config.kinematics.clone(),
            vehicles,
            pedestrians,
            collisions: Vec::new(),
            near_misses: Vec::new(),
        };
        Simulation {
            world,
            driver: EgoDriver::new(config.driver.clone()),
            config,
        }
    }

    /// Hands the ego driver a recommendation now.
    pub fn recommend(&mut self, action: RowAction) {
        self.driver.recommend(self.world.time, action);
    }

    /// Advances the world by one step of `dt`.
    pub fn step(&mut self) {
        let dt = self.config.dt;
        let n = self.world.vehicles.len();
        let mut accels = Vec::with_capacity(n);
        for i in 1..n {
            let free = free_to_go(&self.world, i);
            let now = self.world.time;
            let v = &mut self.world.vehicles[i];
            v.free_since = if free {
                v.free_since.or(Some(now))
            } else {
                None
            };
        }
        accels.push(self.driver.accel(&self.world));
        for i in 1..n {
            accels.push(other_driver_accel(&self.world, i));
        }
        for (i, a) in accels.into_iter().enumerate() {
            self.world.move_vehicle(i, a, dt);
        }
        self.world.move_pedestrians(dt);
        self.world.time += dt;
        self.world.detect_encounters();
    }

    /// Advances the world to the next decision time.
    pub fn run_interval(&mut self) {
        let steps = (self.config.decision_interval / self.config.dt).round() as usize;
        for _ in 0..steps {
            self.step();
        }
    }

    /// Whether the loop is over: everyone cleared, or the time cap reached.
    pub fn finished(&self) -> bool {
        self.world.all_cleared() || self.world.time >= self.config.time_cap - 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::{GeneratorConfig, generate};

    /// The divisors of 10 Hz set the interval; any other rate, 0 included, is refused.
    #[test]
    fn a_frame_rate_must_divide_the_ten_hertz_step() {
        for hz in [1, 2, 5, 10] {
            let config = SimConfig::default().at_frame_rate(hz).unwrap();
            assert_eq!(config.decision_interval, 1.0 / hz as f64);
        }
        for hz in [0, 3, 4, 20, u64::MAX] {
            assert_eq!(
                SimConfig::default().at_frame_rate(hz),
                Err(UnsupportedFrameRate(hz))
            );
        }
    }

    /// With the ego always told GO and nobody else around, it crosses without incident.
    #[test]
    fn a_lone_ego_told_go_clears() {
        let mut sc = generate(&GeneratorConfig::default(), 3, 0, false);
        sc.others.clear();
        sc.pedestrians.clear();
        let mut sim = Simulation::new(&sc, SimConfig::default());
        while !sim.finished() {
            sim.recommend(RowAction::Go);
            sim.run_interval();
        }
        assert!(sim.world.all_cleared());
        assert!(sim.world.collisions.is_empty());
        assert!(sim.world.time < 15.0);
    }

    /// Compliant drivers left alone never collide with each other, in either control.
    #[test]
    fn compliant_traffic_sorts_itself_out() {
        let cfg = GeneratorConfig {
            stop_runner: 0.0,
            ..GeneratorConfig::default()
        };
        let mut cleared = 0;
        for i in 0..200 {
            let mut sc = generate(&cfg, 11, i, false);
            sc.pedestrians.clear();
            // The ego waits far back and out of the way: told STOP throughout.
            sc.ego_arrival = 30.0;
            let mut sim = Simulation::new(&sc, SimConfig::default());
            while sim.world.time < 30.0 {
                sim.recommend(RowAction::Stop);
                sim.run_interval();
            }
            let others_collided = sim
                .world
                .collisions
                .iter()
                .filter(|e| !e.involves_ego())
                .count();
            assert_eq!(others_collided, 0, "scenario {i}: {:?}", sc.describe());
            cleared += sim.world.vehicles[1..].iter().all(|v| v.cleared()) as usize;
        }
        assert_eq!(cleared, 200, "everyone else got through");
    }

    /// At the varied suite's junctions too, with queues and long vehicles, compliant
    /// drivers left alone never collide and all get through.
    #[test]
    fn compliant_traffic_sorts_itself_out_at_varied_junctions() {
        let cfg = GeneratorConfig {
            stop_runner: 0.0,
            ..GeneratorConfig::default()
        };
        for i in 0..200 {
            let mut sc = crate::sim::varied::generate_varied(&cfg, 12, i, false);
            sc.pedestrians.clear();
            sc.ego_arrival = 40.0;
            let mut sim = Simulation::new(&sc, SimConfig::default());
            while sim.world.time < 40.0 {
                sim.recommend(RowAction::Stop);
                sim.run_interval();
            }
            let collided: Vec<_> = sim
                .world
                .collisions
                .iter()
                .filter(|e| !e.involves_ego())
                .collect();
            assert!(
                collided.is_empty(),
                "scenario {i}: {} {collided:?}",
                sc.describe()
            );
            let stuck: Vec<usize> = (1..sim.world.vehicles.len())
                .filter(|&k| !sim.world.vehicles[k].cleared())
                .collect();
            assert!(
                stuck.is_empty(),
                "scenario {i}: {} {stuck:?}",
                sc.describe()
            );
        }
    }
}

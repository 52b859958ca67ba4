//! What the road users want to do: the other drivers (compliant or stop-runners), and the
//! simulated ego driver who follows the latest recommendation after a reaction time.
//! Pedestrians simply walk (see [`super::world::World::move_pedestrians`]).

use super::drivers::Behaviour;
use super::rules::{committed, may_proceed, must_yield_to};
use super::world::{Vehicle, World, braking_to_stop_in};
use crate::pomdp::right_of_way::RowAction;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Speed compliant drivers slow to near an uncontrolled intersection, m/s.
pub const UNCONTROLLED_APPROACH_SPEED: f64 = 5.0;
/// Distance from the line at which they start slowing to it, metres.
pub const SLOW_ZONE: f64 = 15.0;
/// Seconds everyone has waited at the line before the lowest approach goes first (breaks
/// the four-way "yield to the right" deadlock).
pub const DEADLOCK_WAIT: f64 = 3.0;
/// Where a vehicle stops, metres before its line.
pub const STOP_SHORT: f64 = 0.3;

/// Acceleration that holds `v` at `target`.
fn toward(v: f64, target: f64, accel: f64, brake: f64) -> f64 {
    if v < target {
        accel.min((target - v) * 2.0)
    } else {
        -brake.min((v - target) * 2.0)
    }
}

/// Acceleration that stops vehicle `i` at its line (or holds it there), else keeps it
/// rolling at `speed`.
fn stop_at_line(world: &World, i: usize, speed: f64) -> f64 {
    let v = &world.vehicles[i];
    let k = &world.kinematics;
    let gap = v.distance_to_line() - stop_point(v);
    // A creeper that has made its stop rolls on to its line at a walking pace.
    let speed = match v.profile.behaviour {
        Behaviour::Creeper { .. } if v.stopped_at_line => speed.min(CREEP_SPEED),
        _ => speed,
    };
    match braking_to_stop_in(v.v, gap, k.comfort_brake) {
        Some(a) => a,
        None => toward(v.v, speed, k.accel, k.comfort_brake),
    }
}

/// Speed a creeper rolls at, m/s.
const CREEP_SPEED: f64 = 1.0;

/// Where before its line (metres; negative: past it) a driver comes to rest: the paper's
/// [`STOP_SHORT`], a late braker past the line, a creeper short of it until it has
/// stopped once, then at the line.
fn stop_point(v: &Vehicle) -> f64 {
    match v.profile.behaviour {
        Behaviour::Creeper { creep_m } if !v.stopped_at_line => STOP_SHORT + creep_m,
        _ => v.profile.stop_short(STOP_SHORT),
    }
}

/// Whether vehicle `i` is part of a wait that nobody breaks: it and everyone it yields to
/// are stopped at their lines, and have been for [`DEADLOCK_WAIT`].
fn deadlocked(world: &World, i: usize) -> bool {
    let waiting = |j: usize| {
        let v = &world.vehicles[j];
        v.stopped()
            && v.distance_to_line() < 2.0
            && v.arrived_at.is_some_and(|t| world.time - t > DEADLOCK_WAIT)
    };
    if !waiting(i) {
        return false;
    }
    let blockers: Vec<usize> = (0..world.vehicles.len())
        .filter(|&j| must_yield_to(world, i, j))
        .collect();
    !blockers.is_empty()
        && blockers.iter().all(|&j| waiting(j))
        && blockers
            .iter()
            .all(|&j| world.vehicles[j].approach.index() > world.vehicles[i].approach.index())
}

/// The acceleration another (non-ego) driver wants: what the rules ask, and never closer
/// to the vehicle ahead on its approach than the intelligent driver model allows.
pub fn other_driver_accel(world: &World, i: usize) -> f64 {
    let wanted = rule_accel(world, i);
    match following_accel(world, i) {
        Some(follow) => wanted.min(follow),
        None => wanted,
    }
}

/// Following distance at a standstill, metres (the time headway is the driver's own).
const STANDSTILL_GAP: f64 = 2.0;

/// The intelligent driver model's acceleration behind the nearest vehicle ahead on the
/// same approach (queued for the line, or through the junction on its heels), if any is
/// within 60 m.
fn following_accel(world: &World, i: usize) -> Option<f64> {
    let v = &world.vehicles[i];
    let k = &world.kinematics;
    let leader = world
        .vehicles
        .iter()
        .filter(|o| o.id != v.id && o.approach == v.approach && o.s > v.s && !o.cleared())
        .min_by(|a, b| a.s.total_cmp(&b.s))?;
    let gap = leader.s - leader.length - v.s;
    if gap > 60.0 {
        return None;
    }
    if gap <= 0.5 {
        return Some(-world.max_brake());
    }
    let wanted_gap = STANDSTILL_GAP
        + (v.v * v.profile.headway_s
            + v.v * (v.v - leader.v) / (2.0 * (k.accel * k.comfort_brake).sqrt()))
        .max(0.0);
    let free = 1.0 - (v.v / v.cruise.max(1.0)).powi(4);
    Some(k.accel * (free - (wanted_gap / gap).powi(2)))
}

/// A driver below this speed moves off only after its reaction time, m/s.
const STOPPED_SPEED_OF_START: f64 = 1.0;

/// Whether the rules let another driver `i` go now (or its patience has run out): no one
/// it must yield to, its stop made where it must stop.
pub fn free_to_go(world: &World, i: usize) -> bool {
    let v = &world.vehicles[i];
    if let Behaviour::Impatient { patience_s } = v.profile.behaviour
        && v.stopped_at_line
        && v.arrived_at.is_some_and(|t| world.time - t > patience_s)
    {
        return true;
    }
    let must_stop = world.must_stop(v.approach) && !v.stopped_at_line;
    (may_proceed(world, i) || deadlocked(world, i)) && !must_stop
}

/// The acceleration the rules of the road ask of another driver.
fn rule_accel(world: &World, i: usize) -> f64 {
    let v = &world.vehicles[i];
    let k = &world.kinematics;
    if v.stop_runner || committed(world, v) {
        return toward(v.v, v.cruise, k.accel, k.comfort_brake);
    }
    // Free to go, and past its reaction time since (a driver moving already needs none).
    let reacted = v.v > STOPPED_SPEED_OF_START
        || v.free_since
            .is_some_and(|t| world.time - t + 1e-9 >= v.profile.reaction_s);
    let go = free_to_go(world, i) && reacted;
    if go {
        // Through an unsigned arm drivers roll at the approach speed.
        let slow =
            world.control.slows_at(&world.layout, v.approach) && v.distance_to_line() < SLOW_ZONE;
        let target = if slow {
            UNCONTROLLED_APPROACH_SPEED.min(v.cruise)
        } else {
            v.cruise
        };
        return toward(v.v, target, k.accel, k.comfort_brake);
    }
    stop_at_line(world, i, v.cruise)
}

/// Settings of the simulated ego driver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriverConfig {
    /// Seconds between a recommendation and the driver acting on it. Default 0.5.
    pub reaction_time: f64,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig { reaction_time: 0.5 }
    }
}

/// The ego's driver: acts on the latest recommendation that is at least one reaction time
/// old. Before the first one takes effect the driver approaches cautiously (as on YIELD).
#[derive(Clone, Debug)]
pub struct EgoDriver {
    config: DriverConfig,
    pending: VecDeque<(f64, RowAction)>,
    active: RowAction,
}

impl EgoDriver {
    /// A driver with `config`.
    pub fn new(config: DriverConfig) -> Self {
        EgoDriver {
            config,
            pending: VecDeque::new(),
            active: RowAction::Yield,
        }
    }

    /// Hands the driver a recommendation at time `t`.
    pub fn recommend(&mut self, t: f64, action: RowAction) {
        self.pending.push_back((t, action));
    }

    /// The recommendation the driver follows at time `t`.
    pub fn active(&mut self, t: f64) -> RowAction {
        while let Some(&(issued, a)) = self.pending.front() {
            if t + 1e-9 < issued + self.config.reaction_time {
                break;
            }
            self.active = a;
            self.pending.pop_front();
        }
        self.active
    }

    /// The acceleration the driver applies to the ego (vehicle 0) at the world's time.
    pub fn accel(&mut self, world: &World) -> f64 {
        let action = self.active(world.time);
        let v = &world.vehicles[0];
        let k = &world.kinematics;
        match action {
            RowAction::Go => toward(v.v, v.cruise, k.accel, k.comfort_brake),
            // Once past the line the only safe way to yield is to keep clearing.
            RowAction::Yield if v.s >= 0.0 => toward(v.v, v.cruise, k.accel, k.comfort_brake),
            RowAction::Yield => stop_at_line(world, 0, UNCONTROLLED_APPROACH_SPEED),
            RowAction::Stop => {
                let gap = v.distance_to_line() - STOP_SHORT;
                let needed = if gap > 0.0 {
                    v.v * v.v / (2.0 * gap)
                } else {
                    f64::INFINITY
                };
                if needed <= world.max_brake() {
                    braking_to_stop_in(v.v, gap, 0.0).unwrap_or(0.0)
                } else {
                    -world.max_brake()
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_driver_reacts_after_the_reaction_time() {
        let mut d = EgoDriver::new(DriverConfig { reaction_time: 0.5 });
        assert_eq!(d.active(0.0), RowAction::Yield);
        d.recommend(1.0, RowAction::Go);
        assert_eq!(d.active(1.2), RowAction::Yield);
        assert_eq!(d.active(1.5), RowAction::Go);
        d.recommend(2.0, RowAction::Stop);
        d.recommend(2.1, RowAction::Go);
        assert_eq!(d.active(2.55), RowAction::Stop);
        assert_eq!(d.active(2.7), RowAction::Go);
    }
}

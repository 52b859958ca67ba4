//! The closed-loop world: vehicles on their paths, pedestrians on crosswalks, kinematics,
//! and collision and near-miss detection.
//!
//! Vehicles move along their [`Path`] with bounded acceleration; what each wants to do is
//! decided by [`super::agents`]. Vehicle 0 is the ego. Collisions are centre distances below
//! [`VEHICLE_COLLISION_DISTANCE`] (vehicle–vehicle) or [`PEDESTRIAN_COLLISION_DISTANCE`]
//! (vehicle–pedestrian); a near miss is a pair that comes within twice that without
//! colliding while at least one of them moves.

use super::drivers::DriverProfile;
use crate::intersection::{
    ARRIVAL_ZONE, Approach, ConflictTable, Control, Layout, Path, Route, STOPPED_SPEED,
};
use crate::sensors::ObjectClass;
use serde::{Deserialize, Serialize};

/// Centre distance below which two vehicles collide, metres.
pub const VEHICLE_COLLISION_DISTANCE: f64 = 2.0;
/// Centre distance below which a vehicle hits a pedestrian, metres.
pub const PEDESTRIAN_COLLISION_DISTANCE: f64 = 1.5;

/// Length of the simulator's cars, metres (their width is [`CAR_WIDTH`]).
pub const CAR_LENGTH: f64 = 4.5;
/// Width of the simulator's cars, metres.
pub const CAR_WIDTH: f64 = 1.8;

/// Kinematic limits of the vehicles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    /// Acceleration, m/s². Default 2.0.
    pub accel: f64,
    /// Comfortable braking, m/s². Default 3.0.
    pub comfort_brake: f64,
    /// Hardest braking on a dry road, m/s². Default 6.0.
    pub max_brake: f64,
    /// Hardest braking on a slippery road, m/s². Default 3.0.
    pub slippery_max_brake: f64,
    /// Speed limit inside the box for turning vehicles, m/s. Default 5.0.
    pub turn_speed: f64,
}

impl Default for Kinematics {
    fn default() -> Self {
        Kinematics {
            accel: 2.0,
            comfort_brake: 3.0,
            max_brake: 6.0,
            slippery_max_brake: 3.0,
            turn_speed: 5.0,
        }
    }
}

/// One vehicle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Vehicle {
    /// Index in the world; 0 is the ego.
    pub id: usize,
    /// Where it comes from.
    pub approach: Approach,
    /// Where it goes (hidden from the ego for the others).
    pub route: Route,
    /// Arc length along its path (0 at the stop line).
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// Speed it cruises at.
    pub cruise: f64,
    /// A driver who ignores stop signs and right of way.
    pub stop_runner: bool,
    /// When it arrived at the line (stopped within the arrival zone, or crossed the line).
    pub arrived_at: Option<f64>,
    /// Whether it has come to a full stop at the line (what an all-way stop requires).
    pub stopped_at_line: bool,
    /// When its front crossed the stop line.
    pub entered_at: Option<f64>,
    /// When it cleared the intersection.
    pub cleared_at: Option<f64>,
    /// When it would reach the line at cruise speed with no one in the way.
    pub free_arrival: f64,
    /// Its acceleration over the last step, m/s².
    pub accel: f64,
    /// Length of its body, metres; `s` is its front.
    pub length: f64,
    /// How its driver behaves (the ego's: the paper's).
    pub profile: DriverProfile,
    /// Since when the rules have let it go, seconds (for its reaction time).
    pub free_since: Option<f64>,
}

impl Vehicle {
    /// Distance to the stop line (negative once past it).
    pub fn distance_to_line(&self) -> f64 {
        -self.s
    }

    /// Whether it has cleared.
    pub fn cleared(&self) -> bool {
        self.cleared_at.is_some()
    }

    /// How far past its line it comes to rest when it stops, metres (a late braker's
    /// overshoot; 0 for everyone else).
    pub fn overshoot(&self) -> f64 {
        (-self.profile.stop_short(0.0)).max(0.0)
    }

    /// Whether it is (nearly) stopped.
    pub fn stopped(&self) -> bool {
        self.v < STOPPED_SPEED
    }

    /// What it is, by its length: a bicycle up to 2.5 m, a car up to 5.5 m, a van or truck
    /// up to 9 m, a bus or articulated truck beyond (the class sensors and stacks report).
    pub fn class(&self) -> ObjectClass {
        if self.length <= 2.5 {
            ObjectClass::Bicycle
        } else if self.length <= 5.5 {
            ObjectClass::Car
        } else if self.length <= 9.0 {
            ObjectClass::Truck
        } else {
            ObjectClass::Bus
        }
    }

    /// Width of its body, metres, by its class.
    pub fn width(&self) -> f64 {
        match self.class() {
            ObjectClass::Bicycle => 0.6,
            ObjectClass::Car => CAR_WIDTH,
            ObjectClass::Truck => 2.5,
            _ => 2.55,
        }
    }
}

/// A pedestrian crossing the road `road` on its crosswalk.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pedestrian {
    /// Which crosswalk.
    pub road: Approach,
    /// When they step onto the crosswalk, seconds.
    pub start: f64,
    /// Walking speed, m/s.
    pub speed: f64,
    /// Whether they start on the side to the right of inbound traffic (else the left).
    pub from_right: bool,
    /// Whether the ego's sensors cannot see them until they step out (hidden by a
    /// parked vehicle or a building).
    pub occluded_until_start: bool,
    /// Metres walked along the crosswalk.
    pub walked: f64,
}

impl Pedestrian {
    /// Whether they are on the crosswalk at time `t` (between stepping on and off).
    pub fn on_crosswalk(&self, t: f64, crossing_length: f64) -> bool {
        t >= self.start && self.walked < crossing_length
    }
}

/// A collision or near miss between two parties.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Encounter {
    /// When it happened (first contact, or closest approach for a near miss).
    pub time: f64,
    /// The vehicle.
    pub vehicle: usize,
    /// The other vehicle, or `None` for a pedestrian.
    pub other_vehicle: Option<usize>,
    /// The pedestrian, if it was one.
    pub pedestrian: Option<usize>,
    /// Closest centre distance, metres.
    pub distance: f64,
}

impl Encounter {
    /// Whether the ego is one of the parties.
    pub fn involves_ego(&self) -> bool {
        self.vehicle == 0 || self.other_vehicle == Some(0)
    }
}

/// The state of the whole intersection.
#[derive(Clone, Debug)]
pub struct World {
    /// Simulated time, seconds.
    pub time: f64,
    /// Dimensions.
    pub layout: Layout,
    /// Paths and conflicts.
    pub conflicts: ConflictTable,
    /// Sign control.
    pub control: Control,
    /// Whether the road is slippery (longer braking).
    pub slippery: bool,
    /// Limits.
    pub kinematics: Kinematics,
    /// Vehicles; 0 is the ego.
    pub vehicles: Vec<Vehicle>,
    /// Pedestrians.
    pub pedestrians: Vec<Pedestrian>,
    /// Collisions so far (one per pair).
    pub collisions: Vec<Encounter>,
    /// Near misses so far (one per pair, closest approach).
    pub near_misses: Vec<Encounter>,
}

impl World {
    /// Length of the crosswalk across `road` (the road's width plus a kerb margin each
    /// side).
    pub fn crossing_length(&self, road: Approach) -> f64 {
        self.layout.arm(road).crossing_length()
    }

    /// Whether traffic on `approach` must stop at its line (the rule set's sign there, or
    /// the layout's own).
    pub fn must_stop(&self, approach: Approach) -> bool {
        self.control.must_stop_at(&self.layout, approach)
    }

    /// The path of vehicle `i`.
    pub fn path(&self, i: usize) -> &Path {
        let v = &self.vehicles[i];
        self.conflicts.path(v.approach, v.route)
    }

    /// World position of vehicle `i`.
    pub fn vehicle_position(&self, i: usize) -> (f64, f64) {
        self.path(i).position(self.vehicles[i].s)
    }

    /// The unit direction of travel of vehicle `i` (its path's tangent where it is).
    pub fn vehicle_direction(&self, i: usize) -> (f64, f64) {
        self.direction_at(i, self.vehicles[i].s)
    }

    fn direction_at(&self, i: usize, s: f64) -> (f64, f64) {
        let path = self.path(i);
        let (a, b) = (path.position(s - 0.25), path.position(s + 0.25));
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let n = dx.hypot(dy).max(1e-9);
        (dx / n, dy / n)
    }

    /// The centre of vehicle `i`'s body and its direction there: half its length behind
    /// its front (its arc length `s`) along its path. What sensors and stacks report.
    pub fn body_centre(&self, i: usize) -> ((f64, f64), (f64, f64)) {
        let v = &self.vehicles[i];
        let s = v.s - v.length / 2.0;
        (self.path(i).position(s), self.direction_at(i, s))
    }

    /// World position of pedestrian `p` (on the kerb before they start or after they
    /// finish).
    pub fn pedestrian_position(&self, p: usize) -> (f64, f64) {
        let ped = &self.pedestrians[p];
        let arm = self.layout.arm(ped.road);
        let (near, far) = arm.crosswalk_band();
        let along = (near + far) / 2.0;
        // Across the road, from the kerb of the inbound lanes (`from_right`) or the other.
        let (lo, hi) = arm.crossing_span();
        let half = (hi - lo) / 2.0;
        let middle = (lo + hi) / 2.0;
        let walked = ped.walked.clamp(0.0, hi - lo);
        let offset = if ped.from_right {
            half - walked
        } else {
            walked - half
        };
        arm.point(along, middle + offset)
    }

    /// Whether pedestrian `p` is on the crosswalk now.
    pub fn pedestrian_on_crosswalk(&self, p: usize) -> bool {
        let ped = &self.pedestrians[p];
        ped.on_crosswalk(self.time, self.crossing_length(ped.road))
    }

    /// Hardest braking the road allows.
    pub fn max_brake(&self) -> f64 {
        if self.slippery {
            self.kinematics.slippery_max_brake
        } else {
            self.kinematics.max_brake
        }
    }

    /// Advances vehicle `i` by `dt` with wanted acceleration `accel` (clamped to the
    /// limits), and updates its arrival, entry and clearance times.
    pub fn move_vehicle(&mut self, i: usize, accel: f64, dt: f64) {
        let max_brake = self.max_brake();
        let k = self.kinematics.clone();
        let end = self.path(i).end;
        let (box_entry, box_exit) = (self.path(i).box_entry, self.path(i).box_exit);
        let t = self.time;
        let v = &mut self.vehicles[i];
        let a = accel.clamp(-max_brake, k.accel);
        let mut speed = (v.v + a * dt).max(0.0);
        // Turning vehicles keep to the turn speed inside the box.
        if v.route != Route::Straight && v.s >= box_entry - 2.0 && v.s <= box_exit {
            speed = speed.min(k.turn_speed.max(v.v - k.comfort_brake * dt));
        }
        let ds = (v.v + speed) / 2.0 * dt;
        v.s += ds;
        v.accel = (speed - v.v) / dt;
        v.v = speed;
        if v.arrived_at.is_none() && ((v.s > -ARRIVAL_ZONE && v.stopped()) || v.s >= 0.0) {
            v.arrived_at = Some(t + dt);
        }
        if v.s > -ARRIVAL_ZONE && v.s <= 0.5 + v.overshoot() && v.stopped() {
            v.stopped_at_line = true;
        }
        if v.entered_at.is_none() && v.s >= 0.0 {
            v.entered_at = Some(t + dt);
        }
        if v.cleared_at.is_none() && v.s >= end {
            v.cleared_at = Some(t + dt);
        }
    }

    /// Advances the pedestrians by `dt`.
    pub fn move_pedestrians(&mut self, dt: f64) {
        let t = self.time;
        for p in &mut self.pedestrians {
            if t >= p.start {
                p.walked += p.speed * dt;
            }
        }
    }

    /// Records new collisions and near misses at the current positions.
    pub fn detect_encounters(&mut self) {
        let n = self.vehicles.len();
        let positions: Vec<(f64, f64)> = (0..n).map(|i| self.vehicle_position(i)).collect();
        let active = |v: &Vehicle| v.s > -15.0 && !v.cleared();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.vehicles[i], &self.vehicles[j]);
                if !active(a) || !active(b) || (a.stopped() && b.stopped()) {
                    continue;
                }
                let d = dist(positions[i], positions[j]);
                self.record(i, Some(j), None, d, VEHICLE_COLLISION_DISTANCE);
            }
        }
        for p in 0..self.pedestrians.len() {
            if !self.pedestrian_on_crosswalk(p) {
                continue;
            }
            let pp = self.pedestrian_position(p);
            for (i, &vp) in positions.iter().enumerate() {
                if !active(&self.vehicles[i]) || self.vehicles[i].stopped() {
                    continue;
                }
                let d = dist(pp, vp);
                self.record(i, None, Some(p), d, PEDESTRIAN_COLLISION_DISTANCE);
            }
        }
    }

    fn record(&mut self, i: usize, j: Option<usize>, p: Option<usize>, d: f64, limit: f64) {
        let same = |e: &Encounter| e.vehicle == i && e.other_vehicle == j && e.pedestrian == p;
        let time = self.time;
        if d < limit {
            if !self.collisions.iter().any(same) {
                self.near_misses.retain(|e| !same(e));
                self.collisions.push(Encounter {
                    time,
                    vehicle: i,
                    other_vehicle: j,
                    pedestrian: p,
                    distance: d,
                });
            }
        } else if d < 2.0 * limit && !self.collisions.iter().any(same) {
            match self.near_misses.iter_mut().find(|e| same(e)) {
                Some(e) if d < e.distance => {
                    e.distance = d;
                    e.time = time;
                }
                Some(_) => {}
                None => self.near_misses.push(Encounter {
                    time,
                    vehicle: i,
                    other_vehicle: j,
                    pedestrian: p,
                    distance: d,
                }),
            }
        }
    }

    /// Whether every vehicle has cleared.
    pub fn all_cleared(&self) -> bool {
        self.vehicles.iter().all(Vehicle::cleared)
    }
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// The acceleration that brings a vehicle at speed `v` to rest `gap` metres ahead, or
/// `None` if it need not brake yet (the comfortable stopping distance is shorter).
pub fn braking_to_stop_in(v: f64, gap: f64, comfort: f64) -> Option<f64> {
    if gap <= 0.05 {
        return Some(f64::NEG_INFINITY);
    }
    let needed = v * v / (2.0 * gap);
    // Start braking a little before the comfortable distance would be exceeded.
    (needed >= 0.8 * comfort).then_some(-needed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::fixtures::car as vehicle;

    fn world_with(vehicles: Vec<Vehicle>) -> World {
        crate::sim::fixtures::world(Control::Uncontrolled, 0.0, vehicles)
    }

    #[test]
    fn crossing_straights_collide_when_both_drive_through() {
        let mut w = world_with(vec![
            vehicle(0, Approach::South, Route::Straight, -10.0, 8.0),
            vehicle(1, Approach::East, Route::Straight, -10.0, 8.0),
        ]);
        // Place them so both reach the conflict point together.
        let cp = w
            .conflicts
            .conflict(
                Approach::South,
                Route::Straight,
                Approach::East,
                Route::Straight,
            )
            .unwrap();
        w.vehicles[1].s = -10.0 + cp.s_b - cp.s_a;
        for _ in 0..40 {
            for i in 0..2 {
                w.move_vehicle(i, 0.0, 0.1);
            }
            w.time += 0.1;
            w.detect_encounters();
        }
        assert_eq!(w.collisions.len(), 1);
        assert!(w.collisions[0].involves_ego());
    }

    #[test]
    fn opposite_straights_pass_without_incident() {
        let mut w = world_with(vec![
            vehicle(0, Approach::South, Route::Straight, -10.0, 8.0),
            vehicle(1, Approach::North, Route::Straight, -10.0, 8.0),
        ]);
        for _ in 0..60 {
            for i in 0..2 {
                w.move_vehicle(i, 0.0, 0.1);
            }
            w.time += 0.1;
            w.detect_encounters();
        }
        assert!(w.collisions.is_empty());
        assert!(w.all_cleared());
        assert!(w.vehicles[0].arrived_at.is_some() && w.vehicles[0].entered_at.is_some());
    }

    #[test]
    fn braking_distance_rule() {
        assert!(braking_to_stop_in(8.0, 40.0, 3.0).is_none());
        let a = braking_to_stop_in(8.0, 10.0, 3.0).unwrap();
        assert!((a + 3.2).abs() < 1e-9);
    }

    #[test]
    fn slippery_roads_brake_less() {
        let mut w = world_with(vec![vehicle(
            0,
            Approach::South,
            Route::Straight,
            -30.0,
            10.0,
        )]);
        w.slippery = true;
        w.move_vehicle(0, -100.0, 1.0);
        assert!((w.vehicles[0].v - 7.0).abs() < 1e-9);
    }

    #[test]
    fn pedestrians_walk_across_their_crosswalk() {
        let mut w = world_with(vec![]);
        w.pedestrians.push(Pedestrian {
            road: Approach::North,
            start: 0.0,
            speed: 1.0,
            from_right: true,
            occluded_until_start: false,
            walked: 0.0,
        });
        let start = w.pedestrian_position(0);
        for _ in 0..5 {
            w.move_pedestrians(1.0);
            w.time += 1.0;
        }
        let end = w.pedestrian_position(0);
        assert!((dist(start, end) - 5.0).abs() < 1e-9);
        assert!(w.pedestrian_on_crosswalk(0));
        // The crosswalk lies across the north road, between the box and the stop line.
        let arm = w.layout.arm(Approach::North);
        assert!(start.1 > arm.box_edge && start.1 < arm.stop_line);
    }
}

//! Right of way in the simulator: who goes first at the intersection, by the rule set of
//! [`crate::intersection::rules`] on the simulator's reading of each vehicle (arrival in
//! seconds, commitment by its braking distance). The compliant drivers and the oracle's
//! labels both use it. For the paper's two rule sets it reads:
//!
//! 1. Pedestrians on a crosswalk in a vehicle's path go first.
//! 2. A vehicle already past its stop line goes first (it is committed).
//! 3. Otherwise the earlier arrival at the line goes first ("first come, first served";
//!    at an all-way stop, arrival counts once the vehicle has stopped). Arrivals within
//!    [`TIE_WINDOW`] seconds are a tie.
//! 4. On a tie, [`crate::intersection::tie_break`]: the vehicle on the right goes first;
//!    between opposite approaches, a left turn yields to traffic going straight or turning
//!    right; a remaining tie goes to the approach that comes first clockwise from north.
//!
//! Rules 2–4 apply only between vehicles whose paths conflict.

use super::world::{Vehicle, World};
use crate::intersection::{Claim, Control, OrderClock, TIE_WINDOW};

/// A vehicle whose expected arrival is more than this many seconds away does not yet take
/// part in the order.
pub const ORDER_HORIZON: f64 = 4.0;

/// When `v` arrives or arrived at its line: the recorded arrival (on a stop-controlled arm,
/// once it has stopped), or for a vehicle still approaching, `now` plus its distance over
/// its speed (at least 1 m/s), plus a second for the stop it has still to make.
pub fn expected_arrival(v: &Vehicle, now: f64, must_stop: bool) -> f64 {
    match v.arrived_at {
        Some(t) if !must_stop || v.stopped_at_line => t,
        _ => now + v.distance_to_line().max(0.0) / v.v.max(1.0) + if must_stop { 1.0 } else { 0.0 },
    }
}

/// Whether `v` is past its line or cannot stop before it with the hardest braking.
pub fn committed(world: &World, v: &Vehicle) -> bool {
    // A late braker that came to rest past its line has not gone yet.
    if v.s >= v.overshoot() + if v.overshoot() > 0.0 { 0.3 } else { 0.0 } {
        return true;
    }
    let gap = (v.distance_to_line() - v.profile.stop_short(0.3)).max(0.01);
    v.v * v.v / (2.0 * gap) > world.max_brake()
}

/// Whether vehicle `i` must let vehicle `j` go first (their paths conflict, `j` has not
/// passed the conflict, and `j` has precedence by the rules above).
pub fn must_yield_to(world: &World, i: usize, j: usize) -> bool {
    if i == j {
        return false;
    }
    let (a, b) = (&world.vehicles[i], &world.vehicles[j]);
    if b.cleared() || a.cleared() {
        return false;
    }
    let Some(cp) = world
        .conflicts
        .conflict(a.approach, a.route, b.approach, b.route)
    else {
        return false;
    };
    // `j` has passed the conflict point with its whole length.
    if b.s > cp.s_b + 5.0 {
        return false;
    }
    // A vehicle past its line, or too fast to stop before it, has committed: it goes
    // first, and it no longer yields to anyone who has not.
    let claim = |v: &Vehicle| Claim {
        approach: v.approach,
        route: v.route,
        committed: committed(world, v),
        arrival: expected_arrival(v, world.time, world.must_stop(v.approach)),
    };
    let mut clock = OrderClock {
        now: world.time,
        tie_window: TIE_WINDOW,
        // The asking driver's critical gap: a vehicle expected later does not hold it.
        horizon: a.profile.critical_gap_s,
        standoff: false,
        traffic: world.layout.traffic(),
    };
    if world.control == Control::RightBeforeLeft {
        let waiting: Vec<Claim> = world
            .vehicles
            .iter()
            .filter(|v| !v.cleared())
            .map(claim)
            .collect();
        clock.standoff = world.control.standoff(&waiting, &clock, &world.conflicts);
    }
    world.control.yields(&claim(a), &claim(b), &clock)
}

/// Whether a pedestrian is on, or about to step onto, a crosswalk that vehicle `i` has
/// still to cross.
pub fn pedestrian_blocks(world: &World, i: usize) -> bool {
    let v = &world.vehicles[i];
    let path = world.path(i);
    world.pedestrians.iter().enumerate().any(|(p, ped)| {
        let Some((_, end)) = path.crosswalk_span(ped.road) else {
            return false;
        };
        let soon = ped.start - world.time < 1.0 && ped.walked < world.crossing_length(ped.road);
        (world.pedestrian_on_crosswalk(p) || soon) && v.s < end
    })
}

/// Whether vehicle `i` may go now under the rules: no pedestrian in its way and no
/// conflicting vehicle with precedence.
pub fn may_proceed(world: &World, i: usize) -> bool {
    !pedestrian_blocks(world, i) && (0..world.vehicles.len()).all(|j| !must_yield_to(world, i, j))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Route};
    use crate::sim::Pedestrian;
    use crate::sim::fixtures::waiting as at_line;

    fn world(control: Control, vehicles: Vec<Vehicle>) -> World {
        crate::sim::fixtures::world(control, 5.0, vehicles)
    }

    #[test]
    fn simultaneous_arrival_yields_to_the_right() {
        // Ego from the south; a vehicle from the east is on its right.
        let w = world(
            Control::AllWayStop,
            vec![
                at_line(0, Approach::South, Route::Straight, 4.0),
                at_line(1, Approach::East, Route::Straight, 4.2),
            ],
        );
        assert!(must_yield_to(&w, 0, 1));
        assert!(!must_yield_to(&w, 1, 0));
        assert!(!may_proceed(&w, 0));
        assert!(may_proceed(&w, 1));
    }

    #[test]
    fn first_come_first_served() {
        let w = world(
            Control::Uncontrolled,
            vec![
                at_line(0, Approach::South, Route::Straight, 2.0),
                at_line(1, Approach::East, Route::Straight, 4.0),
            ],
        );
        assert!(may_proceed(&w, 0));
        assert!(must_yield_to(&w, 1, 0));
    }

    #[test]
    fn left_turn_yields_to_oncoming() {
        let w = world(
            Control::Uncontrolled,
            vec![
                at_line(0, Approach::South, Route::Left, 4.0),
                at_line(1, Approach::North, Route::Straight, 4.3),
            ],
        );
        assert!(must_yield_to(&w, 0, 1));
        assert!(!must_yield_to(&w, 1, 0));
    }

    #[test]
    fn non_conflicting_paths_never_yield() {
        let w = world(
            Control::Uncontrolled,
            vec![
                at_line(0, Approach::South, Route::Straight, 4.0),
                at_line(1, Approach::North, Route::Straight, 1.0),
            ],
        );
        assert!(may_proceed(&w, 0) && may_proceed(&w, 1));
    }

    #[test]
    fn pedestrians_go_first() {
        let mut w = world(
            Control::Uncontrolled,
            vec![at_line(0, Approach::South, Route::Straight, 4.0)],
        );
        w.pedestrians.push(Pedestrian {
            road: Approach::North,
            start: 4.0,
            speed: 1.3,
            from_right: true,
            occluded_until_start: false,
            walked: 1.0,
        });
        assert!(
            pedestrian_blocks(&w, 0),
            "the ego's exit crosswalk is occupied"
        );
        assert!(!may_proceed(&w, 0));
    }

    #[test]
    fn a_vehicle_in_the_box_goes_first() {
        let mut late = at_line(1, Approach::East, Route::Straight, 4.9);
        late.s = 5.0;
        late.v = 6.0;
        late.entered_at = Some(4.9);
        let w = world(
            Control::Uncontrolled,
            vec![at_line(0, Approach::South, Route::Straight, 1.0), late],
        );
        assert!(must_yield_to(&w, 0, 1));
    }

    #[test]
    fn right_before_left_breaks_a_four_way_standoff_by_arrival() {
        use Approach::*;
        // Three arms waiting: the one with nobody on its right goes (the north, whose
        // right is the west), whoever came first.
        let three = world(
            Control::RightBeforeLeft,
            vec![
                at_line(0, South, Route::Straight, 1.0),
                at_line(1, East, Route::Straight, 2.0),
                at_line(2, North, Route::Straight, 4.0),
            ],
        );
        let free: Vec<bool> = (0..3).map(|i| may_proceed(&three, i)).collect();
        assert_eq!(free, [false, false, true]);
        // A vehicle on every arm: each has someone on its right, so the earliest goes.
        let four = world(
            Control::RightBeforeLeft,
            vec![
                at_line(0, South, Route::Straight, 2.0),
                at_line(1, East, Route::Straight, 0.5),
                at_line(2, North, Route::Straight, 4.0),
                at_line(3, West, Route::Straight, 3.0),
            ],
        );
        let free: Vec<bool> = (0..4).map(|i| may_proceed(&four, i)).collect();
        assert_eq!(free, [false, true, false, false]);
        // First come, first served has no standoff to break: the same order.
        let fcfs = World {
            control: Control::Uncontrolled,
            ..four.clone()
        };
        let free: Vec<bool> = (0..4).map(|i| may_proceed(&fcfs, i)).collect();
        assert_eq!(free, [false, true, false, false]);
    }
}

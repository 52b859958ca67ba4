//! The oracle: the correct recommendation at a moment, from the true state and the true
//! intents of everyone (routes, compliance, hidden pedestrians).
//!
//! * **STOP** when the law or a person demands a halt: a pedestrian is on (or stepping
//!   onto) a crosswalk the ego has still to cross, or at an all-way stop the ego has not yet
//!   made its stop.
//! * **YIELD** when someone else goes first: a conflicting vehicle has right of way over the
//!   ego (the simulator's right of way, `rules.rs`), or a stop-runner on a conflicting path will reach the
//!   conflict before the ego could clear it, even when the ego has right of way.
//! * **GO** otherwise, and always once the ego is inside the box (the way out is through).
//!
//! Each other vehicle's true intent relative to the ego is [`Intent::Yield`] when it will let
//! the ego go first, otherwise [`Intent::Proceed`] (straight) or [`Intent::Turn`].

use super::rules::{must_yield_to, pedestrian_blocks};
use super::world::World;
use crate::intersection::Intent;
use crate::pomdp::right_of_way::RowAction;
use serde::{Deserialize, Serialize};

/// The oracle's label of one moment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Label {
    /// The correct recommendation.
    pub action: RowAction,
    /// `(vehicle id, true intent)` for every other vehicle that has not cleared.
    pub intents: Vec<(usize, Intent)>,
}

/// Seconds a stop-runner's arrival at the conflict may trail the ego's and still force the
/// ego to wait.
pub const RUNNER_MARGIN: f64 = 3.0;

/// Whether a stop-runner on a conflicting path threatens the ego.
fn runner_threat(world: &World) -> bool {
    let ego = &world.vehicles[0];
    world.vehicles.iter().skip(1).any(|v| {
        if !v.stop_runner || v.cleared() {
            return false;
        }
        let Some(cp) = world
            .conflicts
            .conflict(ego.approach, ego.route, v.approach, v.route)
        else {
            return false;
        };
        if v.s > cp.s_b + 5.0 || ego.s > cp.s_a + 5.0 {
            return false;
        }
        let runner_eta = (cp.s_b - v.s).max(0.0) / v.v.max(1.0);
        let ego_eta = (cp.s_a - ego.s).max(0.0) / ego.v.max(world.kinematics.turn_speed);
        runner_eta < ego_eta + RUNNER_MARGIN
    })
}

/// The correct recommendation and the true intents, or `None` once the ego has cleared.
pub fn label(world: &World) -> Option<Label> {
    let ego = &world.vehicles[0];
    if ego.cleared() {
        return None;
    }
    let in_box = ego.s >= world.path(0).box_entry;
    let action = if in_box {
        RowAction::Go
    } else if pedestrian_blocks(world, 0)
        || (world.must_stop(ego.approach) && !ego.stopped_at_line && ego.s < 0.0)
    {
        RowAction::Stop
    } else if runner_threat(world) || (1..world.vehicles.len()).any(|j| must_yield_to(world, 0, j))
    {
        RowAction::Yield
    } else {
        RowAction::Go
    };
    let intents = world
        .vehicles
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, v)| !v.cleared())
        .map(|(j, v)| {
            let yields = !v.stop_runner && v.s < 0.0 && must_yield_to(world, j, 0);
            (
                j,
                if yields {
                    Intent::Yield
                } else {
                    Intent::going(v.route)
                },
            )
        })
        .collect();
    Some(Label { action, intents })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Control, Route};
    use crate::sim::fixtures::{car, waiting};
    use crate::sim::{Pedestrian, Vehicle};

    fn world(control: Control, vehicles: Vec<Vehicle>) -> World {
        crate::sim::fixtures::world(control, 6.0, vehicles)
    }

    #[test]
    fn simultaneous_arrival_the_vehicle_on_the_right_goes_first() {
        let w = world(
            Control::AllWayStop,
            vec![
                waiting(0, Approach::South, Route::Straight, 5.0),
                waiting(1, Approach::East, Route::Straight, 5.3),
            ],
        );
        let l = label(&w).unwrap();
        assert_eq!(l.action, RowAction::Yield);
        assert_eq!(l.intents, vec![(1, Intent::Proceed)]);
        // Seen from the other side: the ego on the right goes, the other yields.
        let w = world(
            Control::AllWayStop,
            vec![
                waiting(0, Approach::East, Route::Straight, 5.0),
                waiting(1, Approach::South, Route::Straight, 5.3),
            ],
        );
        let l = label(&w).unwrap();
        assert_eq!(l.action, RowAction::Go);
        assert_eq!(l.intents, vec![(1, Intent::Yield)]);
    }

    #[test]
    fn a_pedestrian_in_the_path_means_stop() {
        let mut w = world(
            Control::Uncontrolled,
            vec![car(0, Approach::South, Route::Left, -12.0, 8.0)],
        );
        // The ego turns left from the south into the west road: that crosswalk is in its path.
        w.pedestrians.push(Pedestrian {
            road: Approach::West,
            start: 5.0,
            speed: 1.2,
            from_right: false,
            occluded_until_start: true,
            walked: 1.0,
        });
        assert_eq!(label(&w).unwrap().action, RowAction::Stop);
        // On a crosswalk it does not use, the pedestrian changes nothing.
        w.pedestrians[0].road = Approach::East;
        assert_eq!(label(&w).unwrap().action, RowAction::Go);
    }

    #[test]
    fn a_left_turn_yields_to_oncoming_straight_traffic() {
        let w = world(
            Control::Uncontrolled,
            vec![
                car(0, Approach::South, Route::Left, -3.0, 5.0),
                car(1, Approach::North, Route::Straight, -4.0, 5.0),
            ],
        );
        let l = label(&w).unwrap();
        assert_eq!(l.action, RowAction::Yield);
        assert_eq!(l.intents, vec![(1, Intent::Proceed)]);
    }

    #[test]
    fn the_ego_waits_for_a_stop_runner_despite_having_right_of_way() {
        // The ego arrived first and has right of way ...
        let mut runner = car(1, Approach::East, Route::Straight, -14.0, 9.0);
        let w = world(
            Control::AllWayStop,
            vec![
                waiting(0, Approach::South, Route::Straight, 2.0),
                runner.clone(),
            ],
        );
        assert_eq!(
            label(&w).unwrap().action,
            RowAction::Go,
            "a compliant driver would stop"
        );
        // ... but the other driver will not stop.
        runner.stop_runner = true;
        let w = world(
            Control::AllWayStop,
            vec![waiting(0, Approach::South, Route::Straight, 2.0), runner],
        );
        let l = label(&w).unwrap();
        assert_eq!(l.action, RowAction::Yield);
        assert_eq!(l.intents, vec![(1, Intent::Proceed)]);
    }

    #[test]
    fn an_all_way_stop_is_a_stop() {
        let w = world(
            Control::AllWayStop,
            vec![car(0, Approach::South, Route::Straight, -6.0, 5.0)],
        );
        assert_eq!(label(&w).unwrap().action, RowAction::Stop);
        let w = world(
            Control::AllWayStop,
            vec![waiting(0, Approach::South, Route::Straight, 5.0)],
        );
        assert_eq!(label(&w).unwrap().action, RowAction::Go);
    }

    #[test]
    fn no_label_after_the_ego_clears() {
        let mut ego = car(0, Approach::South, Route::Straight, 40.0, 8.0);
        ego.cleared_at = Some(5.0);
        assert!(label(&world(Control::Uncontrolled, vec![ego])).is_none());
    }
}
